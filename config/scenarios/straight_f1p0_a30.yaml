# Straight swimming, open loop, gait 1.0 Hz / 30 deg (model.md §8.2 speed table).
duration_s: 60.0
controller: {type: none}
gait: {frequency_hz: 1.0, amplitude_deg: 30.0}

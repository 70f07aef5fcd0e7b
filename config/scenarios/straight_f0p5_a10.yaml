# Straight swimming, open loop, gait 0.5 Hz / 10 deg (model.md §8.2 speed table).
duration_s: 60.0
controller: {type: none}
gait: {frequency_hz: 0.5, amplitude_deg: 10.0}

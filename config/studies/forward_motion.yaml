# Forward motion over the gait grid (thesis ch. 3; model.md V1-V4): straight swimming from
# rest, tail offset 0, for each tail-beat frequency and amplitude. Read mean_surge_m_s and
# strouhal in the last third of each run.
name: forward_motion
base: ../scenarios/straight_f1p0_a20.yaml
grid:
  gait.frequency_hz: [0.5, 1.0, 1.5]
  gait.amplitude_deg: [10.0, 20.0, 30.0]

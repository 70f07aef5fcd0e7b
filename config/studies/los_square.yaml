# The 10 m LOS square with PID and SMC under each guidance law (thesis ch. 5.3; model.md V15).
# Read mission_time_s, cross_track_mean_m and cross_track_max_m.
name: los_square
base: ../scenarios/square_mission.yaml
grid:
  controller.type: [pid, smc]
  guidance.law: [pursuit, lookahead, ilos, alos]

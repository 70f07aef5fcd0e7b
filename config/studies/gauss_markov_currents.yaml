# The square mission in orthogonal and opposite Gauss-Markov currents (thesis ch. 6.3;
# model.md section 7.4), 20 seeds each: mean 0.05 m/s, std about 15 % of the mean, bounded
# at 0.1 m/s. Read mission_time_s and cross_track_mean_m, mean and 95 % CI across seeds.
name: gauss_markov_currents
base: ../scenarios/square_mission_current_orthogonal.yaml
grid:
  controller.type: [pid, smc]
  current.direction_deg: [90.0, 180.0]
seeds: 20

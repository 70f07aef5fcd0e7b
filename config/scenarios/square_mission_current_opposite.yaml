# The square mission (PID, pursuit LOS) in a Gauss-Markov current opposite to the first leg
# (model.md §7.4): mean 0.05 m/s towards 180 deg, std about 15 % of the mean.
duration_s: 600.0
controller: {type: pid}
guidance: {law: pursuit, acceptance_radius_m: 1.7}
waypoints:
  - {north_m: 10.0, east_m: 0.0}
  - {north_m: 10.0, east_m: 10.0}
  - {north_m: 0.0, east_m: 10.0}
  - {north_m: 0.0, east_m: 0.0}
current:
  model: gauss_markov
  speed_m_s: 0.05
  direction_deg: 180.0
  mu: 0.05
  sigma: 0.0024
  speed_max_m_s: 0.10
  seed: 11

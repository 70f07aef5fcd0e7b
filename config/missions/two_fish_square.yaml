# Two fish in one world: the 10 m square mission, side by side 20 m apart, one with PID and
# one with sliding mode, in one Gauss-Markov current. Time and the current are the world's;
# each vehicle may set controller, guidance, initial, waypoints, gait, model and servo.
duration_s: 400.0
controller: {type: pid}
guidance: {law: pursuit, acceptance_radius_m: 1.7}
current: {model: gauss_markov, speed_m_s: 0.03, direction_deg: 90.0, mu: 0.05, sigma: 0.005,
          seed: 7}
waypoints:
  - {north_m: 10.0, east_m: 0.0}
  - {north_m: 10.0, east_m: 10.0}
  - {north_m: 0.0, east_m: 10.0}
  - {north_m: 0.0, east_m: 0.0}
vehicles:
  - namespace: fish1
  - namespace: fish2
    controller: {type: smc}
    initial: {east_m: 20.0}
    waypoints:
      - {north_m: 10.0, east_m: 20.0}
      - {north_m: 10.0, east_m: 30.0}
      - {north_m: 0.0, east_m: 30.0}
      - {north_m: 0.0, east_m: 20.0}

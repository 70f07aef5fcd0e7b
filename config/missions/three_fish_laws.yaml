# Three fish, one 15 m straight-line mission each, 15 m apart, under one cross current: the
# guidance laws compared in the same water (pursuit, lookahead LOS, integral LOS), as the thesis
# compared them one run at a time.
duration_s: 150.0
controller: {type: pid}
guidance: {acceptance_radius_m: 1.7, lookahead_m: 3.0}
current: {model: constant, speed_m_s: 0.04, direction_deg: 90.0}
vehicles:
  - namespace: pursuit
    guidance: {law: pursuit}
    waypoints: [{north_m: 15.0, east_m: 0.0}]
  - namespace: lookahead
    guidance: {law: lookahead}
    initial: {east_m: 15.0}
    waypoints: [{north_m: 15.0, east_m: 15.0}]
  - namespace: ilos
    guidance: {law: ilos}
    initial: {east_m: 30.0}
    waypoints: [{north_m: 15.0, east_m: 30.0}]

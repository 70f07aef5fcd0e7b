# The 10 m square waypoint mission with pursuit LOS and the sliding-mode controller.
duration_s: 400.0
controller: {type: smc}
guidance: {law: pursuit, acceptance_radius_m: 1.7}
waypoints:
  - {north_m: 10.0, east_m: 0.0}
  - {north_m: 10.0, east_m: 10.0}
  - {north_m: 0.0, east_m: 10.0}
  - {north_m: 0.0, east_m: 0.0}

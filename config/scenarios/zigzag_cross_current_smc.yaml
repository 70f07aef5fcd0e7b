# A zig-zag northwards (legs 39 deg either side of north) in a constant 0.15 m/s current
# towards the east, with the sliding-mode controller and pursuit LOS (issue 15). The legs
# against the current need a crab angle of about 50 deg. With the ground-referenced sway of
# odom on its sliding surface, SMC used to settle at yaw +44 deg against a reference of
# -116 deg, offset near 0, for the whole run; its surface now takes the sway relative to the
# water (estimated), and the mission completes in about 570 s.
duration_s: 700.0
controller: {type: smc}
guidance: {law: pursuit, acceptance_radius_m: 1.7}
waypoints:
  - {north_m: 10.0, east_m: 8.0}
  - {north_m: 20.0, east_m: 0.0}
  - {north_m: 30.0, east_m: 8.0}
  - {north_m: 40.0, east_m: 0.0}
current:
  model: constant
  speed_m_s: 0.15
  direction_deg: 90.0

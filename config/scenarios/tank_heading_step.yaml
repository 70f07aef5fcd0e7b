# A first check in the tank or with the servo in the loop (robosalmon mission --hil): 10 s at the
# cruise gait, a 20 deg heading step at t = 3 s, PID.
duration_s: 10.0
heading_steps:
  - {t_s: 3.0, yaw_deg: 20.0}

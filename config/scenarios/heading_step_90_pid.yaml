# Heading step of 90 deg with the PID controller, from cruise (model.md §5.3).
duration_s: 90.0
initial: {u_m_s: 0.19}
controller: {type: pid}
heading_steps:
  - {t_s: 5.0, yaw_deg: 90.0}

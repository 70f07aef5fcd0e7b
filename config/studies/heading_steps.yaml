# Small and large heading steps with PID and SMC (thesis ch. 4.3; model.md V14): the step at
# t = 5 s from cruise. Read overshoot_deg, settling_time_s (2 deg), rise_time_s,
# offset_rms_deg and servo_energy_j.
name: heading_steps
base: ../scenarios/heading_step_45_pid.yaml
grid:
  controller.type: [pid, smc]
  heading_steps:
    - [{t_s: 5.0, yaw_deg: 20.0}]
    - [{t_s: 5.0, yaw_deg: 45.0}]
    - [{t_s: 5.0, yaw_deg: 90.0}]
    - [{t_s: 5.0, yaw_deg: 180.0}]

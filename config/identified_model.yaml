# Linear steering model identified from the simulator at the cruise gait (1 Hz, 20 deg),
# written by `robosalmon identify --write` (robosalmon_ros/commands/identify.py).
# pid_design holds the default PID gains (scenario key controller.pid; this file is
# their one home), designed on K and T + tau_f (the recoil filter);
# the SMC gains are designed at load time on A and b from controller.smc.poles.
nomoto_k: 0.663423        # 1/s
nomoto_t_s: 0.055000
speed_m_s: 0.191233
a_matrix:                # x = [v, r, psi], NED/FRD
  - [-0.221059, 0.239383, 0.000000]
  - [-0.163979, -3.131710, 0.000000]
  - [0.000000, 1.000000, 0.000000]
b_vector: [-0.297015, 2.066954, 0.000000]
pid_design:               # pole placement on the Nomoto model
  omega_n: 0.6
  zeta: 1.6
  kp: 0.301165
  ki: 0.018070
  kd: 0.098881

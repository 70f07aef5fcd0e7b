# State of the tail: servo, tendon-driven joints, fin and the forces it produces (body frame).
std_msgs/Header header
float64 servo_angle_rad     # measured/simulated servo shaft angle [rad]
float64 servo_rate_rad_s    # servo shaft rate [rad/s]
float64 servo_current_a     # servo current [A]
float64 servo_voltage_v     # servo supply voltage [V]
float64 servo_setpoint_rad  # servo setpoint being tracked [rad]
float64[10] joint_angles_rad  # the 10 tail joint angles [rad]
float64 fin_tip_x_m         # fin tip position, body x [m]
float64 fin_tip_y_m         # fin tip position, body y [m]
float64 fin_angle_rad       # fin angle [rad]
float64 thrust_n            # surge force as applied, after calibration [N]
float64 lateral_force_n     # lateral force [N]
float64 yaw_moment_n_m      # yaw moment [N m]

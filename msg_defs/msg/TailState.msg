# State of the tail: servo, tendon-driven joints, fin and the forces it produces.
# Servo and joint angles use the tail's own convention (positive bends the tail to starboard);
# positions, the fin angle, forces and moments are in base_link (FLU, REP-103): a tail bent to
# starboard has fin_tip_y_m < 0 and fin_angle_rad < 0.
std_msgs/Header header
float64 servo_angle_rad     # servo arm angle, positive = starboard tendon pulled [rad]
float64 servo_rate_rad_s    # servo arm rate [rad/s]
float64 servo_current_a     # motor current [A]
float64 servo_voltage_v     # motor voltage from the servo's position loop [V]
float64 servo_setpoint_rad  # servo setpoint being tracked [rad]
float64[10] joint_angles_rad  # the 10 tail joint angles, root first, positive to starboard [rad]
float64 fin_tip_x_m         # trailing-edge position, base_link x [m]
float64 fin_tip_y_m         # trailing-edge position, base_link y (port positive) [m]
float64 fin_angle_rad       # fin angle about base_link z [rad]
float64 thrust_n            # surge force of the tail as applied, after calibration [N]
float64 lateral_force_n     # lateral force of the tail, base_link y [N]
float64 yaw_moment_n_m      # yaw moment of the tail about base_link z [N m]
float64 servo_energy_j      # electrical energy drawn by the servo since the start [J]

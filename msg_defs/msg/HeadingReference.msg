# Heading reference for the heading controller.
std_msgs/Header header
float64 yaw_rad         # reference yaw, ENU (REP-103) [rad]
float64 yaw_rate_rad_s  # reference yaw rate [rad/s]

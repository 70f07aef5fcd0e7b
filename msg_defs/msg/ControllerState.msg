# Internal state of the heading controller.
std_msgs/Header header
string controller          # pid | smc
float64 heading_error_rad  # wrapped heading error [rad]
float64 integrator         # PID integrator state (0 for smc)
float64 sliding_surface    # SMC sliding surface (0 for pid)
float64 offset_rad         # commanded tail offset [rad]
bool saturated             # output at its limit

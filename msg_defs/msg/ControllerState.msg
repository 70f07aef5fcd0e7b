# Internal state of the heading controller.
std_msgs/Header header
string controller          # pid | smc | ismc | none
float64 heading_error_rad  # wrapped heading error [rad]
float64 integrator         # PID integrator state (0 for the others)
float64 sliding_surface    # SMC or ISMC sliding surface (0 for pid and none)
float64 offset_rad         # commanded tail offset [rad]
bool saturated             # output at its limit

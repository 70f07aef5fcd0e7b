# Tail-beat command: sinusoidal servo motion about a centre-line offset.
std_msgs/Header header
float64 frequency_hz   # tail-beat frequency [Hz]
float64 amplitude_rad  # servo amplitude about the offset [rad]
float64 offset_rad     # centre-line offset (steering) [rad]

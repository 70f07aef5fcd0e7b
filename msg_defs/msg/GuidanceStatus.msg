# Status of the waypoint manager / LOS guidance.
uint8 STATE_IDLE=0
uint8 STATE_ACTIVE=1
uint8 STATE_COMPLETED=2
uint8 STATE_REJECTED=3
uint8 STATE_HOLDING=4
uint8 STATE_QUEUED=5      # a path is queued and waits for the next tick (before tick 0: for sim/start)

std_msgs/Header header
uint8 state             # one of STATE_*
string law              # pursuit | lookahead | ilos | alos
uint32 active_index     # 0-based active waypoint; equals waypoint_count when done
uint32 waypoint_count   # number of waypoints in the active mission
float64 distance_m      # distance to the active waypoint [m]
float64 cross_track_m   # signed cross-track error, positive to starboard of the leg [m]
string message          # human-readable detail (e.g. why a path was rejected)

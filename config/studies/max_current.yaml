# The maximum average current the fish can handle (thesis ch. 6.3): for each controller,
# guidance law and current direction (orthogonal to the first leg: towards 90 deg; opposite
# to it: towards 180 deg), the largest constant current speed at which the square mission
# still completes within 3 times its time in still water, found by bisection to 5 mm/s.
name: max_current
base:  # the square of ../scenarios/square_mission.yaml, with time for 3x its still-water time
  duration_s: 700.0
  guidance: {acceptance_radius_m: 1.7}
  waypoints:
    - {north_m: 10.0, east_m: 0.0}
    - {north_m: 10.0, east_m: 10.0}
    - {north_m: 0.0, east_m: 10.0}
    - {north_m: 0.0, east_m: 0.0}
  current: {model: constant}
grid:
  controller.type: [pid, smc]
  guidance.law: [pursuit, lookahead]
  current.direction_deg: [90.0, 180.0]
search:
  key: current.speed_m_s
  low: 0.0
  high: 0.25
  tolerance: 0.005
  max_time_factor: 3.0

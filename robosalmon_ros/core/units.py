"""Unit conversions the package shares."""

NS_PER_S = 1_000_000_000  # nanoseconds a second: ROS stamps, bag log times, tick lengths

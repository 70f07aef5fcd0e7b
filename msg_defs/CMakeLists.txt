cmake_minimum_required(VERSION 3.16)
project(robosalmon_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TailCommand.msg"
  "msg/TailState.msg"
  "msg/HeadingReference.msg"
  "msg/GuidanceStatus.msg"
  "msg/ControllerState.msg"
  "action/FollowWaypoints.action"
  DEPENDENCIES std_msgs geometry_msgs nav_msgs action_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

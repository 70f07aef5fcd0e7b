"""The simulated RoboSalmon graph (what `robosalmon mission` starts), for a full ROS 2 install:

    ros2 launch robosalmon_ros sim.launch.py namespace:=/robosalmon

Parameters come from config/sim.yaml (installed under share/robosalmon_ros/config). The plant
waits at tick 0 (start: on_request): send the mission (`robosalmon waypoints --namespace NS
--point X,Y ...`, or a nav_msgs/Path on <namespace>/waypoints, frame map), then
`robosalmon start --namespace NS`.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

NODES = (
    ('robosalmon_ros', 'plant_simulator'),
    ('robosalmon_ros', 'current_disturbance'),
    ('robosalmon_ros', 'los_guidance'),
    ('robosalmon_ros', 'heading_controller'),
    ('robosalmon_ros', 'tail_servo_driver'),
)


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory('robosalmon_ros')
    params = os.path.join(share, 'config', 'sim.yaml')  # 'config/sim.yaml' in the source tree
    namespace = LaunchConfiguration('namespace')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='/robosalmon'),
        Node(package='robosalmon_ros', executable='plant_simulator', namespace=namespace,
             parameters=[params], output='screen'),
        Node(package='robosalmon_ros', executable='current_disturbance', namespace=namespace,
             parameters=[params], output='screen'),
        Node(package='robosalmon_ros', executable='los_guidance', namespace=namespace,
             parameters=[params], output='screen'),
        Node(package='robosalmon_ros', executable='heading_controller', namespace=namespace,
             parameters=[params], output='screen'),
        Node(package='robosalmon_ros', executable='tail_servo_driver', namespace=namespace,
             parameters=[params], output='screen'),
    ])

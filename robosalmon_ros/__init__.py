"""robosalmon_ros: ROS 2 autonomy stack and simulator for the RoboSalmon biomimetic AUV."""

__version__ = '0.1.0'

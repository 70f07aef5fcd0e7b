"""The RViz side of a vehicle node (the plant in simulation, hardware_bridge on the vehicle):
``robot_description`` (latched, once), ``tail/joint_states`` and ``markers``, the last two only
while something subscribes.

Whether anybody reads is asked of the graph every READERS_CHECK_S (wall), not every tick: a
lock-step plant ticks a thousand times a second. In lock-step the joint states go out at most
VIEW_RATE_HZ of wall time (a viewer needs no more, and the graph runs many times faster than
real time); the markers at most MARKERS_RATE_HZ, and only when they changed.
"""

import time
from typing import Any

from rclpy.node import Node
from std_msgs.msg import String

from robosalmon_ros.core.frames import ned_to_enu_position
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.view import ViewState, joint_states_bytes, markers
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.ticks import steady_clock

READERS_CHECK_S = 0.5
VIEW_RATE_HZ = 30.0
MARKERS_RATE_HZ = 2.0


class VehicleView:
    """Publishes what RViz shows of one vehicle; the node calls :meth:`update` each tick."""

    def __init__(self, node: Node, urdf: str, joint_names: tuple[str, ...],
                 acceptance_radius_m: float, lockstep: bool) -> None:
        self.node = node
        self.joint_names = joint_names
        self.lockstep = lockstep
        self.view = ViewState(acceptance_radius_m)
        self.namespace = node.get_namespace()
        description = advertise(node, topics.ROBOT_DESCRIPTION)
        description.publish(String(data=urdf))
        self.description_pub = description  # kept: a latched sample lives with its writer
        self.joints_pub = advertise(node, topics.JOINT_STATES)
        self.markers_pub = advertise(node, topics.MARKERS)
        subscribe(node, topics.WAYPOINTS, self.on_path)
        self.want_joints = False
        self.want_markers = False
        self.joints_sent_at = 0.0
        self.markers_sent_at = 0.0
        self.last_stamp_ns = 0
        node.create_timer(READERS_CHECK_S, self.check_readers, clock=steady_clock())

    def check_readers(self) -> None:
        self.want_joints = self.joints_pub.get_subscription_count() > 0
        self.want_markers = self.markers_pub.get_subscription_count() > 0
        if self.want_markers and self.view.changed:
            self.send_markers()

    def on_path(self, msg: Any) -> None:
        self.view.set_path(msg)  # the guidance node judges the path; this only draws it

    def update(self, stamp_ns: int, north_m: float, east_m: float,
               joint_angles_rad: tuple[float, ...]) -> None:
        """The tick's position (NED) and tail joints (the tail's convention: positive to
        starboard, the URDF's too)."""
        self.last_stamp_ns = stamp_ns
        x, y, _ = ned_to_enu_position(north_m, east_m, 0.0)
        self.view.add_position(x, y)
        if not (self.want_joints or self.want_markers):
            return
        now = time.monotonic()
        if self.want_joints and (not self.lockstep
                                 or now - self.joints_sent_at >= 1.0 / VIEW_RATE_HZ):
            self.joints_sent_at = now
            self.joints_pub.publish(joint_states_bytes(self.joint_names, joint_angles_rad,
                                                       stamp_ns))
        if (self.want_markers and self.view.changed
                and now - self.markers_sent_at >= 1.0 / MARKERS_RATE_HZ):
            self.send_markers()

    def send_markers(self) -> None:
        self.markers_sent_at = time.monotonic()
        self.view.changed = False
        self.markers_pub.publish(markers(self.view, self.namespace, self.last_stamp_ns))

"""Translation between ROS messages (ENU ``map``, FLU ``base_link``) and the core (NED, FRD).

Every frame conversion goes through :mod:`robosalmon_ros.core.frames`.
"""

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from numpy.typing import NDArray
from sensor_msgs.msg import JointState

from robosalmon_ros.core import frames
from robosalmon_ros.core.errors import GuidanceError
from robosalmon_ros.core.guidance import Waypoint

if TYPE_CHECKING:
    from robosalmon_ros.core.plant import PlantOutputs

WORLD_FRAME = 'map'
BODY_FRAME = 'base_link'
SERVO_JOINT = 'tail_servo'


@dataclass(frozen=True)
class Measurement:
    """What the core's guidance and controllers need from ``odom``, in NED/FRD."""

    north_m: float
    east_m: float
    down_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    u_m_s: float
    v_m_s: float
    w_m_s: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    north_rate_m_s: float
    east_rate_m_s: float

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in self.__dict__.values())


def odometry_from_state(x: NDArray[np.float64], stamp: Time) -> Odometry:
    """Odometry (map/ENU, twist in base_link/FLU) from a kernel state vector (NED/FRD)."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    pos = msg.pose.pose.position
    pos.x, pos.y, pos.z = frames.ned_to_enu_position(float(x[0]), float(x[1]), float(x[2]))
    q = frames.ned_euler_to_enu_quaternion(float(x[3]), float(x[4]), float(x[5]))
    ori = msg.pose.pose.orientation
    ori.x, ori.y, ori.z, ori.w = q
    lin = msg.twist.twist.linear
    lin.x, lin.y, lin.z = frames.frd_to_flu_vector(float(x[6]), float(x[7]), float(x[8]))
    ang = msg.twist.twist.angular
    ang.x, ang.y, ang.z = frames.frd_to_flu_vector(float(x[9]), float(x[10]), float(x[11]))
    return msg


def measurement_from_odometry(msg: Odometry) -> Measurement:
    """NED/FRD measurement from Odometry; the ground velocity from body velocity and attitude."""
    p = msg.pose.pose.position
    north, east, down = frames.enu_to_ned_position(p.x, p.y, p.z)
    o = msg.pose.pose.orientation
    roll, pitch, yaw = frames.enu_quaternion_to_ned_euler(o.x, o.y, o.z, o.w)
    lin = msg.twist.twist.linear
    ang = msg.twist.twist.angular
    u, v, w = frames.flu_to_frd_vector(lin.x, lin.y, lin.z)
    pr, qr, rr = frames.flu_to_frd_vector(ang.x, ang.y, ang.z)
    n_dot, e_dot, _ = frames.body_to_ned_velocity(roll, pitch, yaw, u, v, w)
    return Measurement(north, east, down, roll, pitch, yaw, u, v, w, pr, qr, rr, n_dot, e_dot)


def waypoints_from_path(msg: Path) -> tuple[Waypoint, ...]:
    """NED waypoints from a nav_msgs/Path in ``map`` (ENU); z and orientation are ignored.

    Raises:
        GuidanceError: wrong frame id (header or pose), or a non-finite coordinate.
    """
    if msg.header.frame_id != WORLD_FRAME:
        raise GuidanceError(f'path frame_id is {msg.header.frame_id!r}, expected {WORLD_FRAME!r}')
    out = []
    for i, pose in enumerate(msg.poses):
        if pose.header.frame_id not in ('', WORLD_FRAME):
            raise GuidanceError(f'pose {i} frame_id is {pose.header.frame_id!r}, expected '
                                f'{WORLD_FRAME!r} or empty')
        x, y = pose.pose.position.x, pose.pose.position.y
        if not (math.isfinite(x) and math.isfinite(y)):
            raise GuidanceError(f'pose {i} is not finite: ({x}, {y})')
        north, east, _ = frames.enu_to_ned_position(x, y, 0.0)
        out.append(Waypoint(north, east))
    return tuple(out)


def path_from_waypoints(waypoints: tuple[Waypoint, ...], stamp: Time) -> Path:
    """A nav_msgs/Path in ``map`` (ENU) from NED waypoints."""
    from geometry_msgs.msg import PoseStamped

    msg = Path()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = stamp
    for wp in waypoints:
        pose = PoseStamped()
        pose.header.frame_id = WORLD_FRAME
        pose.header.stamp = stamp
        x, y, _ = frames.ned_to_enu_position(wp.north_m, wp.east_m, 0.0)
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def current_message(current_ned: NDArray[np.float64], stamp: Time) -> TwistStamped:
    """env/current: the water velocity in ``map`` (ENU)."""
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = WORLD_FRAME
    lin = msg.twist.linear
    lin.x, lin.y, lin.z = frames.ned_to_enu_position(
        float(current_ned[0]), float(current_ned[1]), float(current_ned[2]))
    return msg


def current_from_message(msg: TwistStamped) -> NDArray[np.float64]:
    """NED water velocity from env/current."""
    lin = msg.twist.linear
    return np.array(frames.enu_to_ned_position(lin.x, lin.y, lin.z))


def joint_state(position_rad: float, velocity_rad_s: float, stamp: Time) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = [SERVO_JOINT]
    msg.position = [float(position_rad)]
    msg.velocity = [float(velocity_rad_s)]
    return msg


def servo_from_joint_state(msg: JointState) -> tuple[float, float]:
    """(angle, rate) of the ``tail_servo`` joint; ValueError when the joint is absent."""
    if SERVO_JOINT not in msg.name:
        raise ValueError(f'joint {SERVO_JOINT!r} not in {list(msg.name)}')
    i = list(msg.name).index(SERVO_JOINT)
    angle = float(msg.position[i]) if i < len(msg.position) else math.nan
    rate = float(msg.velocity[i]) if i < len(msg.velocity) else 0.0
    return angle, rate


def wrench_message(out: 'PlantOutputs', stamp: Time) -> WrenchStamped:
    """tail/wrench: the tail's force and moment on the body, base_link (FLU)."""
    msg = WrenchStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = BODY_FRAME
    f = msg.wrench.force
    f.x, f.y, f.z = frames.frd_to_flu_vector(out.thrust_n, out.lateral_force_n, 0.0)
    t = msg.wrench.torque
    t.x, t.y, t.z = frames.frd_to_flu_vector(0.0, 0.0, out.yaw_moment_n_m)
    return msg

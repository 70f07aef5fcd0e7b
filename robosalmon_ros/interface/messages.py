"""Translation between ROS messages (ENU ``map``, FLU ``base_link``) and the core (NED, FRD).

Every frame conversion goes through :mod:`robosalmon_ros.core.frames`.
"""

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Path
from numpy.typing import NDArray

from robosalmon_ros.core import frames
from robosalmon_ros.core.errors import GuidanceError
from robosalmon_ros.core.guidance import Waypoint
from robosalmon_ros.interface import wire

if TYPE_CHECKING:
    from sensor_msgs.msg import Imu

    from robosalmon_ros.core.plant import PlantOutputs

WORLD_FRAME = 'map'
BODY_FRAME = 'base_link'
SERVO_JOINT = 'tail_servo'


class Measurement(NamedTuple):
    """What the core's guidance and controllers need from ``odom``, in NED/FRD (a NamedTuple:
    two nodes build one every tick, and a tuple is quicker to build than a frozen dataclass)."""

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
        return all(map(math.isfinite, self))


def odometry_bytes(x: NDArray[np.float64], stamp_ns: int) -> bytes:
    """Serialized Odometry (map/ENU, twist in base_link/FLU) from a kernel state (NED/FRD)."""
    position = frames.ned_to_enu_position(float(x[0]), float(x[1]), float(x[2]))
    q = frames.ned_euler_to_enu_quaternion(float(x[3]), float(x[4]), float(x[5]))
    linear = frames.frd_to_flu_vector(float(x[6]), float(x[7]), float(x[8]))
    angular = frames.frd_to_flu_vector(float(x[9]), float(x[10]), float(x[11]))
    return wire.encode_odometry(stamp_ns, WORLD_FRAME, BODY_FRAME, (*position, *q),
                                (*linear, *angular))


# odom beyond these is no vehicle's (a bug, a fuzzer): its readers keep their last safe state
ODOM_MAX_POSITION_M = 1e7  # beyond the Earth's radius
ODOM_MAX_SPEED_M_S = 100.0
ODOM_MAX_RATE_RAD_S = 100.0
ODOM_QUATERNION_TOLERANCE = 1e-3


def odometry_problem(odom: wire.Odometry) -> str | None:
    """Why an odom is not a vehicle's state (None: it can be): a value that is not finite, a
    position, speed or rate beyond the ODOM_MAX_* bounds, an orientation that is no unit
    quaternion."""
    numbers = (*odom.position, *odom.orientation, *odom.linear, *odom.angular)
    if not all(math.isfinite(x) for x in numbers):
        return 'odom has a value that is not finite'
    if max(abs(x) for x in odom.position) > ODOM_MAX_POSITION_M:
        return f'odom position {odom.position} is beyond {ODOM_MAX_POSITION_M:g} m'
    if max(abs(x) for x in odom.linear) > ODOM_MAX_SPEED_M_S:
        return f'odom velocity {odom.linear} is beyond {ODOM_MAX_SPEED_M_S:g} m/s'
    if max(abs(x) for x in odom.angular) > ODOM_MAX_RATE_RAD_S:
        return f'odom rates {odom.angular} are beyond {ODOM_MAX_RATE_RAD_S:g} rad/s'
    if abs(math.sqrt(sum(q * q for q in odom.orientation)) - 1.0) > ODOM_QUATERNION_TOLERANCE:
        return f'odom orientation {odom.orientation} is not a unit quaternion'
    return None


def measurement_from_odometry(odom: wire.Odometry) -> Measurement:
    """NED/FRD measurement from Odometry; the ground velocity from body velocity and attitude.
    The values are taken as they are (a node that steers by them checks
    :func:`odometry_problem`: :func:`odom_from_bytes`).

    Raises:
        WireError: the frames are not ``map`` and ``base_link``.
    """
    if odom.frame_id != WORLD_FRAME or odom.child_frame_id != BODY_FRAME:
        raise wire.WireError(f'odom frames are {odom.frame_id!r} -> {odom.child_frame_id!r}, '
                             f'expected {WORLD_FRAME!r} -> {BODY_FRAME!r}')
    north, east, down = frames.enu_to_ned_position(*odom.position)
    roll, pitch, yaw = frames.enu_quaternion_to_ned_euler(*odom.orientation)
    u, v, w = frames.flu_to_frd_vector(*odom.linear)
    pr, qr, rr = frames.flu_to_frd_vector(*odom.angular)
    n_dot, e_dot, _ = frames.body_to_ned_velocity(roll, pitch, yaw, u, v, w)
    return Measurement(north, east, down, roll, pitch, yaw, u, v, w, pr, qr, rr, n_dot, e_dot)


def odom_from_bytes(data: bytes) -> tuple[int, Measurement, str | None]:
    """(stamp ns, measurement, :func:`odometry_problem`) of a serialized ``odom``: a node that
    steers by it holds its last output for a tick whose odom has a problem, so that the tick is
    still answered. WireError when malformed or in the wrong frames."""
    odom = wire.decode_odometry(data)
    return odom.stamp_ns, measurement_from_odometry(odom), odometry_problem(odom)


def measurement_from_bytes(data: bytes) -> tuple[int, Measurement]:
    """(stamp ns, measurement) of a serialized ``odom``, its values as they are (the columns of
    a recorded run); WireError when malformed or in the wrong frames."""
    odom = wire.decode_odometry(data)
    return odom.stamp_ns, measurement_from_odometry(odom)


def waypoints_from_path(msg: Path) -> tuple[Waypoint, ...]:
    """NED waypoints from a nav_msgs/Path in ``map`` (ENU); z and orientation are ignored.

    Raises:
        GuidanceError: wrong frame id (header or pose), a non-finite coordinate, or more
            poses than a mission file may hold (MAX_RECORDS).
    """
    from robosalmon_ros.interface.parameters import MAX_RECORDS

    if len(msg.poses) > MAX_RECORDS:
        raise GuidanceError(f'the path has {len(msg.poses)} poses, more than a mission may '
                            f'have ({MAX_RECORDS})')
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


def imu_attitude(msg: 'Imu') -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """(stamp ns, NED roll/pitch/yaw rad, FRD rates p/q/r rad/s) of an ``imu/data`` message.

    Raises:
        WireError: the orientation is not a finite unit quaternion, or a rate is not finite.
    """
    q, w = msg.orientation, msg.angular_velocity
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not all(math.isfinite(v) for v in (norm, w.x, w.y, w.z)) or abs(norm - 1.0) > 1e-3:
        raise wire.WireError('imu/data orientation is not a finite unit quaternion')
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return (stamp, frames.enu_quaternion_to_ned_euler(q.x, q.y, q.z, q.w),
            frames.flu_to_frd_vector(w.x, w.y, w.z))


def path_answer(text: str, path_stamp_ns: int) -> str:
    """The message of guidance's answer to a path (QUEUED, or REJECTED): ``text``, naming the
    path by its header stamp, so that a sender takes its own path's answer and no other
    (guidance says a waiting path's QUEUED again whenever a status reader matches)."""
    return f'{text} {_path_tag(path_stamp_ns)}'


def answers_path(message: str, path_stamp_ns: int) -> bool:
    """True when a guidance status ``message`` answers the path stamped ``path_stamp_ns``."""
    return message.endswith(' ' + _path_tag(path_stamp_ns))


def _path_tag(stamp_ns: int) -> str:
    return f'(path stamp {stamp_ns} ns)'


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


def current_bytes(current_ned: NDArray[np.float64], stamp_ns: int) -> bytes:
    """Serialized env/current: the water velocity in ``map`` (ENU), TwistStamped."""
    linear = frames.ned_to_enu_position(
        float(current_ned[0]), float(current_ned[1]), float(current_ned[2]))
    return wire.encode_twist_stamped(stamp_ns, WORLD_FRAME, linear)


def current_from_twist(twist: wire.Stamped) -> NDArray[np.float64]:
    """NED water velocity from a decoded env/current.

    Raises:
        WireError: the frame is not ``map``.
    """
    if twist.frame_id != WORLD_FRAME:
        raise wire.WireError(f'env/current frame is {twist.frame_id!r}, expected '
                             f'{WORLD_FRAME!r}')
    lin = twist.values
    return np.array(frames.enu_to_ned_position(lin[0], lin[1], lin[2]))


def joint_state_bytes(position_rad: float, velocity_rad_s: float, stamp_ns: int) -> bytes:
    """Serialized JointState of the ``tail_servo`` joint."""
    return wire.encode_joint_state(stamp_ns, (SERVO_JOINT,), (float(position_rad),),
                                   (float(velocity_rad_s),))


def servo_from_joint_state(msg: wire.JointStateWire) -> tuple[float, float]:
    """(angle, rate) of the ``tail_servo`` joint; WireError when the joint is absent."""
    if SERVO_JOINT not in msg.name:
        raise wire.WireError(f'joint {SERVO_JOINT!r} not in {list(msg.name)}')
    i = msg.name.index(SERVO_JOINT)
    angle = float(msg.position[i]) if i < len(msg.position) else math.nan
    rate = float(msg.velocity[i]) if i < len(msg.velocity) else 0.0
    return angle, rate


def setpoint_from_bytes(data: bytes) -> tuple[int, float]:
    """(stamp ns, servo angle rad) of a serialized ``tail/servo_setpoint``."""
    msg = wire.decode_joint_state(data)
    return msg.stamp_ns, servo_from_joint_state(msg)[0]


def current_from_bytes(data: bytes) -> tuple[int, NDArray[np.float64]]:
    """(stamp ns, NED water velocity m/s) of a serialized ``env/current``."""
    msg = wire.decode_twist_stamped(data)
    return msg.stamp_ns, current_from_twist(msg)


def tail_state_bytes(x: NDArray[np.float64], out: 'PlantOutputs', setpoint_rad: float,
                     stamp_ns: int) -> bytes:
    """Serialized TailState: servo and joints in the tail's starboard-positive convention, fin
    position, angle, forces and moments in base_link (FLU)."""
    return wire.encode_tail_state(stamp_ns, BODY_FRAME, (
        float(x[12]), float(x[13]), out.servo_current_a, out.servo_voltage_v,
        float(setpoint_rad), *out.joint_angles_rad,
        out.fin_tip_x_m, -out.fin_tip_y_m, -out.fin_angle_rad, out.thrust_n,
        -out.lateral_force_n, -out.yaw_moment_n_m, float(x[15]),
    ))


class TailStateReading(NamedTuple):
    """A decoded TailState, fields and conventions as on the wire (see TailState.msg)."""

    servo_angle_rad: float
    servo_rate_rad_s: float
    servo_current_a: float
    servo_voltage_v: float
    servo_setpoint_rad: float
    joint_angles_rad: tuple[float, ...]
    fin_tip_x_m: float
    fin_tip_y_m: float
    fin_angle_rad: float
    thrust_n: float
    lateral_force_n: float
    yaw_moment_n_m: float
    servo_energy_j: float


def tail_state_reading(msg: wire.Stamped) -> TailStateReading:
    v = msg.values
    return TailStateReading(v[0], v[1], v[2], v[3], v[4], tuple(v[5:15]), v[15], v[16], v[17],
                            v[18], v[19], v[20], v[21])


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

"""The one place where the core's NED/FRD convention meets the wire's ENU/FLU (REP-103/105).

Inside the core: world frame NED (x north, y east, z down), body frame FRD (x forward, y starboard,
z down), yaw positive to starboard (clockwise seen from above). On the wire: world ``map`` ENU,
body ``base_link`` FLU, yaw positive counter-clockwise from east.
"""

import math

from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.jit import jit


def ned_to_enu_position(
    north_m: float, east_m: float, down_m: float
) -> tuple[float, float, float]:
    """NED position to ENU (x east, y north, z up)."""
    return east_m, north_m, -down_m


def enu_to_ned_position(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """ENU position (x east, y north, z up) to NED (north, east, down)."""
    return y_m, x_m, -z_m


def ned_yaw_to_enu_yaw(yaw_ned_rad: float) -> float:
    """NED yaw (from north, clockwise) to ENU yaw (from east, counter-clockwise), in (-pi, pi]."""
    return ssa(0.5 * math.pi - yaw_ned_rad)


def enu_yaw_to_ned_yaw(yaw_enu_rad: float) -> float:
    """ENU yaw to NED yaw, in (-pi, pi]. The map is its own inverse."""
    return ssa(0.5 * math.pi - yaw_enu_rad)


def frd_to_flu_vector(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A body-frame vector (velocity, angular rate, force, moment) from FRD to FLU."""
    return x, -y, -z


def flu_to_frd_vector(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A body-frame vector from FLU to FRD (the map is its own inverse)."""
    return x, -y, -z


def ned_euler_to_enu_quaternion(
    roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[float, float, float, float]:
    """ZYX Euler angles of FRD in NED to the quaternion (x, y, z, w) of FLU in ENU.

    Roll keeps its sign (both frames rotate about the forward axis the same way once the y and z
    axes are both flipped), pitch and yaw change sign, and yaw is measured from east.
    """
    roll = roll_rad
    pitch = -pitch_rad
    yaw = ned_yaw_to_enu_yaw(yaw_rad)
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def enu_quaternion_to_ned_euler(
    x: float, y: float, z: float, w: float
) -> tuple[float, float, float]:
    """Quaternion (x, y, z, w) of FLU in ENU to ZYX Euler (roll, pitch, yaw) of FRD in NED
    (a quaternion with a NaN gives NaN angles)."""
    roll_enu = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = 2.0 * (w * y - z * x)
    sinp = sinp if math.isnan(sinp) else max(-1.0, min(1.0, sinp))  # (min/max drop a NaN)
    pitch_enu = math.asin(sinp)
    yaw_enu = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll_enu, -pitch_enu, enu_yaw_to_ned_yaw(yaw_enu)


@jit  # the compiled closed loop's ground velocity too
def body_to_ned_velocity(
    roll_rad: float, pitch_rad: float, yaw_rad: float, u: float, v: float, w: float
) -> tuple[float, float, float]:
    """Body (FRD) velocity to NED velocity: J1(eta2) nu1 (model.md §1.3)."""
    cphi, sphi = math.cos(roll_rad), math.sin(roll_rad)
    cth, sth = math.cos(pitch_rad), math.sin(pitch_rad)
    cpsi, spsi = math.cos(yaw_rad), math.sin(yaw_rad)
    north = cpsi * cth * u + (-spsi * cphi + cpsi * sth * sphi) * v + (
        spsi * sphi + cpsi * cphi * sth) * w
    east = spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v + (
        -cpsi * sphi + sth * spsi * cphi) * w
    down = -sth * u + cth * sphi * v + cth * cphi * w
    return north, east, down

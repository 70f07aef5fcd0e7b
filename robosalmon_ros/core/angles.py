"""Angle helpers. Every angle difference in the project goes through :func:`ssa`, which is
compiled (:mod:`jit`) so the compiled closed loop calls the same function Python does."""

import math

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.jit import jit

TWO_PI = 2.0 * math.pi


@jit
def ssa(angle_rad: float) -> float:
    """Smallest signed angle: wrap ``angle_rad`` to (-pi, pi].

    Equivalent to MSS ``ssa.m`` except that +pi (not -pi) is kept, so a heading of exactly 180 deg
    stays +pi as the trajectory file convention (yaw in (-pi, pi]) requires.
    """
    wrapped: float = np.fmod(angle_rad + math.pi, TWO_PI)  # (numba has no math.fmod)
    if wrapped < 0.0:
        wrapped += TWO_PI
    wrapped -= math.pi
    if wrapped == -math.pi:
        return math.pi
    return wrapped


def wrap_deg(angle_deg: float) -> float:
    """Wrap an angle in degrees to (-180, 180]."""
    return math.degrees(ssa(math.radians(angle_deg)))


def ssa_array(angles_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`ssa` of every element (NaN stays NaN)."""
    wrapped: NDArray[np.float64] = np.mod(angles_rad + math.pi, TWO_PI) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)

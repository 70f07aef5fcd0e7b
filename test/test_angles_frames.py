"""Angle wrap (model.md §8.2 check vi) and the NED/ENU conversion module."""

import math

import numpy as np
import pytest

from robosalmon_ros.core import frames
from robosalmon_ros.core.angles import ssa, wrap_deg


@pytest.mark.parametrize(
    ('angle', 'expected'),
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3.0 * math.pi, math.pi),
        (math.radians(190.0), math.radians(-170.0)),
        (math.radians(-190.0), math.radians(170.0)),
        (math.radians(359.0), math.radians(-1.0)),
        (4.0 * math.pi + 0.1, 0.1),
    ],
)
def test_ssa_wraps_into_half_open_interval(angle: float, expected: float) -> None:
    assert ssa(angle) == pytest.approx(expected, abs=1e-12)
    assert -math.pi < ssa(angle) <= math.pi


def test_ssa_difference_across_180_deg_is_small() -> None:
    # 179 deg minus -179 deg is -2 deg, not 358 deg
    assert ssa(math.radians(179.0) - math.radians(-179.0)) == pytest.approx(math.radians(-2.0))
    assert wrap_deg(540.0) == pytest.approx(180.0)


def _rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@pytest.mark.parametrize('attitude', [(0.0, 0.0, 0.0), (0.1, -0.2, 1.0), (-0.3, 0.25, -2.9),
                                      (0.05, 0.1, math.pi)])
def test_quaternion_is_the_same_physical_rotation(attitude: tuple[float, float, float]) -> None:
    roll, pitch, yaw = attitude
    r_ned_frd = _rot_zyx(roll, pitch, yaw)
    swap = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])  # NED <-> ENU
    flip = np.diag([1.0, -1.0, -1.0])  # FRD <-> FLU
    expected = swap @ r_ned_frd @ flip
    q = frames.ned_euler_to_enu_quaternion(roll, pitch, yaw)
    assert np.allclose(_quat_matrix(*q), expected, atol=1e-12)
    back = frames.enu_quaternion_to_ned_euler(*q)
    assert back[0] == pytest.approx(roll, abs=1e-12)
    assert back[1] == pytest.approx(pitch, abs=1e-12)
    assert ssa(back[2] - yaw) == pytest.approx(0.0, abs=1e-12)


def test_positions_and_yaw_convert_both_ways() -> None:
    assert frames.ned_to_enu_position(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert frames.enu_to_ned_position(2.0, 1.0, -3.0) == (1.0, 2.0, 3.0)
    # heading north (NED 0) is ENU yaw +90 deg; east (NED 90 deg) is ENU 0
    assert frames.ned_yaw_to_enu_yaw(0.0) == pytest.approx(math.pi / 2)
    assert frames.ned_yaw_to_enu_yaw(math.pi / 2) == pytest.approx(0.0)
    assert frames.enu_yaw_to_ned_yaw(frames.ned_yaw_to_enu_yaw(-2.5)) == pytest.approx(-2.5)
    assert frames.frd_to_flu_vector(1.0, 2.0, 3.0) == (1.0, -2.0, -3.0)

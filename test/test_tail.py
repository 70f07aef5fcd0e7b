"""Tendon tail kinematics (model.md §3.2-3.4, consistency check i) and the hull strip integrals."""

import itertools
import math

import numpy as np
import pytest

from robosalmon_ros.core import kernel
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.plant import build_plant_model
from robosalmon_ros.core.tail import (
    TAB_DPHI,
    TAB_DX,
    TAB_DY,
    TAB_PHI,
    TAB_X,
    TAB_Y,
    joint_angles_rad,
    tail_geometry,
    tail_pose,
    tendon_lengths_m,
    tendon_shortening_m,
)

GEOM = tail_geometry(VehicleParams())


@pytest.mark.parametrize(('beta_deg', 'delta_mm'),
                         [(10, 3.5), (20, 6.9), (30, 10.2), (40, 13.1), (45, 14.4)])
def test_tendon_shortening_matches_spec(beta_deg: float, delta_mm: float) -> None:
    x_l, x_r = tendon_lengths_m(GEOM, math.radians(beta_deg))
    # the spec's example numbers use -min(x_l, x_r); the audited model uses max(x_l, x_r),
    # 2-3.5 % smaller
    assert -min(x_l, x_r) * 1e3 == pytest.approx(delta_mm, abs=0.06)
    active, _ = tendon_shortening_m(GEOM, math.radians(beta_deg))
    assert active == pytest.approx(max(x_l, x_r))
    assert 0.96 < active / -min(x_l, x_r) < 0.985


@pytest.mark.parametrize(('beta_deg', 'fin_deg', 'y_m', 'x_m', 'theta10_deg'), [
    (10, 13.2, 0.0505, -0.420, 2.40),
    (20, 26.1, 0.0978, -0.407, 4.71),
    (30, 38.1, 0.1389, -0.387, 6.87),
    (40, 48.8, 0.1717, -0.363, 8.77),
])
def test_kinematic_map_matches_reference_table(
    beta_deg: float, fin_deg: float, y_m: float, x_m: float, theta10_deg: float
) -> None:
    pose = tail_pose(GEOM, math.radians(beta_deg))
    # the reference table was made with the -min tendon rule: at most 4 % larger
    assert math.degrees(pose.fin_angle_rad) == pytest.approx(fin_deg, rel=0.04)
    assert pose.y_m == pytest.approx(y_m, rel=0.04)
    assert pose.x_m == pytest.approx(x_m, abs=0.006)
    assert math.degrees(pose.joint_angles_rad[-1]) == pytest.approx(theta10_deg, rel=0.04)
    thetas = pose.joint_angles_rad
    # nearer the fin bends more
    assert all(b > a for a, b in itertools.pairwise(thetas))
    assert sum(thetas) == pytest.approx(pose.fin_angle_rad)


def test_fin_angle_gain_near_zero() -> None:
    beta = 1e-4
    assert tail_pose(GEOM, beta).fin_angle_rad / beta == pytest.approx(1.32, abs=0.01)
    assert tail_pose(GEOM, beta).dphi_dbeta == pytest.approx(1.3267, abs=1e-3)


def test_total_bend_first_order() -> None:
    # sum theta ~ Delta / (l + w/2) for small bends
    beta = math.radians(5.0)
    delta, _ = tendon_shortening_m(GEOM, beta)
    thetas, _ = joint_angles_rad(GEOM, beta)
    assert sum(thetas) == pytest.approx(delta / GEOM.tendon_offset_m, rel=0.01)


@pytest.mark.parametrize('beta_deg', [0.5, 7.0, 20.0, 33.0, 45.0, 58.0])
def test_map_symmetry(beta_deg: float) -> None:
    plus = tail_pose(GEOM, math.radians(beta_deg))
    minus = tail_pose(GEOM, -math.radians(beta_deg))
    assert minus.y_m == pytest.approx(-plus.y_m, abs=1e-15)
    assert minus.x_m == pytest.approx(plus.x_m, abs=1e-15)
    assert minus.fin_angle_rad == pytest.approx(-plus.fin_angle_rad, abs=1e-15)
    assert tail_pose(GEOM, 0.0).y_m == 0.0


@pytest.mark.parametrize('beta_deg', [-41.3, -10.0, -0.01, 0.0, 0.02, 3.3, 27.77, 44.9])
def test_exact_derivatives_and_table_readback(beta_deg: float) -> None:
    beta = math.radians(beta_deg)
    pose = tail_pose(GEOM, beta)
    h = 1e-6
    hi, lo = tail_pose(GEOM, beta + h), tail_pose(GEOM, beta - h)
    if abs(beta) > 2 * h:
        assert pose.dy_dbeta == pytest.approx((hi.y_m - lo.y_m) / (2 * h), rel=1e-6)
        assert pose.dx_dbeta == pytest.approx((hi.x_m - lo.x_m) / (2 * h), abs=1e-8)
        assert pose.dphi_dbeta == pytest.approx(
            (hi.fin_angle_rad - lo.fin_angle_rad) / (2 * h), rel=1e-6)
    model = build_plant_model()
    out = np.zeros(model.table.shape[1])
    kernel.tail_lookup(model.table, model.params, beta, out)
    assert out[TAB_X] == pytest.approx(pose.x_m, abs=1e-10)
    assert out[TAB_Y] == pytest.approx(pose.y_m, abs=1e-10)
    assert out[TAB_PHI] == pytest.approx(pose.fin_angle_rad, abs=1e-10)
    assert out[TAB_DX] == pytest.approx(pose.dx_dbeta, abs=1e-7)
    assert out[TAB_DY] == pytest.approx(pose.dy_dbeta, abs=1e-7)
    assert out[TAB_DPHI] == pytest.approx(pose.dphi_dbeta, abs=1e-6)


@pytest.mark.parametrize(('v', 'c'), [(0.1, 0.0), (0.0, 0.2), (0.1, 0.05), (0.03, 0.2),
                                      (-0.05, 0.12), (0.05, -0.12), (-0.2, -0.1), (0.0, 0.0)])
def test_cross_flow_closed_form_matches_quadrature(v: float, c: float) -> None:
    t = np.linspace(-1.0, 1.0, 400001)
    s = v + c * t
    g = s * np.abs(s)
    w = np.sqrt(1.0 - t * t)
    i0, i1 = kernel.cross_flow(v, c)
    assert i0 == pytest.approx(np.trapezoid(w * g, t), abs=1e-7)
    assert i1 == pytest.approx(np.trapezoid(t * w * g, t), abs=1e-7)


def test_pure_rotation_yaw_drag_closed_form() -> None:
    # N_h = -1/2 rho C_D (8/15) a^4 b r|r| with no sway (model.md §1.8)
    a, b, r = 0.425, 0.0524, 0.3
    _, i1 = kernel.cross_flow(0.0, a * r)
    integral = 2.0 * a * a * b * i1
    assert integral == pytest.approx(8.0 / 15.0 * a**4 * b * r * abs(r), rel=1e-9)
    assert 8.0 / 15.0 * a**4 * b == pytest.approx(9.11e-4, rel=0.01)

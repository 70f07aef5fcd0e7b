"""Tendon tail: servo arm to tendon shortening, joint angles, D-H chain (model.md §3.2-3.4).

Sign convention (model.md §1.1): a servo arm angle beta > 0 shortens the starboard tendon, bends
the tail to starboard (joint angles > 0), puts the trailing edge at y > 0 and gives a fin angle
> 0.

The map depends on the servo angle only, so it is tabulated once (:func:`build_tail_table`) with
exact first derivatives and read back by cubic Hermite interpolation on the hot path.
"""

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.params import VehicleParams

# columns of the tail table (see build_tail_table)
TAB_X = 0
TAB_DX = 1
TAB_Y = 2
TAB_DY = 3
TAB_PHI = 4
TAB_DPHI = 5
TAB_SX1 = 6  # d/dbeta of sum m_k x_k
TAB_SX2 = 7  # d2/dbeta2 of sum m_k x_k
TAB_SY1 = 8
TAB_SY2 = 9
TAB_H = 10  # sum m_k (x_k y_k' - y_k x_k') + sum I_k Theta_k'
TAB_DH = 11
TAB_COLUMNS = 12

TABLE_HALF_RANGE_RAD = math.radians(60.0)
TABLE_STEP_RAD = math.radians(0.05)


@dataclass(frozen=True)
class TailGeometry:
    """Derived tendon-tail geometry (model.md §2), SI."""

    arm_radius_m: float
    servo_to_entry_m: float
    tendon_half_spacing_m: float
    neutral_tendon_m: float  # x_c
    tendon_offset_m: float  # l + w/2, lateral distance of the tendon from the spine
    pivot_to_anchor_m: float  # b_j
    joint_tendon_m: float  # l_t
    link_lengths_m: tuple[float, ...]  # 10 spine links, then the rigid fin
    joint_count: int
    tail_root_x_m: float


def tail_geometry(params: VehicleParams) -> TailGeometry:
    """Derive x_c, b_j and l_t from the assumed dimensions (model.md §2)."""
    la, ls, z = params.arm_radius_m, params.servo_to_entry_m, params.tendon_half_spacing_m
    offset = params.tendon_gap_m + 0.5 * params.joint_width_m
    b_j = math.hypot(0.5 * params.link_length_m, offset)
    links = (params.link_length_m,) * params.joint_count + (params.fin_chord_m,)
    return TailGeometry(
        arm_radius_m=la,
        servo_to_entry_m=ls,
        tendon_half_spacing_m=z,
        neutral_tendon_m=math.hypot(la - z, ls),
        tendon_offset_m=offset,
        pivot_to_anchor_m=b_j,
        joint_tendon_m=2.0 * math.sqrt(b_j * b_j - offset * offset),
        link_lengths_m=links,
        joint_count=params.joint_count,
        tail_root_x_m=params.tail_root_x_m,
    )


def tendon_lengths_m(geom: TailGeometry, beta_rad: float) -> tuple[float, float]:
    """(x_l, x_r): arm-to-entry path of each tendon minus the neutral length (eqs 3.36-3.37)."""
    la, ls, z = geom.arm_radius_m, geom.servo_to_entry_m, geom.tendon_half_spacing_m
    c, s = math.cos(beta_rad), math.sin(beta_rad)
    x_l = math.hypot(la * c - z, ls - la * s) - geom.neutral_tendon_m
    x_r = math.hypot(la * c - z, ls + la * s) - geom.neutral_tendon_m
    return x_l, x_r


def tendon_shortening_m(geom: TailGeometry, beta_rad: float) -> tuple[float, float]:
    """Shortening Delta >= 0 of the active tendon inside the tail and dDelta/dbeta.

    The active tendon is the one whose arm-to-entry path grows: Delta = max(x_l, x_r) (audit note).
    """
    la, ls, z = geom.arm_radius_m, geom.servo_to_entry_m, geom.tendon_half_spacing_m
    b = abs(beta_rad)
    c, s = math.cos(b), math.sin(b)
    dx, dy = la * c - z, ls + la * s
    length = math.hypot(dx, dy)
    d_length = (dx * (-la * s) + dy * (la * c)) / length
    sign = 1.0 if beta_rad >= 0.0 else -1.0
    return length - geom.neutral_tendon_m, sign * d_length


def joint_angles_rad(geom: TailGeometry, beta_rad: float) -> tuple[list[float], list[float]]:
    """Joint angles theta_i (root first) and d theta_i / d beta (eq. 3.38, linear distribution)."""
    delta, d_delta = tendon_shortening_m(geom, beta_rad)
    n = geom.joint_count
    total = n * (n + 1) / 2.0
    sign = 0.0 if beta_rad == 0.0 else (1.0 if beta_rad > 0.0 else -1.0)
    phi0 = math.asin(geom.tendon_offset_m / geom.pivot_to_anchor_m)
    b_j = geom.pivot_to_anchor_m
    thetas: list[float] = []
    d_thetas: list[float] = []
    for i in range(1, n + 1):
        share = i / total
        arg = (geom.joint_tendon_m - delta * share) / (2.0 * b_j)
        thetas.append(sign * (math.pi - 2.0 * phi0 - 2.0 * math.asin(arg)))
        # d/dbeta: sign * 2 / sqrt(1 - arg^2) * (dDelta share) / (2 b_j); sign * dDelta is even
        d_thetas.append(abs(d_delta) * share / (b_j * math.sqrt(1.0 - arg * arg)))
    return thetas, d_thetas


@dataclass(frozen=True)
class TailPose:
    """Fin tip position (body FRD, m), fin angle (rad) and their derivatives by beta."""

    x_m: float
    y_m: float
    fin_angle_rad: float
    dx_dbeta: float
    dy_dbeta: float
    dphi_dbeta: float
    joint_angles_rad: tuple[float, ...]


def tail_pose(geom: TailGeometry, beta_rad: float) -> TailPose:
    """Forward kinematics of the planar D-H chain (model.md §3.4), exact, with d/dbeta."""
    thetas, d_thetas = joint_angles_rad(geom, beta_rad)
    cum = 0.0
    d_cum = 0.0
    px = py = dpx = dpy = 0.0
    for k, a in enumerate(geom.link_lengths_m):
        if k < geom.joint_count:
            cum += thetas[k]
            d_cum += d_thetas[k]
        c, s = math.cos(cum), math.sin(cum)
        px += a * c
        py += a * s
        dpx -= a * s * d_cum
        dpy += a * c * d_cum
    return TailPose(
        x_m=geom.tail_root_x_m - px,
        y_m=py,
        fin_angle_rad=cum,
        dx_dbeta=-dpx,
        dy_dbeta=dpy,
        dphi_dbeta=d_cum,
        joint_angles_rad=tuple(thetas),
    )


def _link_moments(
    geom: TailGeometry, tail_mass_kg: float, beta_rad: float
) -> tuple[float, float, float]:
    """(sum m_k x_k, sum m_k y_k, H) of the tail links at beta (body frame), for inertial recoil.

    Mass is spread along the tail in proportion to link length; I_k = m_k a_k^2 / 12 (slender rod).
    H = sum m_k (x_k dy_k/dbeta - y_k dx_k/dbeta) + sum I_k dTheta_k/dbeta, so the inertial yaw
    moment is -d/dt (H beta_dot).
    """
    thetas, d_thetas = joint_angles_rad(geom, beta_rad)
    total_len = sum(geom.link_lengths_m)
    px = py = dpx = dpy = 0.0
    cum = d_cum = 0.0
    sx = sy = h = 0.0
    for k, a in enumerate(geom.link_lengths_m):
        if k < geom.joint_count:
            cum += thetas[k]
            d_cum += d_thetas[k]
        c, s = math.cos(cum), math.sin(cum)
        m_k = tail_mass_kg * a / total_len
        cx = px + 0.5 * a * c
        cy = py + 0.5 * a * s
        dcx = dpx - 0.5 * a * s * d_cum
        dcy = dpy + 0.5 * a * c * d_cum
        xb, yb = geom.tail_root_x_m - cx, cy
        dxb, dyb = -dcx, dcy
        sx += m_k * xb
        sy += m_k * yb
        h += m_k * (xb * dyb - yb * dxb) + m_k * a * a / 12.0 * d_cum
        px += a * c
        py += a * s
        dpx -= a * s * d_cum
        dpy += a * c * d_cum
    return sx, sy, h


def build_tail_table(geom: TailGeometry, tail_mass_kg: float) -> NDArray[np.float64]:
    """Tabulate the tail map on a uniform grid in servo angle.

    Returns an (n, TAB_COLUMNS) array over beta in [-60, 60] deg at 0.05 deg steps (0 is a grid
    point, where the second derivative has its kink). Columns: x_T, dx_T/dbeta, y_T, dy_T/dbeta,
    phi_f, dphi_f/dbeta (exact), then the first and second derivatives of the link mass moments and
    H with its derivative (central differences of exact values) for the optional inertial recoil.
    """
    n_half = round(TABLE_HALF_RANGE_RAD / TABLE_STEP_RAD)
    betas = np.arange(-n_half, n_half + 1) * TABLE_STEP_RAD
    table = np.zeros((betas.size, TAB_COLUMNS))
    eps = 1e-5
    for row, beta in enumerate(betas):
        pose = tail_pose(geom, float(beta))
        table[row, TAB_X] = pose.x_m
        table[row, TAB_DX] = pose.dx_dbeta
        table[row, TAB_Y] = pose.y_m
        table[row, TAB_DY] = pose.dy_dbeta
        table[row, TAB_PHI] = pose.fin_angle_rad
        table[row, TAB_DPHI] = pose.dphi_dbeta
        lo = _link_moments(geom, tail_mass_kg, float(beta) - eps)
        mid = _link_moments(geom, tail_mass_kg, float(beta))
        hi = _link_moments(geom, tail_mass_kg, float(beta) + eps)
        table[row, TAB_SX1] = (hi[0] - lo[0]) / (2.0 * eps)
        table[row, TAB_SX2] = (hi[0] - 2.0 * mid[0] + lo[0]) / (eps * eps)
        table[row, TAB_SY1] = (hi[1] - lo[1]) / (2.0 * eps)
        table[row, TAB_SY2] = (hi[1] - 2.0 * mid[1] + lo[1]) / (eps * eps)
        table[row, TAB_H] = mid[2]
        table[row, TAB_DH] = (hi[2] - lo[2]) / (2.0 * eps)
    return table

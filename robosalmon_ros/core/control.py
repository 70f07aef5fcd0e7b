"""Heading controllers (model.md §5): PID and sliding-mode steering on the tail offset.

Conventions: NED yaw, positive to starboard; the control input is the tail centre-line offset
delta (rad), positive to starboard, which turns the fish to starboard (Nomoto K > 0).

Both controllers share the recoil filter: first-order low-pass (time constant ``filter_tau_s``)
of the yaw rate and the heading error, the error filtered through its wrapped increment
ssa(e - e_f) so the filter never sees a 2 pi jump.

The sliding-mode surface's sway is the sway relative to the water, which no sensor gives: it
is estimated from the identified sway equation, v_dot = a11 v + a12 r + b1 delta, driven by
the filtered yaw rate and the offset applied (an open-loop observer, stable as a11 < 0). The
ground-referenced sway of odom would not do: a current's share of it cancels a heading error
on the surface, and the fish settles with that error (a false equilibrium).

A switch of controller at run time is bumpless: the PID integrator is preset so its first
output equals the last offset, and any remaining difference decays with ``transfer_tau_s``.
"""

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.errors import ParameterError, require_non_negative, require_positive

CONTROLLER_TYPES = ('pid', 'smc', 'ismc', 'none')


@dataclass(frozen=True)
class PidGains:
    """PID heading gains: offset (rad) per rad of error (kp), per rad s (ki), per rad/s (kd)."""

    kp: float
    ki: float
    kd: float

    def __post_init__(self) -> None:
        require_non_negative(self, 'PID gain', 'kp', 'ki', 'kd')


@dataclass(frozen=True)
class SmcGains:
    """Sliding-mode steering (Healey & Lienard) on x = [v, r, psi].

    k: state feedback (k3 = 0); h: sliding vector (left null vector of A - b k^T, h3 = 1);
    eta (rad/s) switching gain; phi (rad) boundary-layer width of tanh(sigma / phi);
    sway_model: (a11 1/s, a12 m/rad, b1 m/s^2/rad), the design model's sway row, which the
    water-relative sway estimate integrates.
    """

    k: tuple[float, float, float]
    h: tuple[float, float, float]
    hb: float  # h^T b of the design model
    eta: float
    phi: float
    sway_model: tuple[float, float, float]

    def __post_init__(self) -> None:
        values = (*self.k, *self.h, self.hb, self.eta, self.phi, *self.sway_model)
        if not all(math.isfinite(v) for v in values):
            raise ParameterError('SMC gains must be finite')
        if self.sway_model[0] >= 0.0:
            raise ParameterError(
                f'SMC needs a stable sway mode (a11 < 0), got a11 = {self.sway_model[0]}')
        if self.eta < 0.0 or self.phi <= 0.0:
            raise ParameterError(f'SMC needs eta >= 0 and phi > 0, got {self.eta}, {self.phi}')
        if abs(self.hb) < 1e-9:
            raise ParameterError('SMC needs h^T b != 0')


@dataclass(frozen=True)
class IsmcGains:
    """Integral SMC on the Nomoto model (Fossen 2021 eq. 16.479).

    nomoto_k (1/s), nomoto_t (s), lam (1/s), k_d (-), k_sigma (rad), phi_b (rad/s).
    """

    nomoto_k: float
    nomoto_t: float
    lam: float
    k_d: float
    k_sigma: float
    phi_b: float

    def __post_init__(self) -> None:
        values = (self.nomoto_k, self.nomoto_t, self.lam, self.k_d, self.k_sigma, self.phi_b)
        if not all(math.isfinite(v) for v in values):
            raise ParameterError('integral SMC gains must be finite')
        if self.nomoto_k <= 0.0 or self.nomoto_t <= 0.0 or self.phi_b <= 0.0 or self.lam < 0.0:
            raise ParameterError('integral SMC needs K, T, phi_b > 0 and lambda >= 0')


@dataclass(frozen=True)
class ControllerConfig:
    """Which controller runs and the gains of all of them (so a run-time switch needs nothing)."""

    controller: str
    pid: PidGains
    smc: SmcGains
    ismc: IsmcGains
    max_offset_rad: float = math.radians(20.0)
    filter_tau_s: float = 0.5
    transfer_tau_s: float = 1.0

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLER_TYPES:
            raise ParameterError(
                f'controller {self.controller!r} unknown; choose one of {CONTROLLER_TYPES}'
            )
        require_positive(self, 'controller', 'max_offset_rad', 'filter_tau_s', 'transfer_tau_s')


@dataclass(frozen=True)
class ControllerState:
    """Filters and integrators; ``initialized`` is False until the first measurement."""

    initialized: bool = False
    error_f_rad: float = 0.0
    yaw_rate_f_rad_s: float = 0.0
    sway_est_m_s: float = 0.0  # water-relative sway, estimated (see the module docstring)
    yaw_rate_ref_f_rad_s: float = 0.0
    integral_rad_s: float = 0.0
    ismc_integral_rad_s: float = 0.0
    bump_rad: float = 0.0
    last_offset_rad: float = 0.0
    active: str = ''


@dataclass(frozen=True)
class ControllerOutput:
    """Offset command and diagnostics of one step."""

    offset_rad: float
    error_rad: float  # filtered ssa(yaw_ref - yaw)
    integrator: float  # PID integral term (rad) or the ISMC integral
    sliding_surface: float  # sigma for smc/ismc, 0 for pid
    saturated: bool


def _sat(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def heading_control_step(
    config: ControllerConfig,
    state: ControllerState,
    yaw_rad: float,
    yaw_rate_rad_s: float,
    yaw_ref_rad: float,
    yaw_rate_ref_rad_s: float,
    dt_s: float,
) -> tuple[ControllerState, ControllerOutput]:
    """One control step at the tick rate.

    Raises:
        ParameterError: a measurement or reference is NaN/infinite (the caller holds the last
            offset), or dt_s is not > 0.
    """
    values = (yaw_rad, yaw_rate_rad_s, yaw_ref_rad, yaw_rate_ref_rad_s, dt_s)
    if not all(map(math.isfinite, values)):
        raise ParameterError('heading controller input is not finite')
    if dt_s <= 0.0:
        raise ParameterError(f'dt_s must be > 0, got {dt_s}')
    error = ssa(yaw_ref_rad - yaw_rad)
    a11, a12, b1 = config.smc.sway_model
    if not state.initialized:
        e_f, r_f, v_est = error, yaw_rate_rad_s, 0.0
        rd_f = yaw_rate_ref_rad_s
    else:
        alpha = 1.0 - math.exp(-dt_s / config.filter_tau_s)
        e_f = ssa(state.error_f_rad + alpha * ssa(error - state.error_f_rad))
        r_f = state.yaw_rate_f_rad_s + alpha * (yaw_rate_rad_s - state.yaw_rate_f_rad_s)
        # exact step of v_dot = a11 v + a12 r + b1 delta with r and the last offset held
        decay = math.exp(a11 * dt_s)
        v_est = state.sway_est_m_s * decay + (decay - 1.0) / a11 * (
            a12 * r_f + b1 * state.last_offset_rad)
        rd_f = state.yaw_rate_ref_f_rad_s + alpha * (
            yaw_rate_ref_rad_s - state.yaw_rate_ref_f_rad_s
        )
    limit = config.max_offset_rad
    integral = state.integral_rad_s
    ismc_integral = state.ismc_integral_rad_s
    bump = state.bump_rad * math.exp(-dt_s / config.transfer_tau_s)
    switched = state.initialized and state.active != config.controller
    sigma = 0.0
    integrator_out = 0.0
    kind = config.controller
    if kind == 'pid':
        g = config.pid
        if switched and g.ki > 0.0:
            # bumpless transfer: preset the integral so the raw output equals the last offset
            integral = (state.last_offset_rad - g.kp * e_f + g.kd * r_f) / g.ki
            integral = _sat(integral, limit / g.ki)
            bump = 0.0
        raw = g.kp * e_f + g.ki * integral - g.kd * (r_f - rd_f)
        unsat = raw + bump
        offset = _sat(unsat, limit)
        # conditional integration: only when not saturated or when the error unwinds it
        if offset == unsat or e_f * unsat < 0.0:
            integral += e_f * dt_s
        integrator_out = g.ki * integral
    elif kind == 'smc':
        sg = config.smc
        k1, k2, _ = sg.k
        h1, h2, h3 = sg.h
        sigma = h1 * v_est + h2 * (r_f - rd_f) + h3 * (-e_f)
        switching = sg.eta * math.tanh(sigma / sg.phi)
        raw = -(k1 * v_est + k2 * r_f) + (h3 * rd_f - switching) / sg.hb
        if switched:
            bump = state.last_offset_rad - raw
        unsat = raw + bump
        offset = _sat(unsat, limit)
    elif kind == 'ismc':
        g2 = config.ismc
        e_psi = -e_f
        e_r = r_f - rd_f
        lam = g2.lam
        r_r_dot = -2.0 * lam * e_r - lam * lam * e_psi
        r_r = rd_f - 2.0 * lam * e_psi - lam * lam * ismc_integral
        sigma = r_f - r_r
        sat_s = _sat(sigma / g2.phi_b, 1.0)
        raw = (g2.nomoto_t * r_r_dot + r_r - g2.k_d * sigma - g2.k_sigma * sat_s) / g2.nomoto_k
        if switched:
            bump = state.last_offset_rad - raw
        unsat = raw + bump
        offset = _sat(unsat, limit)
        if offset == unsat or e_psi * unsat > 0.0:
            ismc_integral += e_psi * dt_s
        integrator_out = ismc_integral
    else:  # 'none': hold zero offset
        unsat = 0.0
        offset = 0.0
    new_state = ControllerState(
        initialized=True,
        error_f_rad=e_f,
        yaw_rate_f_rad_s=r_f,
        sway_est_m_s=v_est,
        yaw_rate_ref_f_rad_s=rd_f,
        integral_rad_s=integral,
        ismc_integral_rad_s=ismc_integral,
        bump_rad=bump,
        last_offset_rad=offset,
        active=kind,
    )
    return new_state, ControllerOutput(
        offset_rad=offset,
        error_rad=e_f,
        integrator=integrator_out,
        sliding_surface=sigma,
        saturated=offset != unsat,
    )


# ---- design ----------------------------------------------------------------------------------
def design_pid(nomoto_k: float, nomoto_t: float, omega_n: float, zeta: float) -> PidGains:
    """Pole placement on T r_dot + r = K delta (Fossen; PythonVehicleSimulator PIDpolePlacement).

    K_p = T w_n^2 / K, K_d = (2 zeta w_n T - 1) / K, K_i = w_n K_p / 10.

    Raises:
        ParameterError: 2 zeta w_n T <= 1 (negative derivative gain) or non-positive inputs.
    """
    if min(nomoto_k, nomoto_t, omega_n, zeta) <= 0.0:
        raise ParameterError('PID design needs K, T, omega_n, zeta > 0')
    if 2.0 * zeta * omega_n * nomoto_t <= 1.0:
        raise ParameterError(
            f'2 zeta omega_n T = {2 * zeta * omega_n * nomoto_t:.3f} <= 1 gives K_d < 0'
        )
    kp = nomoto_t * omega_n**2 / nomoto_k
    kd = (2.0 * zeta * omega_n * nomoto_t - 1.0) / nomoto_k
    return PidGains(kp=kp, ki=omega_n * kp / 10.0, kd=kd)


def design_smc(
    a_matrix: NDArray[np.float64], b_vector: NDArray[np.float64], poles: tuple[float, float],
    eta: float, phi: float,
) -> SmcGains:
    """Healey-Lienard design on x_dot = A x + b delta, x = [v, r, psi] (model.md §5.2).

    k places the eigenvalues of A - b k^T at {0, poles} with k3 = 0 (Ackermann on the (v, r)
    block); h is the left eigenvector for the zero eigenvalue with h3 = 1.

    Raises:
        ParameterError: the (v, r) block is not controllable or a pole is not negative real.
    """
    a = np.asarray(a_matrix, dtype=float)
    b = np.asarray(b_vector, dtype=float).reshape(3)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)) or not np.all(np.isfinite(b)):
        raise ParameterError('SMC design needs a finite 3x3 A and a 3-vector b')
    if any(not math.isfinite(pole) or pole >= 0.0 for pole in poles):
        raise ParameterError(f'SMC poles must be negative reals, got {poles}')
    a2 = a[:2, :2]
    b2 = b[:2]
    ctrb = np.column_stack([b2, a2 @ b2])
    if abs(np.linalg.det(ctrb)) < 1e-12:
        raise ParameterError('the sway-yaw model is not controllable from the offset')
    p1, p2 = poles
    # Ackermann: k^T = [0 1] C^-1 phi(A), phi(s) = (s - p1)(s - p2)
    phi_a = a2 @ a2 - (p1 + p2) * a2 + (p1 * p2) * np.eye(2)
    k2 = np.array([0.0, 1.0]) @ np.linalg.inv(ctrb) @ phi_a
    k = np.array([k2[0], k2[1], 0.0])
    a_c = a - np.outer(b, k)
    # left null vector: h^T A_c = 0 with h3 = 1  ->  A_c[:2,:2]^T h12 = -A_c[2,:2]
    h12 = np.linalg.solve(a_c[:2, :2].T, -a_c[2, :2])
    h = np.array([h12[0], h12[1], 1.0])
    hb = float(h @ b)
    return SmcGains(
        k=(float(k[0]), float(k[1]), 0.0), h=(float(h[0]), float(h[1]), 1.0), hb=hb, eta=eta,
        phi=phi, sway_model=(float(a[0, 0]), float(a[0, 1]), float(b[0])),
    )

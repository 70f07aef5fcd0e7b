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
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.errors import ParameterError, require_non_negative, require_positive
from robosalmon_ros.core.jit import jit

Array = NDArray[np.float64]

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


# ---- the compiled step -------------------------------------------------------------------------
# The step is scalar code over float64 vectors, compiled with the plant (core/loop.py runs it in
# the closed loop); heading_control_step packs the dataclasses into these vectors, so the
# simulator and the heading_controller node run one implementation.
CTRL_PID, CTRL_SMC, CTRL_ISMC, CTRL_NONE = range(4)  # CONTROLLER_TYPES in order
# the configuration vector
(C_KIND, C_KP, C_KI, C_KD, C_SMC_K1, C_SMC_K2, C_SMC_H1, C_SMC_H2, C_SMC_H3, C_SMC_HB, C_SMC_ETA,
 C_SMC_PHI, C_SMC_A11, C_SMC_A12, C_SMC_B1, C_NOMOTO_K, C_NOMOTO_T, C_ISMC_LAMBDA, C_ISMC_KD,
 C_ISMC_KSIGMA, C_ISMC_PHIB, C_MAX_OFFSET, C_FILTER_TAU, C_TRANSFER_TAU) = range(24)
N_CONFIG = 24
# the state vector (CS_ACTIVE: the code of the controller of the last step, -1 before it)
(CS_INITIALIZED, CS_ERROR_F, CS_RATE_F, CS_SWAY_EST, CS_RATE_REF_F, CS_INTEGRAL, CS_ISMC_INTEGRAL,
 CS_BUMP, CS_LAST_OFFSET, CS_ACTIVE) = range(10)
N_STATE = 10
# the output vector (CO_SATURATED: 1.0 or 0.0)
CO_OFFSET, CO_ERROR, CO_INTEGRATOR, CO_SIGMA, CO_SATURATED = range(5)
N_OUTPUT = 5
# what control_kernel returns
CONTROL_OK, CONTROL_NOT_FINITE, CONTROL_BAD_STEP = range(3)


@jit
def _sat(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


@jit
def control_kernel(cfg: Array, st: Array, yaw_rad: float, yaw_rate_rad_s: float,
                   yaw_ref_rad: float, yaw_rate_ref_rad_s: float, dt_s: float,
                   out: Array) -> int:
    """One control step on the vectors above: updates ``st`` in place and fills ``out``.
    Returns CONTROL_OK, or CONTROL_NOT_FINITE / CONTROL_BAD_STEP with ``st`` untouched."""
    if not (math.isfinite(yaw_rad) and math.isfinite(yaw_rate_rad_s)
            and math.isfinite(yaw_ref_rad) and math.isfinite(yaw_rate_ref_rad_s)
            and math.isfinite(dt_s)):
        return CONTROL_NOT_FINITE
    if dt_s <= 0.0:
        return CONTROL_BAD_STEP
    error = ssa(yaw_ref_rad - yaw_rad)
    a11, a12, b1 = cfg[C_SMC_A11], cfg[C_SMC_A12], cfg[C_SMC_B1]
    initialized = st[CS_INITIALIZED] != 0.0
    if not initialized:
        e_f, r_f, v_est = error, yaw_rate_rad_s, 0.0
        rd_f = yaw_rate_ref_rad_s
    else:
        alpha = 1.0 - math.exp(-dt_s / cfg[C_FILTER_TAU])
        e_f = ssa(st[CS_ERROR_F] + alpha * ssa(error - st[CS_ERROR_F]))
        r_f = st[CS_RATE_F] + alpha * (yaw_rate_rad_s - st[CS_RATE_F])
        # exact step of v_dot = a11 v + a12 r + b1 delta with r and the last offset held
        decay = math.exp(a11 * dt_s)
        v_est = st[CS_SWAY_EST] * decay + (decay - 1.0) / a11 * (
            a12 * r_f + b1 * st[CS_LAST_OFFSET])
        rd_f = st[CS_RATE_REF_F] + alpha * (yaw_rate_ref_rad_s - st[CS_RATE_REF_F])
    limit = cfg[C_MAX_OFFSET]
    integral = st[CS_INTEGRAL]
    ismc_integral = st[CS_ISMC_INTEGRAL]
    last_offset = st[CS_LAST_OFFSET]
    bump = st[CS_BUMP] * math.exp(-dt_s / cfg[C_TRANSFER_TAU])
    kind = int(cfg[C_KIND])
    switched = initialized and int(st[CS_ACTIVE]) != kind
    sigma = 0.0
    integrator_out = 0.0
    if kind == CTRL_PID:
        kp, ki, kd = cfg[C_KP], cfg[C_KI], cfg[C_KD]
        if switched and ki > 0.0:
            # bumpless transfer: preset the integral so the raw output equals the last offset
            integral = (last_offset - kp * e_f + kd * r_f) / ki
            integral = _sat(integral, limit / ki)
            bump = 0.0
        raw = kp * e_f + ki * integral - kd * (r_f - rd_f)
        unsat = raw + bump
        offset = _sat(unsat, limit)
        # conditional integration: only when not saturated or when the error unwinds it
        if offset == unsat or e_f * unsat < 0.0:
            integral += e_f * dt_s
        integrator_out = ki * integral
    elif kind == CTRL_SMC:
        h3 = cfg[C_SMC_H3]
        sigma = cfg[C_SMC_H1] * v_est + cfg[C_SMC_H2] * (r_f - rd_f) + h3 * (-e_f)
        switching = cfg[C_SMC_ETA] * math.tanh(sigma / cfg[C_SMC_PHI])
        raw = -(cfg[C_SMC_K1] * v_est + cfg[C_SMC_K2] * r_f) + (
            h3 * rd_f - switching) / cfg[C_SMC_HB]
        if switched:
            bump = last_offset - raw
        unsat = raw + bump
        offset = _sat(unsat, limit)
    elif kind == CTRL_ISMC:
        e_psi = -e_f
        e_r = r_f - rd_f
        lam = cfg[C_ISMC_LAMBDA]
        r_r_dot = -2.0 * lam * e_r - lam * lam * e_psi
        r_r = rd_f - 2.0 * lam * e_psi - lam * lam * ismc_integral
        sigma = r_f - r_r
        sat_s = _sat(sigma / cfg[C_ISMC_PHIB], 1.0)
        raw = (cfg[C_NOMOTO_T] * r_r_dot + r_r - cfg[C_ISMC_KD] * sigma
               - cfg[C_ISMC_KSIGMA] * sat_s) / cfg[C_NOMOTO_K]
        if switched:
            bump = last_offset - raw
        unsat = raw + bump
        offset = _sat(unsat, limit)
        if offset == unsat or e_psi * unsat > 0.0:
            ismc_integral += e_psi * dt_s
        integrator_out = ismc_integral
    else:  # 'none': hold zero offset
        unsat = 0.0
        offset = 0.0
    st[CS_INITIALIZED] = 1.0
    st[CS_ERROR_F] = e_f
    st[CS_RATE_F] = r_f
    st[CS_SWAY_EST] = v_est
    st[CS_RATE_REF_F] = rd_f
    st[CS_INTEGRAL] = integral
    st[CS_ISMC_INTEGRAL] = ismc_integral
    st[CS_BUMP] = bump
    st[CS_LAST_OFFSET] = offset
    st[CS_ACTIVE] = kind
    out[CO_OFFSET] = offset
    out[CO_ERROR] = e_f
    out[CO_INTEGRATOR] = integrator_out
    out[CO_SIGMA] = sigma
    out[CO_SATURATED] = 1.0 if offset != unsat else 0.0
    return CONTROL_OK


@lru_cache(maxsize=64)
def _config_tuple(config: ControllerConfig) -> tuple[float, ...]:
    pid, smc, ismc = config.pid, config.smc, config.ismc
    values = [0.0] * N_CONFIG
    values[C_KIND] = CONTROLLER_TYPES.index(config.controller)
    values[C_KP], values[C_KI], values[C_KD] = pid.kp, pid.ki, pid.kd
    values[C_SMC_K1], values[C_SMC_K2] = smc.k[0], smc.k[1]
    values[C_SMC_H1], values[C_SMC_H2], values[C_SMC_H3] = smc.h
    values[C_SMC_HB], values[C_SMC_ETA], values[C_SMC_PHI] = smc.hb, smc.eta, smc.phi
    values[C_SMC_A11], values[C_SMC_A12], values[C_SMC_B1] = smc.sway_model
    values[C_NOMOTO_K], values[C_NOMOTO_T] = ismc.nomoto_k, ismc.nomoto_t
    values[C_ISMC_LAMBDA], values[C_ISMC_KD] = ismc.lam, ismc.k_d
    values[C_ISMC_KSIGMA], values[C_ISMC_PHIB] = ismc.k_sigma, ismc.phi_b
    values[C_MAX_OFFSET] = config.max_offset_rad
    values[C_FILTER_TAU] = config.filter_tau_s
    values[C_TRANSFER_TAU] = config.transfer_tau_s
    return tuple(float(v) for v in values)


def config_vector(config: ControllerConfig) -> Array:
    """The configuration vector of control_kernel."""
    return np.array(_config_tuple(config))


def state_vector(state: ControllerState) -> Array:
    """The state vector of control_kernel."""
    st = np.empty(N_STATE)
    st[CS_INITIALIZED] = 1.0 if state.initialized else 0.0
    st[CS_ERROR_F] = state.error_f_rad
    st[CS_RATE_F] = state.yaw_rate_f_rad_s
    st[CS_SWAY_EST] = state.sway_est_m_s
    st[CS_RATE_REF_F] = state.yaw_rate_ref_f_rad_s
    st[CS_INTEGRAL] = state.integral_rad_s
    st[CS_ISMC_INTEGRAL] = state.ismc_integral_rad_s
    st[CS_BUMP] = state.bump_rad
    st[CS_LAST_OFFSET] = state.last_offset_rad
    st[CS_ACTIVE] = CONTROLLER_TYPES.index(state.active) if state.active else -1
    return st


def state_from_vector(st: Array) -> ControllerState:
    """The ControllerState a state vector holds."""
    active = int(st[CS_ACTIVE])
    return ControllerState(
        initialized=bool(st[CS_INITIALIZED]), error_f_rad=float(st[CS_ERROR_F]),
        yaw_rate_f_rad_s=float(st[CS_RATE_F]), sway_est_m_s=float(st[CS_SWAY_EST]),
        yaw_rate_ref_f_rad_s=float(st[CS_RATE_REF_F]), integral_rad_s=float(st[CS_INTEGRAL]),
        ismc_integral_rad_s=float(st[CS_ISMC_INTEGRAL]), bump_rad=float(st[CS_BUMP]),
        last_offset_rad=float(st[CS_LAST_OFFSET]),
        active=CONTROLLER_TYPES[active] if active >= 0 else '')


def control_error(code: int, dt_s: float) -> ParameterError:
    """The error a control_kernel code other than CONTROL_OK stands for."""
    if code == CONTROL_NOT_FINITE:
        return ParameterError('heading controller input is not finite')
    return ParameterError(f'dt_s must be > 0, got {dt_s}')


def heading_control_step(
    config: ControllerConfig,
    state: ControllerState,
    yaw_rad: float,
    yaw_rate_rad_s: float,
    yaw_ref_rad: float,
    yaw_rate_ref_rad_s: float,
    dt_s: float,
) -> tuple[ControllerState, ControllerOutput]:
    """One control step at the tick rate (control_kernel on the dataclasses).

    Raises:
        ParameterError: a measurement or reference is NaN/infinite (the caller holds the last
            offset), or dt_s is not > 0.
    """
    st = state_vector(state)
    out = np.empty(N_OUTPUT)
    code = control_kernel(config_vector(config), st, float(yaw_rad), float(yaw_rate_rad_s),
                          float(yaw_ref_rad), float(yaw_rate_ref_rad_s), float(dt_s), out)
    if code != CONTROL_OK:
        raise control_error(code, dt_s)
    return state_from_vector(st), ControllerOutput(
        offset_rad=float(out[CO_OFFSET]), error_rad=float(out[CO_ERROR]),
        integrator=float(out[CO_INTEGRATOR]), sliding_surface=float(out[CO_SIGMA]),
        saturated=bool(out[CO_SATURATED]),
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

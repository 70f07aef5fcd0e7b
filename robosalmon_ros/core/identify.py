"""Identify the steering model from the simulator itself and design the default gains.

model.md §4.2 (audit): the printed linear sway-yaw model is only an approximation of the full
model, so the controllers are designed on a model identified from the simulator at the cruise
gait (1 Hz, 20 deg):

1. cruise straight until steady; U = mean surge;
2. Nomoto K, T: an offset step of ``STEP_OFFSET_DEG`` from cruise, the tail-beat-averaged yaw rate
   fitted by a first-order model driven by the same averaged input;
3. (A, b) of x = [v, r, psi]: a seeded random offset sequence of +-``STEP_OFFSET_DEG``; the
   averaged v, r, delta and their derivatives fitted by least squares.

The designs: PID by pole placement on (K, T + tau_f) with ``PID_OMEGA_N`` and ``PID_ZETA``, where
tau_f is the recoil filter in the loop (with the filter the loop is s^2 (1 + T s)(1 + tau_f s) +
K (K_d s^2 + K_p s + K_i), and T + tau_f plays the Nomoto T of the design formula); SMC by pole
placement on (A, b) with the poles, eta and phi the caller passes (``robosalmon identify``
takes them and tau_f from config/defaults.yaml, their one home). ``robosalmon identify``
runs this; test_identify.py checks that the shipped files are what it finds.
"""

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.control import PidGains, SmcGains, design_pid, design_smc
from robosalmon_ros.core.errors import IdentificationError
from robosalmon_ros.core.gait import TailBeatLimits, TailBeatState, TailCommand, tail_beat_step
from robosalmon_ros.core.metrics import period_average
from robosalmon_ros.core.plant import PlantModel, build_plant_model, initial_state, plant_step
from robosalmon_ros.core.scenario import IdentifiedModel

Array = NDArray[np.float64]

GAIT_FREQUENCY_HZ = 1.0
GAIT_AMPLITUDE_DEG = 20.0
TICK_HZ = 50.0
DT_S = 0.005
CRUISE_S = 40.0
STEP_OFFSET_DEG = 5.0
STEP_WINDOW_S = 15.0
PRBS_S = 240.0
PRBS_SEED = 7
# PID: w_n at most 2 pi f / 10 keeps the loop clear of the tail beat (model.md §5.1); the
# design lag is the Nomoto T plus the recoil filter, which dominates here (T is about 0.05 s:
# moving the tail sideways paddles the fish round at once, so the yaw rate follows the offset
# within a fraction of a beat), and zeta is the smallest round value that keeps K_d > 0.
PID_OMEGA_N = 0.6
PID_ZETA = 1.6


@dataclass(frozen=True)
class Design:
    """Gains designed on an identified model."""

    pid: PidGains
    smc: SmcGains
    pid_omega_n: float
    pid_zeta: float


def _simulate_offsets(
    model: PlantModel, offsets_rad: Array, u0: float
) -> tuple[Array, Array, Array, Array]:
    """Open-loop run with a per-tick offset sequence; returns (t, u, v, r) per tick."""
    tick = 1.0 / TICK_HZ
    n_sub = round(tick / DT_S)
    limits = TailBeatLimits()
    tb = TailBeatState()
    state = initial_state(surge_m_s=u0)
    n = offsets_rad.size
    t = np.arange(n, dtype=np.float64) * tick
    u = np.empty(n)
    v = np.empty(n)
    r = np.empty(n)
    zero = np.zeros(3)
    amp = math.radians(GAIT_AMPLITUDE_DEG)
    for i in range(n):
        x = state.x
        u[i], v[i], r[i] = x[6], x[7], x[11]
        tb, setpoint, _ = tail_beat_step(
            limits, tb, TailCommand(GAIT_FREQUENCY_HZ, amp, float(offsets_rad[i])), tick
        )
        state = plant_step(model, state, setpoint, zero, tick, n_sub)
    return t, u, v, r


def _first_order_response(u_in: Array, k_gain: float, t_const: float, dt: float) -> Array:
    """Exact ZOH discretisation of T y' + y = K u, y(0) = 0."""
    a = math.exp(-dt / t_const)
    y = np.empty_like(u_in)
    acc = 0.0
    for i, value in enumerate(u_in):
        y[i] = acc
        acc = a * acc + (1.0 - a) * k_gain * value
    return y


def fit_nomoto(t: Array, r_avg: Array, delta_avg: Array) -> tuple[float, float]:
    """Least-squares K (grid over T, K linear) of a first-order response to delta_avg."""
    dt = float(t[1] - t[0])
    best: tuple[float, float, float] | None = None
    for t_const in np.arange(0.01, 5.0, 0.005):
        basis = _first_order_response(delta_avg, 1.0, float(t_const), dt)
        denom = float(basis @ basis)
        if denom <= 0.0:
            continue
        k_gain = float(basis @ r_avg) / denom
        resid = float(np.sum((r_avg - k_gain * basis) ** 2))
        if best is None or resid < best[2]:
            best = (k_gain, float(t_const), resid)
    if best is None or best[0] <= 0.0:
        raise IdentificationError('the offset step produced no positive yaw-rate response')
    return best[0], best[1]


def identify_cruise_model(model: PlantModel | None = None) -> IdentifiedModel:
    """Run the identification experiments on the full simulator (about 300 s of sim time)."""
    model = model or build_plant_model()
    window = round(TICK_HZ / GAIT_FREQUENCY_HZ)
    n_cruise = round(CRUISE_S * TICK_HZ)
    n_step = round(STEP_WINDOW_S * TICK_HZ)
    delta0 = math.radians(STEP_OFFSET_DEG)
    # cruise, then step
    offsets = np.concatenate([np.zeros(n_cruise), np.full(n_step, delta0)])
    t, u, _, r = _simulate_offsets(model, offsets, 0.19)
    speed = float(np.mean(u[n_cruise - 10 * window:n_cruise]))
    r_avg = period_average(r, window)
    d_avg = period_average(offsets, window)
    base = float(np.mean(r_avg[n_cruise - 5 * window:n_cruise - window]))
    sel = slice(n_cruise - window, n_cruise + n_step - window)
    k_gain, t_const = fit_nomoto(t[sel], r_avg[sel] - base, d_avg[sel])
    # random binary offset sequence from cruise
    rng = np.random.default_rng(PRBS_SEED)
    seq: list[float] = [0.0] * n_cruise
    level = delta0
    while len(seq) < n_cruise + round(PRBS_S * TICK_HZ):
        hold = int(rng.integers(round(1.5 * TICK_HZ), round(5.0 * TICK_HZ)))
        seq.extend([level] * hold)
        level = -level if rng.random() < 0.8 else level
    prbs = np.array(seq)
    _, _, v2, r2 = _simulate_offsets(model, prbs, 0.19)
    v_avg = period_average(v2, window)
    r2_avg = period_average(r2, window)
    d2_avg = period_average(prbs, window)
    dt = 1.0 / TICK_HZ
    fit = slice(n_cruise + window, prbs.size - window)
    vd = np.gradient(v_avg, dt)[fit]
    rd = np.gradient(r2_avg, dt)[fit]
    # the offset rate is a regressor too: moving the tail sideways paddles the fish round
    # (the fin's reactive force follows y_T_dot), so leaving it out would bias A and b
    dd = np.gradient(d2_avg, dt)[fit]
    regress = np.column_stack([v_avg[fit], r2_avg[fit], d2_avg[fit], dd, np.ones(vd.size)])
    if np.linalg.cond(regress) > 1e8:
        raise IdentificationError('the sway-yaw regression is ill-conditioned')
    coef_v, *_ = np.linalg.lstsq(regress, vd, rcond=None)
    coef_r, *_ = np.linalg.lstsq(regress, rd, rcond=None)
    a = (
        (float(coef_v[0]), float(coef_v[1]), 0.0),
        (float(coef_r[0]), float(coef_r[1]), 0.0),
        (0.0, 1.0, 0.0),
    )
    b = (float(coef_v[2]), float(coef_r[2]), 0.0)
    return IdentifiedModel(
        nomoto_k=k_gain, nomoto_t=t_const, a_matrix=a, b_vector=b, speed_m_s=speed,
    )


def design_defaults(
    identified: IdentifiedModel,
    filter_tau_s: float,
    poles: tuple[float, float],
    eta: float,
    phi: float,
) -> Design:
    """The default PID and SMC gains designed on an identified model, with the recoil filter
    ``filter_tau_s`` (s) in the PID's loop and the SMC's poles (1/s), eta (rad/s), phi (rad)."""
    pid = design_pid(
        identified.nomoto_k, identified.nomoto_t + filter_tau_s, PID_OMEGA_N, PID_ZETA
    )
    smc = design_smc(
        np.array(identified.a_matrix), np.array(identified.b_vector), poles, eta, phi
    )
    return Design(pid=pid, smc=smc, pid_omega_n=PID_OMEGA_N, pid_zeta=PID_ZETA)

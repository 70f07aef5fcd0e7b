"""Ocean current: constant or first-order Gauss-Markov speed and direction (model.md §7).

The speed follows dV = -mu (V - V_mean) dt + sigma dW, discretised exactly,

    V[k+1] = V_mean + e^{-mu h} (V[k] - V_mean) + sqrt((1 - e^{-2 mu h}) sigma^2 / (2 mu)) n[k],

(mu = 0: a random walk with increment sigma sqrt(h) n[k]) and saturated to [V_min, V_max], so its
statistics do not depend on the step h; the stationary standard deviation is sigma / sqrt(2 mu).
The direction (towards which the water moves, from north) follows its own process about its mean.
The noise n[k] is a counter-based function of (seed, stream, k), so the current of tick k is the
same whichever process computes it and however it is stepped.
"""

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.errors import ParameterError, require_finite, require_non_negative
from robosalmon_ros.core.jit import jit

Array = NDArray[np.float64]

CURRENT_MODELS = ('none', 'constant', 'gauss_markov')
# the largest current (m/s, magnitude) the model applies and the plant takes from env/current:
# twice the mean speed a scenario may set and beyond the fastest tidal races (about 5 m/s); the
# model was never meant for more, and 1e6 m/s made the integration diverge
MAX_CURRENT_SPEED_M_S = 10.0
_MASK64 = (1 << 64) - 1
# splitmix64's constants, as uint64 so the compiled code keeps to unsigned 64-bit arithmetic
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_STREAM_MUL = np.uint64(0x10001)
_U30, _U27, _U31, _U11, _U8 = (np.uint64(n) for n in (30, 27, 31, 11, 8))


@jit
def _splitmix64(value: np.uint64) -> np.uint64:
    value = value + _GOLDEN
    value = (value ^ (value >> _U30)) * _MIX1
    value = (value ^ (value >> _U27)) * _MIX2
    return value ^ (value >> _U31)


@jit
def _standard_normal(seed: np.uint64, stream: np.uint64, index: np.uint64) -> float:
    key = _splitmix64(seed ^ _splitmix64(stream * _STREAM_MUL + (index << _U8)))
    u1 = (float(key >> _U11) + 1.0) / 9007199254740993.0  # in (0, 1]
    u2 = float(_splitmix64(key) >> _U11) / 9007199254740992.0
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def standard_normal(seed: int, stream: int, index: int) -> float:
    """A N(0, 1) sample that depends only on (seed, stream, index) (splitmix64 + Box-Muller)."""
    return float(_standard_normal(np.uint64(seed & _MASK64), np.uint64(stream & _MASK64),
                                  np.uint64(index & _MASK64)))


@dataclass(frozen=True)
class CurrentParams:
    """Current model: angles rad, speeds m/s, mu 1/s, sigma m/s/sqrt(s) (direction rad/sqrt(s))."""

    model: str = 'none'
    speed_m_s: float = 0.0
    direction_rad: float = 0.0
    vertical_rad: float = 0.0
    mu: float = 0.05
    sigma: float = 0.0
    direction_mu: float = 0.05
    direction_sigma: float = 0.0
    speed_min_m_s: float = 0.0
    speed_max_m_s: float = math.inf
    seed: int = 1

    def __post_init__(self) -> None:
        if self.model not in CURRENT_MODELS:
            raise ParameterError(f'current model {self.model!r} unknown; one of {CURRENT_MODELS}')
        require_finite(self, 'current parameter', 'direction_rad', 'vertical_rad')
        require_non_negative(self, 'current parameter', 'speed_m_s', 'mu', 'sigma',
                             'direction_mu', 'direction_sigma', 'speed_min_m_s')
        if math.isnan(self.speed_max_m_s) or self.speed_max_m_s < self.speed_min_m_s:
            raise ParameterError('speed_max_m_s must be >= speed_min_m_s')
        if abs(self.vertical_rad) > 0.5 * math.pi:
            raise ParameterError('vertical angle must lie within +-90 deg')


def current_params_from_config(values: Mapping[str, Any]) -> CurrentParams:
    """CurrentParams from the configuration keys shared by scenario files and the
    current_disturbance node (degrees where the key says so; speed_max_m_s None or < 0: none).

    Raises:
        ParameterError: a value is out of range.
    """
    speed_max = values['speed_max_m_s']
    return CurrentParams(
        model=values['model'], speed_m_s=values['speed_m_s'],
        direction_rad=math.radians(values['direction_deg']),
        vertical_rad=math.radians(values['vertical_deg']), mu=values['mu'],
        sigma=values['sigma'], direction_mu=values['direction_mu'],
        direction_sigma=math.radians(values['direction_sigma_deg']),
        speed_min_m_s=values['speed_min_m_s'],
        speed_max_m_s=math.inf if speed_max is None or speed_max < 0.0 else speed_max,
        seed=values['seed'],
    )


@dataclass(frozen=True)
class CurrentState:
    """Current at tick ``index``: speed (m/s) and direction (rad, towards, from north)."""

    index: int
    speed_m_s: float
    direction_rad: float


def current_start(params: CurrentParams) -> CurrentState:
    """The current at tick 0: the mean speed (saturated) and the mean direction."""
    speed = 0.0 if params.model == 'none' else params.speed_m_s
    speed = min(max(speed, params.speed_min_m_s), params.speed_max_m_s)
    return CurrentState(index=0, speed_m_s=speed, direction_rad=params.direction_rad)


# ---- the compiled step -------------------------------------------------------------------------
# Scalar code over float64 vectors, compiled with the plant (core/loop.py runs it in the closed
# loop); current_advance and current_ned pack the dataclasses into them, so the simulator and
# the current_disturbance node run one implementation. The seed goes alongside, as uint64.
CM_NONE, CM_CONSTANT, CM_GAUSS_MARKOV = range(3)  # CURRENT_MODELS in order
# the parameter vector
(CP_MODEL, CP_SPEED, CP_DIRECTION, CP_VERTICAL, CP_MU, CP_SIGMA, CP_DIRECTION_MU,
 CP_DIRECTION_SIGMA, CP_SPEED_MIN, CP_SPEED_MAX) = range(10)
N_PARAMS = 10
CS_INDEX, CS_SPEED, CS_DIRECTION = range(3)  # the state vector (the tick index as a float)
N_STATE = 3


@jit
def _ou_step(value: float, mean: float, mu: float, sigma: float, h: float, noise: float) -> float:
    if mu > 0.0:
        decay = math.exp(-mu * h)
        spread = sigma * math.sqrt((1.0 - decay * decay) / (2.0 * mu))
        return mean + decay * (value - mean) + spread * noise
    return value + sigma * math.sqrt(h) * noise


@jit
def current_advance_kernel(cp: Array, seed: np.uint64, cs: Array, dt_s: float) -> None:
    """The current one step of dt_s (> 0) later, in place (the exact discretisation above)."""
    index = cs[CS_INDEX]
    cs[CS_INDEX] = index + 1.0
    if int(cp[CP_MODEL]) != CM_GAUSS_MARKOV:
        return
    tick = np.uint64(index)
    n_speed = _standard_normal(seed, np.uint64(0), tick)
    n_dir = _standard_normal(seed, np.uint64(1), tick)
    speed = _ou_step(cs[CS_SPEED], cp[CP_SPEED], cp[CP_MU], cp[CP_SIGMA], dt_s, n_speed)
    cs[CS_SPEED] = min(max(speed, cp[CP_SPEED_MIN]), cp[CP_SPEED_MAX])
    cs[CS_DIRECTION] = _ou_step(cs[CS_DIRECTION], cp[CP_DIRECTION], cp[CP_DIRECTION_MU],
                                cp[CP_DIRECTION_SIGMA], dt_s, n_dir)


@jit
def current_ned_kernel(cp: Array, cs: Array, vcn: Array) -> None:
    """Fill vcn with the current's NED velocity (see current_ned)."""
    speed = min(max(cs[CS_SPEED], -MAX_CURRENT_SPEED_M_S), MAX_CURRENT_SPEED_M_S)
    beta, alpha = cs[CS_DIRECTION], cp[CP_VERTICAL]
    vcn[0] = speed * math.cos(alpha) * math.cos(beta)
    vcn[1] = speed * math.sin(beta)
    vcn[2] = speed * math.sin(alpha) * math.cos(beta)


@lru_cache(maxsize=64)
def _params_tuple(params: CurrentParams) -> tuple[float, ...]:
    values = [0.0] * N_PARAMS
    values[CP_MODEL] = CURRENT_MODELS.index(params.model)
    values[CP_SPEED], values[CP_DIRECTION] = params.speed_m_s, params.direction_rad
    values[CP_VERTICAL], values[CP_MU], values[CP_SIGMA] = (
        params.vertical_rad, params.mu, params.sigma)
    values[CP_DIRECTION_MU] = params.direction_mu
    values[CP_DIRECTION_SIGMA] = params.direction_sigma
    values[CP_SPEED_MIN], values[CP_SPEED_MAX] = params.speed_min_m_s, params.speed_max_m_s
    return tuple(float(v) for v in values)


def params_vector(params: CurrentParams) -> Array:
    """The parameter vector of the compiled current steps."""
    return np.array(_params_tuple(params))


def seed_word(params: CurrentParams) -> np.uint64:
    """The seed as the compiled steps take it (two's complement for a negative seed)."""
    return np.uint64(params.seed & _MASK64)


def state_vector(state: CurrentState) -> Array:
    """The state vector of the compiled current steps."""
    return np.array((state.index, state.speed_m_s, state.direction_rad), dtype=np.float64)


def current_advance(params: CurrentParams, state: CurrentState, dt_s: float) -> CurrentState:
    """The current one step of dt_s later (the exact discretisation above)."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ParameterError(f'current step must be finite and > 0, got {dt_s}')
    if params.model != 'gauss_markov':
        return CurrentState(state.index + 1, state.speed_m_s, state.direction_rad)
    cs = state_vector(state)
    current_advance_kernel(params_vector(params), seed_word(params), cs, float(dt_s))
    return CurrentState(state.index + 1, float(cs[CS_SPEED]), float(cs[CS_DIRECTION]))


def current_ned(params: CurrentParams, state: CurrentState) -> NDArray[np.float64]:
    """Current velocity in NED: V [cos a cos b, sin b, sin a cos b] (model.md §7.2), with |V|
    at most MAX_CURRENT_SPEED_M_S (a process without an upper bound can wander past what the
    plant takes; the simulator and the node graph apply the same current)."""
    vcn = np.empty(3)
    current_ned_kernel(params_vector(params), state_vector(state), vcn)
    return vcn

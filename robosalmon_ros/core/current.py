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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.errors import ParameterError, require_finite, require_non_negative

CURRENT_MODELS = ('none', 'constant', 'gauss_markov')
# the largest current (m/s, magnitude) the model applies and the plant takes from env/current:
# twice the mean speed a scenario may set and beyond the fastest tidal races (about 5 m/s); the
# model was never meant for more, and 1e6 m/s made the integration diverge
MAX_CURRENT_SPEED_M_S = 10.0
_MASK64 = (1 << 64) - 1


def _splitmix64(value: int) -> int:
    value = (value + 0x9E3779B97F4A7C15) & _MASK64
    value = ((value ^ (value >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    value = ((value ^ (value >> 27)) * 0x94D049BB133111EB) & _MASK64
    return value ^ (value >> 31)


def standard_normal(seed: int, stream: int, index: int) -> float:
    """A N(0, 1) sample that depends only on (seed, stream, index) (splitmix64 + Box-Muller)."""
    key = _splitmix64((seed & _MASK64) ^ _splitmix64(stream * 0x10001 + (index << 8)))
    u1 = ((key >> 11) + 1) / 9007199254740993.0  # in (0, 1]
    u2 = (_splitmix64(key) >> 11) / 9007199254740992.0
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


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


def _ou_step(value: float, mean: float, mu: float, sigma: float, h: float, noise: float) -> float:
    if mu > 0.0:
        decay = math.exp(-mu * h)
        spread = sigma * math.sqrt((1.0 - decay * decay) / (2.0 * mu))
        return mean + decay * (value - mean) + spread * noise
    return value + sigma * math.sqrt(h) * noise


def current_advance(params: CurrentParams, state: CurrentState, dt_s: float) -> CurrentState:
    """The current one step of dt_s later (the exact discretisation above)."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ParameterError(f'current step must be finite and > 0, got {dt_s}')
    if params.model != 'gauss_markov':
        return CurrentState(state.index + 1, state.speed_m_s, state.direction_rad)
    n_speed = standard_normal(params.seed, 0, state.index)
    n_dir = standard_normal(params.seed, 1, state.index)
    speed = _ou_step(state.speed_m_s, params.speed_m_s, params.mu, params.sigma, dt_s, n_speed)
    speed = min(max(speed, params.speed_min_m_s), params.speed_max_m_s)
    direction = _ou_step(
        state.direction_rad, params.direction_rad, params.direction_mu, params.direction_sigma,
        dt_s, n_dir,
    )
    return CurrentState(state.index + 1, speed, direction)


def current_ned(params: CurrentParams, state: CurrentState) -> NDArray[np.float64]:
    """Current velocity in NED: V [cos a cos b, sin b, sin a cos b] (model.md §7.2), with |V|
    at most MAX_CURRENT_SPEED_M_S (a process without an upper bound can wander past what the
    plant takes; the simulator and the node graph apply the same current)."""
    speed = min(max(state.speed_m_s, -MAX_CURRENT_SPEED_M_S), MAX_CURRENT_SPEED_M_S)
    beta, alpha = state.direction_rad, params.vertical_rad
    return np.array([
        speed * math.cos(alpha) * math.cos(beta),
        speed * math.sin(beta),
        speed * math.sin(alpha) * math.cos(beta),
    ])

"""Ocean current: Gauss-Markov statistics independent of the step, determinism, saturation (§7)."""

import math

import numpy as np
import pytest

from robosalmon_ros.core.current import (
    CurrentParams,
    current_advance,
    current_ned,
    current_start,
    standard_normal,
)
from robosalmon_ros.core.errors import ParameterError


def speeds(params: CurrentParams, dt: float, seconds: float) -> np.ndarray:
    state = current_start(params)
    out = []
    for _ in range(round(seconds / dt)):
        out.append(state.speed_m_s)
        state = current_advance(params, state, dt)
    return np.array(out)


@pytest.mark.parametrize('dt', [0.02, 0.5])
def test_gauss_markov_mean_and_std_do_not_depend_on_the_step(dt: float) -> None:
    mean, mu, sigma = 0.1, 0.1, 0.01  # stationary std sigma / sqrt(2 mu) = 0.02236
    params = CurrentParams(model='gauss_markov', speed_m_s=mean, mu=mu, sigma=sigma, seed=3)
    v = speeds(params, dt, 20000.0)
    assert float(np.mean(v)) == pytest.approx(mean, abs=0.003)
    assert float(np.std(v)) == pytest.approx(sigma / math.sqrt(2 * mu), rel=0.08)
    # lag-one autocorrelation at 10 s is exp(-mu 10 s)
    lag = round(10.0 / dt)
    dv = v - v.mean()
    rho = float(np.mean(dv[:-lag] * dv[lag:]) / np.var(v))
    assert rho == pytest.approx(math.exp(-mu * 10.0), abs=0.08)


def test_noise_is_standard_normal_and_counter_based() -> None:
    samples = np.array([standard_normal(5, 0, i) for i in range(50000)])
    assert abs(samples.mean()) < 0.02
    assert samples.std() == pytest.approx(1.0, abs=0.02)
    assert standard_normal(5, 0, 17) == standard_normal(5, 0, 17)
    assert standard_normal(5, 0, 17) != standard_normal(6, 0, 17)
    assert standard_normal(5, 0, 17) != standard_normal(5, 1, 17)


def test_same_seed_same_current_and_saturation() -> None:
    params = CurrentParams(model='gauss_markov', speed_m_s=0.05, mu=0.0, sigma=0.05,
                           speed_min_m_s=0.0, speed_max_m_s=0.08, seed=9)
    a, b = speeds(params, 0.02, 200.0), speeds(params, 0.02, 200.0)
    assert np.array_equal(a, b)
    assert a.min() >= 0.0 and a.max() <= 0.08
    assert np.any(a == 0.08) or np.any(a == 0.0)  # the random walk hits a bound


def test_constant_current_vector_in_ned() -> None:
    params = CurrentParams(model='constant', speed_m_s=0.1, direction_rad=math.radians(90.0))
    state = current_start(params)
    assert np.allclose(current_ned(params, state), [0.0, 0.1, 0.0], atol=1e-15)
    state = current_advance(params, state, 0.02)
    assert np.allclose(current_ned(params, state), [0.0, 0.1, 0.0], atol=1e-15)
    three_d = CurrentParams(model='constant', speed_m_s=0.1, vertical_rad=math.radians(30.0))
    v = current_ned(three_d, current_start(three_d))
    assert v == pytest.approx([0.1 * math.cos(math.radians(30)), 0.0,
                               0.1 * math.sin(math.radians(30))])
    none = CurrentParams(model='none', speed_m_s=0.3)
    assert np.all(current_ned(none, current_start(none)) == 0.0)


def test_direction_process_wanders_about_its_mean() -> None:
    params = CurrentParams(model='gauss_markov', speed_m_s=0.1, direction_rad=1.0, mu=0.1,
                           direction_mu=0.1, direction_sigma=math.radians(2.0), seed=4)
    state = current_start(params)
    directions = []
    for _ in range(20000):
        state = current_advance(params, state, 0.1)
        directions.append(state.direction_rad)
    assert float(np.mean(directions)) == pytest.approx(1.0, abs=0.03)
    assert float(np.std(directions)) == pytest.approx(math.radians(2.0) / math.sqrt(0.2), rel=0.15)


@pytest.mark.parametrize('kwargs', [{'model': 'tidal'}, {'speed_m_s': -0.1},
                                    {'sigma': float('nan')}, {'speed_max_m_s': -1.0},
                                    {'vertical_rad': 2.0}])
def test_bad_current_parameters(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        CurrentParams(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ParameterError):
        current_advance(CurrentParams(), current_start(CurrentParams()), 0.0)

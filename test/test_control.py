"""Heading controllers on a Nomoto plant, their design formulas and bad input (model.md §5)."""

import math

import numpy as np
import pytest

from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.control import (
    ControllerConfig,
    ControllerState,
    IsmcGains,
    PidGains,
    design_pid,
    design_smc,
    heading_control_step,
)
from robosalmon_ros.core.errors import ParameterError

K_NOMOTO, T_NOMOTO = 0.66, 0.5
A_REF = np.array([[-0.2263, -0.0043, 0.0], [0.1401, -0.8664, 0.0], [0.0, 1.0, 0.0]])
B_REF = np.array([-0.0568, 0.5113, 0.0])


def config(kind: str, **kwargs: float) -> ControllerConfig:
    return ControllerConfig(
        controller=kind,
        pid=design_pid(K_NOMOTO, T_NOMOTO + 0.5, 0.6, 1.6),
        smc=design_smc(A_REF, B_REF, (-0.4, -0.5), 0.1, 0.2),
        ismc=IsmcGains(nomoto_k=K_NOMOTO, nomoto_t=T_NOMOTO, lam=0.25, k_d=0.5, k_sigma=0.05,
                       phi_b=0.1),
        **kwargs,
    )


def nomoto_run(cfg: ControllerConfig, yaw_ref: float, seconds: float = 80.0, yaw0: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-order Nomoto plant T r' + r = K delta (Euler at 20 ms) under the controller."""
    dt = 0.02
    yaw, r = yaw0, 0.0
    state = ControllerState()
    yaws, offsets = [], []
    for _ in range(round(seconds / dt)):
        state, out = heading_control_step(cfg, state, ssa(yaw), r, yaw_ref, 0.0, dt)
        r += dt * (K_NOMOTO * out.offset_rad - r) / T_NOMOTO
        yaw += dt * r
        yaws.append(yaw)
        offsets.append(out.offset_rad)
    return np.arange(len(yaws)) * dt, np.array(yaws), np.array(offsets)


def test_pid_design_matches_reference_numbers() -> None:
    # model.md §5.1: K = 0.548, T = 1.15, w_n = 0.5, zeta = 1
    gains = design_pid(0.548, 1.15, 0.5, 1.0)
    assert gains.kp == pytest.approx(0.525, abs=1e-3)
    assert gains.kd == pytest.approx(0.274, abs=1e-3)
    assert gains.ki == pytest.approx(0.026, abs=5e-4)
    with pytest.raises(ParameterError, match='K_d < 0'):
        design_pid(0.66, 0.3, 0.5, 1.0)


def test_smc_design_matches_reference_numbers() -> None:
    # model.md §5.2: poles {0, -0.4, -0.5} on the formula model
    gains = design_smc(A_REF, B_REF, (-0.4, -0.5), 0.1, 0.2)
    assert gains.k[0] == pytest.approx(-1.116, abs=3e-3)
    assert gains.k[1] == pytest.approx(-0.501, abs=1e-3)
    assert gains.h[0] == pytest.approx(3.553, abs=6e-3)
    assert gains.h[1] == pytest.approx(1.448, abs=1e-3)
    assert gains.hb == pytest.approx(0.539, abs=1e-3)
    a_c = A_REF - np.outer(B_REF, gains.k)
    assert np.allclose(np.sort(np.linalg.eigvals(a_c).real), [-0.5, -0.4, 0.0], atol=1e-9)
    assert np.allclose(np.array(gains.h) @ a_c, 0.0, atol=1e-9)
    # audit: on the identified A2, b: k = [-0.35, -0.49], h = [1.26, 1.50], h^T b = 0.83
    a2 = np.array([[-0.248, -0.006, 0.0], [0.014, -0.929, 0.0], [0.0, 1.0, 0.0]])
    audit = design_smc(a2, np.array([-0.151, 0.677, 0.0]), (-0.4, -0.5), 0.1, 0.2)
    assert audit.k[0] == pytest.approx(-0.35, abs=0.01)
    assert audit.h[1] == pytest.approx(1.50, abs=0.01)
    assert audit.hb == pytest.approx(0.83, abs=0.01)


@pytest.mark.parametrize('kind', ['pid', 'smc', 'ismc'])
@pytest.mark.parametrize('step_deg', [20.0, 45.0, 90.0, -135.0])
def test_controllers_reach_the_commanded_heading(kind: str, step_deg: float) -> None:
    cfg = config(kind)
    _, yaw, offsets = nomoto_run(cfg, math.radians(step_deg), seconds=120.0)
    assert abs(ssa(yaw[-1] - math.radians(step_deg))) < math.radians(0.5)
    assert np.max(np.abs(offsets)) <= cfg.max_offset_rad + 1e-12


@pytest.mark.parametrize('kind', ['pid', 'smc'])
def test_180_degree_step_goes_the_short_way_round_the_wrap(kind: str) -> None:
    # from 170 deg to -170 deg is a 20 deg turn to starboard through +-180
    cfg = config(kind)
    _, yaw, _ = nomoto_run(cfg, math.radians(-170.0), yaw0=math.radians(170.0), seconds=60.0)
    assert yaw[-1] == pytest.approx(math.radians(190.0), abs=math.radians(0.5))
    assert np.all(np.diff(yaw[:50]) >= -1e-9)  # turned to starboard, not the long way


def test_pid_anti_windup_limits_overshoot_after_saturation() -> None:
    cfg = config('pid')
    _, yaw, offsets = nomoto_run(cfg, math.radians(150.0), seconds=150.0)
    assert np.isclose(np.max(offsets), cfg.max_offset_rad)  # the big step saturates
    overshoot = math.degrees(np.max(yaw) - math.radians(150.0))
    assert overshoot < 15.0
    # without conditional integration the integral winds up through the long saturation
    state = ControllerState()
    integral_free = 0.0
    for _ in range(500):
        state, _ = heading_control_step(cfg, state, 0.0, 0.0, math.radians(150.0), 0.0, 0.02)
        integral_free += math.radians(150.0) * 0.02
    assert state.integral_rad_s < 0.1 * integral_free


@pytest.mark.parametrize(('first', 'second'), [('pid', 'smc'), ('smc', 'pid'), ('pid', 'ismc')])
def test_switching_controller_is_bumpless(first: str, second: str) -> None:
    cfg_a, cfg_b = config(first), config(second)
    state = ControllerState()
    yaw, r = 0.0, 0.0
    offsets = []
    for i in range(1500):
        cfg = cfg_a if i < 600 else cfg_b
        state, out = heading_control_step(cfg, state, yaw, r, math.radians(40.0), 0.0, 0.02)
        r += 0.02 * (K_NOMOTO * out.offset_rad - r) / T_NOMOTO
        yaw += 0.02 * r
        offsets.append(out.offset_rad)
    jumps = np.abs(np.diff(offsets))
    assert jumps[599] < 0.01  # the tick of the switch
    assert np.max(jumps[550:700]) < 0.02


@pytest.mark.parametrize('bad', [float('nan'), float('inf')])
def test_non_finite_input_is_refused(bad: float) -> None:
    with pytest.raises(ParameterError, match='not finite'):
        heading_control_step(config('pid'), ControllerState(), bad, 0.0, 0.0, 0.0, 0.02)
    with pytest.raises(ParameterError, match='not finite'):
        heading_control_step(config('smc'), ControllerState(), 0.0, 0.0, bad, 0.0, 0.02)
    with pytest.raises(ParameterError):
        PidGains(kp=bad, ki=0.0, kd=0.0)
    with pytest.raises(ParameterError, match='unknown'):
        config('lqr')


def test_smc_needs_a_stable_sway_mode_for_its_water_relative_sway_estimate() -> None:
    a = np.array([[0.05, 0.24, 0.0], [-0.16, -3.1, 0.0], [0.0, 1.0, 0.0]])
    b = np.array([-0.3, 2.07, 0.0])
    with pytest.raises(ParameterError, match='stable sway mode'):
        design_smc(a, b, (-1.2, -1.6), 0.2, 0.8)
    a[0, 0] = -0.22
    gains = design_smc(a, b, (-1.2, -1.6), 0.2, 0.8)
    assert gains.sway_model == (-0.22, 0.24, -0.3)


def test_the_smc_sway_estimate_follows_the_sway_equation() -> None:
    """With the offset and yaw rate held, the estimate settles where v_dot = 0."""
    cfg = config('smc')
    a11, a12, b1 = cfg.smc.sway_model
    state = ControllerState()
    for _ in range(3000):  # 60 s, far beyond -1 / a11
        state, out = heading_control_step(cfg, state, 0.0, 0.1, 0.0, 0.0, 0.02)
    settled = -(a12 * 0.1 + b1 * out.offset_rad) / a11
    assert state.sway_est_m_s == pytest.approx(settled, rel=1e-3)

"""The shipped identified model and default gains are what `robosalmon identify` finds."""

import math

import numpy as np
import pytest

from robosalmon_ros.commands.identify import default_design, identified_yaml
from robosalmon_ros.core.control import design_pid
from robosalmon_ros.core.identify import (
    PID_OMEGA_N,
    PID_ZETA,
    fit_nomoto,
    identify_cruise_model,
)
from robosalmon_ros.interface.config import (
    config_dir,
    load_defaults,
    load_identified,
    load_yaml,
    scenario_from_mapping,
)


def test_nomoto_fit_recovers_a_known_first_order_response() -> None:
    dt = 0.02
    t = np.arange(0, 20, dt)
    delta = np.where(t > 2.0, 0.1, 0.0)
    r = np.zeros_like(t)
    a = math.exp(-dt / 1.3)
    for i in range(1, t.size):
        r[i] = a * r[i - 1] + (1 - a) * 0.7 * delta[i - 1]
    k, tc = fit_nomoto(t, r, delta)
    assert k == pytest.approx(0.7, rel=1e-3)
    assert tc == pytest.approx(1.3, abs=0.01)


def test_shipped_identified_model_and_gains_are_reproducible() -> None:
    found = identify_cruise_model()
    shipped = load_identified()
    assert found.nomoto_k == pytest.approx(shipped.nomoto_k, abs=2e-6)
    assert found.nomoto_t == pytest.approx(shipped.nomoto_t, abs=2e-6)
    assert np.allclose(found.a_matrix, shipped.a_matrix, atol=2e-6)
    assert np.allclose(found.b_vector, shipped.b_vector, atol=2e-6)
    design = default_design(found)
    # the file on disk is exactly what `robosalmon identify --write` would write
    text = (config_dir() / 'identified_model.yaml').read_text()
    assert text == identified_yaml(found, design)
    pid = load_defaults()['controller']['pid']
    assert pid['kp'] == pytest.approx(design.pid.kp, abs=2e-6)
    assert pid['ki'] == pytest.approx(design.pid.ki, abs=2e-6)
    assert pid['kd'] == pytest.approx(design.pid.kd, abs=2e-6)
    tau_f = load_defaults()['controller']['filter_tau_s']
    again = design_pid(shipped.nomoto_k, shipped.nomoto_t + tau_f, PID_OMEGA_N, PID_ZETA)
    assert again.kp == pytest.approx(pid['kp'], abs=2e-6)
    # the SMC identify prints is the one every scenario runs (poles, eta, phi: defaults.yaml)
    assert default_design(shipped).smc == scenario_from_mapping(None).controller.smc
    on_disk = load_yaml(config_dir() / 'identified_model.yaml')
    assert on_disk['pid_design']['omega_n'] == PID_OMEGA_N


def test_identified_model_is_physically_plausible() -> None:
    m = load_identified()
    # positive offset turns to starboard; yaw rate follows the offset within a fraction of a beat
    assert 0.4 < m.nomoto_k < 0.9
    assert 0.0 < m.nomoto_t < 0.5
    assert m.b_vector[1] > 0.0
    assert m.a_matrix[1][1] < 0.0
    assert m.speed_m_s == pytest.approx(0.19, abs=0.01)

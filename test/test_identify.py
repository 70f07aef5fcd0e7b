"""The shipped identified model and default gains are what `robosalmon identify` finds."""

from pathlib import Path

import numpy as np
import pytest

from robosalmon_ros.commands.identify import default_design, identified_yaml
from robosalmon_ros.core.control import design_pid
from robosalmon_ros.core.identify import (
    PID_OMEGA_N,
    PID_ZETA,
    TICK_HZ,
    _simulate_offsets,
    averaged_response,
    fit_decay,
    identify_cruise_model,
    offset_sequence,
    yaw_mode,
)
from robosalmon_ros.core.plant import build_plant_model
from robosalmon_ros.interface.config import (
    config_dir,
    load_defaults,
    load_identified,
    load_yaml,
    scenario_from_mapping,
)


def test_the_decay_fit_recovers_a_known_linear_system_across_a_seam() -> None:
    a_true = np.array([[-0.3, 0.05], [-0.02, -0.9]])
    dt = 0.02
    runs, times = [], []
    for n, x0 in enumerate(([0.0, 0.05], [0.02, 0.0])):
        t = np.arange(0.0, 6.0, dt)
        runs.append(np.array([expm(a_true * ti) @ x0 for ti in t]))
        times.append(t + 12.0 * n)
    found = fit_decay(np.concatenate(times), np.vstack(runs))
    np.testing.assert_allclose(found, a_true, atol=1e-4)
    assert yaw_mode(found) == pytest.approx(-0.9, abs=2e-3)


def expm(a: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eig(a)
    return np.real(vectors @ np.diag(np.exp(values)) @ np.linalg.inv(vectors))


def test_shipped_identified_model_and_gains_are_reproducible() -> None:
    found = identify_cruise_model()
    shipped = load_identified()
    assert found.nomoto_k == pytest.approx(shipped.nomoto_k, abs=2e-6)
    assert found.nomoto_t == pytest.approx(shipped.nomoto_t, abs=2e-6)
    assert np.allclose(found.a_matrix, shipped.a_matrix, atol=2e-6)
    assert np.allclose(found.b_vector, shipped.b_vector, atol=2e-6)
    assert np.allclose(found.e_vector, shipped.e_vector, atol=2e-6)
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
    # positive offset turns to starboard; the yaw mode is model.md's 0.8-1.2 s, and the yaw
    # rate answers an offset change at once through the offset-rate (paddling) term
    assert 0.4 < m.nomoto_k < 0.9
    assert 0.8 < m.nomoto_t < 1.2
    assert m.b_vector[1] > 0.0 and m.e_vector[1] > 0.0
    assert m.a_matrix[1][1] < 0.0
    assert m.speed_m_s == pytest.approx(0.19, abs=0.01)


def test_the_identified_yaw_mode_is_the_decay_of_a_kick_on_the_full_model() -> None:
    # a kick the identification did not use: twice its size, half a beat later in the cycle
    model = build_plant_model()
    n_cruise = round(40.5 * TICK_HZ)
    zeros = np.zeros(n_cruise + round(4.0 * TICK_HZ))
    t, _, _, r0 = _simulate_offsets(model, zeros, 0.19)
    _, _, _, r = _simulate_offsets(model, zeros, 0.19, (n_cruise, 11, 0.1))
    late = slice(n_cruise + round(0.2 * TICK_HZ), n_cruise + round(3.0 * TICK_HZ))
    slope = np.polyfit(t[late], np.log(np.abs(r - r0)[late]), 1)[0]
    kick_tau_s = -1.0 / slope
    assert 0.8 < kick_tau_s < 1.2  # model.md §4.2: the kick decays in about 1.1 s
    assert load_identified().nomoto_t == pytest.approx(kick_tau_s, rel=0.05)


def test_the_identified_model_predicts_an_offset_sequence_it_was_not_fitted_on() -> None:
    m = load_identified()
    a2 = np.array(m.a_matrix)[:2, :2]
    b2, e2 = np.array(m.b_vector)[:2], np.array(m.e_vector)[:2]
    offsets = offset_sequence(11, 120.0)  # the identification uses seed 7
    _, r_avg, d_avg = averaged_response(build_plant_model(), offsets)
    start = round(40.0 * TICK_HZ)
    dt = 1.0 / TICK_HZ
    d_dot = np.gradient(d_avg, dt)

    def predicted_r(with_rate: bool) -> np.ndarray:
        x, out = np.zeros(2), []
        for k in range(start, offsets.size):
            out.append(x[1])
            x = x + dt * (a2 @ x + b2 * d_avg[k] + (e2 * d_dot[k] if with_rate else 0.0))
        return np.array(out)

    measured = r_avg[start:] - np.mean(r_avg[start - 5 * round(TICK_HZ):start])
    rms = float(np.sqrt(np.mean(measured**2)))
    error = float(np.sqrt(np.mean((predicted_r(True) - measured) ** 2)))
    without = float(np.sqrt(np.mean((predicted_r(False) - measured) ** 2)))
    assert error < 0.15 * rms
    assert without > 1.5 * error  # the offset-rate term is needed, not decoration


def test_identify_on_a_fitted_model_writes_an_overlay_and_leaves_the_shipped_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """identify --model fit.yaml --write OUT: the steering model identified on the fitted
    model, the PID designed on it; sim --model OUT designs its SMC on that steering model."""
    from robosalmon_ros.cli import main
    from robosalmon_ros.core.scenario import steering_model
    from robosalmon_ros.interface.config import load_model_overlay

    shipped = {name: (config_dir() / name).read_bytes()
               for name in ('identified_model.yaml', 'defaults.yaml', 'sim.yaml')}
    fit = tmp_path / 'fit.yaml'
    fit.write_text('model: {eta_t: 0.3, k_d: 4.0, tendon_bias_deg: 1.0}\nfit: {bags: []}\n')
    tuned = tmp_path / 'tuned.yaml'
    assert main(['identify', '--model', str(fit), '--write', str(tuned)]) == 0
    assert f'wrote {tuned}' in capsys.readouterr().out
    assert {name: (config_dir() / name).read_bytes() for name in shipped} == shipped
    overlay = load_model_overlay(tuned)
    assert overlay['model'] == {'eta_t': 0.3, 'k_d': 4.0, 'tendon_bias_deg': 1.0}
    scenario = scenario_from_mapping({'model': overlay['model']})
    identified = identify_cruise_model(build_plant_model(scenario.vehicle))
    steering = steering_model(overlay['controller']['steering'], load_identified())
    assert steering == identified and steering != load_identified()
    design = default_design(identified)
    assert overlay['controller']['pid'] == pytest.approx(
        {'kp': design.pid.kp, 'ki': design.pid.ki, 'kd': design.pid.kd})
    # a scenario run with the overlay: its SMC is designed on the fitted steering model
    run = scenario_from_mapping({'controller': {**overlay['controller'], 'type': 'smc'},
                                 'model': overlay['model']})
    assert run.controller.smc.hb == pytest.approx(design.smc.hb)
    assert run.controller.smc.hb != pytest.approx(scenario.controller.smc.hb)


@pytest.mark.parametrize(('words', 'says'), [
    (['--write'], 'with --model, --write needs a FILE'),
    (['--write', '{out}'], "a 'model:' mapping"),
])
def test_identify_with_a_bad_model_request_is_exit_2(
        words: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from robosalmon_ros.cli import main

    fit = tmp_path / 'fit.yaml'
    fit.write_text('model: {eta_t: 0.3}\n' if says.startswith('with') else 'eta_t: 0.3\n')
    before = (config_dir() / 'identified_model.yaml').read_bytes()
    argv = ['identify', '--model', str(fit), *(w.format(out=tmp_path / 'o.yaml') for w in words)]
    assert main(argv) == 2
    assert says in capsys.readouterr().err
    assert (config_dir() / 'identified_model.yaml').read_bytes() == before
    assert not (tmp_path / 'o.yaml').exists()

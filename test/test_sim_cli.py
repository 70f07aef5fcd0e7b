"""`robosalmon sim`: every shipped scenario writes its CSV, summary and plot; exit codes (§6-7)."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from robosalmon_ros.cli import main
from robosalmon_ros.core.runner import COLUMNS
from robosalmon_ros.interface.config import config_dir, load_scenario

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((config_dir() / 'scenarios').glob('*.yaml'))
REQUIRED_COLUMNS = [
    't_s', 'north_m', 'east_m', 'down_m', 'roll_rad', 'pitch_rad', 'yaw_rad', 'u_m_s', 'v_m_s',
    'w_m_s', 'p_rad_s', 'q_rad_s', 'r_rad_s', 'servo_cmd_rad', 'servo_rad', 'servo_current_a',
    'tail_offset_rad', 'fin_tip_y_m', 'fin_angle_rad', 'thrust_n', 'yaw_ref_rad', 'cross_track_m',
    'waypoint_index', 'current_north_m_s', 'current_east_m_s',
]
SUMMARY_KEYS = [
    'mean_surge_m_s', 'strouhal', 'turning_diameter_m', 'overshoot_deg', 'settling_time_s',
    'mission_completed', 'mission_time_s', 'waypoints_reached', 'cross_track_mean_m',
    'cross_track_max_m', 'servo_energy_j', 'provenance',
]


@pytest.mark.parametrize('path', SCENARIOS, ids=lambda p: p.stem)
def test_every_shipped_scenario_produces_csv_summary_and_plot(path: Path, tmp_path: Path) -> None:
    out = tmp_path / path.stem
    assert main(['sim', str(path), '--out', str(out)]) == 0
    with (out / 'trajectory.csv').open() as f:
        rows = list(csv.DictReader(f))
    header = list(rows[0].keys())
    assert header[:len(REQUIRED_COLUMNS)] == REQUIRED_COLUMNS
    assert header == list(COLUMNS)
    assert float(rows[0]['t_s']) == 0.0
    for row in rows[:: max(1, len(rows) // 50)]:
        assert -math.pi < float(row['yaw_rad']) <= math.pi
    summary = json.loads((out / 'summary.json').read_text())
    for key in SUMMARY_KEYS:
        assert key in summary
    prov = summary['provenance']
    assert prov['version']
    assert prov['parameters']['dt_s'] > 0
    assert prov['command_line'][-3:] == [str(path), '--out', str(out)]
    assert 'current' in prov['seeds']
    assert (out / 'plot.png').stat().st_size > 10_000
    wp_field = rows[-1]['waypoint_index']
    if load_scenario(path).waypoints:
        assert summary['mission_completed'] is True
        assert int(wp_field) == 4  # equals the number of waypoints when done
        assert rows[0]['cross_track_m'] != ''
    else:
        assert wp_field == ''
        assert summary['mission_completed'] is None
    if path.stem.startswith('straight'):
        assert rows[0]['yaw_ref_rad'] == ''  # nothing commands heading
        assert summary['strouhal'] > 0.35


def test_output_rate_and_first_row(tmp_path: Path) -> None:
    scenario = tmp_path / 's.yaml'
    scenario.write_text('duration_s: 2.0\noutput_rate_hz: 25.0\ncontroller: {type: none}\n')
    assert main(['sim', str(scenario), '--out', str(tmp_path / 'o')]) == 0
    lines = (tmp_path / 'o' / 'trajectory.csv').read_text().splitlines()
    assert len(lines) == 1 + 51  # header, then t = 0 ... 2 s at 25 Hz
    assert lines[2].split(',')[0] == '0.04'


def test_bad_file_exits_2_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('guidance: {law: carrot}\n')
    assert main(['sim', str(bad), '--out', str(tmp_path / 'o')]) == 2
    assert 'guidance.law' in capsys.readouterr().err
    assert main(['sim', str(tmp_path / 'nope.yaml')]) == 2


def test_installed_command_runs_with_nothing_sourced(tmp_path: Path) -> None:
    exe = REPO / '.venv' / 'bin' / 'robosalmon'
    if not exe.exists():
        pytest.fail(f'{exe} is missing: run make setup')
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', str(tmp_path)),
           'MPLBACKEND': 'Agg'}
    scenario = tmp_path / 's.yaml'
    scenario.write_text('duration_s: 5.0\n')
    done = subprocess.run([str(exe), 'sim', str(scenario), '--out', str(tmp_path / 'o')],
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / 'o' / 'summary.json').is_file()
    bad = subprocess.run([str(exe), 'sim', str(tmp_path / 'missing.yaml')], env=env,
                         capture_output=True, text=True, timeout=120, check=False)
    assert bad.returncode == 2
    assert 'no such file' in bad.stderr
    assert sys.executable  # the test itself runs in the venv too


def test_a_non_empty_out_is_refused_unless_overwrite(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A reused --out would mix or overwrite an earlier run's outputs: exit 2 naming --overwrite;
    with it, the run's own outputs are replaced and nothing else in the folder is touched."""
    scenario = config_dir() / 'scenarios' / 'heading_step_20_pid.yaml'
    out = tmp_path / 'run'
    assert main(['sim', str(scenario), '--out', str(out)]) == 0
    first = (out / 'summary.json').stat().st_mtime_ns
    (out / 'my_notes.txt').write_text('keep me')
    capsys.readouterr()
    for command in (['sim', str(scenario)], ['mission', str(scenario)]):
        assert main([*command, '--out', str(out)]) == 2
        err = capsys.readouterr().err
        assert 'is not empty' in err and '--overwrite' in err
    assert (out / 'summary.json').stat().st_mtime_ns == first
    (out / 'plot.png').unlink()  # what the new run does not write must not survive from the old
    (out / 'stale.log').write_text('an earlier run')
    assert main(['sim', str(scenario), '--out', str(out), '--overwrite']) == 0
    assert (out / 'summary.json').stat().st_mtime_ns != first
    assert (out / 'my_notes.txt').read_text() == 'keep me'
    assert not (out / 'stale.log').exists()
    assert (out / 'plot.png').is_file()


def test_a_full_disk_is_one_line_and_exit_1(tmp_path: Path) -> None:
    """Outputs that do not fit: a clear line naming the file, no traceback (a real 64 KiB
    tmpfs; skipped where mounting is not allowed)."""
    full = tmp_path / 'full'
    full.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=64k', 'tmpfs', str(full)],
                             capture_output=True, check=False)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {mounted.stderr.decode().strip()}')
    try:
        done = subprocess.run(
            [str(REPO / '.venv' / 'bin' / 'robosalmon'), 'sim',
             str(config_dir() / 'scenarios' / 'square_mission.yaml'), '--out', str(full / 'r')],
            capture_output=True, text=True, timeout=300, check=False,
            env={**os.environ, 'MPLBACKEND': 'Agg'})
    finally:
        subprocess.run(['umount', '-l', str(full)], check=False)
    assert done.returncode == 1, done.stderr
    assert 'Traceback' not in done.stderr
    assert 'cannot write the outputs' in done.stderr and 'No space left' in done.stderr


def test_no_plot_writes_the_same_run_without_plot_png_or_matplotlib(tmp_path: Path) -> None:
    scenario = config_dir() / 'scenarios' / 'heading_step_20_pid.yaml'
    assert main(['sim', str(scenario), '--out', str(tmp_path / 'plot')]) == 0
    # a process of its own: this one may have loaded matplotlib already
    done = subprocess.run(
        [sys.executable, '-c', 'import sys\nfrom robosalmon_ros.cli import main\n'
         f'code = main(["sim", {str(scenario)!r}, "--out", {str(tmp_path / "bare")!r}, '
         '"--no-plot"])\nprint("matplotlib" in sys.modules)\nsys.exit(code)'],
        capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == 'False'
    assert not (tmp_path / 'bare' / 'plot.png').exists()
    for name in ('trajectory.csv',):
        assert (tmp_path / 'bare' / name).read_text() == (tmp_path / 'plot' / name).read_text()
    plot = json.loads((tmp_path / 'plot' / 'summary.json').read_text())
    bare = json.loads((tmp_path / 'bare' / 'summary.json').read_text())
    assert {k: v for k, v in bare.items() if k != 'provenance'} == {
        k: v for k, v in plot.items() if k != 'provenance'}


MODEL_FILE = ('model: {eta_t: 0.3, k_d: 4.0}\n'
              'fit: {parameters: {eta_t: {estimate: 0.3, ci95: [0.29, 0.31]}}}\n')


def test_a_model_file_overlays_the_scenario_s_model_section(tmp_path: Path) -> None:
    """--model FILE: its model keys win over the scenario's, the scenario's other model keys
    stay, and the run is the one of a scenario holding the merged section."""
    base = 'duration_s: 30.0\nheading_steps: [{t_s: 5.0, yaw_deg: 30.0}]\n'
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(base + 'model: {eta_t: 0.15, tendon_bias_deg: 1.5}\n')
    merged = tmp_path / 'merged.yaml'
    merged.write_text(base + 'model: {eta_t: 0.3, k_d: 4.0, tendon_bias_deg: 1.5}\n')
    model = tmp_path / 'fit.yaml'
    model.write_text(MODEL_FILE)
    assert main(['sim', str(scenario), '--model', str(model), '--out', str(tmp_path / 'm'),
                 '--no-plot']) == 0
    assert main(['sim', str(merged), '--out', str(tmp_path / 'inline'), '--no-plot']) == 0
    assert main(['sim', str(scenario), '--out', str(tmp_path / 'own'), '--no-plot']) == 0
    trajectory = (tmp_path / 'm' / 'trajectory.csv').read_text()
    assert trajectory == (tmp_path / 'inline' / 'trajectory.csv').read_text()
    assert trajectory != (tmp_path / 'own' / 'trajectory.csv').read_text()
    summary = json.loads((tmp_path / 'm' / 'summary.json').read_text())
    assert json.dumps(summary).count(str(model)) >= 1  # the model file is in the provenance
    resolved = load_scenario(scenario, model).resolved['model']
    assert (resolved['eta_t'], resolved['k_d'], resolved['tendon_bias_deg']) == (0.3, 4.0, 1.5)


@pytest.mark.parametrize('text, says', [
    (None, 'no such file'),
    ('model: [1, 2]\n', "a 'model:' mapping"),
    ('eta_t: 0.3\n', "a 'model:' mapping"),
    ('model: {eta_t: 0.3}\nwaypoints: []\n', 'waypoints: a model file holds'),
    ('model: {eta_t: 0.3}\ncontroller: [pid]\n', 'controller: expected a mapping'),
    ('model: {eta_t: 0.3}\ncontroller: {steering: {nomoto_k: 0.5}}\n',
     'controller.steering: give all of its keys or none'),
    ('model: {eta_t: 50.0}\n', 'model.eta_t'),
    ('model: {eta: 0.3}\n', 'model.eta: unknown key'),
    ('model: {eta_t: 0.3\n', 'not valid YAML'),
])
def test_a_bad_model_file_is_exit_2_naming_it(text: str | None, says: str, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / 'fit.yaml'
    if text is not None:
        model.write_text(text)
    scenario = config_dir() / 'scenarios' / 'heading_step_20_pid.yaml'
    assert main(['sim', str(scenario), '--model', str(model), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert says in err and str(model) in err, err
    assert not (tmp_path / 'o').exists()


@pytest.mark.parametrize('command', ['sim', 'mission'])
def test_an_empty_model_path_is_exit_2_not_ignored(command: str, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    scenario = config_dir() / 'scenarios' / 'heading_step_20_pid.yaml'
    assert main([command, str(scenario), '--model', '', '--out', str(tmp_path / 'o')]) == 2
    assert '--model: an empty path' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists()

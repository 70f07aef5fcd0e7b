"""Every shipped scenario runs through every entry point: `robosalmon sim`, `robosalmon mission`
(separate processes for one of each kind, composed for the rest), cut short (issue 13). The
mission through its console script; `sim` in this process, where its rows are compared."""

import json
import subprocess
from pathlib import Path

import pytest
import yaml
from graph_helpers import REPO, ros_env

from robosalmon_ros.cli import main

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
SCENARIOS = sorted((REPO / 'config' / 'scenarios').glob('*.yaml'))
# one scenario of each kind runs as separate processes (the rest composed in one process)
AS_PROCESSES = {'heading_step_20_pid', 'pullout', 'square_mission_current_orthogonal',
                'straight_f1p0_a20'}
DURATION_S = 1.0


def shortened(path: Path, tmp: Path) -> Path:
    doc = yaml.safe_load(path.read_text())
    doc['duration_s'] = DURATION_S
    # heading steps and offset schedules beyond the short run keep their first entry in it
    for key, field in (('heading_steps', 't_s'), ('offset_schedule', 't_s')):
        if doc.get(key):
            doc[key] = [{**doc[key][0], field: min(doc[key][0][field], 0.5)}]
    out = tmp / path.name
    out.write_text(yaml.safe_dump(doc))
    return out


# the quick tier's one graph test (test/conftest.py): five node processes over DDS, 1 s of a
# heading step
SMOKE = 'heading_step_20_pid'


@pytest.mark.parametrize('path', [
    pytest.param(p, marks=pytest.mark.smoke) if p.stem == SMOKE else p for p in SCENARIOS],
    ids=lambda p: p.stem)
def test_every_shipped_scenario_runs_as_sim_and_as_mission(path: Path, tmp_path: Path) -> None:
    scenario = shortened(path, tmp_path)
    # `sim` in this process (test_sim_cli runs each whole; test_install, the console script)
    assert main(['sim', str(scenario), '--out', str(tmp_path / 'sim'), '--no-plot']) == 0
    mode = [] if path.stem in AS_PROCESSES else ['--single-process']
    mission = subprocess.run(
        [str(ROBOSALMON), 'mission', str(scenario), '--out', str(tmp_path / 'mission'), *mode,
         '--no-plot'],
        env=ros_env(tmp_path), capture_output=True, text=True, timeout=300, check=False)
    assert 'Traceback' not in mission.stderr, mission.stderr
    waypoints = bool(yaml.safe_load(path.read_text()).get('waypoints'))
    # a mission with waypoints cut to 1 s times out (exit 1); every other run reaches its end
    assert mission.returncode == (1 if waypoints else 0), mission.stderr
    summary = json.loads((tmp_path / 'mission' / 'summary.json').read_text())
    rows = (tmp_path / 'mission' / 'trajectory.csv').read_text().splitlines()
    sim_rows = (tmp_path / 'sim' / 'trajectory.csv').read_text().splitlines()
    assert len(rows) == len(sim_rows) > 1
    assert summary['provenance']['parameters']['duration_s'] == DURATION_S
    assert not (tmp_path / 'mission' / 'plot.png').exists()  # (--no-plot)

"""Several fish in one world (issue 18): mission files with ``vehicles:`` through ``robosalmon
sim`` and ``robosalmon mission``, one world clock for every plant, and the bag tools taking one
vehicle of a bag that holds several."""

import json
import re
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from graph_helpers import REPO, ROBOSALMON, ros_env
from test_readme import worlds_the_readme_runs_whole

from robosalmon_ros.core.errors import ScenarioError
from robosalmon_ros.interface.config import load_defaults, load_scenario, load_world

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

MISSIONS = sorted((REPO / 'config' / 'missions').glob('*.yaml'))
# the world of the graph tests: short, a Gauss-Markov current, two controllers and two laws
TWO_FISH: dict[str, Any] = {
    'duration_s': 10.0,
    'controller': {'type': 'pid'},
    'guidance': {'law': 'pursuit', 'acceptance_radius_m': 1.0},
    'current': {'model': 'gauss_markov', 'speed_m_s': 0.05, 'direction_deg': 90.0, 'mu': 0.05,
                'sigma': 0.02, 'seed': 11},
    'waypoints': [{'north_m': 1.5, 'east_m': 0.3}],
    'vehicles': [
        {'namespace': 'fish1'},
        {'namespace': 'fleet/fish2', 'controller': {'type': 'smc'},
         'guidance': {'law': 'lookahead'}, 'initial': {'east_m': 10.0, 'yaw_deg': 10.0},
         'waypoints': [{'north_m': 2.0, 'east_m': 10.5}]},
    ],
}
MM = 1e-3


def write(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def run(*args: str, tmp: Path, timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ROBOSALMON), *args], env=ros_env(tmp), capture_output=True,
                          text=True, timeout=timeout_s, check=False)


def table(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=',', names=True)


def merged_by_hand(world: dict[str, Any], index: int) -> dict[str, Any]:
    """A vehicle's own scenario as a user would write it from the world file: the shared keys,
    the vehicle's sections merged over them key by key, its waypoints instead."""
    doc = {k: v for k, v in world.items() if k != 'vehicles'}
    for key, value in world['vehicles'][index].items():
        if isinstance(value, dict):
            doc[key] = {**doc.get(key, {}), **value}
        else:
            doc[key] = value
    return doc


def assert_same_track(graph: np.ndarray, alone: np.ndarray) -> None:
    assert len(graph) == len(alone) > 10
    for column in ('north_m', 'east_m', 'yaw_rad', 'current_north_m_s', 'current_east_m_s'):
        gap = float(np.max(np.abs(graph[column] - alone[column])))
        assert gap < MM, (column, gap)


# ---- the file ------------------------------------------------------------------------------


def test_each_vehicle_is_the_world_file_with_its_own_keys_merged(tmp_path: Path) -> None:
    world = load_world(write(tmp_path / 'w.yaml', TWO_FISH))
    assert world.names == ('fish1', 'fleet_fish2')
    fish1, fish2 = world.vehicles
    assert (fish1.namespace, fish2.namespace) == ('/fish1', '/fleet/fish2')
    assert fish1.controller.controller == 'pid' and fish2.controller.controller == 'smc'
    assert fish2.guidance.law == 'lookahead'
    # a section is merged key by key: the file's acceptance radius stays
    assert fish2.guidance.acceptance_radius_m == fish1.guidance.acceptance_radius_m == 1.0
    assert (fish2.initial_east_m, fish2.initial_north_m) == (10.0, 0.0)
    assert [(w.north_m, w.east_m) for w in fish2.waypoints] == [(2.0, 10.5)]
    assert fish1.current == fish2.current  # the world's
    assert fish1.duration_s == fish2.duration_s == 10.0


@pytest.mark.parametrize('vehicle, key', [
    ({'namespace': 'a', 'duration_s': 5.0}, 'vehicles[1].duration_s'),
    ({'namespace': 'a', 'tick_hz': 25.0}, 'vehicles[1].tick_hz'),
    ({'namespace': 'a', 'dt_s': 0.002}, 'vehicles[1].dt_s'),
    ({'namespace': 'a', 'current': {'model': 'none'}}, 'vehicles[1].current'),
    ({'namespace': 'a', 'heading_steps': []}, 'vehicles[1].heading_steps'),
    ({'namespace': 'a', 'record': False}, 'vehicles[1].record'),
    ({'namespace': 'a', 'controler': {}}, 'vehicles[1].controler'),
    ({'initial': {'east_m': 3.0}}, 'vehicles[1].namespace'),
    ({'namespace': 'fish1'}, 'vehicles[1].namespace'),
    ({'namespace': '/'}, 'vehicles[1].namespace'),
    ({'namespace': '2fish'}, 'vehicles[1].namespace'),
    ({'namespace': 'a', 'guidance': {'law': 'warp'}}, 'vehicles[1] (/a): guidance.law'),
    ('fish2', 'vehicles[1]'),
])
def test_a_key_a_vehicle_may_not_set_is_exit_2_naming_it(tmp_path: Path, vehicle: Any,
                                                         key: str) -> None:
    doc = {**TWO_FISH, 'vehicles': [{'namespace': 'fish1'}, vehicle]}
    path = write(tmp_path / 'bad.yaml', doc)
    with pytest.raises(ScenarioError) as caught:
        load_world(path)
    assert str(caught.value).startswith(key), caught.value


def test_a_mistake_of_the_files_own_keys_is_not_said_as_a_vehicles(tmp_path: Path) -> None:
    """Two top-level keys that cannot go together: the file's mistake, said as the file's
    keys (it said 'vehicles[0] (/f1): heading_steps: ...'); a vehicle's own key that clashes
    with the file's stays the vehicle's."""
    steps = {'heading_steps': [{'t_s': 5.0, 'yaw_deg': 20.0}]}
    point = {'waypoints': [{'north_m': 5.0, 'east_m': 0.0}]}
    for doc, says in (({**steps, **point, 'vehicles': [{'namespace': 'f1'}]},
                       'heading_steps: cannot be combined with waypoints'),
                      ({**steps, 'vehicles': [{'namespace': 'f1', **point}]},
                       'vehicles[0] (/f1): heading_steps: cannot be combined')):
        with pytest.raises(ScenarioError) as caught:
            load_world(write(tmp_path / 'w.yaml', doc))
        assert str(caught.value).startswith(says), caught.value


@pytest.mark.parametrize('command', ['sim', 'mission'])
def test_the_commands_refuse_a_bad_vehicle_before_anything_runs(tmp_path: Path,
                                                                command: str) -> None:
    doc = {**TWO_FISH, 'vehicles': [{'namespace': 'fish1'},
                                    {'namespace': 'fish2', 'duration_s': 5.0}]}
    path = write(tmp_path / 'bad.yaml', doc)
    done = run(command, str(path), '--out', str(tmp_path / command), tmp=tmp_path)
    assert done.returncode == 2, done.stderr
    assert 'vehicles[1].duration_s: a vehicle may set only namespace' in done.stderr
    assert 'Traceback' not in done.stderr
    assert not (tmp_path / command).exists() or not any((tmp_path / command).iterdir())


def test_world_level_mistakes_are_exit_2(tmp_path: Path) -> None:
    for doc, says in (
            ({**TWO_FISH, 'namespace': 'x'}, 'namespace: each of the vehicles'),
            ({**TWO_FISH, 'vehicles': []}, 'vehicles: expected a list'),
            ({**TWO_FISH, 'vehicles': {'namespace': 'a'}}, 'vehicles: expected a list'),
            ({**TWO_FISH, 'vehicles': [{'namespace': 'a_b'}, {'namespace': 'a/b'}]},
             "gives the output folder 'a_b'"),
            ({**TWO_FISH, 'vehicles': [{'namespace': f'f{i}'} for i in range(33)]},
             'at most 32'),
            ({**TWO_FISH, 'vehicles': [{'namespace': 'fish1'}, {'namespace': 'bag'}]},
             "/bag would write into the world's own bag/ folder"),
            # the file's own keys are checked even where every vehicle sets its own
            ({**TWO_FISH, 'controller': 5, 'vehicles': [
                {'namespace': 'a', 'controller': {'type': 'pid'}}]},
             'controller: expected a mapping')):
        done = run('sim', str(write(tmp_path / 'bad.yaml', doc)), '--out',
                   str(tmp_path / 'out'), tmp=tmp_path)
        assert done.returncode == 2 and says in done.stderr, done.stderr
    # the one-vehicle tools refuse a world instead of running one fish of it
    with pytest.raises(ScenarioError, match='several vehicles'):
        load_scenario(write(tmp_path / 'w.yaml', TWO_FISH))
    done = run('mission', str(tmp_path / 'w.yaml'), '--realtime', '--out',
               str(tmp_path / 'rt'), tmp=tmp_path)
    assert done.returncode == 2 and 'not with --hil or --realtime' in done.stderr, done.stderr
    # the options of one fish are checked for a world too, before anything is written
    for options, says in ((['--foxglove-port', '9000'], '--foxglove-port needs --foxglove'),
                          (['--remote-vehicle'], '--remote-vehicle needs --hil'),
                          (['--domain-id', '150'], '--domain-id must lie in 0..101'),
                          (['--pic-port', '/dev/ttyS0'], 'need --hil')):
        done = run('mission', str(tmp_path / 'w.yaml'), *options, '--out',
                   str(tmp_path / 'opt'), tmp=tmp_path)
        assert done.returncode == 2 and says in done.stderr, (options, done.stderr)
        assert not (tmp_path / 'opt').exists()


@pytest.mark.parametrize('path', MISSIONS, ids=lambda p: p.stem)
def test_every_shipped_world_runs_in_sim_with_a_folder_per_vehicle(path: Path,
                                                                   tmp_path: Path) -> None:
    world = load_world(path)
    done = run('sim', str(path), '--out', str(tmp_path / 'out'), tmp=tmp_path)
    assert done.returncode == 0, done.stderr
    out = tmp_path / 'out'
    assert (out / 'plot.png').stat().st_size > 10_000
    listing = json.loads((out / 'world.json').read_text())
    assert [v['namespace'] for v in listing['vehicles']] == [
        sc.namespace for sc in world.vehicles]
    doc = yaml.safe_load(path.read_text())
    for i, name in enumerate(world.names):
        folder = out / name
        assert {'trajectory.csv', 'summary.json', 'plot.png', 'scenario.yaml'} <= {
            p.name for p in folder.iterdir()}
        summary = json.loads((folder / 'summary.json').read_text())
        assert summary['mission_completed'] is True, (name, summary['end_reason'])
        assert listing['vehicles'][i]['mission_completed'] is True
        # the vehicle alone, from a scenario written by hand, swims the same track
        alone = run('sim', str(write(tmp_path / f'{name}.yaml', merged_by_hand(doc, i))),
                    '--out', str(tmp_path / f'{name}_alone'), '--no-plot', tmp=tmp_path)
        assert alone.returncode == 0, alone.stderr
        assert_same_track(table(folder / 'trajectory.csv'),
                          table(tmp_path / f'{name}_alone' / 'trajectory.csv'))
    # --overwrite replaces the world's outputs and in each vehicle's folder only the run's
    mine = out / world.names[0] / 'notes.txt'
    mine.write_text('a file of my own')
    (out / 'mine').mkdir()
    again = run('sim', str(path), '--out', str(out), '--overwrite', '--no-plot', tmp=tmp_path)
    assert again.returncode == 0, again.stderr
    assert not (out / 'plot.png').exists() and not (out / world.names[0] / 'plot.png').exists()
    assert mine.read_text() == 'a file of my own' and (out / 'mine').is_dir()


# ---- the graph -----------------------------------------------------------------------------


# the world the graph tests share: the two fish and a third of its own gait and law
THREE_FISH: dict[str, Any] = {**TWO_FISH, 'vehicles': [
    *TWO_FISH['vehicles'],
    {'namespace': 'fish3', 'guidance': {'law': 'ilos'}, 'initial': {'north_m': -5.0},
     'gait': {'frequency_hz': 1.2}, 'waypoints': [{'north_m': -3.5, 'east_m': -0.5}]}]}
FOLDERS = ('fish1', 'fleet_fish2', 'fish3')


@pytest.fixture(scope='module')
def world_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One world mission of three fish on the graph, recorded: its run folder (every test of
    the world's run and its bag shares it)."""
    tmp = tmp_path_factory.mktemp('three_fish')
    path = write(tmp / 'three_fish.yaml', THREE_FISH)
    done = run('mission', str(path), '--out', str(tmp / 'run'), '--no-plot', tmp=tmp,
               timeout_s=400)
    assert done.returncode == 0, done.stdout + done.stderr
    return tmp / 'run'


def test_every_fish_on_the_graph_swims_as_each_alone(world_run: Path, tmp_path: Path) -> None:
    for i, name in enumerate(FOLDERS):
        alone = write(tmp_path / f'{name}.yaml', merged_by_hand(THREE_FISH, i))
        done = run('sim', str(alone), '--out', str(tmp_path / name), '--no-plot', tmp=tmp_path)
        assert done.returncode == 0, done.stderr
        assert_same_track(table(world_run / name / 'trajectory.csv'),
                          table(tmp_path / name / 'trajectory.csv'))
        summary = json.loads((world_run / name / 'summary.json').read_text())
        assert summary['mission_completed'] is True
        assert summary['provenance']['vehicle'] == '/' + THREE_FISH['vehicles'][i]['namespace']


def test_the_world_has_one_clock_and_one_bag(world_run: Path) -> None:
    from rosbags.highlevel import AnyReader

    with AnyReader([world_run / 'bag']) as reader:
        names = {c.topic for c in reader.connections}
        assert {'/fish1/odom', '/fleet/fish2/odom', '/clock', '/world/tick'} <= names
        clock = [c for c in reader.connections if c.topic == '/clock']
        assert len(clock) == 1
        stamps = [reader.deserialize(raw, c.msgtype).clock
                  for c, _, raw in reader.messages(connections=clock)]
        ns = [s.sec * 10**9 + s.nanosec for s in stamps]
        assert len(ns) > 10 and ns == sorted(ns), 'the clock went back'
    logs = {p.name for p in world_run.iterdir()}
    assert 'world_clock.log' in logs
    assert (world_run / 'fish1' / 'plant_simulator.log').is_file()


def test_the_report_takes_one_vehicle_and_never_mixes_them(world_run: Path,
                                                          tmp_path: Path) -> None:
    mixed = run('report', str(world_run / 'bag'), '--out', str(tmp_path / 'mixed'), tmp=tmp_path)
    assert mixed.returncode == 2
    assert 'several vehicles (/fish1, /fish3, /fleet/fish2): give --namespace' in mixed.stderr
    for name, ns in (('fish1', 'fish1'), ('fleet_fish2', '/fleet/fish2')):
        done = run('report', str(world_run / 'bag'), '--namespace', ns, '--out',
                   str(tmp_path / name), tmp=tmp_path)
        assert done.returncode == 0, done.stderr
        report = json.loads((tmp_path / name / 'summary.json').read_text())
        own = json.loads((world_run / name / 'summary.json').read_text())
        for key in ('mission_completed', 'mission_time_s', 'waypoints_reached',
                    'cross_track_mean_m', 'cross_track_max_m', 'mean_surge_m_s'):
            assert report[key] == pytest.approx(own[key], rel=1e-6, abs=1e-9), key
    wrong = run('report', str(world_run / 'bag'), '--namespace', 'fish9', '--out',
                str(tmp_path / 'none'), tmp=tmp_path)
    assert wrong.returncode == 2 and 'no vehicle /fish9' in wrong.stderr


def test_replay_check_takes_one_vehicle_of_the_world(world_run: Path, tmp_path: Path) -> None:
    mixed = run('replay-check', str(world_run / 'bag'), '--out', str(tmp_path / 'm'),
                tmp=tmp_path)
    assert mixed.returncode == 2 and 'give --namespace' in mixed.stderr
    # the SMC fish: its own parameters, taken from the world's params file
    done = run('replay-check', str(world_run / 'bag'), '--namespace', 'fleet/fish2', '--out',
               str(tmp_path / 'c'), tmp=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'PASS' in done.stdout
    params = yaml.safe_load((tmp_path / 'c' / 'node_params.yaml').read_text())
    assert params['/**/heading_controller']['ros__parameters']['controller'] == 'smc'


def test_record_and_replay_take_one_vehicle(world_run: Path, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    def recorded(replay_ns: list[str], record_ns: list[str], name: str) -> set[str]:
        bag = tmp_path / name
        recorder = subprocess.Popen(
            [str(ROBOSALMON), 'record', '--out', str(bag), *record_ns],
            env=ros_env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(2.0)
        player = run('replay', str(world_run / 'bag'), '--rate', '20', *replay_ns,
                     tmp=tmp_path, timeout_s=120)
        assert player.returncode == 0, player.stderr
        time.sleep(1.0)
        recorder.send_signal(2)
        assert recorder.wait(timeout=30) == 0
        with AnyReader([bag]) as reader:
            return {c.topic for c in reader.connections if c.msgcount}

    world = {'/clock', '/diagnostics', '/world/tick'}
    only1 = recorded([], ['--namespace', 'fish1'], 'fish1_bag')
    assert '/fish1/odom' in only1
    assert all(t.startswith('/fish1/') or t in world for t in only1), only1
    only2 = recorded(['--namespace', '/fleet/fish2'], [], 'fish2_bag')
    assert '/fleet/fish2/odom' in only2
    assert not any(t.startswith('/fish1/') for t in only2), only2
    # the world's lock-step handshake is no data: a replay leaves it out
    assert '/world/tick' not in only2 and '/fleet/fish2/sim/ready' not in only2, only2
    none = run('replay', str(world_run / 'bag'), '--namespace', 'fish9', tmp=tmp_path)
    assert none.returncode != 0 and 'no topic of /fish9' in none.stdout + none.stderr


def test_a_vehicle_that_times_out_is_named_and_the_others_end_on_time(tmp_path: Path) -> None:
    doc = {**TWO_FISH, 'duration_s': 8.0, 'vehicles': [
        TWO_FISH['vehicles'][0],
        {**TWO_FISH['vehicles'][1], 'waypoints': [{'north_m': 50.0, 'east_m': 10.0}]}]}
    done = run('mission', str(write(tmp_path / 'late.yaml', doc)), '--out',
               str(tmp_path / 'run'), tmp=tmp_path, timeout_s=400)
    assert done.returncode == 1, done.stderr
    assert 'timed out before the last waypoint: /fleet/fish2' in done.stderr
    early = table(tmp_path / 'run' / 'fish1' / 'trajectory.csv')
    late = table(tmp_path / 'run' / 'fleet_fish2' / 'trajectory.csv')
    fish1 = json.loads((tmp_path / 'run' / 'fish1' / 'summary.json').read_text())
    assert fish1['mission_completed'] is True
    # fish1 stops where it would alone (a second after its last waypoint), fish2 at the time-out
    assert early['t_s'][-1] == pytest.approx(fish1['mission_time_s'] + 1.0, abs=0.11)
    assert late['t_s'][-1] == pytest.approx(8.0)
    # the progress goes on past the first vehicle's end (it stopped there): a line a quarter
    progress_s = [float(t) for t in re.findall(r'sim t = +([0-9.]+) / 8\.0 s', done.stderr)]
    assert early['t_s'][-1] + 1.0 < max(progress_s, default=0.0), done.stderr
    assert max(progress_s) == pytest.approx(8.0, abs=0.2)


def test_the_readme_runs_a_shipped_world_whole() -> None:
    """(test_readme.py compares each fish's track there with sim's; each shipped world runs
    below as processes, cut short)"""
    assert worlds_the_readme_runs_whole()


@pytest.mark.parametrize('path', MISSIONS, ids=lambda p: p.stem)
def test_every_shipped_world_runs_on_the_graph_cut_short(path: Path, tmp_path: Path) -> None:
    doc = {**yaml.safe_load(path.read_text()), 'duration_s': 2.0}
    short = write(tmp_path / path.name, doc)
    world = load_world(short)
    sim = run('sim', str(short), '--out', str(tmp_path / 'sim'), '--no-plot', tmp=tmp_path)
    assert sim.returncode == 0, sim.stderr
    done = run('mission', str(short), '--out', str(tmp_path / 'mission'), tmp=tmp_path)
    # every vehicle has waypoints, so 2 s is a time-out for each, and each is named
    assert done.returncode == 1, done.stderr
    assert ('timed out before the last waypoint: '
            + ', '.join(sc.namespace for sc in world.vehicles)) in done.stderr
    for name in world.names:
        assert_same_track(table(tmp_path / 'mission' / name / 'trajectory.csv'),
                          table(tmp_path / 'sim' / name / 'trajectory.csv'))


def test_a_vehicle_nested_in_another_is_not_taken_with_it() -> None:
    from robosalmon_ros.interface import topics

    names = ['/a/odom', '/a/tail/state', '/a/b/odom', '/a/b/tail/state', '/a/c/extra',
             '/clock', '/diagnostics', '/world/tick', '/other/odom']
    assert topics.vehicles_in(names) == ['/a', '/a/b', '/other']
    # /a/c is no vehicle (no odom): its topics are /a's
    assert topics.of_vehicles(names, ['/a']) == {
        '/a/odom', '/a/tail/state', '/a/c/extra', '/clock', '/diagnostics', '/world/tick'}
    assert topics.of_vehicles(names, ['/a/b']) == {
        '/a/b/odom', '/a/b/tail/state', '/clock', '/diagnostics', '/world/tick'}
    assert topics.of_vehicles(names, []) == set(names)


def test_the_start_up_budget_grows_with_the_worlds_processes(tmp_path: Path) -> None:
    """Six fish could not start on 2 cores within the 60 s three need ('the graph did not come
    up within 60 s'): the world's budget, and its clock's wait for the last plant, grow with
    its processes."""
    from robosalmon_ros.interface.graph import (
        MIN_STARTUP_S,
        STARTUP_S_PER_PROCESS,
        startup_budget_s,
        world_params_document,
        world_processes,
    )

    def clock_wait_s(fish: int) -> float:
        doc = {**TWO_FISH, 'vehicles': [{'namespace': f'f{i}'} for i in range(fish)]}
        params = world_params_document(load_world(write(tmp_path / 'w.yaml', doc)))
        # (absent: the node's default, config/defaults.yaml's)
        return float(params['/world_clock']['ros__parameters'].get(
            'startup_timeout_s', load_defaults()['nodes']['world_clock']['startup_timeout_s']))

    assert world_processes(2) == 12 and startup_budget_s(12) == MIN_STARTUP_S
    assert startup_budget_s(world_processes(8)) == STARTUP_S_PER_PROCESS * 42
    assert clock_wait_s(2) == MIN_STARTUP_S
    assert clock_wait_s(8) == STARTUP_S_PER_PROCESS * 42

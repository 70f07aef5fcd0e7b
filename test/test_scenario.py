"""Scenario files: schema, defaults, every shipped file, and bad input with clear errors (§7)."""

import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from helpers import scenario

from robosalmon_ros.core.errors import ScenarioError
from robosalmon_ros.interface.config import config_dir, load_defaults, load_scenario
from robosalmon_ros.interface.parameters import NODES_SECTION, SCENARIO

SCENARIOS = sorted((config_dir() / 'scenarios').glob('*.yaml'))


def _keys(tree: dict[str, Any], prefix: str = '') -> set[str]:
    out = set()
    for key, value in tree.items():
        if isinstance(value, dict):
            out |= _keys(value, f'{prefix}{key}.')
        else:
            out.add(prefix + key)
    return out


def test_defaults_file_and_schema_have_the_same_keys() -> None:
    defaults = {k: v for k, v in load_defaults().items() if k != NODES_SECTION}
    assert _keys(defaults) == set(SCENARIO)


def test_architecture_keys_are_all_in_the_schema() -> None:
    listed = {'duration_s', 'dt_s', 'tick_hz', 'output_rate_hz', 'gait.frequency_hz',
              'gait.amplitude_deg', 'controller.type', 'controller.pid.kp', 'controller.pid.ki',
              'controller.pid.kd', 'controller.smc.poles', 'controller.smc.eta',
              'controller.smc.phi', 'heading_steps', 'offset_schedule', 'waypoints',
              'guidance.law', 'guidance.acceptance_radius_m', 'guidance.lookahead_m',
              'guidance.ilos_kappa', 'guidance.alos_gamma', 'current.model', 'current.speed_m_s',
              'current.direction_deg', 'current.vertical_deg', 'current.mu', 'current.sigma',
              'current.seed', 'servo.profile', 'model.eta_t', 'model.k_d', 'initial.north_m',
              'initial.east_m', 'initial.yaw_deg', 'initial.u_m_s', 'namespace', 'record'}
    assert listed <= set(SCENARIO)


def test_shipped_scenarios_cover_the_issue() -> None:
    names = {p.stem for p in SCENARIOS}
    for step in (20, 45, 90, 180):
        assert {f'heading_step_{step}_pid', f'heading_step_{step}_smc'} <= names
    assert {'pullout', 'square_mission', 'square_mission_current_orthogonal',
            'square_mission_current_opposite'} <= names
    assert len([n for n in names if n.startswith('straight_')]) >= 3
    assert len([n for n in names if n.startswith('turning_circle_')]) >= 3


@pytest.mark.parametrize('path', SCENARIOS, ids=lambda p: p.stem)
def test_every_shipped_scenario_parses(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.duration_s > 0.0
    assert sc.substeps >= 1


def test_defaults_alone_are_a_valid_scenario() -> None:
    sc = load_scenario(None)
    assert sc.controller.controller == 'pid'
    assert sc.tick_hz == 50.0
    assert sc.resolved['guidance']['law'] == 'pursuit'


def test_values_are_converted_to_si_radians() -> None:
    sc = scenario({'gait': {'amplitude_deg': 10.0}, 'initial': {'yaw_deg': 90.0},
                   'heading_steps': [{'t_s': 1.0, 'yaw_deg': -45.0}],
                   'current': {'model': 'constant', 'speed_m_s': 0.1, 'direction_deg': 180.0}})
    assert sc.amplitude_rad == pytest.approx(math.radians(10.0))
    assert sc.initial_yaw_rad == pytest.approx(math.pi / 2)
    assert sc.heading_steps == ((1.0, pytest.approx(-math.pi / 4)),)
    assert sc.current.direction_rad == pytest.approx(math.pi)


@pytest.mark.parametrize(('doc', 'key', 'message'), [
    ({'duraton_s': 10}, 'duraton_s', 'unknown key'),
    ({'controller': {'pid': {'kq': 1.0}}}, 'controller.pid.kq', 'unknown key'),
    ({'gait': 3}, 'gait', 'expected a mapping'),
    ({'dt_s': 'fast'}, 'dt_s', 'expected a number'),
    ({'dt_s': 0.003}, 'dt_s', 'does not divide'),
    ({'dt_s': -0.01}, 'dt_s', 'out of range'),
    ({'duration_s': float('nan')}, 'duration_s', 'finite'),
    ({'output_rate_hz': 7.0}, 'output_rate_hz', 'must divide'),
    ({'controller': {'type': 'lqr'}}, 'controller.type', 'expected one of pid, smc'),
    ({'controller': {'pid': {'kp': -1.0}}}, 'controller.pid.kp', r'out of range \[0, 20\]'),
    ({'controller': {'smc': {'poles': [0.4, -0.5]}}}, 'controller.smc.poles[0]', 'out of range'),
    ({'controller': {'smc': {'poles': [-0.4]}}}, 'controller.smc.poles', 'a list of 2 numbers'),
    ({'gait': {'frequency_hz': 5.0}}, 'gait.frequency_hz', '[0, 2]'),
    ({'waypoints': []}, None, None),
    ({'waypoints': [{'north_m': 1.0}]}, 'waypoints[0]', 'missing east_m'),
    ({'waypoints': [{'north_m': 1.0, 'east_m': 2.0, 'up_m': 0}]}, 'waypoints[0].up_m',
     'unknown key'),
    ({'waypoints': [{'north_m': 5.0, 'east_m': 0.0}, {'north_m': 5.0, 'east_m': 0.0}]},
     'waypoints', 'same point'),
    ({'waypoints': [{'north_m': 5.0, 'east_m': 0.0}, {'north_m': 6.0, 'east_m': 0.0}]},
     'waypoints', 'shorter than twice'),
    ({'waypoints': [{'north_m': 5.0, 'east_m': 0.0}], 'heading_steps': [{'t_s': 1, 'yaw_deg': 2}]},
     'heading_steps', 'cannot be combined'),
    ({'offset_schedule': [{'t_s': 1.0, 'offset_deg': 5.0}]}, 'offset_schedule', 'type: none'),
    ({'controller': {'type': 'none'}, 'heading_steps': [{'t_s': 1.0, 'yaw_deg': 5.0}]},
     'controller.type', 'none cannot follow'),
    ({'heading_steps': [{'t_s': 5.0, 'yaw_deg': 1.0}, {'t_s': 2.0, 'yaw_deg': 2.0}]},
     'heading_steps', 'increasing'),
    ({'servo': {'profile': 'thesis'}}, 'servo.profile', 'dt_s <= 0.001'),
    ({'current': {'seed': 1.5}}, 'current.seed', 'integer'),
    ({'current': {'speed_m_s': -0.2}}, 'current.speed_m_s', 'out of range'),
    ({'duration_s': 1e9}, 'duration_s', 'out of range'),
    ({'tick_hz': 1e9}, 'tick_hz', 'out of range'),
    ({'duration_s': 86400.0, 'tick_hz': 1000.0, 'dt_s': 0.001}, 'duration_s', 'ticks'),
    ({'initial': {'u_m_s': 1}}, None, None),
    ({'gait': {'frequency_hz': 1}}, None, None),
    ({'model': {'inertial_recoil': 'yes'}}, 'model.inertial_recoil', 'true or false'),
    ({'namespace': '/bad ns!'}, 'namespace', 'not a ROS namespace'),
    ({'namespace': 'fish1//x'}, 'namespace', 'not a ROS namespace'),
    ({'namespace': '/_fish'}, 'namespace', 'hidden to ROS tools'),
    ({'namespace': 'fleet/_f1'}, 'namespace', 'hidden to ROS tools'),
    ([1, 2], '', 'expected a mapping'),
])
def test_bad_scenarios_name_the_key(doc: Any, key: str | None, message: str | None) -> None:
    if key is None:
        scenario(doc)  # an empty waypoint list is simply no mission
        return
    with pytest.raises(ScenarioError, match=message) as info:
        scenario(doc)
    assert info.value.key == key


def test_unreadable_files_are_scenario_errors(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('duration_s: [1, 2\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match='no such file'):
        load_scenario(tmp_path / 'missing.yaml')
    top = tmp_path / 'list.yaml'
    top.write_text(yaml.safe_dump([1, 2]))
    with pytest.raises(ScenarioError, match='top level'):
        load_scenario(top)
    empty = tmp_path / 'empty.yaml'
    empty.write_text('')
    assert load_scenario(empty).duration_s == load_defaults()['duration_s']


def test_a_relative_namespace_is_made_absolute() -> None:
    assert scenario({'namespace': 'fish1'}).namespace == '/fish1'
    assert scenario({'namespace': '/fish1/a_2'}).namespace == '/fish1/a_2'


def test_a_namespace_leaves_room_for_the_graphs_longest_name() -> None:
    """rmw refuses names over 247 characters: a namespace of 205 passed validation and ended in
    an InvalidServiceNameException traceback when its nodes started (sim took it too)."""
    from robosalmon_ros.interface.schema import (
        LONGEST_NAME_IN_A_NAMESPACE,
        MAX_NAMESPACE_LENGTH,
        ROS_NAME_MAX_LENGTH,
        absolute_topic,
    )

    longest = '/' + 'a' * (MAX_NAMESPACE_LENGTH - 1)
    assert len(longest + LONGEST_NAME_IN_A_NAMESPACE) == ROS_NAME_MAX_LENGTH
    assert scenario({'namespace': longest}).namespace == longest
    with pytest.raises(ScenarioError, match=f'at most {MAX_NAMESPACE_LENGTH}') as info:
        scenario({'namespace': longest + 'a'})
    assert info.value.key == 'namespace'
    with pytest.raises(ScenarioError, match=f'at most {MAX_NAMESPACE_LENGTH}'):
        scenario({'namespace': '/'.join(['fish'] * 50)})
    # topic names as the commands take them: relative ones made absolute, bad ones refused
    assert absolute_topic('topic', 'robosalmon/odom') == '/robosalmon/odom'
    for bad, says in (('', 'names no topic'), ('/', 'names no topic'),
                      ('/bad name', 'not a ROS topic name'), ('a//b', 'not a ROS topic name'),
                      ('/' + 'a' * 300, 'at most 247')):
        with pytest.raises(ScenarioError, match=says):
            absolute_topic('topic', bad)


def test_graph_only_keys_are_accepted() -> None:
    sc = scenario({'namespace': '/fish2', 'record': False})
    assert sc.namespace == '/fish2'
    assert sc.record is False


TRICKY_DOCUMENT = {
    'names': ['yes', 'No', 'off', 'null', '~', '', '1.0', '0x1', '.inf', 'a: b', '#x', '-x',
              'tab\there', 'quote"s', 'back\\slash', 'line\nbreak', ' padded ', 'ü', 'a\x85b',
              '\x7f', '\u2028', '\U0001f41f', 'pid', 'path/to/file.yaml', 'x' * 2000],
    'floats': [1e-05, 1e16, -0.0, 5e-324, 1.7976931348623157e308, 0.1, 2.0 / 3.0, 3.0,
               math.inf, -math.inf],
    'ints': [0, -1, 10**30, True, False],
    'nested': [{'x': [{'y': 1}], 'z': {}}, [1, [2]], {}, [], [{}]],
    'empty': [], 'none': None, 'flag': False, 'deep': {'a': {'b': {'c': [True, 7]}}},
}


def typed(value: Any) -> Any:
    """``value`` with every scalar tagged by its type (== takes True for 1 and 3 for 3.0)."""
    if isinstance(value, dict):
        return {typed(k): typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [typed(v) for v in value]
    return (type(value).__name__, repr(value))


@pytest.mark.parametrize('path', SCENARIOS, ids=lambda p: p.stem)
def test_a_resolved_scenario_written_by_document_yaml_reads_back_equal(path: Path) -> None:
    from robosalmon_ros.interface.config import document_yaml, load_yaml
    from robosalmon_ros.interface.parameters import resolve_scenario

    resolved = resolve_scenario(load_yaml(path), load_defaults())
    text = document_yaml(resolved)
    assert typed(yaml.safe_load(text)) == typed(resolved)
    assert typed(yaml.safe_load(text)) == typed(yaml.safe_load(yaml.safe_dump(resolved)))
    assert text.isascii()


@pytest.mark.parametrize('name, document', [
    ('every kind', TRICKY_DOCUMENT),
    # keys that YAML 1.1 reads as booleans or null, at any depth
    ('keyword keys', {'on': 1, 'a': [{'off': 2}], 'b': {'null': 3, 'Yes': 4}}),
    ('a long key', {'k' * 1500: 1}),
    ('keys not names', {'a b': 1, 'x.y-z': 2, '': 3}),
])
def test_document_yaml_reads_back_equal_with_types_and_floats_exact(
        name: str, document: dict[str, Any]) -> None:
    from robosalmon_ros.interface.config import document_yaml

    assert typed(yaml.safe_load(document_yaml(document))) == typed(document), name


def test_document_yaml_writes_pyyaml_s_forms_and_leaves_the_rest_to_it() -> None:
    import numpy as np

    from robosalmon_ros.interface.config import document_yaml

    text = document_yaml({'floats': TRICKY_DOCUMENT['floats'], 'ok': ['a: b', 'yes', 'pid']})
    # PyYAML's own form where a plain writer would be read back as a string
    assert text == ('floats: [1.0e-05, 1.0e+16, -0.0, 5.0e-324, 1.7976931348623157e+308, 0.1, '
                    '0.6666666666666666, 3.0, .inf, -.inf]\nok: ["a: b", "yes", pid]\n')
    assert math.isnan(yaml.safe_load(document_yaml({'x': math.nan}))['x'])
    assert document_yaml({'a b': 1, 2: 'x'}) == yaml.safe_dump({'a b': 1, 2: 'x'},
                                                                sort_keys=False)
    # a numpy float is no float to YAML's safe dumper: refused, not written as its repr
    with pytest.raises(yaml.representer.RepresenterError):
        document_yaml({'x': np.float64(1.5)})


def test_floats_as_yaml_1_2_writes_them_are_numbers_in_every_file_and_on_the_line(
        tmp_path: Path) -> None:
    """`duration_s: 6e1`, a grid value `1e-1`, a segment's `t_end_s: 1e9` and `param set ...
    6e1` were strings to YAML 1.1 ('expected a number'); they are the floats YAML 1.2 and
    ros2 param read. An int stays an int, a date a date, a word a word."""
    from robosalmon_ros.commands.graph_tools import parse_param_value
    from robosalmon_ros.interface.config import load_yaml, parse_yaml
    from robosalmon_ros.study.spec import load_study

    path = tmp_path / 'm.yaml'
    path.write_text('duration_s: 6e1\nwaypoints: [{north_m: 1E1, east_m: -2.5e+0}]\n')
    loaded = load_scenario(path)
    assert loaded.duration_s == 60.0
    assert (loaded.waypoints[0].north_m, loaded.waypoints[0].east_m) == (10.0, -2.5)
    study = tmp_path / 'study.yaml'
    study.write_text(f'base: {path}\ngrid: {{current.speed_m_s: [0, 1e-1, 2e-1]}}\n')
    assert dict(load_study(study).grid)['current.speed_m_s'] == (0.0, 0.1, 0.2)
    segments = tmp_path / 'segments.yaml'
    segments.write_text('- {t_start_s: 0, t_end_s: 1e9}\n')  # (fit reads it with load_yaml)
    assert load_yaml(segments) == [{'t_start_s': 0, 't_end_s': 1e9}]
    assert parse_param_value('6e1') == 60.0 and parse_param_value('[1e-1, 2]') == [0.1, 2.0]
    assert [parse_yaml(t) for t in ('1', '1_000', '6e', 'e5', 'pid')] == [1, 1000, '6e', 'e5',
                                                                          'pid']
    assert str(parse_yaml('2001-12-14')) == '2001-12-14' and parse_yaml('1.e3') == 1000.0


def test_a_files_waypoint_is_within_ten_kilometres_of_the_initial_position(
        tmp_path: Path) -> None:
    path = tmp_path / 'far.yaml'
    path.write_text('waypoints: [{north_m: 20000.0, east_m: 0.0}]\n')
    with pytest.raises(ScenarioError, match=r'waypoints: waypoint 0 .* more than 10000 m'):
        load_scenario(path)
    path.write_text('initial: {north_m: 15000.0}\nwaypoints: [{north_m: 20000.0, east_m: 0.0}]\n')
    assert load_scenario(path).waypoints[0].north_m == 20000.0

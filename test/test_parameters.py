"""The parameter schema: one definition, one default, the same checks in `sim`, `mission` and
every node (issue 13)."""

import importlib
import math
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from graph_helpers import REPO, built_node
from rclpy.parameter import Parameter

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.interface.config import load_defaults, scenario_from_mapping
from robosalmon_ros.interface.graph import node_parameters
from robosalmon_ros.interface.parameters import NODES, SCENARIO, SIM_NODES, nest
from robosalmon_ros.interface.reference import parameter_reference, sim_params_document
from robosalmon_ros.interface.schema import Spec
from robosalmon_ros.runtime.parameters import StartupError

CLASSES = {
    'plant_simulator': 'PlantSimulator', 'current_disturbance': 'CurrentDisturbance',
    'los_guidance': 'LosGuidance', 'heading_controller': 'HeadingController',
    'tail_servo_driver': 'TailServoDriver', 'hardware_bridge': 'HardwareBridge',
    'mcap_recorder': 'McapRecorder', 'mcap_replayer': 'McapReplayer',
}


@pytest.fixture(scope='module')
def context() -> Iterator[rclpy.Context]:
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def build(node: str, context: rclpy.Context, values: dict[str, Any]) -> Any:
    """The node object with ``values`` as its overrides (what a params file gives)."""
    cls = getattr(importlib.import_module(f'robosalmon_ros.nodes.{node}'), CLASSES[node])
    overrides = [Parameter(k, value=v) for k, v in values.items() if v != []]
    return cls(context=context, parameter_overrides=overrides)


def edges(spec: Spec) -> list[Any]:
    """Values at and just beyond the edges of what ``spec`` allows."""
    if spec.kind == 'bool':
        return [True, False, 1]
    if spec.kind == 'string':
        return [*spec.choices, 'bogus'] if spec.choices else []
    if spec.kind == 'integer':
        assert spec.low is not None and spec.high is not None
        return [int(spec.low), int(spec.high), int(spec.low) - 1, int(spec.high) + 1, 1.5]
    if spec.kind == 'double':
        assert spec.low is not None and spec.high is not None
        eps = 1e-6 * max(1.0, spec.high - spec.low)
        out: list[Any] = [spec.low, spec.high, spec.low - eps, spec.high + eps, math.nan]
        out += [v for v in (math.ceil(spec.low), math.floor(spec.high))
                if spec.in_range(v)]  # integer literals
        return out
    if spec.kind == 'double_array' and spec.length:
        assert spec.low is not None and spec.high is not None
        return [[spec.low, spec.high], [spec.high, spec.high], [spec.high + 1.0, spec.low],
                [spec.low]]
    if spec.kind == 'double_array' and spec.max_items:
        assert spec.low is not None and spec.high is not None
        full = spec.max_items
        return [[], [spec.low] * full, [spec.high] * full, [spec.high + 1.0] * full,
                [0.0] * (full + 1)]
    return []


def test_a_whole_steering_model_designs_the_same_smc_in_sim_and_in_the_node(
        context: rclpy.Context) -> None:
    """controller.steering given whole: sim and heading_controller design the SMC and ISMC on
    it, not on the shipped identified model."""
    from robosalmon_ros.interface.config import load_identified

    shipped = load_identified()
    steering = {'nomoto_k': 0.9, 'nomoto_t_s': 1.4, 'speed_m_s': 0.2,
                'a_matrix': [v for row in shipped.a_matrix for v in row],
                'b_vector': [1.3 * v for v in shipped.b_vector], 'e_vector': [0.0] * 3}
    sc = scenario_from_mapping({'controller': {'type': 'smc', 'steering': steering}})
    plain = scenario_from_mapping({'controller': {'type': 'smc'}})
    assert sc.controller.smc != plain.controller.smc
    assert sc.controller.ismc.nomoto_k == 0.9 and sc.controller.ismc.nomoto_t == 1.4
    node = build('heading_controller', context, node_parameters(sc)['heading_controller'])
    try:
        assert node.config.smc == sc.controller.smc  # type: ignore[attr-defined]
        assert node.config.ismc == sc.controller.ismc  # type: ignore[attr-defined]
    finally:
        node.destroy_node()
    node = build('heading_controller', context, node_parameters(plain)['heading_controller'])
    try:
        assert node.config.smc == plain.controller.smc  # type: ignore[attr-defined]
    finally:
        node.destroy_node()


KEY_CASES = [(key, value) for key, spec in SCENARIO.items() for value in edges(spec)]


def mirrors(key: str) -> list[str]:
    return [node for node in SIM_NODES if any(p.scenario == key for p in NODES[node])]


@pytest.mark.parametrize(('key', 'value'), KEY_CASES, ids=[f'{k}={v!r}' for k, v in KEY_CASES])
def test_a_scenario_value_is_valid_for_sim_iff_for_mission(
        key: str, value: Any, context: rclpy.Context) -> None:
    """`sim` accepts a value exactly when every node of the mission's graph does."""
    # a mission needs something to follow for the controller's keys; dt_s must divide the tick
    doc: dict[str, Any] = nest({key: value})
    if key == 'tick_hz' and isinstance(value, int | float) and value == value:
        doc['dt_s'] = 1.0 / value if value > 0 else 0.005
        doc['output_rate_hz'] = value if value > 0 else 10.0
    try:
        sc = scenario_from_mapping(doc)
    except RoboSalmonError:
        sim_ok = False
    else:
        sim_ok = True
    if not sim_ok:
        return  # the mission parses the same file with the same function: it refuses too
    params = node_parameters(sc)
    for node in mirrors(key):
        try:
            build(node, context, params[node]).destroy_node()
        except (StartupError, RoboSalmonError) as exc:
            pytest.fail(f'sim accepts {key} = {value!r} but {node} refuses it: {exc}')


def test_every_scenario_key_has_edges_or_choices() -> None:
    untested = [k for k, s in SCENARIO.items() if not edges(s) and s.kind != 'records'
                and k != 'namespace']
    assert untested == []


def test_shipped_generated_files_are_current() -> None:
    done = subprocess.run([sys.executable, str(REPO / 'tools' / 'generate_config.py'),
                           '--check'], capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 0, done.stderr


def test_a_default_changed_in_one_place_reaches_every_view(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tmp_path / 'config'
    shutil.copytree(REPO / 'config', config)
    defaults = yaml.safe_load((config / 'defaults.yaml').read_text())
    defaults['guidance']['acceptance_radius_m'] = 1.93
    defaults['nodes']['tail_servo_driver']['max_rate_rad_s'] = 4.25
    (config / 'defaults.yaml').write_text(yaml.safe_dump(defaults))
    identified = yaml.safe_load((config / 'identified_model.yaml').read_text())
    identified['pid_design']['kp'] = 0.4321
    (config / 'identified_model.yaml').write_text(yaml.safe_dump(identified))
    monkeypatch.setenv('ROBOSALMON_CONFIG_DIR', str(config))
    from robosalmon_ros.runtime import parameters

    parameters.declared_defaults.cache_clear()
    try:
        loaded = load_defaults()
        # sim's view
        sc = scenario_from_mapping(None)
        assert sc.guidance.acceptance_radius_m == 1.93 and sc.controller.pid.kp == 0.4321
        # the node defaults (what a node started by hand declares)
        assert parameters.declared_defaults('los_guidance')['acceptance_radius_m'] == 1.93
        assert parameters.declared_defaults('heading_controller')['pid.kp'] == 0.4321
        assert parameters.declared_defaults('tail_servo_driver')['max_rate_rad_s'] == 4.25
        # sim.yaml and the README table
        sim_yaml = yaml.safe_load(sim_params_document(loaded))
        guidance = sim_yaml['/**/los_guidance']['ros__parameters']
        assert guidance['acceptance_radius_m'] == 1.93
        assert sim_yaml['/**/heading_controller']['ros__parameters']['pid']['kp'] == 0.4321
        table = parameter_reference(loaded)
        assert '| `guidance.acceptance_radius_m` | double | m | 1.93 |' in table
        assert '| `max_rate_rad_s` | double | rad/s | 4.25 |' in table
        assert '| `pid.kp` | double |  | 0.4321 |' in table
    finally:
        monkeypatch.delenv('ROBOSALMON_CONFIG_DIR')
        parameters.declared_defaults.cache_clear()


def test_a_node_started_without_params_runs_the_shipped_defaults(
        context: rclpy.Context) -> None:
    identified = yaml.safe_load((REPO / 'config' / 'identified_model.yaml').read_text())
    node = build('heading_controller', context, {})
    try:
        for gain in ('kp', 'ki', 'kd'):
            assert node.get_parameter(f'pid.{gain}').value == identified['pid_design'][gain]
    finally:
        node.destroy_node()
    guidance = build('los_guidance', context, {})
    try:
        assert guidance.get_parameter('heading_steps.t_s').value == []
        assert guidance.get_parameter('heading_steps.t_s').type_ == Parameter.Type.DOUBLE_ARRAY
    finally:
        guidance.destroy_node()
    plant = build('plant_simulator', context, {})
    try:
        assert plant.get_parameter('start').value == 'on_request'
    finally:
        plant.destroy_node()


def test_set_parameters_takes_integers_and_rejects_with_the_schemas_reason(
        context: rclpy.Context) -> None:
    node = build('heading_controller', context, {})
    try:
        result = node.set_parameters([Parameter('pid.kp', value=1)])[0]
        assert result.successful, result.reason
        assert node.get_parameter('pid.kp').value == 1.0
        assert node.get_parameter('pid.kp').type_ == Parameter.Type.DOUBLE
        bad = node.set_parameters([Parameter('pid.kp', value='fast')])[0]
        assert not bad.successful and 'pid.kp' in bad.reason and '[0, 20]' in bad.reason
        arrays = node.set_parameters([Parameter('smc.poles', value=[-1000.0, -2000.0])])[0]
        assert not arrays.successful and 'out of range' in arrays.reason
        # the refused value left the default (config/defaults.yaml) in place
        assert node.get_parameter('smc.poles').value == pytest.approx(
            load_defaults()['controller']['smc']['poles'])
        ints = node.set_parameters([Parameter('smc.poles', value=[-1, -2])])[0]
        assert ints.successful, ints.reason
        assert list(node.get_parameter('smc.poles').value) == [-1.0, -2.0]
        schedule = node.set_parameters([Parameter('offset_schedule.t_s', value=[])])[0]
        assert schedule.successful, schedule.reason
    finally:
        node.destroy_node()
    guidance = build('los_guidance', context, {})
    try:
        steps = guidance.set_parameters_atomically([
            Parameter('heading_steps.t_s', value=[1, 2]),
            Parameter('heading_steps.yaw_deg', value=[10, 20])])
        assert steps.successful, steps.reason
    finally:
        guidance.destroy_node()


def _integer_for(spec: Spec, default: float) -> int | None:
    """An integer literal this double parameter allows, near its default (None: none)."""
    for value in (round(default), math.ceil(spec.low or 0.0), math.floor(spec.high or 0.0)):
        if spec.in_range(value):
            return int(value)
    return None


@pytest.mark.parametrize('node', list(NODES))
def test_every_node_takes_every_double_as_an_integer_literal(node: str, tmp_path: Path) -> None:
    """`ros2 run ... -p name:=5` for every double at once: the node builds as its executable
    builds it (rcl parses the overrides), or refuses with its one start-up error; a double that
    allows no integer is refused naming it. (Built in this process: test_bad_input starts each
    executable for the exit-2 path.)"""
    from robosalmon_ros.runtime.parameters import declared_defaults

    defaults = declared_defaults(node)
    args = []
    refused = []
    for param in NODES[node]:
        spec = param.spec
        if spec.kind != 'double':
            continue
        value = _integer_for(spec, defaults[param.name])
        if value is None:
            refused.append(param.name)
        elif not (node == 'plant_simulator' and param.name == 'tick_hz'):  # dt_s must divide
            args += ['-p', f'{param.name}:={value}']
    if node == 'hardware_bridge':
        args += ['-p', 'mode:=absent']
    if node == 'mcap_recorder':
        args += ['-p', f'output:={tmp_path / "bag"}']
    if node == 'world_clock':  # (it refuses to run for no plants)
        args += ['-p', 'vehicles:=[/a]']
    try:
        with built_node(node, *args) as built:
            for name in args[1::2]:  # each double took its integer, as a double
                key, value = name.split(':=')
                if key in {p.name for p in NODES[node] if p.spec.kind == 'double'}:
                    assert built.get_parameter(key).value == float(value), key
    except (StartupError, RoboSalmonError) as exc:
        # a combination the node refuses as a whole (one line), never a type error
        assert 'expected a number' not in str(exc), exc
    for name in refused:
        with pytest.raises((StartupError, RoboSalmonError)) as exc, \
                built_node(node, '-p', f'{name}:=1000000'):
            pass
        assert name in str(exc.value)


def test_identify_write_updates_the_gains_home_and_what_is_derived_from_it(
        tmp_path: Path) -> None:
    """`robosalmon identify --write FILE` writes identified_model.yaml; sim.yaml and the README
    beside it follow (before, it regex-patched defaults.yaml and left sim.yaml stale)."""
    config = tmp_path / 'config'
    shutil.copytree(REPO / 'config', config)
    shutil.copy(REPO / 'README.md', tmp_path / 'README.md')
    identified = yaml.safe_load((config / 'identified_model.yaml').read_text())
    identified['pid_design']['kp'] = 0.5
    (config / 'identified_model.yaml').write_text(yaml.safe_dump(identified))
    from robosalmon_ros.interface.reference import stale_files, write_generated

    write_generated(config)
    assert yaml.safe_load((config / 'sim.yaml').read_text())[
        '/**/heading_controller']['ros__parameters']['pid']['kp'] == 0.5
    defaults_before = (config / 'defaults.yaml').read_text()
    done = subprocess.run([str(REPO / '.venv' / 'bin' / 'robosalmon'), 'identify', '--write',
                           str(config / 'identified_model.yaml')], capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert (config / 'identified_model.yaml').read_text() == (
        REPO / 'config' / 'identified_model.yaml').read_text()
    assert (config / 'defaults.yaml').read_text() == defaults_before  # no patching
    assert stale_files(config) == []
    assert (config / 'sim.yaml').read_text() == (REPO / 'config' / 'sim.yaml').read_text()
    assert (tmp_path / 'README.md').read_text() == (REPO / 'README.md').read_text()


def test_a_string_override_reaches_the_node_as_that_string() -> None:
    """A port or path given on a command line goes to a node as ``-p name:=value``, which rcl
    reads as YAML: unquoted, `y` was the bool True ('parameter pic_port: True is not allowed')
    and `a: b` a mapping. string_override quotes it."""
    from robosalmon_ros.interface.parameters import string_override

    ports = {'pololu_port': 'y', 'pic_port': "/tmp/it's: #1"}
    with built_node('hardware_bridge', '-p', 'mode:=absent',
                    *[arg for name, value in ports.items()
                      for arg in string_override(name, value)]) as node:
        values = node.table.values()
        assert {name: values[name] for name in ports} == ports

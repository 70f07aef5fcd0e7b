"""Node parameters: every shipped key is declared, ranges are enforced at start-up and at run
time, the launch file names what exists (architecture.md §3)."""

import re
import subprocess
from pathlib import Path

import pytest
import rclpy
import yaml
from graph_helpers import BIN, NODES, REPO, SIM_YAML, ros_env, wait_for_status
from rclpy.parameter import Parameter

from robosalmon_ros.interface.config import load_scenario
from robosalmon_ros.interface.graph import flatten, node_parameters, params_document

CLASSES = {
    'plant_simulator': ('robosalmon_ros.nodes.plant_simulator', 'PlantSimulator'),
    'current_disturbance': ('robosalmon_ros.nodes.current_disturbance', 'CurrentDisturbance'),
    'los_guidance': ('robosalmon_ros.nodes.los_guidance', 'LosGuidance'),
    'heading_controller': ('robosalmon_ros.nodes.heading_controller', 'HeadingController'),
    'tail_servo_driver': ('robosalmon_ros.nodes.tail_servo_driver', 'TailServoDriver'),
}


def declared(name: str) -> dict[str, object]:
    import importlib

    module, cls = CLASSES[name]
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = getattr(importlib.import_module(module), cls)(context=context)
        values = {p: node.get_parameter(p).value for p in node._parameters}
        node.destroy_node()
        return values
    finally:
        rclpy.try_shutdown(context=context)


def test_every_key_of_sim_yaml_is_a_declared_parameter() -> None:
    doc = yaml.safe_load(SIM_YAML.read_text())
    assert {re.sub(r'^/\*\*/', '', k) for k in doc} == set(NODES)
    for key, body in doc.items():
        node = key.removeprefix('/**/')
        names = declared(node)
        for pname in flatten(body['ros__parameters']):
            assert pname in names, f'{key}: {pname} is not declared by {node}'


def test_sim_yaml_is_the_default_scenario() -> None:
    doc = yaml.safe_load(SIM_YAML.read_text())
    mission = params_document(node_parameters(load_scenario(None)))
    for key, body in mission.items():
        # everything a mission sets is in sim.yaml with the same value, and the plant waits
        assert flatten(body['ros__parameters']).items() <= flatten(
            doc[key]['ros__parameters']).items()
    assert doc['/**/plant_simulator']['ros__parameters']['start'] == 'on_request'


def test_mission_parameters_are_declared() -> None:
    sc = load_scenario(REPO / 'config' / 'scenarios' / 'square_mission_current_orthogonal.yaml')
    for node, values in node_parameters(sc).items():
        names = declared(node)
        assert set(values) <= set(names), set(values) - set(names)


@pytest.mark.graph
def test_out_of_range_parameter_is_a_clear_startup_error(tmp_path: Path) -> None:
    done = subprocess.run(
        [str(BIN / 'plant_simulator'), '--ros-args', '-p', 'model.k_d:=99.0'],
        env=ros_env(tmp_path), capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2
    assert 'model.k_d' in done.stderr and 'out of range' in done.stderr
    bad_choice = subprocess.run(
        [str(BIN / 'heading_controller'), '--ros-args', '-p', 'controller:=lqr'],
        env=ros_env(tmp_path), capture_output=True, text=True, timeout=60, check=False)
    assert bad_choice.returncode == 2
    assert 'controller' in bad_choice.stderr and 'lqr' in bad_choice.stderr


def test_set_parameters_rejects_bad_values_at_run_time() -> None:
    from robosalmon_ros.nodes.heading_controller import HeadingController

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = HeadingController(context=context)
        assert not node.set_parameters([Parameter('pid.kp', value=-1.0)])[0].successful
        result = node.set_parameters([Parameter('controller', value='lqr')])[0]
        assert not result.successful and 'lqr' in result.reason
        assert not node.set_parameters([Parameter('smc.poles', value=[0.5, -1.0])])[0].successful
        assert node.set_parameters([Parameter('controller', value='smc')])[0].successful
        assert node.pending is not None and node.pending.controller == 'smc'
        read_only = node.set_parameters([Parameter('tick_hz', value=10.0)])[0]
        assert not read_only.successful
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_launch_file_names_existing_executables_and_files() -> None:
    text = (REPO / 'launch' / 'sim.launch.py').read_text()
    executables = set(re.findall(r"executable='([a-z_]+)'", text))
    assert executables == set(NODES)
    for exe in executables:
        assert (BIN / exe).is_file()
    for name in re.findall(r"'(config/[a-z_./]+)'", text):
        assert (REPO / name).is_file(), name


@pytest.mark.graph
@pytest.mark.parametrize('node', NODES)
def test_every_node_executable_exits_0_on_sigint(node: str, tmp_path: Path) -> None:
    import signal

    proc = subprocess.Popen([str(BIN / node), '--ros-args', '--params-file', str(SIM_YAML),
                             '-r', f'__ns:=/sigint_{node}'], env=ros_env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    # past start-up: it spins (its status is out)
    assert wait_for_status({f'/sigint_{node}/{node}'}, 60.0, proc), proc.communicate()[0]
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0

"""Bad input found in review (issue 13): each is a clear line and exit 2, never a traceback, for
the commands and for every node executable."""

import signal
import subprocess
import time
from pathlib import Path

import pytest
from graph_helpers import BIN, REPO, built_node, ros_env

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.interface.parameters import NODES
from robosalmon_ros.runtime.parameters import StartupError

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
DEEP = 50_000


def run(*args: str, tmp: Path, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ROBOSALMON), *args], env=ros_env(tmp), capture_output=True,
                          text=True, timeout=timeout, check=False)


def bad_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name: (scenario file, what the error line says)."""
    files = {
        'namespace': ('namespace: "/bad ns!"\n', 'not a ROS namespace'),
        'duration': ('duration_s: 1.0e9\n', 'duration_s'),
        'tick_rate': ('tick_hz: 1.0e9\n', 'tick_hz'),
        'long_at_1khz': ('duration_s: 86400.0\ntick_hz: 1000.0\ndt_s: 0.001\n', 'ticks'),
        'eta_t': ('model: {eta_t: 3.0}\n', 'model.eta_t'),
        'buoyancy': ('model: {buoyancy_ratio: 1.2}\n', 'model.buoyancy_ratio'),
        'offset': ('controller: {max_offset_deg: 60}\n', 'controller.max_offset_deg'),
        'tick_2000': ('tick_hz: 2000\ndt_s: 0.0005\noutput_rate_hz: 10\n', 'tick_hz'),
        'deep': ('a: ' + '[' * DEEP + ']' * DEEP + '\n', 'nested too deeply'),
    }
    out = {}
    for name, (text, says) in files.items():
        path = tmp / f'{name}.yaml'
        path.write_text(text)
        out[name] = (path, says)
    utf8 = tmp / 'utf8.yaml'
    utf8.write_bytes(b'duration_s: 10.0\nnamespace: "\xff\xfe"\n')
    out['utf8'] = (utf8, 'not UTF-8')
    return out


@pytest.mark.graph
@pytest.mark.parametrize('command', ['sim', 'mission'])
def test_bad_scenarios_are_exit_2_with_one_line_in_sim_and_mission(
        command: str, tmp_path: Path) -> None:
    """sim and mission refuse the same files, before anything starts (the mission used to fail
    25 s later, before tick 0, or try to allocate 11 TiB)."""
    for name, (path, says) in bad_files(tmp_path).items():
        started = time.monotonic()
        done = run(command, str(path), '--out', str(tmp_path / f'{command}_{name}'),
                   tmp=tmp_path)
        assert done.returncode == 2, (name, done.stderr)
        assert says in done.stderr, (name, done.stderr)
        assert 'Traceback' not in done.stderr, (name, done.stderr)
        assert time.monotonic() - started < 60.0, name


@pytest.mark.graph
@pytest.mark.parametrize('command', ['sim', 'mission'])
def test_a_bad_model_file_is_exit_2_in_sim_and_mission(command: str, tmp_path: Path) -> None:
    model = tmp_path / 'fit.yaml'
    model.write_text('model: {k_d: -1.0}\n')
    scenario = [str(REPO / 'config' / 'scenarios' / 'square_mission.yaml')] if (
        command == 'sim') else []  # (the mission's default is the square)
    done = run(command, *scenario, '--model', str(model), '--out', str(tmp_path / 'o'),
               tmp=tmp_path)
    assert done.returncode == 2, done.stderr
    assert 'model.k_d' in done.stderr and 'Traceback' not in done.stderr, done.stderr


# (kind, a value of the wrong type as `-p name:=VALUE` writes it)
WRONG = {
    'double': ['abc', 'true', '[1.0, 2.0]'],
    'integer': ['1.5', 'true', '[]'],
    'bool': ['1', 'abc'],
    'string': ['1', '[1, 2]'],
    'double_array': ['1.0', '[a, b]'],
    'string_array': ['1', '[1, 2]'],
}


def cases() -> list[tuple[str, str, str]]:
    out = []
    for node, params in NODES.items():
        seen: set[str] = set()
        for param in params:
            kind = param.spec.kind
            if kind in seen or kind not in WRONG:
                continue
            seen.add(kind)
            out += [(node, param.name, value) for value in WRONG[kind]]
    return out


@pytest.mark.parametrize(('node', 'name', 'value'), cases(),
                         ids=[f'{n}-{p}={v}' for n, p, v in cases()])
def test_a_wrong_type_at_start_up_is_refused_naming_the_parameter(node: str, name: str,
                                                                   value: str) -> None:
    """The node as its executable builds it, in this process (rcl parses the ``-p``): the
    start-up error names the parameter. One real start-up per node follows."""
    with pytest.raises((StartupError, RoboSalmonError)) as refused, \
            built_node(node, '-p', f'{name}:={value}'):
        pass
    assert name in str(refused.value)


@pytest.mark.graph
@pytest.mark.parametrize('node', list(NODES))
def test_a_refused_start_up_is_exit_2_with_one_line(node: str, tmp_path: Path) -> None:
    _, name, value = next(case for case in cases() if case[0] == node)
    done = subprocess.run([str(BIN / node), '--ros-args', '-p', f'{name}:={value}'],
                          env=ros_env(tmp_path), capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 2, done.stdout + done.stderr
    lines = [line for line in done.stderr.splitlines() if 'start-up failed' in line]
    assert len(lines) == 1 and name in lines[0], done.stderr
    assert 'Traceback' not in done.stdout + done.stderr


@pytest.mark.graph
def test_param_and_a_set_parameters_client_take_integers_and_name_what_is_wrong(
        tmp_path: Path) -> None:
    """`robosalmon param` and a plain rclpy SetParameters client against a running node."""
    import rclpy
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor

    proc = subprocess.Popen([str(BIN / 'heading_controller'), '--ros-args', '-r', '__ns:=/pc'],
                            env=ros_env(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        done = run('param', '/pc/heading_controller', 'pid.kp', '1', tmp=tmp_path)
        assert done.returncode == 0, done.stderr
        got = run('param', 'get', '/pc/heading_controller', 'pid.kp', tmp=tmp_path)
        assert got.returncode == 0 and got.stdout.strip() == 'pid.kp: 1.0', got.stdout
        deep = '[' * DEEP + ']' * DEEP
        nested = run('param', 'set', '/pc/heading_controller', 'pid.kp', deep, tmp=tmp_path)
        assert nested.returncode == 2 and 'Traceback' not in nested.stderr, nested.stderr
        mapping = run('param', 'set', '/pc/heading_controller', 'pid.kp', '{a: 1}',
                      tmp=tmp_path)
        assert mapping.returncode == 2 and 'not dict' in mapping.stderr, mapping.stderr
        poles = run('param', 'set', '/pc/heading_controller', 'smc.poles', '[-1000, -2000]',
                    tmp=tmp_path)
        assert poles.returncode == 2 and 'out of range [-50, -0.001]' in poles.stderr
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node('client', context=context)
            client = node.create_client(SetParameters, '/pc/heading_controller/set_parameters')
            assert client.wait_for_service(timeout_sec=30.0)
            request = SetParameters.Request(parameters=[
                ParameterMsg(name='pid.ki', value=ParameterValue(
                    type=ParameterType.PARAMETER_INTEGER, integer_value=2)),
                ParameterMsg(name='pid.kd', value=ParameterValue(
                    type=ParameterType.PARAMETER_STRING, string_value='fast'))])
            future = client.call_async(request)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            executor.spin_until_future_complete(future, timeout_sec=30.0)
            ki, kd = future.result().results
            assert ki.successful, ki.reason
            assert not kd.successful and 'pid.kd' in kd.reason and '[0, 20]' in kd.reason
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        got = run('param', 'get', '/pc/heading_controller', 'pid.ki', tmp=tmp_path)
        assert got.stdout.strip() == 'pid.ki: 2.0', got.stdout
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out


@pytest.mark.graph
def test_the_graph_tools_refuse_bad_input_with_exit_2(tmp_path: Path) -> None:
    for args, says in (
            (['waypoints', '--point', '1,a'], 'two numbers'),
            (['waypoints', '--point', '1e9,0'], 'out of range'),
            (['waypoints'], 'give a FILE or --point'),
            (['waypoints', str(tmp_path / 'none.yaml')], 'no such file'),
            (['start', '--namespace', 'bad ns'], 'not a ROS namespace'),
            (['start', '--domain-id', '500'], 'outside 0..232')):
        done = run(*args, tmp=tmp_path)
        assert done.returncode == 2, (args, done.stderr)
        assert says in done.stderr, (args, done.stderr)
        assert 'Traceback' not in done.stderr
    nobody = run('start', '--namespace', 'nobody_here', '--timeout', '1', tmp=tmp_path)
    assert nobody.returncode == 1 and 'no service /nobody_here/sim/start' in nobody.stderr


@pytest.mark.parametrize('unbuffered', ['1', ''])
def test_a_reader_that_goes_away_is_no_traceback(unbuffered: str, tmp_path: Path) -> None:
    """`robosalmon sim FILE | true`: the pipe is closed before the summary is printed. With
    PYTHONUNBUFFERED=1 the print met it (a traceback: the command's catch-all took the
    BrokenPipeError first); buffered, the exit's own flush did ('Exception ignored', exit
    120)."""
    scenario = REPO / 'config' / 'scenarios' / 'tank_heading_step.yaml'
    env = {**ros_env(tmp_path), 'PYTHONUNBUFFERED': unbuffered}
    done = subprocess.run(f'{ROBOSALMON} sim {scenario} --out {tmp_path / "out"} --no-plot '
                          '| true; exit ${PIPESTATUS[0]}', shell=True, executable='/bin/bash',
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    assert 'Traceback' not in done.stderr and 'Exception ignored' not in done.stderr, \
        done.stderr
    assert done.returncode == 1, done.stderr  # the output did not reach its reader
    assert (tmp_path / 'out' / 'summary.json').is_file()


@pytest.mark.graph
def test_waypoints_follows_the_guidance_status_to_its_exit_code(tmp_path: Path) -> None:
    proc = subprocess.Popen([str(BIN / 'los_guidance'), '--ros-args', '-r', '__ns:=/wp'],
                            env=ros_env(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        rejected = run('waypoints', '--namespace', 'wp', '--point', '10,0', '10.5,0', tmp=tmp_path)
        assert rejected.returncode == 1, rejected.stdout + rejected.stderr
        assert 'REJECTED' in rejected.stdout and 'rejected' in rejected.stderr
        queued = run('waypoints', '--namespace', 'wp', '--point', '10,0', '10,10', tmp=tmp_path)
        assert queued.returncode == 0, queued.stdout + queued.stderr
        assert 'QUEUED), 0/2' in queued.stdout
        # the same path again (east,north in enu) is identical to the queued one: accepted
        again = run('waypoints', '--namespace', 'wp', '--frame', 'enu', '--point', '0,10',
                    '10,10', tmp=tmp_path)
        assert again.returncode == 0, again.stdout + again.stderr
        mission = tmp_path / 'mission.yaml'
        mission.write_text('waypoints: [{north_m: 10.0, east_m: 0.0}, {north_m: 10.0, '
                           'east_m: 10.0}, {north_m: 0.0, east_m: 10.0}]\n')
        from_file = run('waypoints', str(mission), '--namespace', 'wp', tmp=tmp_path)
        assert from_file.returncode == 0 and 'QUEUED), 0/3' in from_file.stdout
        # guidance says the waiting path's QUEUED again to each reader that matches (this
        # command's too): it is no answer to a new path, which guidance rejects
        late = run('waypoints', '--namespace', 'wp', '--point', '10,0', '10.5,0', tmp=tmp_path)
        assert late.returncode == 1, late.stdout + late.stderr
        assert 'REJECTED' in late.stdout and 'rejected' in late.stderr
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0 and 'Traceback' not in out
    started = time.monotonic()
    nobody = run('waypoints', '--namespace', 'wp', '--point', '10,0', '--timeout', '2',
                 tmp=tmp_path)
    assert nobody.returncode == 1 and 'no guidance answered' in nobody.stderr
    assert time.monotonic() - started < 30.0


@pytest.mark.graph
@pytest.mark.parametrize('args', [
    ['--params-file', '/nonexistent.yaml'], ['-p', 'pid.kp'], ['-r', '__ns:=//a'],
    ['--log-level', 'bogus']])
def test_ros_arguments_rcl_cannot_parse_are_exit_2_with_one_line(args: list[str],
                                                                  tmp_path: Path) -> None:
    done = subprocess.run([str(BIN / 'heading_controller'), '--ros-args', *args],
                          env=ros_env(tmp_path), capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 2, done.stderr
    assert 'Traceback' not in done.stderr
    assert '[ERROR] start-up failed: bad ROS arguments' in done.stderr


@pytest.mark.graph
def test_bad_command_lines_are_exit_2(tmp_path: Path) -> None:
    mission = tmp_path / 'wp.yaml'
    mission.write_text('bogus: 1\nwaypoints: [{north_m: 10.0, east_m: 0.0}]\n')
    twice = tmp_path / 'twice.yaml'
    twice.write_text('duration_s: 1.0\nduration_s: 2.0\n')
    for args, says in (
            (['mission', '--out', '/proc/x'], 'cannot create /proc/x'),
            (['sim', str(twice)], 'given twice'),
            (['mission', str(twice)], 'given twice'),
            (['waypoints', str(mission)], 'bogus: unknown key'),
            (['waypoints', str(tmp_path)], 'not a file'),
            (['start', '--timeout', '-1'], '--timeout'),
            (['start', '--timeout', 'nan'], '--timeout'),
            (['topic', 'echo', '/x', '--count', '0'], '--count'),
            (['topic', 'hz', '/x', '--window', '0'], '--window'),
            # at once, not after the 10 s discovery wait of 'no topic'
            (['topic', 'echo', '/bad name', '--wait', '600'], 'not a ROS topic name'),
            (['topic', 'hz', '', '--wait', '600'], 'names no topic'),
            (['param', 'list', '/'], 'not a node name'),
            (['param', 'get', '//a', 'pid.kp'], 'not a ROS namespace'),
            (['param', 'set', '/x/heading_controller', '', '1'], 'not a parameter name')):
        done = run(*args, tmp=tmp_path)
        assert done.returncode == 2, (args, done.stderr)
        assert says in done.stderr, (args, done.stderr)
        assert 'Traceback' not in done.stderr, (args, done.stderr)


@pytest.mark.graph
def test_param_names_what_a_node_lacks_and_keeps_its_clock(tmp_path: Path) -> None:
    proc = subprocess.Popen([str(BIN / 'heading_controller'), '--ros-args', '-r', '__ns:=/pn'],
                            env=ros_env(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        node = '/pn/heading_controller'
        for args, says in (
                (['set', node, 'pid.kp', '99999999999999999999999'], 'out of range [0, 20]'),
                (['set', node, 'bogus', '1'], 'has no parameter bogus'),
                (['get', node, 'bogus'], 'has no parameter bogus'),
                (['set', node, 'use_sim_time', 'false'], 'start-up only')):
            done = run('param', *args, tmp=tmp_path)
            assert done.returncode == 2, (args, done.stderr)
            assert says in done.stderr, (args, done.stderr)
            assert 'Traceback' not in done.stderr
        got = run('param', 'get', node, 'use_sim_time', tmp=tmp_path)
        assert got.stdout.strip() == 'use_sim_time: False', got.stdout
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out


@pytest.mark.graph
def test_echo_reads_a_best_effort_topic_and_its_timeout_bounds_it(tmp_path: Path) -> None:
    script = tmp_path / 'best_effort.py'
    script.write_text(
        'import rclpy\nfrom rclpy.qos import qos_profile_sensor_data\n'
        'from std_msgs.msg import String\nrclpy.init()\nnode = rclpy.create_node("be")\n'
        'pub = node.create_publisher(String, "/review_be", qos_profile_sensor_data)\n'
        'node.create_timer(0.05, lambda: pub.publish(String(data="hello")))\n'
        'try:\n    rclpy.spin(node)\nexcept KeyboardInterrupt:\n    pass\n')
    import sys

    proc = subprocess.Popen([sys.executable, str(script)], env=ros_env(tmp_path),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        echo = run('topic', 'echo', '/review_be', '--once', '--wait', '10', '--timeout', '20',
                   tmp=tmp_path)
        assert echo.returncode == 0, echo.stderr
        assert "data: 'hello'" in echo.stdout
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    silent = run('topic', 'echo', '/parameter_events', '--once', '--timeout', '2', tmp=tmp_path)
    assert silent.returncode == 1 and '0 of 1 messages' in silent.stderr, silent.stderr


EARLY_SIGNAL = """
import os, signal, sys
import robosalmon_ros.nodes  # what the executable imports first
os.kill(os.getpid(), signal.{sig})  # while the node's own imports still run
from robosalmon_ros.nodes.los_guidance import main
raise SystemExit(main())
"""


@pytest.mark.graph
@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_a_signal_while_a_node_loads_stops_it_cleanly(sig: str, tmp_path: Path) -> None:
    """SIGINT or SIGTERM while the node still imports (before, a KeyboardInterrupt traceback,
    or exit 143): exit 0, no traceback."""
    import sys

    script = tmp_path / 'los_guidance'  # the executable's name: the early handler is for it
    script.write_text(EARLY_SIGNAL.format(sig=sig))
    done = subprocess.run([sys.executable, str(script)], env=ros_env(tmp_path),
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert 'Traceback' not in done.stderr

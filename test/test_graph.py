"""The node graph with real processes over DDS (loopback, this worker's domain): a mission from
the installed executables, bad input, run-time switching, the action, determinism against the
pure core, a killed node (architecture.md §3-4, issue: the ROS 2 node graph)."""

import csv
import datetime
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import (
    NODES,
    REPO,
    START_AUTO,
    ros_env,
    ros_node,
    spin_until,
    start_graph,
    start_node,
    stop,
)
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.action import ActionClient
from rclpy.serialization import serialize_message
from std_srvs.srv import Trigger
from test_signals import start_mission, wait_for_progress

from robosalmon_msgs.action import FollowWaypoints
from robosalmon_msgs.msg import GuidanceStatus, TailCommand
from robosalmon_ros.core.guidance import Waypoint
from robosalmon_ros.interface.config import load_identified
from robosalmon_ros.interface.messages import measurement_from_odometry, path_from_waypoints
from robosalmon_ros.interface.topics import STREAM_QOS, WAYPOINTS_QOS
from robosalmon_ros.interface.wire import decode_odometry, stamp_of
from robosalmon_ros.runtime.param_client import set_remote_parameter
from robosalmon_ros.runtime.ticks import ns_stamp

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
MISSION = [Waypoint(8.0, 0.0), Waypoint(8.0, 6.0)]


def domain() -> str:
    return os.environ['ROS_DOMAIN_ID']


@pytest.fixture
def graph(tmp_path: Path):  # type: ignore[no-untyped-def]
    """The five nodes started one by one from install/ with config/sim.yaml, namespace /fish1:
    the plant waits at tick 0 until `robosalmon start` calls sim/start."""
    procs = {name: start_node(name, '/fish1', tmp_path) for name in NODES}
    with ros_node('before_start', '/fish1') as (node, executor):
        odoms: list[object] = []
        node.create_subscription(Odometry, 'odom', odoms.append, STREAM_QOS)
        # the plant is up (its sim/start service answers), and a second later still at tick 0
        start = node.create_client(Trigger, 'sim/start')
        assert spin_until(executor, start.service_is_ready, 60.0), 'no plant came up'
        spin_until(executor, lambda: bool(odoms), 1.0)
        assert odoms == [], 'the plant swam off before sim/start'
    assert 'sim/start' in start_graph('/fish1', tmp_path)
    yield procs
    codes = stop(procs)
    assert codes == dict.fromkeys(NODES, 0), codes


def test_mission_from_installed_executables_with_bad_input_and_switching(graph) -> None:  # type: ignore[no-untyped-def]
    with ros_node('tester', '/fish1') as (node, executor):
        statuses: list[GuidanceStatus] = []
        commands: list[TailCommand] = []
        odoms: list[Odometry] = []
        node.create_subscription(GuidanceStatus, 'guidance/status', statuses.append, STREAM_QOS)
        node.create_subscription(TailCommand, 'tail/command', commands.append, STREAM_QOS)
        node.create_subscription(Odometry, 'odom', odoms.append, STREAM_QOS)
        pub = node.create_publisher(PathMsg, 'waypoints', WAYPOINTS_QOS)
        assert spin_until(executor, lambda: len(odoms) > 10, 60.0), 'the graph did not start'
        pub.publish(path_from_waypoints(tuple(MISSION), ns_stamp(0)))
        assert spin_until(executor, lambda: any(s.state == GuidanceStatus.STATE_ACTIVE
                                                and s.waypoint_count == 2 for s in statuses), 30)
        # switch controller and law mid-mission through the parameter service, first: the
        # mission runs about 6 s of wall time, and the bad input below may take longer than
        # that to be answered on a loaded machine (the switch then came after the end)
        n_cmd = len(commands)
        assert set_remote_parameter('/fish1/heading_controller', 'controller', 'smc') is None
        assert set_remote_parameter('/fish1/los_guidance', 'law', 'lookahead') is None
        assert not any(s.state == GuidanceStatus.STATE_COMPLETED for s in statuses)
        # bad input: NaN pose, wrong frame id; the active mission carries on
        bad = path_from_waypoints((Waypoint(float('nan'), 1.0), Waypoint(5.0, 5.0)), ns_stamp(0))
        pub.publish(bad)
        wrong = path_from_waypoints((Waypoint(20.0, 0.0),), ns_stamp(0))
        wrong.header.frame_id = 'odom'
        n_before = len(statuses)
        pub.publish(wrong)
        assert spin_until(executor, lambda: sum(
            s.state == GuidanceStatus.STATE_REJECTED for s in statuses[n_before - 50:]) >= 1, 30)
        rejected = [s for s in statuses if s.state == GuidanceStatus.STATE_REJECTED]
        assert any('not finite' in s.message for s in rejected) or any(
            "'odom'" in s.message for s in rejected)
        # identical path: ignored (the mission does not restart)
        pub.publish(path_from_waypoints(tuple(MISSION), ns_stamp(0)))
        reason = set_remote_parameter('/fish1/heading_controller', 'pid.kp', -3.0)
        assert reason is not None and 'out of range' in reason
        done = subprocess.run([str(ROBOSALMON), 'param', '/fish1/los_guidance', 'law', 'carrot'],
                              env=ros_env(Path('/tmp')), capture_output=True, text=True,
                              timeout=60, check=False)
        assert done.returncode == 2 and 'carrot' in done.stderr
        assert spin_until(executor, lambda: any(
            s.state == GuidanceStatus.STATE_COMPLETED for s in statuses), 240.0)
        final = [s for s in statuses if s.state == GuidanceStatus.STATE_COMPLETED][-1]
        assert final.active_index == 2
        assert final.law == 'lookahead'
        offsets = np.array([c.offset_rad for c in commands[n_cmd - 5:]])
        assert np.max(np.abs(np.diff(offsets))) < math.radians(3.0)  # no jump at the switch
        meas = measurement_from_odometry(decode_odometry(serialize_message(odoms[-1])))
        assert math.hypot(meas.north_m - 8.0, meas.east_m - 6.0) < 3.0
        stamps = [o.header.stamp.sec * 1e9 + o.header.stamp.nanosec for o in odoms]
        while len(stamps) > 1 and stamps[0] == stamps[1] == 0:
            stamps.pop(0)  # tick 0 goes out again when a peer matched late
        assert np.all(np.diff(stamps) == 20_000_000)  # lock-step: every tick, in order


def test_follow_waypoints_action_feedback_and_cancel(graph) -> None:  # type: ignore[no-untyped-def]
    with ros_node('action_tester', '/fish1') as (node, executor):
        client = ActionClient(node, FollowWaypoints, 'follow_waypoints')
        assert client.wait_for_server(timeout_sec=60.0)
        feedback: list[FollowWaypoints.Feedback] = []
        goal = FollowWaypoints.Goal(path=path_from_waypoints(tuple(MISSION), ns_stamp(0)))
        sent = client.send_goal_async(
            goal, feedback_callback=lambda f: feedback.append(f.feedback))
        assert spin_until(executor, sent.done, 60.0)
        handle = sent.result()
        assert handle.accepted
        assert spin_until(executor, lambda: len(feedback) > 20, 60.0)
        assert feedback[-1].active_index == 0
        assert 0.0 < feedback[-1].distance_remaining_m < 10.0
        cancel = handle.cancel_goal_async()
        assert spin_until(executor, cancel.done, 30.0)
        result = handle.get_result_async()
        assert spin_until(executor, result.done, 30.0)
        from action_msgs.msg import GoalStatus

        assert result.result().status == GoalStatus.STATUS_CANCELED
        assert result.result().result.completed is False
        # a goal with a bad path is rejected
        bad = FollowWaypoints.Goal(path=PathMsg())
        bad.path.header.frame_id = 'map'
        sent = client.send_goal_async(bad)
        assert spin_until(executor, sent.done, 30.0)
        assert not sent.result().accepted


def read_csv(path: Path) -> np.ndarray:
    with path.open() as f:
        rows = list(csv.reader(f))
    return np.array([[float(v) if v else math.nan for v in r] for r in rows[1:]])


def run_cli(*args: str, timeout: float = 600.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ROBOSALMON), *args], env=ros_env(Path('/tmp')),
                          capture_output=True, text=True, timeout=timeout, check=False)


def test_graph_matches_the_core_and_is_deterministic(tmp_path: Path) -> None:
    mission = tmp_path / 'mission.yaml'
    mission.write_text(
        'duration_s: 60.0\n'
        'waypoints: [{north_m: 5.0, east_m: 0.0}, {north_m: 5.0, east_m: 3.5}]\n'
        'current: {model: gauss_markov, speed_m_s: 0.04, direction_deg: 90.0, sigma: 0.003,'
        ' seed: 3}\n')
    sim = run_cli('sim', str(mission), '--out', str(tmp_path / 'sim'))
    assert sim.returncode == 0, sim.stderr
    runs = {}
    for name, extra in (('processes', []), ('again', []), ('single', ['--single-process'])):
        done = run_cli('mission', str(mission), '--out', str(tmp_path / name),
                       '--domain-id', domain(), *extra)
        assert done.returncode == 0, done.stdout + done.stderr
        runs[name] = (tmp_path / name / 'trajectory.csv').read_text()
    assert runs['processes'] == runs['again']  # bit-identical repeated runs
    assert runs['processes'] == runs['single']  # processes against one process
    graph = read_csv(tmp_path / 'processes' / 'trajectory.csv')
    core = read_csv(tmp_path / 'sim' / 'trajectory.csv')
    assert graph.shape == core.shape
    assert np.nanmax(np.abs(graph[:, 1:3] - core[:, 1:3])) < 1e-3  # within 1 mm
    assert np.array_equal(np.isnan(graph), np.isnan(core))


def test_a_model_file_reaches_the_graph_as_it_reaches_sim(tmp_path: Path) -> None:
    """mission --model: the plant node swims with the overlaid model and the SMC is designed
    on the file's steering model (identify --model's output), the run matching `robosalmon sim
    --model` within 1 mm and not the run without it."""
    mission = tmp_path / 'mission.yaml'
    mission.write_text('duration_s: 40.0\ncontroller: {type: smc}\n'
                       'waypoints: [{north_m: 4.0, east_m: 2.0}]\n')
    shipped = load_identified()
    steering = {'nomoto_k': 1.2 * shipped.nomoto_k, 'nomoto_t_s': shipped.nomoto_t,
                'speed_m_s': shipped.speed_m_s,
                'a_matrix': [v for row in shipped.a_matrix for v in row],
                'b_vector': [1.2 * v for v in shipped.b_vector],
                'e_vector': list(shipped.e_vector)}
    model = tmp_path / 'fit.yaml'
    model.write_text(yaml.safe_dump({
        'model': {'eta_t': 0.3, 'k_d': 4.0, 'tendon_bias_deg': 2.0},
        'controller': {'steering': steering}, 'fit': {}, 'identify': {}}))
    for name, extra in (('sim', ['--model', str(model)]), ('plain', [])):
        done = run_cli('sim', str(mission), '--out', str(tmp_path / name), '--no-plot', *extra)
        assert done.returncode == 0, done.stderr
    done = run_cli('mission', str(mission), '--model', str(model), '--out',
                   str(tmp_path / 'graph'), '--domain-id', domain(), '--single-process',
                   '--no-plot')
    assert done.returncode == 0, done.stdout + done.stderr
    params = yaml.safe_load((tmp_path / 'graph' / 'node_params.yaml').read_text())
    plant = params['/**/plant_simulator']['ros__parameters']['model']
    assert (plant['eta_t'], plant['k_d'], plant['tendon_bias_deg']) == (0.3, 4.0, 2.0)
    controller = params['/**/heading_controller']['ros__parameters']['steering']
    assert controller['b_vector'] == steering['b_vector']
    sim_smc = json.loads((tmp_path / 'sim' / 'summary.json').read_text())['provenance']
    plain_smc = json.loads((tmp_path / 'plain' / 'summary.json').read_text())['provenance']
    assert sim_smc['smc_design'] != plain_smc['smc_design']
    assert sim_smc['identified_model']['b_vector'] == steering['b_vector']
    graph = read_csv(tmp_path / 'graph' / 'trajectory.csv')
    core = read_csv(tmp_path / 'sim' / 'trajectory.csv')
    plain = read_csv(tmp_path / 'plain' / 'trajectory.csv')
    assert graph.shape == core.shape
    assert np.nanmax(np.abs(graph[:, 1:3] - core[:, 1:3])) < 1e-3
    rows = min(len(plain), len(core))  # (the mission ends at another time without the model)
    assert np.nanmax(np.abs(plain[:rows, 1:3] - core[:rows, 1:3])) > 0.05


def test_killed_node_stops_the_mission_with_the_silent_input(tmp_path: Path) -> None:
    out = tmp_path / 'run'
    log = out / 'tail_servo_driver.log'
    proc, stderr_file = start_mission(tmp_path, out)
    # past tick 0 (a node killed before it stops the start instead): the first progress line
    wait_for_progress(proc, stderr_file, 120.0)
    killed = subprocess.run(['pkill', '-KILL', '-f', f'tail_servo_driver.*{out}'], check=False)
    assert killed.returncode == 0, 'no tail_servo_driver process found'
    stdout, _ = proc.communicate(timeout=120.0)
    stderr = stderr_file.read_text()
    assert proc.returncode == 1, stdout + stderr
    assert 'tail/servo_setpoint' in stderr
    assert 'stalled' in stderr
    assert log.exists()
    assert (out / 'summary.json').is_file()  # what was collected is still written


def test_real_time_mode_runs_on_the_wall_clock(tmp_path: Path) -> None:
    """lockstep: false: the plant integrates on a wall-clock timer with the latest inputs."""
    extra = ('-p', 'lockstep:=false', '-p', 'use_sim_time:=false', *START_AUTO)
    procs = {name: start_node(name, '/tank', tmp_path, *extra) for name in NODES}
    try:
        with ros_node('rt_tester', '/tank') as (node, executor):
            odoms: list[float] = []
            commands: list[TailCommand] = []
            node.create_subscription(Odometry, 'odom', lambda _m: odoms.append(time.monotonic()),
                                     STREAM_QOS)
            node.create_subscription(TailCommand, 'tail/command', commands.append, STREAM_QOS)
            assert spin_until(executor, lambda: len(odoms) > 20, 60.0)
            start, n0 = time.monotonic(), len(odoms)
            spin_until(executor, lambda: False, 4.0)
            rate = (len(odoms) - n0) / (time.monotonic() - start)
            assert 35.0 < rate < 60.0  # 50 Hz on the wall clock (loaded 2-core margin)
            assert len(commands) > 50
            assert all(math.isfinite(c.offset_rad) for c in commands)
            # the body's time keeps to the wall clock, also over a stall of the plant (late
            # timer callbacks make up the ticks they missed)
            sim_times: list[tuple[float, float]] = []

            def on_diagnostics(msg: DiagnosticArray) -> None:
                for status in msg.status:
                    values = {v.key: v.value for v in status.values}
                    if status.name.endswith('plant_simulator') and 'sim_time_s' in values:
                        sim_times.append((time.monotonic(), float(values['sim_time_s'])))

            node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
            assert spin_until(executor, lambda: len(sim_times) > 2, 10.0)
            wall0, sim0 = sim_times[-1]
            procs['plant_simulator'].send_signal(signal.SIGSTOP)
            time.sleep(1.0)
            procs['plant_simulator'].send_signal(signal.SIGCONT)
            spin_until(executor, lambda: False, 2.0)
            wall1, sim1 = sim_times[-1]
            assert sim1 - sim0 == pytest.approx(wall1 - wall0, abs=0.3)
    finally:
        codes = stop(procs)
    assert codes == dict.fromkeys(NODES, 0), codes


def test_two_missions_at_once_in_separate_domains(tmp_path: Path) -> None:
    """Two graphs with the same topic names and /clock, side by side in two domains: each run
    completes and matches its own pure-core run, so nothing crossed between them."""
    base = int(domain())
    missions = {
        'north': ('waypoints: [{north_m: 5.0, east_m: 0.0}, {north_m: 5.0, east_m: 4.0}]\n'
                  'controller: {type: pid}\n', base + 20),
        'south': ('waypoints: [{north_m: 4.0, east_m: 0.0}, {north_m: 4.0, east_m: -4.0}]\n'
                  'controller: {type: smc}\n', base + 30),
    }
    procs = {}
    for name, (text, domain_id) in missions.items():
        path = tmp_path / f'{name}.yaml'
        path.write_text('duration_s: 60.0\n' + text)
        sim = run_cli('sim', str(path), '--out', str(tmp_path / f'{name}_sim'))
        assert sim.returncode == 0, sim.stderr
        procs[name] = subprocess.Popen(
            [str(ROBOSALMON), 'mission', str(path), '--out', str(tmp_path / name),
             '--domain-id', str(domain_id)], env=ros_env(tmp_path), stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=600.0)
        assert proc.returncode == 0, f'{name}: {stdout}{stderr}'
        graph = read_csv(tmp_path / name / 'trajectory.csv')
        core = read_csv(tmp_path / f'{name}_sim' / 'trajectory.csv')
        assert graph.shape == core.shape
        assert np.nanmax(np.abs(graph[:, 1:3] - core[:, 1:3])) < 1e-3
    ends = {name: read_csv(tmp_path / name / 'trajectory.csv')[-1, 1:3] for name in missions}
    assert ends['north'][1] > 2.0 and ends['south'][1] < -2.0  # each flew its own mission


def test_a_graph_that_does_not_come_up_is_named_in_the_failure(tmp_path: Path) -> None:
    """Start-up times out (0.2 s: too soon for the whole graph, even forked): the failure lists
    what the start waited for, each with its count, and every node stops on SIGINT."""
    from robosalmon_ros.interface.config import config_dir, load_scenario
    from robosalmon_ros.missions.lockstep import run_mission

    square = load_scenario(config_dir() / 'scenarios' / 'square_mission.yaml')
    outcome = run_mission(square, tmp_path / 'run', domain_id=int(domain()),
                          startup_timeout_s=0.2)
    # the node logs go into the message: a rare failure here leaves nothing else behind
    logs = '\n'.join(f'--- {log.name}:\n{log.read_text()[-3000:]}'
                     for log in sorted((tmp_path / 'run').glob('*.log')))
    why = f'{outcome.failure}; exit codes {outcome.exit_codes}\n{logs}'
    assert outcome.failure is not None
    assert re.search(r'did not come up within 0 s; waiting for: [a-z/_]+ \(\d/\d publishers, '
                     r'\d/\d subscribers\)', outcome.failure), why
    assert set(NODES) <= set(outcome.exit_codes), why
    assert None not in outcome.exit_codes.values(), why  # none had to be killed


STUCK_NODE = """
import time
from rclpy.node import Node
from robosalmon_ros.runtime.lifecycle import run_node
from robosalmon_ros.runtime.ticks import steady_clock


class Stuck(Node):
    def __init__(self) -> None:
        super().__init__('stuck')
        self.create_timer(0.05, self.never_returns, clock=steady_clock())

    def never_returns(self) -> None:
        print('stuck now', flush=True)
        while True:
            time.sleep(1.0)


raise SystemExit(run_node(Stuck, ['stuck']))
"""


def test_a_node_that_does_not_stop_writes_its_stacks_and_is_killed(tmp_path: Path) -> None:
    """The supervisor's stop: SIGINT, then (after the time-out) SIGUSR1, whose faulthandler
    dump lands in the node's log, then SIGKILL; the exit code is None."""
    from robosalmon_ros.runtime.supervisor import Supervisor

    script = tmp_path / 'stuck.py'
    script.write_text(STUCK_NODE)
    log_path = tmp_path / 'stuck.log'
    supervisor = Supervisor(tmp_path, ros_env(tmp_path))
    supervisor.start('stuck', command=[sys.executable, str(script)])
    deadline = time.monotonic() + 60.0
    while 'stuck now' not in log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert 'stuck now' in log_path.read_text(), log_path.read_text()
    codes = supervisor.stop(timeout_s=1.0)
    assert codes == {'stuck': None}
    assert 'stuck did not stop on SIGINT and was killed' in str(supervisor.unclean(codes))
    text = log_path.read_text()
    assert 'never_returns' in text, text  # the stuck callback's frame, from the dump
    assert 'Current thread' in text or 'Thread 0x' in text, text


HUNG_TEARDOWN_NODE = """
import ctypes
import sys
import time
from pathlib import Path
from robosalmon_ros.runtime.lifecycle import ClosingNode, run_node
from robosalmon_ros.runtime.ticks import steady_clock
from robosalmon_ros.runtime.teardown import TEARDOWN_TIMEOUT_S


class HungTeardown(ClosingNode):
    def __init__(self) -> None:
        super().__init__('hung_teardown')
        self.create_timer(0.05, lambda: print('spinning', flush=True), clock=steady_clock())

    def release(self) -> None:
        # our own part, slower than the watchdog's time-out: it must not be cut short
        time.sleep(TEARDOWN_TIMEOUT_S + 1.0)
        Path(sys.argv[1]).write_text('released')

    def destroy_node(self) -> None:
        self.close()
        # stands in for Fast DDS's destruction that never returns: a C call that keeps the GIL
        ctypes.PyDLL(None).sleep(3600)


raise SystemExit(run_node(HungTeardown, ['hung_teardown']))
"""


def test_a_hung_rclpy_teardown_is_cut_short_after_the_node_closed_its_own(
        tmp_path: Path) -> None:
    """SIGINT, then rclpy's node destruction never returns, holding the GIL (the rare Fast DDS
    hang): the node's own release runs to its end although slower than the watchdog's
    time-out, then the process writes its stacks and exits 0 by itself."""
    from robosalmon_ros.runtime.teardown import TEARDOWN_TIMEOUT_S

    script = tmp_path / 'hung.py'
    script.write_text(HUNG_TEARDOWN_NODE)
    marker = tmp_path / 'released'
    proc = subprocess.Popen([sys.executable, str(script), str(marker)], env=ros_env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline() == 'spinning\n'
    proc.send_signal(signal.SIGINT)
    try:
        # generous: the release's own sleep, the time-out, and a loaded machine's delays
        _, stderr = proc.communicate(timeout=2 * TEARDOWN_TIMEOUT_S + 30.0)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert marker.read_text() == 'released'  # the untimed part ran to its end
    # faulthandler's header: 'Timeout (0:00:05)!'
    assert f'Timeout ({datetime.timedelta(seconds=TEARDOWN_TIMEOUT_S)})!' in stderr, stderr
    assert 'destroy_node' in stderr, stderr  # the stand-in's frame, from the stacks
    # robosalmon mission notes it from the node's log, and does not fail the run for it
    from robosalmon_ros.runtime.supervisor import teardown_notes

    (tmp_path / 'hung.log').write_text(stderr)
    (tmp_path / 'calm.log').write_text('[INFO] [calm]: Timeout (0:00:05)! in a message\n')
    notes = teardown_notes(tmp_path, ['hung', 'calm', 'absent'])
    assert len(notes) == 1 and notes[0].startswith("hung: rclpy's teardown hung"), notes


def test_the_single_process_collector_taps_every_stream_of_the_composed_nodes() -> None:
    """--single-process collects at the composed nodes' publishers: a tapped publisher still
    publishes over DDS and hands the monitor the same bytes; a stream that no composed node
    publishes is a clear error."""
    import rclpy
    from rclpy.node import Node

    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.interface import wire
    from robosalmon_ros.interface.config import config_dir, load_scenario
    from robosalmon_ros.missions.lockstep import MissionMonitor, compose_nodes
    from robosalmon_ros.runtime.executors import make_executor

    square = load_scenario(config_dir() / 'scenarios' / 'square_mission.yaml')
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        monitor = MissionMonitor(square, None, 20.0, context)
        nodes = compose_nodes(context)
        plant, current = nodes[0], nodes[1]
        with pytest.raises(RoboSalmonError, match='no composed node publishes current'):
            monitor.tap_streams([n for n in nodes if n is not current])
        assert all(pub.publish.__name__ == 'publish' for n in nodes for pub in n.publishers)
        monitor.tap_streams(nodes)
        heard: list[bytes] = []
        listener = Node('listener', context=context)
        listener.create_subscription(Odometry, 'odom', heard.append, STREAM_QOS, raw=True)
        executor = make_executor(context)
        for node in (listener, *nodes):
            executor.add_node(node)
        spin_until(executor, lambda: plant.odom_pub.get_subscription_count() >= 4, 10.0)
        data = wire.encode_odometry(0, 'map', 'base_link', (1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0),
                                    (0.3, 0.0, 0.0, 0.0, 0.0, 0.0))
        plant.odom_pub.publish(data)
        spin_until(executor, lambda: bool(heard), 5.0)
        assert heard == [data]  # over DDS, as before the tap
        assert monitor.pieces[0]['odom'] == data  # and to the collector
        executor.shutdown()
        for node in (listener, *nodes, monitor):
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_mission_takes_only_its_own_paths_answer() -> None:
    """Before the start the mission waits for guidance's QUEUED of its own path (stamped at
    PATH_STAMP_NS): another sender's QUEUED or REJECTED is no answer to it."""
    import rclpy

    from robosalmon_ros.interface import wire
    from robosalmon_ros.interface.config import config_dir, load_scenario
    from robosalmon_ros.interface.messages import path_answer
    from robosalmon_ros.missions.lockstep import MissionMonitor
    from robosalmon_ros.missions.paths import PATH_STAMP_NS

    def status(state: int, text: str) -> bytes:
        return wire.encode_guidance_status(0, state, 'pursuit', 0, 4, 0.0, 0.0, text, 'map')

    square = load_scenario(config_dir() / 'scenarios' / 'square_mission.yaml')
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        monitor = MissionMonitor(square, None, 20.0, context)
        other = PATH_STAMP_NS + 1_000
        monitor.on_status(status(GuidanceStatus.STATE_QUEUED,
                                 path_answer('queued 4 waypoints', other)))
        monitor.on_status(status(GuidanceStatus.STATE_REJECTED, path_answer('bad', other)))
        assert not monitor.queued and monitor.out.failure is None
        assert any('guidance rejected a path' in note for note in monitor.out.notes)
        monitor.on_status(status(GuidanceStatus.STATE_QUEUED,
                                 path_answer('queued 4 waypoints', PATH_STAMP_NS)))
        assert monitor.queued
        monitor.on_status(status(GuidanceStatus.STATE_REJECTED,
                                 path_answer('bad', PATH_STAMP_NS)))
        assert monitor.out.failure == ('guidance rejected the mission: '
                                       + path_answer('bad', PATH_STAMP_NS))
        monitor.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_status_reader_that_matches_after_the_path_still_hears_it_queued(
        tmp_path: Path) -> None:
    """Guidance answers a path with one QUEUED status on a volatile stream: a reader its writer
    had not matched yet (the mission's, on a loaded machine) never heard it, and the mission
    waited 60 s for the graph and failed. Each reader that matches while the path waits for its
    tick hears it now, naming the path by its stamp; once the mission has started, a new reader
    hears no stale QUEUED."""
    from typing import Any

    from robosalmon_ros.interface import wire
    from robosalmon_ros.interface.messages import answers_path

    guidance = start_node('los_guidance', '/g', tmp_path)
    heard: dict[str, list[tuple[int, int, str]]] = {}  # reader -> (state, stamp, message)

    def reader(node: Any, name: str) -> Any:
        heard[name] = []
        return node.create_subscription(
            GuidanceStatus, '/g/guidance/status', lambda msg: heard[name].append((
                msg.state, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                msg.message)), STREAM_QOS)

    def states(name: str) -> list[int]:
        return [state for state, _, _ in heard[name]]

    def tick(k: int) -> bytes:
        return wire.encode_odometry(k * 20_000_000, 'map', 'base_link',
                                    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
                                    (0.3, 0.0, 0.0, 0.0, 0.0, 0.0))

    queued, active = GuidanceStatus.STATE_QUEUED, GuidanceStatus.STATE_ACTIVE
    path_stamp_ns = 1_700_000_000_123_456_789
    try:
        with ros_node('late_reader', '/') as (node, executor):
            path = node.create_publisher(PathMsg, '/g/waypoints', WAYPOINTS_QOS)
            odom = node.create_publisher(Odometry, '/g/odom', STREAM_QOS)
            first = reader(node, 'first')
            assert spin_until(executor, lambda: path.get_subscription_count() == 1
                              and first.get_publisher_count() == 1
                              and odom.get_subscription_count() == 1, 60.0)
            path.publish(path_from_waypoints((Waypoint(10.0, 0.0),), ns_stamp(path_stamp_ns)))
            assert spin_until(executor, lambda: queued in states('first'), 30.0), heard
            reader(node, 'late')
            assert spin_until(executor, lambda: queued in states('late'), 30.0), heard
            # (the first reader hears the answer again, and nothing else)
            assert set(states('first')) == {queued}, heard
            assert all(answers_path(text, path_stamp_ns) for _, _, text in heard['late'])
            assert not answers_path(heard['late'][0][2], path_stamp_ns + 1)
            odom.publish(tick(0))  # tick 0 starts the mission: the path no longer waits
            assert spin_until(executor, lambda: active in states('late'), 30.0), heard
            after = reader(node, 'after')
            assert spin_until(executor, lambda: after.get_publisher_count() == 1, 30.0)
            # tick 1's status reaching the new reader shows its writer has matched it too
            odom.publish(tick(1))
            assert spin_until(executor, lambda: (active, 20_000_000, '') in heard['after']
                              or len(heard['after']) > 1, 30.0), heard
            assert queued not in states('after'), heard
    finally:
        codes = stop({'los_guidance': guidance})
    assert codes == {'los_guidance': 0}, codes


def test_the_plant_holds_tick_0_until_the_whole_tick_dataflow_is_matched() -> None:
    """The start barrier names each missing piece of tick 0's dataflow, and clears once every
    link has its ends: odom readers of another type or of a QoS that cannot match are not
    waited for."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    from robosalmon_ros.nodes.plant_simulator import PlantSimulator

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    plant = PlantSimulator(context=context, namespace='/barrier', parameter_overrides=[
        Parameter('start', value='on_request'), Parameter('min_odom_subscribers', value=2)])
    peers = Node('peers', namespace='/barrier', context=context)
    # a participant of its own: one participant cannot hold two types on a topic name
    stranger_context = rclpy.Context()
    rclpy.init(context=stranger_context)
    stranger = Node('stranger', namespace='/barrier', context=stranger_context)
    try:
        executor.add_node(plant)
        spin_until(executor, lambda: False, 0.3)
        assert plant.unmatched_peers() == [
            'tail/servo_setpoint (no matched publisher)', 'env/current (no matched publisher)',
            'odom (0/2 subscribers matched)',
            'guidance/heading_reference (0/1 publishers, 0/1 subscribers)',
            'tail/command (0/1 publishers, 0/1 subscribers)']
        # a late-joiner's QoS (transient local) cannot match a volatile writer; a reader of
        # another type on the name never matches: neither holds tick 0 back
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        peers.create_subscription(Odometry, 'odom', lambda _: None, latched)
        stranger.create_subscription(Header, 'odom', lambda _: None, STREAM_QOS)
        stranger.create_publisher(Header, 'env/current', STREAM_QOS)  # never matched either
        peers.create_subscription(Odometry, 'odom', lambda _: None, STREAM_QOS)
        peers.create_publisher(JointState, 'tail/servo_setpoint', STREAM_QOS)
        executor.add_node(peers)
        # the stranger's participant is discovered later than the plant's own endpoints
        assert spin_until(executor, lambda: plant.count_subscribers('odom') == 3
                          and plant.count_publishers('env/current') == 1, 10.0)
        assert spin_until(executor, lambda: len(plant.unmatched_peers()) == 4, 10.0)
        assert plant.unmatched_peers()[0] == 'env/current (no matched publisher)'
        assert 'odom (1/2 subscribers matched)' in plant.unmatched_peers()
        peers.create_publisher(TwistStamped, 'env/current', STREAM_QOS)
        peers.create_subscription(Odometry, 'odom', lambda _: None, STREAM_QOS)
        for topic, kind in (('guidance/heading_reference', TailCommand),
                            ('tail/command', TailCommand)):
            peers.create_publisher(kind, topic, STREAM_QOS)
            peers.create_subscription(kind, topic, lambda _: None, STREAM_QOS)
        assert spin_until(executor, lambda: plant.unmatched_peers() == [], 10.0), \
            plant.unmatched_peers()
        plant.check_barrier()
        assert plant.diag.message == 'peers matched; waiting for sim/start'
        assert not plant.started
    finally:
        executor.shutdown()
        for node in (stranger, peers, plant):
            node.destroy_node()
        rclpy.try_shutdown(context=stranger_context)
        rclpy.try_shutdown(context=context)


def test_a_node_that_comes_after_tick_0_gets_it_again(tmp_path: Path) -> None:
    """The driver starts after tick 0 went out (a stand-in held its place at the start
    barrier): the plant sends odom(0) again, the controller answers with its held command, and
    the graph runs every tick in order from there."""
    from sensor_msgs.msg import JointState

    early = [name for name in NODES if name != 'tail_servo_driver']
    procs = {name: start_node(name, '/late', tmp_path, *START_AUTO) for name in early}
    try:
        with ros_node('stand_in', '/late') as (node, executor):
            commands: list[bytes] = []
            odoms: list[int] = []
            node.create_subscription(TailCommand, 'tail/command', commands.append, STREAM_QOS,
                                     raw=True)
            node.create_subscription(Odometry, 'odom', lambda data: odoms.append(
                decode_odometry(data).stamp_ns), STREAM_QOS, raw=True)
            node.create_publisher(JointState, 'tail/servo_setpoint', STREAM_QOS)  # silent
            # tick 0 is answered by the controller, with no driver to take it
            assert spin_until(executor, lambda: len(commands) >= 1, 60.0), 'no tick 0'
            procs['tail_servo_driver'] = start_node('tail_servo_driver', '/late', tmp_path)
            assert spin_until(executor, lambda: len(odoms) > 200, 60.0), odoms[:5]
    finally:
        codes = stop(procs)
    log = (tmp_path / 'plant_simulator.log').read_text()
    assert codes == dict.fromkeys(NODES, 0), (codes, log)
    assert 'sending odom of tick 0 again' in log, log
    repeats = odoms.index(20_000_000)
    assert repeats >= 2 and set(odoms[:repeats]) == {0}
    assert np.all(np.diff(odoms[repeats - 1:]) == 20_000_000)  # then every tick, in order
    assert commands[0] == commands[1]  # the held answer, byte for byte
    assert stamp_of(commands[repeats]) == 20_000_000  # one answer per odom(0)


def test_a_bad_path_sent_during_a_mission_leaves_the_mission_running(tmp_path: Path) -> None:
    """A NaN pose in a new waypoints message ended `robosalmon mission` with 'guidance
    rejected the mission'; guidance keeps the active mission (README), and so does the
    command: it completes (exit 0) and notes the rejection."""
    mission = tmp_path / 'mission.yaml'
    mission.write_text('duration_s: 120.0\nwaypoints: [{north_m: 8.0, east_m: 0.0}]\n')
    proc = None
    try:
        # the sender's reader is up before the mission starts: the mission runs a few wall
        # seconds, which a reader discovered late (a loaded host) could miss whole
        with ros_node('bad_sender', '/robosalmon') as (node, executor):
            statuses: list[GuidanceStatus] = []
            node.create_subscription(GuidanceStatus, 'guidance/status', statuses.append,
                                     STREAM_QOS)
            pub = node.create_publisher(PathMsg, 'waypoints', WAYPOINTS_QOS)
            proc = subprocess.Popen([str(ROBOSALMON), 'mission', str(mission), '--out',
                                     str(tmp_path / 'out')], env=ros_env(tmp_path),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            assert spin_until(executor, lambda: any(
                s.state == GuidanceStatus.STATE_ACTIVE for s in statuses), 90.0)
            bad = path_from_waypoints((Waypoint(3.0, 3.0),), ns_stamp(0))
            bad.poses[0].pose.position.x = math.nan
            pub.publish(bad)
            assert spin_until(executor, lambda: any(
                s.state == GuidanceStatus.STATE_REJECTED for s in statuses), 30.0)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc is not None:
            proc.kill()
    assert proc.returncode == 0, err
    assert 'note: guidance rejected a path sent during the run' in err, err
    assert 'mission_completed    True' in out

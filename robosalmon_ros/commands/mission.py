"""``robosalmon mission``: run a mission on the ROS 2 node graph and collect the run.

Starts the five nodes of the simulated graph as separate processes (as ``ros2 launch`` would) or
composed in this process (``single_process``), publishes the mission's waypoints (latched) from its
own node, starts the plant (``sim/start``), assembles one row per tick from the graph's topics
(reliable, keep-all: no message is lost between the graph and the file; composed nodes are tapped
at their publishers instead), stops every node with SIGINT when the mission completes or times
out, and writes the same outputs as ``robosalmon sim``.
"""

import gc
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.client import Client
from rclpy.node import Node
from std_srvs.srv import Trigger

from robosalmon_msgs.msg import GuidanceStatus, HeadingReference, TailCommand, TailState
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.gait import TailCommand as CoreCommand
from robosalmon_ros.core.gait import limit_command
from robosalmon_ros.core.runner import COLUMNS, MISSION_TAIL_S, RunResult, tail_limits
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.interface import columns as c
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import wire
from robosalmon_ros.interface.graph import NODES, node_parameters, write_params_file
from robosalmon_ros.runtime.node import (
    STREAM_QOS,
    WAYPOINTS_QOS,
    SpinSlices,
    ns_stamp,
    steady_clock,
    tick_ns,
)

REPO = Path(__file__).resolve().parents[2]
# (piece, topic, type): one message of each piece per tick makes a row; the servo setpoint comes
# from tail/state (the plant reports the setpoint it applied), which saves the graph a delivery
STREAMS = (
    ('odom', 'odom', Odometry), ('state', 'tail/state', TailState),
    ('command', 'tail/command', TailCommand),
    ('reference', 'guidance/heading_reference', HeadingReference),
    ('status', 'guidance/status', GuidanceStatus), ('current', 'env/current', TwistStamped),
)
PIECES = tuple(key for key, _, _ in STREAMS)
ProgressCallback = Callable[[float, float, int, int], None]
RECORDER = 'mcap_recorder'
# wall time the recorder gets, after the graph stopped, for the messages still queued for it
RECORDER_DRAIN_S = 0.3
# wall seconds a node that did not stop gets to write its stacks before SIGKILL
STACK_DUMP_WAIT_S = 0.5
# wall seconds between the checks of the spin loops' conditions
SLICE_S = 0.05


def executable(name: str) -> list[str]:
    """The command that runs a node: the installed executable as ``ros2 run`` would find it."""
    for prefix in (REPO / 'install' / 'robosalmon_ros', Path(sys.prefix)):
        path = prefix / 'lib' / 'robosalmon_ros' / name
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    return [sys.executable, '-m', f'robosalmon_ros.nodes.{name}']


def ros_environment(domain_id: int | None, log_dir: Path) -> dict[str, str]:
    """Loopback-only DDS on one domain, logs in the run folder, the fast-discovery profile."""
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_LOG_DIR', str(log_dir))
    profile = REPO / 'config' / 'fastdds_fast_discovery.xml'
    if profile.is_file():
        env.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', str(profile))
    env.pop('RMW_IMPLEMENTATION', None)
    return env


# what a ROS context created in this process reads from the environment
IN_PROCESS_KEYS = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'ROS_DOMAIN_ID',
                   'FASTDDS_DEFAULT_PROFILES_FILE')


def use_ros_environment(domain_id: int | None, log_dir: Path) -> dict[str, str]:
    """:func:`ros_environment`, also applied to this process (for the command's own node);
    returns it for the child processes."""
    env = ros_environment(domain_id, log_dir)
    os.environ.update({k: env[k] for k in IN_PROCESS_KEYS if k in env})
    return env


@dataclass
class Collected:
    """Rows assembled so far and how the run ended."""

    raw_rows: list[tuple[int, dict[str, object]]] = field(default_factory=list)
    completed_tick: int | None = None
    failure: str | None = None
    done: bool = False


class MissionMonitor(Node):
    """The mission command's own node: publishes the waypoints, collects every tick."""

    def __init__(self, scenario: Scenario, progress: ProgressCallback | None,
                 silence_timeout_s: float, context: rclpy.Context) -> None:
        super().__init__('robosalmon_mission', context=context)
        self.sc = scenario
        self.progress = progress
        self.tick_len_ns = tick_ns(scenario.tick_hz)
        self.end_tick = math.floor(scenario.duration_s * scenario.tick_hz + 1e-9)
        self.tail_ticks = round(MISSION_TAIL_S * scenario.tick_hz)
        self.limits = tail_limits(scenario)
        self.has_mission = bool(scenario.waypoints)
        self.closed_loop = scenario.controller.controller != 'none'
        self.pieces: dict[int, dict[str, object]] = {}
        self.next_tick = 0
        self.out = Collected()
        self.queued = not self.has_mission
        self.last_progress = 0.0
        self.last_row_wall = time.monotonic()
        self.silence_timeout_s = silence_timeout_s
        self.started = False
        self.path_pub = self.create_publisher(PathMsg, 'waypoints', WAYPOINTS_QOS)
        self.start_client: Client[Trigger.Request, Trigger.Response] = self.create_client(
            Trigger, 'sim/start')
        self.tapped = False
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 100)
        self.watch = self.create_timer(0.2, self.check_silence, clock=steady_clock())
        self.slices = SpinSlices(self, SLICE_S)
        self.child_check: Callable[[], str | None] | None = None
        self.dead_node: str | None = None
        self.ready_since: float | None = None
        self.dead_since = 0.0

    def piece_sink(self, key: str) -> Callable[[bytes], None]:
        """What takes the serialized messages of one piece."""
        if key == 'status':
            return self.on_status

        def store_raw(data: bytes) -> None:
            self.store(key, round(wire.stamp_of(data) / self.tick_len_ns), data)
        return store_raw

    def subscribe_streams(self) -> None:
        """Collect over DDS (the graph in other processes)."""
        for key, topic, msg_type in STREAMS:
            # raw: stored as bytes and decoded after the run, so collecting costs the graph
            # little
            self.create_subscription(msg_type, topic, self.piece_sink(key), STREAM_QOS, raw=True)

    def tap_streams(self, nodes: Sequence[Node]) -> None:
        """Collect from the publishers of nodes composed in this process: each message as it
        is published, the bytes DDS carries, without a delivery to this node (rclcpp would use
        intra-process delivery here; rclpy has none). The graph's own links stay on DDS.

        Raises:
            RoboSalmonError: a stream has no publisher among ``nodes``.
        """
        by_topic = {self.resolve_topic_name(topic): key for key, topic, _ in STREAMS}
        taps = [(pub, by_topic[pub.topic_name]) for node in nodes for pub in node.publishers
                if pub.topic_name in by_topic]
        missing = sorted(set(PIECES) - {key for _, key in taps})
        if missing:  # checked before any publisher is wrapped
            raise RoboSalmonError(f'no composed node publishes {", ".join(missing)}')
        for pub, key in taps:
            # an instance attribute: only this publisher is tapped
            pub.publish = _tapped(  # type: ignore[method-assign, assignment]
                pub.publish, self.piece_sink(key))
        self.tapped = True

    # (topic, publishers, subscribers) the graph must show before tick 0: every lock-step link
    # and every stream this node records
    LINKS = (
        ('odom', 1, 4), ('tail/state', 1, 1), ('tail/command', 1, 2),
        ('tail/servo_setpoint', 1, 1), ('guidance/heading_reference', 1, 2),
        ('guidance/status', 1, 1), ('env/current', 1, 2),
    )

    def unmatched_links(self) -> list[str]:
        """The links of LINKS the graph does not show yet, with what it shows."""
        extra = 1 if self.sc.record else 0  # the recorder reads every stream too
        recorded = {topic for _, topic, _ in STREAMS}
        missing = []
        for topic, pubs, subs in self.LINKS:
            if self.tapped and topic in recorded:
                subs -= 1  # this node taps the publisher instead
            have_pubs, have_subs = self.count_publishers(topic), self.count_subscribers(topic)
            if have_pubs < pubs or have_subs < subs + extra:
                missing.append(f'{topic} ({have_pubs}/{pubs} publishers, '
                               f'{have_subs}/{subs + extra} subscribers)')
        return missing

    def not_ready(self) -> str:
        """What the start is still waiting for, for the start-up failure."""
        waiting = self.unmatched_links()
        if not self.start_client.service_is_ready():
            waiting.append('the sim/start service')
        if not self.queued:
            waiting.append('los_guidance reporting the mission queued')
        return '; '.join(waiting) or 'nothing (the start came too late)'

    def graph_ready(self) -> bool:
        if self.unmatched_links():
            self.ready_since = None
            return False
        if self.ready_since is None:
            self.ready_since = time.monotonic()
        return time.monotonic() - self.ready_since > 0.5

    def publish_waypoints(self) -> None:
        if self.has_mission:
            self.path_pub.publish(m.path_from_waypoints(self.sc.waypoints, ns_stamp(0)))

    def on_status(self, data: bytes) -> None:
        status = wire.decode_guidance_status(data)
        if status.state == GuidanceStatus.STATE_QUEUED:
            self.queued = True
            return
        if status.state == GuidanceStatus.STATE_REJECTED:
            self.out.failure = f'guidance rejected the mission: {status.message}'
            self.out.done = True
            return
        self.store('status', round(status.stamp_ns / self.tick_len_ns), status)

    def store(self, key: str, k: int, item: object) -> None:
        if k < self.next_tick:
            return
        self.pieces.setdefault(k, {})[key] = item
        self.assemble()

    def assemble(self) -> None:
        while not self.out.done:
            got = self.pieces.get(self.next_tick)
            if got is None or len(got) < len(PIECES):  # its keys are pieces
                return
            k = self.next_tick
            self.pieces.pop(k)
            self.out.raw_rows.append((k, got))
            self.last_row_wall = time.monotonic()
            self.next_tick += 1
            status = cast(wire.GuidanceStatusWire, got['status'])
            if (self.has_mission and self.out.completed_tick is None
                    and status.state == GuidanceStatus.STATE_COMPLETED):
                self.out.completed_tick = k
            done_tick = self.out.completed_tick
            if done_tick is not None and k >= done_tick + self.tail_ticks:
                self.out.done = True
            if k >= self.end_tick:
                self.out.done = True
            if self.out.done:
                self.slices.end_slice()  # the run's wall time ends here, not at the slice's end
            now = time.monotonic()
            if self.progress is not None and (now - self.last_progress > 0.5 or self.out.done):
                self.last_progress = now
                index = status.active_index
                self.progress(k / self.sc.tick_hz, self.sc.duration_s, index,
                              len(self.sc.waypoints))

    def row(self, k: int, got: dict[str, object]) -> np.ndarray:
        """One trajectory.csv row (the COLUMNS of robosalmon sim) from the messages of tick k."""
        def raw(key: str) -> bytes:
            return cast(bytes, got[key])

        values = {'t_s': k / self.sc.tick_hz}
        for key, columns in (('odom', c.odom_columns), ('state', c.tail_state_columns),
                             ('command', c.tail_command_columns),
                             ('reference', c.heading_reference_columns),
                             ('current', c.current_columns)):
            values.update(columns(raw(key))[1])
        status = cast(wire.GuidanceStatusWire, got['status'])
        try:
            cmd = CoreCommand(values['frequency_hz'], values['amplitude_rad'],
                              values['tail_offset_rad'])
            values['tail_offset_rad'] = limit_command(self.limits, cmd).offset_rad
        except RoboSalmonError:
            values['tail_offset_rad'] = math.nan
        if not self.closed_loop:
            values['yaw_ref_rad'] = math.nan
        values['cross_track_m'] = status.cross_track_m if self.has_mission else math.nan
        values['waypoint_index'] = float(status.active_index) if self.has_mission else math.nan
        return np.array([values[c] for c in COLUMNS], dtype=np.float64)

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.level == DiagnosticStatus.ERROR and status.name.endswith('plant_simulator'):
                failure = f'{status.name}: {status.message}'
                if self.dead_node:
                    failure += f' ({self.dead_node})'
                self.out.failure = failure
                self.out.done = True

    def check_silence(self) -> None:
        if self.child_check is not None and self.dead_node is None:
            self.dead_node = self.child_check()
            if self.dead_node:
                self.dead_since = time.monotonic()
                self.get_logger().error(f'{self.dead_node}; waiting for the plant to report')
        if self.dead_node and time.monotonic() - self.dead_since > self.silence_timeout_s:
            self.out.failure = self.dead_node
            self.out.done = True
            return
        if self.started and time.monotonic() - self.last_row_wall > self.silence_timeout_s:
            missing = sorted(set(PIECES) - set(self.pieces.get(self.next_tick, {})))
            self.out.failure = (f'no complete tick {self.next_tick} for '
                                f'{self.silence_timeout_s:.0f} s; missing: {", ".join(missing)}')
            self.out.done = True


@dataclass(frozen=True)
class MissionOutcome:
    """The collected run, how it ended, and wall seconds per phase: ``startup_s`` (nodes up and
    matched), ``run_s`` (tick 0 to the last tick collected), ``shutdown_s``, ``collect_s``
    (decoding the recorded messages into rows)."""

    result: RunResult
    failure: str | None
    exit_codes: dict[str, int | None]
    timing_s: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _tapped(publish: Callable[[bytes], None], sink: Callable[[bytes], None]
            ) -> Callable[[bytes], None]:
    def publish_and_collect(data: bytes) -> None:
        publish(data)
        sink(data)
    return publish_and_collect


def _spin_until(executor: rclpy.executors.Executor, slices: SpinSlices,
                predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        slices.spin(executor)
    return True


def run_mission(
    scenario: Scenario, out_dir: Path, single_process: bool = False,
    domain_id: int | None = None, progress: ProgressCallback | None = None,
    startup_timeout_s: float = 60.0, silence_timeout_s: float = 20.0,
) -> MissionOutcome:
    """Run a mission on the node graph; returns the collected run and how it ended."""
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / 'node_params.yaml'
    write_params_file(params_file, node_parameters(scenario, start='on_request'))
    env = use_ros_environment(domain_id, out_dir / 'log')
    ros_args = ['--ros-args', '--params-file', str(params_file), '-r',
                f'__ns:={scenario.namespace}']
    children: dict[str, subprocess.Popen[bytes]] = {}
    nodes: list[Node] = []
    context = rclpy.Context()
    rclpy.init(args=['robosalmon_mission', *ros_args], context=context)
    executor = make_executor_for(context)
    monitor = None
    marks = {'begin': time.monotonic()}
    try:
        monitor = MissionMonitor(scenario, progress, silence_timeout_s, context)
        executor.add_node(monitor)
        recorder_args = ['-p', f'output:={out_dir / "bag"}', '-p', 'use_sim_time:=true']
        if single_process:
            nodes = compose_nodes(context, out_dir / 'bag' if scenario.record else None)
            for node in nodes:
                executor.add_node(node)
            monitor.tap_streams(nodes)
        else:
            monitor.subscribe_streams()
            for name in (*NODES, RECORDER) if scenario.record else NODES:
                extra = recorder_args if name == RECORDER else []
                with (out_dir / f'{name}.log').open('wb') as log_file:
                    children[name] = subprocess.Popen(
                        [*executable(name), *ros_args, *extra], env=env, stdout=log_file,
                        stderr=subprocess.STDOUT)

            def child_problem() -> str | None:
                for name, proc in children.items():
                    code = proc.poll()
                    if code is not None:
                        return f'{name} exited with code {code} (see {out_dir / (name + ".log")})'
                return None

            monitor.child_check = child_problem
        monitor.publish_waypoints()
        gc.freeze()  # as in spin_nodes
        ready = _spin_until(
            executor, monitor.slices, lambda: monitor.out.done or (
                monitor.start_client.service_is_ready() and monitor.queued
                and monitor.graph_ready()), startup_timeout_s)
        if not ready:
            monitor.out.failure = (f'the graph did not come up within {startup_timeout_s:.0f} s;'
                                   f' waiting for: {monitor.not_ready()}')
        elif not monitor.out.done:
            marks['start'] = time.monotonic()
            future = monitor.start_client.call_async(Trigger.Request())
            monitor.started = True
            monitor.last_row_wall = time.monotonic()
            _spin_until(executor, monitor.slices, lambda: future.done() or monitor.out.done,
                        30.0)
            _spin_until(executor, monitor.slices, lambda: monitor.out.done, 1e9)
            if single_process and scenario.record:
                # the recorder shares the executor: let it take what is queued for it
                _spin_until(executor, monitor.slices, lambda: False, RECORDER_DRAIN_S)
    finally:
        marks['end'] = time.monotonic()
        codes = stop_children(children)
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        if monitor is not None:
            monitor.destroy_node()
        rclpy.try_shutdown(context=context)
    marks['stopped'] = time.monotonic()
    collected = monitor.out if monitor is not None else Collected(failure='no monitor')
    rows = [monitor.row(k, got) for k, got in collected.raw_rows] if monitor else []
    marks['collected'] = time.monotonic()
    start = marks.get('start', marks['end'])
    timing_s = {'startup_s': start - marks['begin'], 'run_s': marks['end'] - start,
                'shutdown_s': marks['stopped'] - marks['end'],
                'collect_s': marks['collected'] - marks['stopped']}
    table = np.array(rows) if rows else np.zeros((0, len(COLUMNS)))
    done_tick = collected.completed_tick
    reached = 0
    if scenario.waypoints and len(table):
        reached = int(table[-1, COLUMNS.index('waypoint_index')])
    result = RunResult(
        scenario=scenario, log=table,
        end_reason='mission_completed' if done_tick is not None else (
            'failed' if collected.failure else 'duration'),
        mission_completed=done_tick is not None,
        mission_time_s=None if done_tick is None else done_tick / scenario.tick_hz,
        waypoints_reached=reached,
        final_state=None,
    )
    bad_exit = {k: v for k, v in codes.items() if v != 0}
    failure = collected.failure
    recording = [str(getattr(n, 'failed', '')) for n in nodes if getattr(n, 'failed', None)]
    if failure is None and recording:
        failure = f'recording failed: {recording[0]}'
    if failure is None and bad_exit:
        failure = 'nodes did not exit cleanly: ' + ', '.join(
            f'{k}={v}' if v is not None else
            f'{k} did not stop on SIGINT and was killed (its stacks: {out_dir / (k + ".log")})'
            for k, v in bad_exit.items())
    return MissionOutcome(result=result, failure=failure, exit_codes=codes, timing_s=timing_s,
                          notes=teardown_notes(out_dir, children))


def make_executor_for(context: rclpy.Context) -> rclpy.executors.Executor:
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def compose_nodes(context: rclpy.Context, bag: Path | None = None) -> list[Node]:
    """The five nodes of the graph in this process (what --single-process runs), and the
    recorder writing to ``bag`` when given."""
    from rclpy.parameter import Parameter

    from robosalmon_ros.nodes.current_disturbance import CurrentDisturbance
    from robosalmon_ros.nodes.heading_controller import HeadingController
    from robosalmon_ros.nodes.los_guidance import LosGuidance
    from robosalmon_ros.nodes.mcap_recorder import McapRecorder
    from robosalmon_ros.nodes.plant_simulator import PlantSimulator
    from robosalmon_ros.nodes.tail_servo_driver import TailServoDriver

    nodes: list[Node] = [cls(context=context) for cls in (
        PlantSimulator, CurrentDisturbance, LosGuidance, HeadingController, TailServoDriver)]
    if bag is not None:
        nodes.append(McapRecorder(context=context, parameter_overrides=[
            Parameter('output', value=str(bag)), Parameter('use_sim_time', value=True)]))
    return nodes


# the header faulthandler writes when a node's teardown watchdog fires (nodes/teardown.py)
TEARDOWN_HANG = re.compile(r'^Timeout \([0-9:.]+\)!$', re.MULTILINE)


def teardown_notes(out_dir: Path, names: Iterable[str]) -> list[str]:
    """A note for each node whose rclpy teardown hung and was cut short (its log has the
    stacks): the node had stopped, so the run is not failed for it."""
    notes = []
    for name in names:
        log = out_dir / f'{name}.log'
        if log.is_file() and TEARDOWN_HANG.search(log.read_text(errors='replace')):
            notes.append(f"{name}: rclpy's teardown hung after the node had stopped and was cut "
                         f'short (its stacks: {log})')
    return notes


def stop_children(children: dict[str, subprocess.Popen[bytes]], timeout_s: float = 15.0
                  ) -> dict[str, int | None]:
    """SIGINT every node, wait for it, kill what does not stop (after SIGUSR1, which has the
    node write its threads' stacks to its log); returns the exit codes (None: killed).

    The recorder goes last, once the graph is quiet, so it writes what is still on its way.
    """
    codes: dict[str, int | None] = {}
    graph = {k: v for k, v in children.items() if k != RECORDER}
    recorder = {k: v for k, v in children.items() if k == RECORDER}
    for group in (graph, recorder):
        if group is recorder and recorder:
            time.sleep(RECORDER_DRAIN_S)
        for proc in group.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for name, proc in group.items():
            try:
                codes[name] = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                # the node's faulthandler writes every thread's stack to its log first
                proc.send_signal(signal.SIGUSR1)
                time.sleep(STACK_DUMP_WAIT_S)
                proc.kill()
                proc.wait()
                codes[name] = None
    return codes


"""``robosalmon mission``: run a mission on the ROS 2 node graph and collect the run.

Starts the five nodes of the simulated graph as separate processes (as ``ros2 launch`` would) or
composed in this process (``single_process``), publishes the mission's waypoints (latched) from its
own node, starts the plant (``sim/start``), assembles one row per tick from the graph's topics
(reliable, keep-all: no message is lost between the graph and the file; composed nodes are tapped
at their publishers instead), stops every node with SIGINT when the mission completes or times
out, and writes the same outputs as ``robosalmon sim``.
"""

import argparse
import gc
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.client import Client
from rclpy.node import Node
from std_srvs.srv import Trigger

from robosalmon_msgs.msg import GuidanceStatus, HeadingReference, TailCommand, TailState
from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    OutputError,
    Progress,
    default_run_dir,
    model_file_arg,
    out_dir_problem,
    print_summary,
    write_run_outputs,
)
from robosalmon_ros.commands.outcome import MissionOutcome
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.gait import TailCommand as CoreCommand
from robosalmon_ros.core.gait import limit_command
from robosalmon_ros.core.runner import COLUMNS, MISSION_TAIL_S, RunResult, tail_limits
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.interface import columns as c
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.graph import (
    DEFAULT_LIVE_VIEW_PORT,
    LIVE_VIEW,
    NODES,
    live_view_args,
    node_parameters,
    write_params_file,
)
from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.runtime.node import (
    SpinSlices,
    advertise,
    make_executor,
    ns_stamp,
    spin_slices_until,
    steady_clock,
    subscribe,
    tick_ns,
    tick_of,
    unmatched,
)
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import (
    RECORDER,
    RECORDER_DRAIN_S,
    Supervisor,
    use_ros_environment,
)

REPO = Path(__file__).resolve().parents[2]
# (piece, topic, type): one message of each piece per tick makes a row; the servo setpoint comes
# from tail/state (the plant reports the setpoint it applied), which saves the graph a delivery
STREAMS = (
    ('odom', topics.ODOM.name, Odometry), ('state', topics.TAIL_STATE.name, TailState),
    ('command', topics.TAIL_COMMAND.name, TailCommand),
    ('reference', topics.HEADING_REFERENCE.name, HeadingReference),
    ('status', topics.GUIDANCE_STATUS.name, GuidanceStatus),
    ('current', topics.CURRENT.name, TwistStamped),
)
PIECES = tuple(key for key, _, _ in STREAMS)
ProgressCallback = Callable[[float, float, int, int], None]
# wall seconds between the checks of the spin loops' conditions
SLICE_S = 0.05
# the world clock's status on /diagnostics (several fish): its ERROR ends every fish's run
WORLD_CLOCK_STATUS = '/world_clock'
PATH_STAMP_NS = 0  # the mission's path: stamped at sim time 0, as the run begins



@dataclass
class Collected:
    """Rows assembled so far and how the run ended."""

    raw_rows: list[tuple[int, dict[str, object]]] = field(default_factory=list)
    completed_tick: int | None = None
    failure: str | None = None
    done: bool = False
    notes: list[str] = field(default_factory=list)


class MissionMonitor(Node):
    """The mission command's own node: publishes the waypoints, collects every tick."""

    def __init__(self, scenario: Scenario, progress: ProgressCallback | None,
                 silence_timeout_s: float, context: rclpy.Context,
                 in_namespace: bool = False, slices: SpinSlices | None = None,
                 startup_timeout_s: float = 60.0) -> None:
        """``in_namespace``: the node runs in the scenario's namespace (several fish share the
        process; one fish's namespace is the context's remap); ``slices``: spin slices shared
        with the other fish's monitors. Tick 0 may take ``startup_timeout_s`` longer than
        ``silence_timeout_s`` after the start: each plant first waits for its own peers to
        match, which a loaded machine can take many seconds to do."""
        super().__init__('robosalmon_mission', context=context,
                         namespace=scenario.namespace if in_namespace else None)
        self.sc = scenario
        self.graph_ns = scenario.namespace.rstrip('/')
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
        self.startup_timeout_s = startup_timeout_s
        self.started = False
        self.path_pub = advertise(self, topics.WAYPOINTS)
        self.start_client: Client[Trigger.Request, Trigger.Response] = self.create_client(
            Trigger, topics.SIM_START.name)
        self.tapped = False
        subscribe(self, topics.DIAGNOSTICS, self.on_diagnostics)
        self.watch = self.create_timer(0.2, self.check_silence, clock=steady_clock())
        self.slices = slices or SpinSlices(self, SLICE_S)
        self.child_check: Callable[[], str | None] | None = None
        self.dead_node: str | None = None
        self.ready_since: float | None = None
        self.dead_since = 0.0

    def piece_sink(self, key: str) -> Callable[[bytes], None]:
        """What takes the serialized messages of one piece."""
        if key == 'status':
            return self.on_status

        def store_raw(data: bytes) -> None:
            self.store(key, tick_of(wire.stamp_of(data), self.tick_len_ns), data)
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
        (topics.ODOM.name, 1, 4), (topics.TAIL_STATE.name, 1, 1),
        (topics.TAIL_COMMAND.name, 1, 2),
        (topics.SERVO_SETPOINT.name, 1, 1), (topics.HEADING_REFERENCE.name, 1, 2),
        (topics.GUIDANCE_STATUS.name, 1, 1), (topics.CURRENT.name, 1, 2),
    )

    def unmatched_links(self) -> list[str]:
        """The links of LINKS the graph does not show yet, with what it shows."""
        extra = 1 if self.sc.record else 0  # the recorder reads every stream too
        # a tapped stream: this node taps the publisher instead of reading it
        tapped = {topic for _, topic, _ in STREAMS} if self.tapped else set()
        return unmatched(self, ((topic, pubs, subs + extra - (topic in tapped))
                                for topic, pubs, subs in self.LINKS))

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
            self.path_pub.publish(m.path_from_waypoints(self.sc.waypoints,
                                                        ns_stamp(PATH_STAMP_NS)))

    def on_status(self, data: bytes) -> None:
        status = wire.decode_guidance_status(data)
        if status.state == GuidanceStatus.STATE_QUEUED:
            # (its own path's answer: another path waiting is no answer to this one)
            self.queued = self.queued or m.answers_path(status.message, PATH_STAMP_NS)
            return
        if status.state == GuidanceStatus.STATE_REJECTED:
            if not self.started and m.answers_path(status.message, PATH_STAMP_NS):
                self.out.failure = f'guidance rejected the mission: {status.message}'
                self.out.done = True
            else:  # a path someone else sent: guidance keeps the active mission (README)
                self.get_logger().warning(
                    f'guidance rejected a path sent during the run ({status.message}); the '
                    'mission carries on')
                self.out.notes.append(f'guidance rejected a path sent during the run: '
                                      f'{status.message}')
            return
        self.store('status', tick_of(status.stamp_ns, self.tick_len_ns), status)

    def store(self, key: str, k: int, item: object) -> None:
        if k < self.next_tick or self.out.done:  # (several fish: the others swim on)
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
        """An ERROR of a node of this graph (``<namespace>/<node>``) ends the run: the plant
        stalled or diverged, a message that cannot go out, a second publisher."""
        for status in msg.status:
            if status.level == DiagnosticStatus.ERROR and (
                    status.name.rpartition('/')[0] == self.graph_ns
                    or status.name == WORLD_CLOCK_STATUS):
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
        limit_s = self.silence_timeout_s + (self.startup_timeout_s if self.next_tick == 0
                                            else 0.0)
        if self.started and time.monotonic() - self.last_row_wall > limit_s:
            missing = sorted(set(PIECES) - set(self.pieces.get(self.next_tick, {})))
            self.out.failure = (f'no complete tick {self.next_tick} for {limit_s:.0f} s; '
                                f'missing: {", ".join(missing)}')
            self.out.done = True


def _tapped(publish: Callable[[bytes], None], sink: Callable[[bytes], None]
            ) -> Callable[[bytes], None]:
    def publish_and_collect(data: bytes) -> None:
        publish(data)
        sink(data)
    return publish_and_collect


def run_mission(
    scenario: Scenario, out_dir: Path, single_process: bool = False,
    domain_id: int | None = None, progress: ProgressCallback | None = None,
    startup_timeout_s: float = 60.0, silence_timeout_s: float = 20.0,
    stop: StopFlag | None = None, live_view_port: int | None = None,
) -> MissionOutcome:
    """Run a mission on the node graph; returns the collected run and how it ended. ``stop``
    (set by a signal) ends the run after the ticks collected so far: end reason 'interrupted'.
    ``live_view_port``: start the Foxglove bridge too, on that port."""
    stop = stop or StopFlag()
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / 'node_params.yaml'
    write_params_file(params_file, node_parameters(scenario, start='on_request'))
    env = use_ros_environment(domain_id, out_dir / 'log')
    ros_args = ['--ros-args', '--params-file', str(params_file), '-r',
                f'__ns:={scenario.namespace}']
    children = Supervisor(out_dir, env, ros_args)
    nodes: list[Node] = []
    context = rclpy.Context()
    rclpy.init(args=['robosalmon_mission', *ros_args], context=context)
    executor = make_executor(context)
    monitor = None
    marks = {'begin': time.monotonic()}
    try:
        monitor = MissionMonitor(scenario, progress, silence_timeout_s, context,
                                 startup_timeout_s=startup_timeout_s)
        # not end_slice itself: a Future's lock is no place for a signal handler
        stop.on_stop = lambda: executor.create_task(monitor.slices.end_slice)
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
                children.start(name, recorder_args if name == RECORDER else ())
            monitor.child_check = children.problem
        if live_view_port is not None:
            children.start(LIVE_VIEW, live_view_args(scenario, live_view_port, lockstep=True))
            monitor.child_check = children.problem
        monitor.publish_waypoints()
        gc.freeze()  # as in spin_nodes
        ready = spin_slices_until(
            executor, monitor.slices, lambda: stop.stop or monitor.out.done or (
                monitor.start_client.service_is_ready() and monitor.queued
                and monitor.graph_ready()), startup_timeout_s)
        if stop.stop:
            pass  # stopped before tick 0: no start
        elif not ready:
            monitor.out.failure = (f'the graph did not come up within {startup_timeout_s:.0f} s;'
                                   f' waiting for: {monitor.not_ready()}')
        elif not monitor.out.done:
            marks['start'] = time.monotonic()
            future = monitor.start_client.call_async(Trigger.Request())
            monitor.started = True
            monitor.last_row_wall = time.monotonic()
            spin_slices_until(executor, monitor.slices,
                              lambda: stop.stop or future.done() or monitor.out.done, 30.0)
            spin_slices_until(executor, monitor.slices, lambda: stop.stop or monitor.out.done,
                              1e9)
            if single_process and scenario.record:
                # the recorder shares the executor: let it take what is queued for it
                spin_slices_until(executor, monitor.slices, lambda: False, RECORDER_DRAIN_S)
    finally:
        stop.on_stop = None  # a later signal has no slice to end; the stop below goes on
        marks['end'] = time.monotonic()
        codes = children.stop()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        if monitor is not None:
            monitor.destroy_node()
        rclpy.try_shutdown(context=context)
    marks['stopped'] = time.monotonic()
    result, failure, notes = collected_run(scenario, monitor, stop)
    marks['collected'] = time.monotonic()
    timing_s = phase_times(marks)
    recording = [str(getattr(n, 'failed', '')) for n in nodes if getattr(n, 'failed', None)]
    if failure is None and recording:
        failure = f'recording failed: {recording[0]}'
    if failure is None:
        failure = children.unclean(codes)
    return MissionOutcome(result=result, failure=failure, exit_codes=codes, timing_s=timing_s,
                          notes=[*notes, *children.notes()])


def phase_times(marks: dict[str, float]) -> dict[str, float]:
    """Wall seconds of a run's phases, from the marks begin, start, end, stopped, collected."""
    start = marks.get('start', marks['end'])
    return {'startup_s': start - marks['begin'], 'run_s': marks['end'] - start,
            'shutdown_s': marks['stopped'] - marks['end'],
            'collect_s': marks['collected'] - marks['stopped']}


def collected_run(scenario: Scenario, monitor: 'MissionMonitor | None', stop: StopFlag
                  ) -> tuple[RunResult, str | None, list[str]]:
    """The run one monitor collected: the result, its failure and notes."""
    collected = monitor.out if monitor is not None else Collected(failure='no monitor')
    rows = [monitor.row(k, got) for k, got in collected.raw_rows] if monitor else []
    table = np.array(rows) if rows else np.zeros((0, len(COLUMNS)))
    done_tick = collected.completed_tick
    reached = 0
    if scenario.waypoints and len(table):
        reached = int(table[-1, COLUMNS.index('waypoint_index')])
    interrupted = stop.stop and not collected.done
    result = RunResult(
        scenario=scenario, log=table,
        end_reason='mission_completed' if done_tick is not None else (
            'interrupted' if interrupted else 'failed' if collected.failure else 'duration'),
        mission_completed=done_tick is not None,
        mission_time_s=None if done_tick is None else done_tick / scenario.tick_hz,
        waypoints_reached=reached,
        final_state=None,
    )
    notes = list(collected.notes)
    if interrupted:
        notes.append(f'interrupted by {stop.signal_name or "a stop request"} after '
                     f'{len(rows)} ticks')
    return result, collected.failure, notes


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


def port_problem(port: int) -> str | None:
    """Why the live view could not listen on 127.0.0.1:``port`` (None when it can)."""
    import socket

    with socket.socket() as probe:
        try:
            probe.bind(('127.0.0.1', port))
        except OSError as exc:
            return f'port {port} on 127.0.0.1 is not free ({exc.strerror or exc})'
    return None


def mission_args_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with the options of ``robosalmon mission`` taken together (None: they
    go), for one fish and a world alike, before anything is read or written."""
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        return '--domain-id must lie in 0..101'
    if args.foxglove_port is not None and not args.foxglove:
        return '--foxglove-port needs --foxglove'
    if args.remote_vehicle and not args.hil:
        return '--remote-vehicle needs --hil'
    if args.remote_vehicle and (args.pololu_port or args.pic_port or args.calibration_file):
        return ('--remote-vehicle: the board is on the vehicle (give its ports to robosalmon '
                'vehicle)')
    if (args.pololu_port or args.pic_port or args.calibration_file) and not args.hil:
        return '--pololu-port, --pic-port and --calibration-file need --hil'
    port = live_view_port(args)
    problem = port_problem(port) if port is not None else None
    if problem:  # said now, not after a run without its live view
        return f'--foxglove: {problem}'
    return None


def live_view_port(args: argparse.Namespace) -> int | None:
    """The live view's port of ``mission --foxglove [--foxglove-port N]`` (None: no live
    view)."""
    return (args.foxglove_port or DEFAULT_LIVE_VIEW_PORT) if args.foxglove else None


def no_run_exit(stop: StopFlag, failure: str | None) -> int:
    """Say why a mission ended before tick 0 (so with no run to write); its exit code."""
    if stop.exit_code is not None:
        print(f'robosalmon mission: interrupted by {stop.signal_name} before tick 0',
              file=sys.stderr)
        return stop.exit_code
    print(f'robosalmon mission: failed before tick 0: {failure}', file=sys.stderr)
    return EXIT_FAILED


def cmd_mission(args: argparse.Namespace) -> int:
    """robosalmon mission [FILE] [--out DIR] [--overwrite] [--single-process] [--no-plot]
    [--domain-id N]
    [--hil ...] [--realtime] [--foxglove [--foxglove-port N]]:
    exit 0, or 1 (failed), 2 (bad input), 130/143 (SIGINT/SIGTERM, after writing the ticks
    run)."""
    stop = StopFlag()
    stop.install()
    from robosalmon_ros.commands.mission import run_mission
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.interface.config import config_dir, is_world, load_scenario

    path = Path(args.file) if args.file else config_dir() / 'scenarios' / 'square_mission.yaml'
    problem = mission_args_problem(args)
    if problem:
        print(f'robosalmon mission: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if is_world(path):
        from robosalmon_ros.commands.fleet import cmd_world_mission

        return cmd_world_mission(args, path, stop)
    try:
        scenario = load_scenario(path, model_file_arg(args.model))
    except RoboSalmonError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.single_process and (args.hil or args.realtime):
        print('robosalmon mission: --single-process runs the lock-step graph only (not with '
              '--hil or --realtime)', file=sys.stderr)
        return EXIT_BAD_INPUT
    live_port = live_view_port(args)
    out = Path(args.out) if args.out else default_run_dir('mission')
    problem = out_dir_problem(out, overwrite=args.overwrite)
    if problem:
        print(f'robosalmon mission: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = Progress(path.stem)
    wall = time.monotonic()
    if args.realtime and not args.hil:
        from robosalmon_ros.commands.hil import run_hil_mission

        outcome = run_hil_mission(scenario, out, None, domain_id=args.domain_id,
                                  progress=progress, stop=stop, live_view_port=live_port)
    elif args.hil and args.remote_vehicle:
        from robosalmon_ros.commands.hil import run_hil_mission

        outcome = run_hil_mission(scenario, out, None, domain_id=args.domain_id,
                                  progress=progress, stop=stop, live_view_port=live_port,
                                  remote_vehicle=True)
    elif args.hil:
        from robosalmon_ros.commands.hil import HilPorts, hil_input_problem, run_hil_mission

        if not (args.pololu_port and args.pic_port):
            print('robosalmon mission: --hil needs --pololu-port and --pic-port',
                  file=sys.stderr)
            return EXIT_BAD_INPUT
        ports = HilPorts(args.pololu_port, args.pic_port,
                         calibration_file=args.calibration_file or '')
        problem = hil_input_problem(ports)
        if problem:
            print(f'robosalmon mission: {problem}', file=sys.stderr)
            return EXIT_BAD_INPUT
        outcome = run_hil_mission(scenario, out, ports, domain_id=args.domain_id,
                                  progress=progress, stop=stop, live_view_port=live_port)
    else:
        try:
            outcome = run_mission(scenario, out, single_process=args.single_process,
                                  domain_id=args.domain_id, progress=progress, stop=stop,
                                  live_view_port=live_port)
        except OSError as exc:  # the run folder: a full disk, a folder that went away
            progress.close()
            print(f'robosalmon mission: cannot write to {exc.filename or out}: '
                  f'{exc.strerror or exc}', file=sys.stderr)
            return stop.exit_code or EXIT_FAILED
    progress.close()
    wall = time.monotonic() - wall
    if len(outcome.result.log) == 0:
        return no_run_exit(stop, outcome.failure)
    try:
        summary = write_run_outputs(
            outcome.result, out, f'{path.stem} ({scenario.controller.controller}, ROS graph)',
            {'scenario_file': str(path), 'model_file': args.model, 'wall_time_s': wall,
             'graph': ('hil_remote_vehicle' if args.remote_vehicle else 'hil') if args.hil
             else 'realtime' if args.realtime else (
                'single_process' if args.single_process else 'processes'),
             'live_view_port': live_port,
             'failure': outcome.failure, 'node_exit_codes': outcome.exit_codes,
             'notes': outcome.notes, 'interrupted_by': stop.signal_name or None,
             'phase_wall_time_s': {k: round(v, 3) for k, v in outcome.timing_s.items()}},
            args.command_line, plot=not args.no_plot)
    except OutputError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    print_summary(path.stem, summary, wall, out)
    for note in outcome.notes:
        print(f'robosalmon mission: note: {note}', file=sys.stderr)
    if stop.exit_code is not None and outcome.result.end_reason == 'interrupted':
        return stop.exit_code  # (a signal after the run had ended changes nothing)
    if outcome.failure:
        print(f'robosalmon mission: FAILED: {outcome.failure}', file=sys.stderr)
        return EXIT_FAILED
    if scenario.waypoints and not outcome.result.mission_completed:
        print('robosalmon mission: timed out before the last waypoint', file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK

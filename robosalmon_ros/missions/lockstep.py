"""The simulated graph in lock-step: ``robosalmon mission`` of one fish.

Starts the five nodes of the simulated graph as separate processes (as ``ros2 launch`` would) or
composed in this process (``single_process``), publishes the mission's waypoints (latched) from its
own node, starts the plant (``sim/start``), assembles one row per tick from the graph's topics
(reliable, keep-all: no message is lost between the graph and the file; composed nodes are tapped
at their publishers instead), and stops every node with SIGINT when the mission completes or times
out. The world's runs (missions/world.py) use the same monitor, one per fish.
"""

import gc
import math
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
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.gait import TailCommand as CoreCommand
from robosalmon_ros.core.gait import limit_command
from robosalmon_ros.core.runner import (
    COLUMNS,
    MISSION_TAIL_S,
    ProgressCallback,
    RunResult,
    tail_limits,
)
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.interface import columns as c
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.graph import (
    LIVE_VIEW,
    SIM_NODES,
    live_view_args,
    node_parameters,
    write_params_file,
)
from robosalmon_ros.interface.parameters import string_override
from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.missions.outcome import MissionOutcome
from robosalmon_ros.missions.paths import PATH_STAMP_NS, PathAnswers, is_path_answer
from robosalmon_ros.missions.session import GraphSession
from robosalmon_ros.runtime.endpoints import advertise, subscribe, unmatched
from robosalmon_ros.runtime.executors import SpinSlices, spin_slices_until
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import (
    RECORDER,
    RECORDER_DRAIN_S,
    is_tick_source_exit,
)
from robosalmon_ros.runtime.ticks import ns_stamp, steady_clock, tick_ns, tick_of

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
# wall seconds between the checks of the spin loops' conditions
SLICE_S = 0.05
# the world clock's status on /diagnostics (several fish): its ERROR ends every fish's run
WORLD_CLOCK_STATUS = '/world_clock'
# wall seconds without a status of the world clock (1 Hz) after which it is stopped or stuck
CLOCK_SILENT_S = 15.0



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
                 startup_timeout_s: float = 60.0, over_dds: bool = False) -> None:
        """``in_namespace``: the node runs in the scenario's namespace (several fish share the
        process; one fish's namespace is the context's remap); ``slices``: spin slices shared
        with the other fish's monitors; ``over_dds``: collect the streams over DDS (the graph
        in other processes; else ``tap_streams``). Tick 0 may take ``startup_timeout_s``
        longer than ``silence_timeout_s`` after the start: each plant first waits for its own
        peers to match, which a loaded machine can take many seconds to do."""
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
        self.answers = PathAnswers()
        self.last_progress = 0.0
        self.last_row_wall = time.monotonic()
        self.silence_timeout_s = silence_timeout_s
        self.startup_timeout_s = startup_timeout_s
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
        if over_dds:
            self.subscribe_streams()
        self.dead_since = 0.0
        # a world's monitor: when its world clock last reported (None: not yet); a clock that
        # stops reporting (stopped, stuck) holds every fish, and is named, not a fish
        self.in_world = False
        self.world_clock_seen: float | None = None

    def piece_sink(self, key: str) -> Callable[[bytes], None]:
        """What takes the serialized messages of one piece."""
        if key == 'status':
            return self.on_status

        def store_raw(data: bytes) -> None:
            self.store(key, tick_of(wire.stamp_of(data), self.tick_len_ns), data)
        return store_raw

    def subscribe_streams(self) -> None:
        """Collect over DDS, from the constructor: before the node is added to its executor.
        Once, subscriptions made after that were never taken from (the executor had not
        picked them up; their readers matched, filled, and held the plant), and a mission
        failed before tick 0 with every stream missing."""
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

    @property
    def started(self) -> bool:
        """Whether the plant was asked to start (tick 0 on): guidance's answers from then on
        answer other paths."""
        return self.answers.started

    @started.setter
    def started(self, value: bool) -> None:
        self.answers.started = value

    @property
    def queued(self) -> bool:
        """Whether guidance queued the mission's path (a run of no waypoints sends none)."""
        return self.answers.queued or not self.has_mission

    def ready_to_start(self) -> bool:
        """Whether tick 0 may start: the start service is up, guidance queued the mission and
        the graph's links have shown matched for half a second."""
        return (self.start_client.service_is_ready() and self.queued
                and self.graph_ready())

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
        if is_path_answer(status.state):
            note = self.answers.take(status.state, status.message)
            if note is not None:
                self.get_logger().warning(f'{note}; the mission carries on')
                self.out.notes.append(note)
            if self.answers.failure is not None:
                self.out.failure = self.answers.failure
                self.out.done = True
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
            if status.name == WORLD_CLOCK_STATUS:
                self.world_clock_seen = time.monotonic()
            if status.level == DiagnosticStatus.ERROR and (
                    status.name.rpartition('/')[0] == self.graph_ns
                    or status.name == WORLD_CLOCK_STATUS):
                failure = f'{status.name}: {status.message}'
                if self.dead_node:
                    failure += f' ({self.dead_node})'
                self.out.failure = failure
                self.out.done = True

    def check_silence(self) -> None:
        if self.out.done:
            # a vehicle whose run has ended is not stalled: its next tick is nobody's business
            # (the other fish of its world swim on; 20 s later this failed the world)
            return
        if self.child_check is not None and self.dead_node is None:
            self.dead_node = self.child_check()
            if self.dead_node:
                self.dead_since = time.monotonic()
                if is_tick_source_exit(self.dead_node) or not self.started:
                    # no tick comes after a tick source, and before tick 0 no plant can name
                    # the input it lacks: the run (or its start) ends, naming the node
                    self.out.failure = self.dead_node
                    self.out.done = True
                    return
                self.get_logger().error(f'{self.dead_node}; waiting for the plant to report')
        seen = self.world_clock_seen
        if self.in_world and seen is not None and time.monotonic() - seen > CLOCK_SILENT_S:
            self.out.failure = (f'{WORLD_CLOCK_STATUS}: no status for '
                                f'{time.monotonic() - seen:.0f} s: the world clock is stopped '
                                'or stuck (its log is in the run folder), and no fish gets a tick')
            self.out.done = True
            return
        if self.dead_node and time.monotonic() - self.dead_since > self.silence_timeout_s:
            self.out.failure = self.dead_node
            self.out.done = True
            return
        limit_s = self.silence_timeout_s + (self.startup_timeout_s if self.next_tick == 0
                                            else 0.0)
        if self.started and time.monotonic() - self.last_row_wall > limit_s:
            missing = sorted(set(PIECES) - set(self.pieces.get(self.next_tick, {})))
            self.out.failure = ((f'{self.dead_node}; ' if self.dead_node else '')
                                + f'no complete tick {self.next_tick} for {limit_s:.0f} s; '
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
    ros_args = ['--ros-args', '--params-file', str(params_file), '-r',
                f'__ns:={scenario.namespace}']
    nodes: list[Node] = []
    monitor = None
    with GraphSession('robosalmon_mission', out_dir, domain_id, node_args=ros_args,
                      context_args=ros_args, stop=stop,
                      preload=not single_process or live_view_port is not None) as session:
        children, executor = session.children, session.executor
        monitor = session.add(MissionMonitor(scenario, progress, silence_timeout_s,
                                             session.context,
                                             startup_timeout_s=startup_timeout_s,
                                             over_dds=not single_process))
        # not end_slice itself: a Future's lock is no place for a signal handler
        stop.on_stop = lambda: executor.create_task(monitor.slices.end_slice)
        recorder_args = [*string_override('output', out_dir / 'bag'), '-p', 'use_sim_time:=true']
        if single_process:
            nodes = [session.add(node) for node in compose_nodes(
                session.context, out_dir / 'bag' if scenario.record else None)]
            monitor.tap_streams(nodes)
        else:
            for name in (*SIM_NODES, RECORDER) if scenario.record else SIM_NODES:
                children.start(name, recorder_args if name == RECORDER else ())
            monitor.child_check = children.problem
        if live_view_port is not None:
            children.start(LIVE_VIEW, live_view_args(scenario, live_view_port, lockstep=True))
            monitor.child_check = children.problem
        monitor.publish_waypoints()
        gc.freeze()  # as in spin_nodes
        ready = spin_slices_until(
            executor, monitor.slices,
            lambda: stop.stop or monitor.out.done or monitor.ready_to_start(), startup_timeout_s)
        if stop.stop:
            pass  # stopped before tick 0: no start
        elif not ready:
            monitor.out.failure = (f'the graph did not come up within {startup_timeout_s:.0f} s;'
                                   f' waiting for: {monitor.not_ready()}')
        elif not monitor.out.done:
            session.mark('start')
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
    result, failure, notes = collected_run(scenario, monitor, stop)
    timing_s = session.phase_times()
    if failure is None:
        failure = recording_failure(nodes)
    if failure is None:
        failure = children.unclean(session.exit_codes)
    return MissionOutcome(result=result, failure=failure, exit_codes=session.exit_codes,
                          timing_s=timing_s, notes=[*notes, *children.notes()])


def recording_failure(nodes: Sequence[Node]) -> str | None:
    """What failed the recording of a recorder among ``nodes`` (composed here), or None."""
    failed = [str(getattr(n, 'failed', '')) for n in nodes if getattr(n, 'failed', None)]
    return f'recording failed: {failed[0]}' if failed else None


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


def compose_nodes(context: rclpy.Context, bag: Path | None = None,
                  node_args: Sequence[str] | None = None) -> list[Node]:
    """The five nodes of the graph in this process (what --single-process runs), and the
    recorder writing to ``bag`` when given. ``node_args``: the five nodes' own arguments (one
    fish of a world: its namespace and the world's params file); else the context's arguments
    apply."""
    from robosalmon_ros.nodes.current_disturbance import CurrentDisturbance
    from robosalmon_ros.nodes.heading_controller import HeadingController
    from robosalmon_ros.nodes.los_guidance import LosGuidance
    from robosalmon_ros.nodes.plant_simulator import PlantSimulator
    from robosalmon_ros.nodes.tail_servo_driver import TailServoDriver

    own = {} if node_args is None else {'cli_args': list(node_args)}
    nodes: list[Node] = [cls(context=context, **own) for cls in (
        PlantSimulator, CurrentDisturbance, LosGuidance, HeadingController, TailServoDriver)]
    if bag is not None:
        nodes.append(compose_recorder(context, bag))
    return nodes


def compose_recorder(context: rclpy.Context, bag: Path) -> Node:
    """The recorder in this process, writing to ``bag`` on sim time."""
    from rclpy.parameter import Parameter

    from robosalmon_ros.nodes.mcap_recorder import McapRecorder

    return McapRecorder(context=context, parameter_overrides=[
        Parameter('output', value=str(bag)), Parameter('use_sim_time', value=True)])

"""The wall-clock graph: ``robosalmon mission --hil``, a mission with the real servo in the loop;
``mission --realtime``, the same graph with the plant's own servo model and no board; and the
shore's half of ``mission --hil --remote-vehicle``.

The graph runs in real time (``lockstep: false``, wall clock): ``tail_servo_driver`` sends its
setpoints to ``hardware_bridge`` (mode ``hil``), which drives the servo through the Pololu board
and publishes the pot as ``tail/servo_measured``; ``plant_simulator`` (``servo_source:
measured``) swims the simulated body with that servo. The waypoints go out once the board is
present. Everything is recorded; the run's table and figures come from the bag
(bag/report.py), on the mission's own scenario. The mission ends one second after the last
waypoint, at ``duration_s`` (wall seconds), or fails when a node exits, guidance falls silent
for SILENCE_S or the bridge reports an ERROR (the board lost) for BOARD_LOST_S; the shore's
half also when the vehicle leaves (its nodes gone from the graph, or no status from any of
them for VEHICLE_SILENT_S: ``robosalmon vehicle`` stopped or killed). A calibration
file the bridge cannot read is bad input, said before anything starts
(:func:`hil_input_problem`); a node that exits while the graph comes up ends the start-up at
once, with its last error line.
"""

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node

from robosalmon_msgs.msg import GuidanceStatus
from robosalmon_ros.bag.report import load_run, run_result
from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.core.runner import MISSION_TAIL_S, ProgressCallback, RunResult
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.graph import (
    HARDWARE_BRIDGE,
    LIVE_VIEW,
    SIM_NODES,
    VEHICLE_NODES,
    live_view_args,
    node_parameters,
    write_params_file,
)
from robosalmon_ros.interface.parameters import string_override
from robosalmon_ros.missions.outcome import MissionOutcome
from robosalmon_ros.missions.paths import PATH_STAMP_NS, PathAnswers, is_path_answer
from robosalmon_ros.missions.session import GraphSession
from robosalmon_ros.runtime.diagnostics import SECOND_PUBLISHER_ERROR_S, Whereabouts
from robosalmon_ros.runtime.endpoints import advertise, subscribe, unmatched
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import RECORDER
from robosalmon_ros.runtime.ticks import ns_stamp

SILENCE_S = 10.0  # no guidance/status this long (wall): a node is stuck
STATUS_GRACE_S = 5.0  # the first status may take this long after the waypoints
# the bridge's ERROR (the board lost) this long ends the mission; a shorter gap (a loaded
# machine, a noisy cable) only holds the arm still meanwhile
BOARD_LOST_S = 2.0
# the shore's half: no status from the vehicle's nodes (1 Hz each) this long is a vehicle gone;
# a link cut for a moment, or a late status on a loaded host, is shorter
VEHICLE_SILENT_S = 6.0
GRAPH_CHECK_S = 0.5  # wall seconds between the shore's looks at the graph for the vehicle
# the vehicle's nodes off the graph in every look for this long: gone (a loaded host's graph
# cache can miss them for a moment)
VEHICLE_GONE_S = 2.0


@dataclass(frozen=True)
class HilPorts:
    pololu_port: str
    pic_port: str
    pololu_baud: int = 9600
    pic_baud: int = 115200
    calibration_file: str = ''


@dataclass
class HilWatch:
    """What the mission command sees of the graph (wall seconds)."""

    completed_at_s: float | None = None
    active_index: int = 0
    failure: str | None = None
    last_status_wall: float = field(default_factory=time.monotonic)
    board_present: bool = False
    board_error: tuple[float, str] | None = None  # (since, the bridge's ERROR)
    board_status: str = ''  # the bridge's last status message
    started: bool = False
    answers: PathAnswers = field(default_factory=PathAnswers)
    vehicle_seen_at: float = field(default_factory=time.monotonic)  # its last status
    graph_checked_at: float = 0.0
    vehicle_gone_since: float | None = None  # its nodes off the graph since (every look)
    second_writers_since: float | None = None  # before tick 0: a stream of two writers since


def hil_input_problem(ports: HilPorts) -> str | None:
    """What would stop the bridge at start-up (exit 2): ports that cannot be the board's
    (hardware/serial_port.py ``ports_problem``), the servo calibration it would load
    (``calibration_file``, or the shipped one) missing, not UTF-8, not YAML or invalid. None
    when all is usable."""
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.hardware.serial_port import ports_problem
    from robosalmon_ros.interface.config import load_calibration

    problem = ports_problem(ports.pololu_port, ports.pic_port)
    if problem:
        return problem
    try:
        load_calibration(Path(ports.calibration_file) if ports.calibration_file else None)
    except (RoboSalmonError, FileNotFoundError) as exc:  # FileNotFoundError: no config dir
        return f'servo calibration: {exc}'
    return None


def last_error_line(log: Path) -> str:
    """The node's own error line from its log (run_node prints '[ERROR] start-up failed: ...'),
    or '' when there is none."""
    try:
        lines = log.read_text(errors='replace').splitlines()
    except OSError:
        return ''
    errors = [line.strip() for line in lines if '[ERROR]' in line or 'Error' in line]
    return errors[-1] if errors else ''


def vehicle_left(node: Node, namespace: str, watch: HilWatch, now: float) -> str | None:
    """Why the vehicle of a shore's half is gone, or None: its nodes are off the graph for
    VEHICLE_GONE_S (it stopped), or none of them has sent a status for VEHICLE_SILENT_S
    (killed, or the link down)."""
    silent_s = now - watch.vehicle_seen_at
    if silent_s > VEHICLE_SILENT_S:
        return (f'the vehicle left: no status from its nodes in {namespace} for '
                f'{silent_s:.0f} s (robosalmon vehicle stopped or killed, or the link is down)')
    if now - watch.graph_checked_at < GRAPH_CHECK_S:
        return None
    watch.graph_checked_at = now
    present = {name for name, ns in node.get_node_names_and_namespaces() if ns == namespace}
    if present & set(VEHICLE_NODES):
        watch.vehicle_gone_since = None
        return None
    if watch.vehicle_gone_since is None:
        watch.vehicle_gone_since = now
    if now - watch.vehicle_gone_since < VEHICLE_GONE_S:
        return None
    return (f'the vehicle left: its nodes ({", ".join(VEHICLE_NODES)}) are gone from the '
            f'graph in {namespace} (robosalmon vehicle stopped)')


def second_writers(node: Node, whereabouts: Whereabouts) -> str | None:
    """The streams of ``node``'s namespace that more than one node writes, named with where
    each writer runs; None when each has one."""
    found = []
    for topic in topics.SINGLE_WRITER:
        name = node.resolve_topic_name(topic.name)
        infos = [i for i in node.get_publishers_info_by_topic(name)
                 if i.topic_type == topic.type_name]
        if len(infos) > 1:
            found.append(f'{name} has {len(infos)} publishers ({whereabouts.names(infos)})')
    if not found:
        return None
    return '; '.join(found) + (': one node writes each stream (two vehicles in one '
                               'namespace, or a node started twice?)')


def lasting(watch: HilWatch, second: str | None, now: float) -> str | None:
    """The second writers ``second`` once they have lasted SECOND_PUBLISHER_ERROR_S (the
    nodes' own bound for a second publisher: longer than a killed node's endpoints linger),
    else None; ``watch`` keeps since when."""
    if second is None:
        watch.second_writers_since = None
        return None
    if watch.second_writers_since is None:
        watch.second_writers_since = now
    return second if now - watch.second_writers_since > SECOND_PUBLISHER_ERROR_S else None


def hil_parameters(scenario: Scenario) -> dict[str, dict[str, object]]:
    params = {name: dict(values) for name, values in node_parameters(
        scenario, start='auto', lockstep=False).items()}
    params['plant_simulator']['servo_source'] = 'measured'
    return params


def run_hil_mission(scenario: Scenario, out_dir: Path, ports: HilPorts | None,
                    domain_id: int | None = None, progress: ProgressCallback | None = None,
                    startup_timeout_s: float = 60.0, stop: StopFlag | None = None,
                    live_view_port: int | None = None, remote_vehicle: bool = False
                    ) -> MissionOutcome:
    """Run the mission against the real (or emulated) board; outputs from the recorded bag.
    ``stop`` (set by a signal) ends it early: the servo goes back to neutral as the bridge
    stops, and the run so far is collected (end reason 'interrupted').

    ``ports`` None: no board, the plant's own servo model, on the wall clock (``mission
    --realtime``). ``live_view_port``: the Foxglove bridge runs with the graph.
    ``remote_vehicle``: the shore's half (``mission --hil --remote-vehicle``): the plant with the
    measured servo, the current, guidance and the recorder here; the bridge, controller and
    driver run on the vehicle (``robosalmon vehicle``), reached over DDS, and are waited for."""
    stop = stop or StopFlag()
    problem = hil_input_problem(ports) if ports is not None else None
    if problem is not None:  # nothing started: the bridge would only exit 2 on it
        return MissionOutcome(result=hil_result(scenario, out_dir / 'bag'), failure=problem,
                              exit_codes={})
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / 'node_params.yaml'
    measured = ports is not None or remote_vehicle
    params = hil_parameters(scenario) if measured else {
        name: dict(values) for name, values in node_parameters(
            scenario, start='auto', lockstep=False).items()}
    write_params_file(params_file, params, use_sim_time=False)
    ros_args = ['--ros-args', '--params-file', str(params_file), '-r',
                f'__ns:={scenario.namespace}']
    extra = {RECORDER: string_override('output', out_dir / 'bag')}
    names = [*SIM_NODES, RECORDER]
    if remote_vehicle:
        names = [name for name in names if name not in VEHICLE_NODES]
    elif ports is not None:
        names.insert(0, HARDWARE_BRIDGE)
        extra[HARDWARE_BRIDGE] = [
            '-p', 'mode:=hil', *string_override('pololu_port', ports.pololu_port),
            *string_override('pic_port', ports.pic_port),
            '-p', f'pololu_baud:={ports.pololu_baud}', '-p', f'pic_baud:={ports.pic_baud}']
        if ports.calibration_file:  # (an empty override does not parse)
            extra[HARDWARE_BRIDGE] += string_override('calibration_file', ports.calibration_file)
    if live_view_port is not None:
        names.append(LIVE_VIEW)
        extra[LIVE_VIEW] = live_view_args(scenario, live_view_port, lockstep=False)
    watch = HilWatch()
    came_up = False
    with GraphSession('robosalmon_hil', out_dir, domain_id, node_args=ros_args,
                      stop=stop) as session:
        children = session.children
        node = session.add(Node('robosalmon_hil_mission', namespace=scenario.namespace,
                                context=session.context))

        def on_status(data: bytes) -> None:
            status = wire.decode_guidance_status(data)
            if is_path_answer(status.state):
                note = watch.answers.take(status.state, status.message)
                if note is not None:
                    node.get_logger().warning(f'{note}; the mission carries on')
                watch.failure = watch.failure or watch.answers.failure
                return
            # guidance follows a path since the mission's went out: the run has started
            if watch.started and status.state in (GuidanceStatus.STATE_ACTIVE,
                                                  GuidanceStatus.STATE_COMPLETED):
                watch.answers.started = True
            watch.last_status_wall = time.monotonic()
            watch.active_index = status.active_index
            if status.state == GuidanceStatus.STATE_COMPLETED and watch.completed_at_s is None:
                watch.completed_at_s = time.monotonic()

        vehicle_statuses = {f'{scenario.namespace.rstrip("/")}/{name}' for name in VEHICLE_NODES}
        bridge_status = f'{scenario.namespace.rstrip("/")}/{HARDWARE_BRIDGE}'

        whereabouts = Whereabouts()  # (fed by on_diagnostics: one reader of the statuses)

        def on_diagnostics(msg: DiagnosticArray) -> None:
            whereabouts.take(msg)
            for status in msg.status:
                if status.name in vehicle_statuses:
                    watch.vehicle_seen_at = time.monotonic()
                if status.name != bridge_status:  # (another vehicle's bridge is not ours)
                    continue
                values = {kv.key: kv.value for kv in status.values}
                watch.board_present = values.get('board_present') == 'True'
                watch.board_status = status.message
                if status.level != DiagnosticStatus.ERROR:
                    watch.board_error = None
                elif watch.board_error is None:
                    watch.board_error = (time.monotonic(), f'{status.name}: {status.message}')

        subscribe(node, topics.GUIDANCE_STATUS, on_status, raw=True)
        subscribe(node, topics.DIAGNOSTICS, on_diagnostics)
        path_pub = advertise(node, topics.WAYPOINTS)
        for name in names:
            children.start(name, extra.get(name, []))
        links: tuple[tuple[str, int, int], ...] = (
            (topics.ODOM.name, 1, 0), (topics.WAYPOINTS.name, 1, 2))
        if remote_vehicle:  # the vehicle's nodes, over the network
            links += ((topics.SERVO_MEASURED.name, 1, 1), (topics.TAIL_COMMAND.name, 1, 1),
                      (topics.SERVO_SETPOINT.name, 1, 1), (topics.ODOM.name, 1, 2))
        elif ports is None:
            watch.board_present = True  # no board to wait for

        def up_or_failed() -> bool:
            if stop.stop:
                return True
            if not (unmatched(node, links) or not watch.board_present):
                # up: one writer of each stream, or two vehicles (say) share the namespace,
                # and their topics would mix from tick 0 on; a second writer that lasts, since
                # a killed node's endpoints linger until its lease ends (a vehicle started again)
                watch.failure = lasting(watch, second_writers(node, whereabouts),
                                        time.monotonic())
                return watch.failure is not None or watch.second_writers_since is None
            dead = children.problem()
            if dead:  # (a bridge that cannot start is no absent board)
                name = next(iter(children.exited()))
                line = last_error_line(children.log(name))
                watch.failure = f'{dead}: {line}' if line else dead
            return dead is not None

        if not session.spin_until(up_or_failed, startup_timeout_s):
            waiting = ', '.join(unmatched(node, links))
            absent_why = watch.board_status or (
                f'{ports.pic_port} sends no telemetry' if ports is not None else '')
            watch.failure = (
                f'the board is absent ({absent_why})'
                if ports is not None and not watch.board_present else
                f"the vehicle's board is absent ({watch.board_status})"
                if remote_vehicle and watch.board_status and not waiting else
                f'the vehicle did not come up within {startup_timeout_s:.0f} s (waiting for '
                f'{waiting or "its hardware_bridge to report the board"}): is robosalmon '
                'vehicle running, with the same --domain-id and --discovery subnet or '
                '--peers on both hosts?' if remote_vehicle else
                f'the graph did not come up within {startup_timeout_s:.0f} s')
        # the mission starts with the servo in the loop
        came_up = watch.failure is None and not stop.stop
        watch.vehicle_seen_at = time.monotonic()  # it is up: its statuses count from here
        if scenario.waypoints and came_up:
            path_pub.publish(m.path_from_waypoints(scenario.waypoints,
                                                   ns_stamp(PATH_STAMP_NS)))
        watch.started = True
        watch.last_status_wall = time.monotonic() + STATUS_GRACE_S
        session.mark('start')
        began = session.marks['start']
        last_progress = [0.0]

        def over() -> bool:
            if watch.failure is not None or stop.stop:
                return True
            now = time.monotonic()
            if watch.completed_at_s is not None and now > watch.completed_at_s + MISSION_TAIL_S:
                return True
            if watch.board_error is not None and now - watch.board_error[0] > BOARD_LOST_S:
                watch.failure = f'{watch.board_error[1]} (for {BOARD_LOST_S:.0f} s)'
            if now - watch.last_status_wall > SILENCE_S:
                watch.failure = f'no guidance/status for {SILENCE_S:.0f} s (see {out_dir})'
            if remote_vehicle and came_up:
                left = vehicle_left(node, scenario.namespace, watch, now)
                if left:
                    watch.failure = left
            dead = children.problem()
            if dead:
                watch.failure = dead
            if progress is not None and now - last_progress[0] > 0.5:
                last_progress[0] = now
                progress(now - began, scenario.duration_s, watch.active_index,
                         len(scenario.waypoints))
            return watch.failure is not None

        session.spin_until(over, max(0.0, began + scenario.duration_s - time.monotonic()))
    # a graph that never came up ran no mission: its plant's ticks are no run
    result = hil_result(scenario, out_dir / 'bag' if came_up else out_dir / 'no_run',
                        measured_servo=measured)
    timing = session.phase_times()
    failure = watch.failure
    notes = [*watch.answers.notes, *children.notes()]
    if stop.stop and failure is None and not result.mission_completed and len(result.log):
        result = replace(result, end_reason='interrupted')
        notes.append(f'interrupted by {stop.signal_name or "a stop request"}')
    if failure is None:
        failure = children.unclean(session.exit_codes)
    if failure is not None and not result.mission_completed and result.end_reason != 'interrupted':
        result = replace(result, end_reason='failed')  # not 'duration': it did not run out
    return MissionOutcome(result=result, failure=failure, exit_codes=session.exit_codes,
                          timing_s=timing, notes=notes)


def hil_result(scenario: Scenario, bag: Path, measured_servo: bool = True) -> RunResult:
    """The run as robosalmon sim would give it, from the bag (the scenario's own keys).
    ``measured_servo``: the real servo's (HIL), whose electrics nothing measures; without it
    (``--realtime``) the plant's simulated servo reports them."""
    from robosalmon_ros.core.runner import COLUMNS

    try:
        run = load_run(bag)
    except BagError:  # no bag (the graph never came up): an empty run
        return RunResult(scenario, np.zeros((0, len(COLUMNS))), 'failed', False, None, 0, None)
    if len(run.table) == 0:
        return RunResult(scenario, run.table, 'failed', False, None, 0, None)
    result = run_result(run, scenario)
    if measured_servo:  # the real servo's electrics are not measured: no energy, current, volts
        for name in ('servo_energy_j', 'servo_current_a', 'servo_voltage_v'):
            run.table[:, COLUMNS.index(name)] = np.nan
    return RunResult(
        scenario=scenario, log=run.table,
        end_reason=result.end_reason if result.mission_completed else 'duration',
        mission_completed=result.mission_completed,
        mission_time_s=result.mission_time_s,
        waypoints_reached=result.waypoints_reached, final_state=None)

"""The vehicle's half of the graph, on the vehicle computer (``robosalmon vehicle``).

``hardware_bridge``, ``heading_controller`` and ``tail_servo_driver`` run in real time in the
vehicle's namespace. With the shore's half (``mission --hil --remote-vehicle``) the run lasts
until a signal or until one of its nodes exits. A tank manoeuvre (heading steps, an offset
schedule) is run by the vehicle itself: its clock starts with the first ``imu/data`` (the
PIC's heading), the heading steps go out as the reference on the wall clock, and the vehicle's
topics are recorded for ``duration_s``.
"""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from robosalmon_ros.core import frames
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.core.schedule import schedule_value
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.graph import (
    HARDWARE_BRIDGE,
    VEHICLE_NODES,
    node_parameters,
    write_params_file,
)
from robosalmon_ros.interface.parameters import string_override
from robosalmon_ros.missions.realtime import HilPorts, last_error_line
from robosalmon_ros.missions.session import GraphSession
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import RECORDER

IMU_WAIT_S = 10.0  # wall seconds for the first heading of a manoeuvre (the PIC sends 100/s)
STARTUP_TIMEOUT_S = 60.0  # wall seconds for the bridge to come up
SPIN_STEP_S = 0.02  # wall seconds of one spin between the run's checks


@dataclass
class VehicleOutcome:
    """How the vehicle's run ended: its failure (None: none), the wall seconds of the
    manoeuvre that ran (None: it never began), the node exit codes and notes."""

    failure: str | None
    manoeuvre_s: float | None
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def is_manoeuvre(scenario: Scenario) -> bool:
    """Whether the vehicle runs the scenario itself (heading steps or an offset schedule)."""
    return bool(scenario.heading_steps or scenario.offset_schedule)


def run_vehicle(scenario: Scenario, ports: HilPorts, out: Path, domain_id: int | None,
                stop: StopFlag, say: Callable[[str], None],
                announce: Callable[[], None]) -> VehicleOutcome:
    """Run the vehicle's nodes until a signal, a node's exit or the manoeuvre's end.
    ``announce`` runs once the nodes are started; ``say`` takes the run's progress lines."""
    manoeuvre = is_manoeuvre(scenario)
    params = {name: dict(values) for name, values in node_parameters(
        scenario, lockstep=False).items() if name in VEHICLE_NODES}
    params['heading_controller']['heading_source'] = 'imu' if manoeuvre else 'odom'
    params_file = out / 'node_params.yaml'
    write_params_file(params_file, params, use_sim_time=False)
    bridge = ['-p', f'mode:={"hardware" if manoeuvre else "hil"}',
              *string_override('pololu_port', ports.pololu_port),
              *string_override('pic_port', ports.pic_port)]
    if ports.calibration_file:
        bridge += string_override('calibration_file', ports.calibration_file)
    node_args = ['--ros-args', '--params-file', str(params_file), '-r',
                 f'__ns:={scenario.namespace}']
    failure: str | None = None
    began: float | None = None
    with GraphSession('robosalmon_vehicle', out, domain_id, node_args=node_args,
                      stop=stop) as session:
        children = session.children
        node = session.add(Node('robosalmon_vehicle', namespace=scenario.namespace,
                                context=session.context))
        # the tank's heading steps only: with the shore, guidance publishes the reference
        reference = advertise(node, topics.HEADING_REFERENCE) if scenario.heading_steps else None
        seen = {'imu': 0, 'command': 0}

        def counter(key: str) -> Callable[[bytes], None]:
            def count(_data: bytes) -> None:
                seen[key] += 1
            return count

        subscribe(node, topics.IMU, counter('imu'), raw=True)
        subscribe(node, topics.TAIL_COMMAND, counter('command'), raw=True)
        bridge_status = f'{scenario.namespace.rstrip("/")}/{HARDWARE_BRIDGE}'
        said: list[tuple[int, str]] = [(0, '')]

        def relay(msg: DiagnosticArray) -> None:
            # the bridge's WARN and ERROR (a port missing, the ports swapped, the board lost)
            # said on this command's terminal as they change, and its OK once they clear
            for status in msg.status:
                now_said = (int(status.level[0]), status.message)
                if status.name != bridge_status or now_said == said[-1]:
                    continue
                if now_said[0] or said[-1][0]:
                    level = ('OK', 'WARN', 'ERROR', 'STALE')[min(now_said[0], 3)]
                    say(f'{HARDWARE_BRIDGE}: {level}: {status.message}')
                said[-1] = now_said

        subscribe(node, topics.DIAGNOSTICS, relay)
        started_at = time.monotonic()
        # the wait for a heading starts once the bridge is up (it advertises imu/data): its
        # start-up (imports, the kernels, discovery) takes seconds on a slow vehicle computer
        waited_from: float | None = None
        began = None if manoeuvre else started_at
        for name in VEHICLE_NODES:
            children.start(name, bridge if name == HARDWARE_BRIDGE else ())
        if manoeuvre:
            children.start(RECORDER, args=[
                '--ros-args', '-r', f'__ns:={scenario.namespace}',
                *string_override('output', out / 'bag'),
                '-p', f'namespaces:=[{scenario.namespace}]'])
        announce()
        last_ref = 0.0
        while not stop.stop:
            session.executor.spin_once(timeout_sec=SPIN_STEP_S)
            dead = children.problem()
            if dead:
                name = next(iter(children.exited()))
                line = last_error_line(children.log(name))
                failure = f'{dead}: {line}' if line else dead
                break
            now = time.monotonic()
            if began is None:  # the manoeuvre starts with the first heading
                if waited_from is None and node.count_publishers(topics.IMU.name):
                    waited_from = now
                if seen['imu']:
                    began = now
                    say('first heading: the manoeuvre begins')
                elif waited_from is None and now - started_at > STARTUP_TIMEOUT_S:
                    failure = (f'the hardware bridge did not come up within '
                               f'{STARTUP_TIMEOUT_S:.0f} s (no {topics.IMU.name} publisher)')
                    break
                elif waited_from is not None and now - waited_from > IMU_WAIT_S:
                    failure = (f'no {topics.IMU.name} within {IMU_WAIT_S:.0f} s: the PIC sends '
                               'no heading (HEADING frames), so there is no manoeuvre to run')
                    break
                continue
            t_s = now - began
            if manoeuvre and t_s > scenario.duration_s:
                if not seen['command']:
                    failure = (f'no {topics.TAIL_COMMAND.name} in the whole manoeuvre: the '
                               'controller did not answer the heading')
                break
            # the heading steps as the reference, each tick (before the first: the heading
            # the controller holds)
            if (reference is not None and t_s >= scenario.heading_steps[0][0]
                    and now - last_ref >= scenario.tick_s):
                last_ref = now
                yaw = schedule_value(scenario.heading_steps, t_s, math.nan)
                stamp = node.get_clock().now().nanoseconds
                reference.publish(wire.encode_heading_reference(
                    stamp, frames.ned_yaw_to_enu_yaw(yaw), 0.0, m.WORLD_FRAME))
    failure = failure or children.unclean(session.exit_codes)
    ran = None if began is None else time.monotonic() - began
    return VehicleOutcome(failure=failure, manoeuvre_s=ran, exit_codes=session.exit_codes,
                          notes=children.notes())

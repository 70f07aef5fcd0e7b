"""``robosalmon vehicle [FILE] --pololu-port P --pic-port Q [--namespace NS]``: the vehicle's
half of the graph, on the vehicle computer.

It runs ``hardware_bridge``, ``heading_controller`` and ``tail_servo_driver`` in real time in
the vehicle's namespace, with the parameters of FILE (or the defaults).

* Without FILE, or with a mission of waypoints, the shore runs the rest
  (``robosalmon mission FILE --hil --remote-vehicle``): the bridge in mode ``hil`` publishes
  the servo it measures, and the controller steers on the shore plant's ``odom`` and guidance's
  reference, over DDS (``--discovery subnet``, ``--peers``). It runs until SIGINT or SIGTERM,
  or until one of its nodes exits.
* With a FILE of ``heading_steps`` or an ``offset_schedule``, the vehicle runs the tank
  manoeuvre itself: the bridge in mode ``hardware`` (the PIC's heading on ``imu/data``), the
  controller on that heading, this command publishing the heading steps as the reference on
  the wall clock. The vehicle's topics are recorded to ``DIR/bag`` for ``duration_s``: the bag
  ``robosalmon fit`` takes from the real fish.

The manoeuvre's clock starts with the first ``imu/data`` (the PIC's heading): a board that sends
no heading within IMU_WAIT_S is a failure, as is a manoeuvre the controller never answered.

Exit 0 when stopped by a signal (the shore's half) or when the manoeuvre has run; 1 when a node
exits, or the manoeuvre got no heading or no command; 2 bad input; 130/143 when a signal cuts
the manoeuvre short (the bag keeps what ran).
"""

import argparse
import math
import os
import stat
import sys
import time
from pathlib import Path
from typing import Any

from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    default_run_dir,
    model_file_arg,
    out_dir_problem,
)
from robosalmon_ros.runtime.signals import StopFlag

BRIDGE = 'hardware_bridge'
VEHICLE_NODES = (BRIDGE, 'heading_controller', 'tail_servo_driver')
IMU_WAIT_S = 10.0  # wall seconds for the first heading of a manoeuvre (the PIC sends 100/s)
STARTUP_TIMEOUT_S = 60.0  # wall seconds for the bridge to come up


def ports_problem(*ports: str) -> str | None:
    """What is wrong with the serial ports given (None: usable, or not there yet: a board may
    be plugged in later and the bridge says it is absent meanwhile)."""
    if any(not p.strip() for p in ports):
        return '--pololu-port and --pic-port name the serial ports (an empty one names none)'
    if len(set(ports)) < len(ports):
        return f'--pololu-port and --pic-port are one port ({ports[0]}): the board has two'
    for port in ports:
        try:
            mode = os.stat(port).st_mode
        except FileNotFoundError:
            continue
        except OSError as exc:
            return f'{port}: {exc.strerror or exc}'
        if not stat.S_ISCHR(mode):
            return f'{port} is not a serial device (a character device, e.g. /dev/ttyUSB0)'
        # a serial port is a terminal (/dev/null, say, is a character device but none)
        try:
            fd = os.open(port, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
        except OSError as exc:
            return f'{port}: cannot open it: {exc.strerror or exc}'
        try:
            if not os.isatty(fd):
                return f'{port} is not a serial device (not a terminal, e.g. /dev/ttyUSB0)'
        finally:
            os.close(fd)
    return None


def cmd_vehicle(args: argparse.Namespace) -> int:
    stop = StopFlag()
    stop.install()
    import rclpy
    from rclpy.node import Node

    from robosalmon_ros.commands.hil import HilPorts, hil_input_problem, last_error_line
    from robosalmon_ros.core import frames
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.core.schedule import schedule_value
    from robosalmon_ros.interface import messages as m
    from robosalmon_ros.interface import topics, wire
    from robosalmon_ros.interface.config import load_scenario
    from robosalmon_ros.interface.graph import node_parameters, write_params_file
    from robosalmon_ros.runtime.node import advertise, make_executor, subscribe
    from robosalmon_ros.runtime.supervisor import RECORDER, Supervisor, use_ros_environment

    say = 'robosalmon vehicle'
    path = Path(args.file) if args.file else None
    try:
        scenario = load_scenario(path, model_file_arg(args.model))
    except RoboSalmonError as exc:
        print(f'{say}: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.namespace:
        from dataclasses import replace

        scenario = replace(scenario, namespace=args.namespace)
    manoeuvre = bool(scenario.heading_steps or scenario.offset_schedule)
    ports = HilPorts(args.pololu_port, args.pic_port,
                     calibration_file=args.calibration_file or '')
    problem = ports_problem(ports.pololu_port, ports.pic_port) or hil_input_problem(ports)
    if problem:
        print(f'{say}: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else default_run_dir('vehicle')
    problem = out_dir_problem(out, overwrite=args.overwrite)
    if problem:
        print(f'{say}: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    params = {name: dict(values) for name, values in node_parameters(
        scenario, lockstep=False).items() if name in VEHICLE_NODES}
    params['heading_controller']['heading_source'] = 'imu' if manoeuvre else 'odom'
    params_file = out / 'node_params.yaml'
    write_params_file(params_file, params, use_sim_time=False)
    env = use_ros_environment(args.domain_id, out / 'log')
    children = Supervisor(out, env, ['--ros-args', '--params-file', str(params_file), '-r',
                                     f'__ns:={scenario.namespace}'])
    bridge = ['-p', f'mode:={"hardware" if manoeuvre else "hil"}',
              '-p', f'pololu_port:={ports.pololu_port}', '-p', f'pic_port:={ports.pic_port}']
    if ports.calibration_file:
        bridge += ['-p', f'calibration_file:={ports.calibration_file}']
    context = rclpy.Context()
    rclpy.init(args=['robosalmon_vehicle'], context=context)
    executor = make_executor(context)
    node = Node('robosalmon_vehicle', namespace=scenario.namespace, context=context)
    executor.add_node(node)
    # the tank's heading steps only: with the shore, guidance publishes the reference
    reference = advertise(node, topics.HEADING_REFERENCE) if scenario.heading_steps else None
    seen = {'imu': 0, 'command': 0}

    def counter(key: str) -> Any:
        def count(_data: bytes) -> None:
            seen[key] += 1
        return count

    subscribe(node, topics.IMU, counter('imu'), raw=True)
    subscribe(node, topics.TAIL_COMMAND, counter('command'), raw=True)
    failure: str | None = None
    started_at = time.monotonic()
    # the wait for a heading starts once the bridge is up (it advertises imu/data): its
    # start-up (imports, the kernels, discovery) takes seconds on a slow vehicle computer
    waited_from: float | None = None
    began: float | None = None if manoeuvre else started_at
    try:
        for name in VEHICLE_NODES:
            children.start(name, bridge if name == BRIDGE else ())
        if manoeuvre:
            children.start(RECORDER, args=[
                '--ros-args', '-r', f'__ns:={scenario.namespace}', '-p',
                f'output:={out / "bag"}', '-p', f'namespaces:=[{scenario.namespace}]'])
        network = ('' if args.discovery or args.peers else
                   '; DDS on loopback: give --discovery subnet or --peers for a shore on '
                   'another host')
        print(f'{say}: {scenario.namespace} running ('
              + (f'the manoeuvre of {path}, {scenario.duration_s:g} s from the first heading, '
                 f'recorded to {out / "bag"}' if manoeuvre else
                 f'waiting for the shore: robosalmon mission FILE --hil --remote-vehicle{network}')
              + '); Ctrl-C stops it', file=sys.stderr, flush=True)
        last_ref = 0.0
        while not stop.stop:
            executor.spin_once(timeout_sec=0.02)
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
                    print(f'{say}: first heading: the manoeuvre begins', file=sys.stderr,
                          flush=True)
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
    finally:
        codes = children.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    for note in children.notes():
        print(f'{say}: note: {note}', file=sys.stderr)
    failure = failure or children.unclean(codes)
    if failure:
        print(f'{say}: FAILED: {failure}', file=sys.stderr)
        return EXIT_FAILED
    if manoeuvre and stop.stop:
        ran = 0.0 if began is None else time.monotonic() - began
        print(f'{say}: interrupted by {stop.signal_name} after {ran:.1f} s of the '
              f'{scenario.duration_s:g} s manoeuvre; {out / "bag"} holds what ran',
              file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    if manoeuvre:
        print(f'{say}: recorded {out / "bag"} (robosalmon fit {out / "bag"})')
    return EXIT_OK  # a signal is how the vehicle side ends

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

Exit 0 when stopped by a signal or when the manoeuvre has run; 1 when a node exits or the board
is lost; 2 bad input.
"""

import argparse
import math
import sys
import time
from pathlib import Path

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
    from robosalmon_ros.runtime.node import advertise, make_executor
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
    problem = hil_input_problem(ports)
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
    failure: str | None = None
    began = time.monotonic()
    try:
        for name in VEHICLE_NODES:
            children.start(name, bridge if name == BRIDGE else ())
        if manoeuvre:
            children.start(RECORDER, args=[
                '--ros-args', '-r', f'__ns:={scenario.namespace}', '-p',
                f'output:={out / "bag"}', '-p', f'namespaces:=[{scenario.namespace}]'])
        print(f'{say}: {scenario.namespace} running ('
              + (f'the manoeuvre of {path}, {scenario.duration_s:g} s, recorded to {out / "bag"}'
                 if manoeuvre else 'waiting for the shore: robosalmon mission FILE --hil '
                 '--remote-vehicle') + '); Ctrl-C stops it', file=sys.stderr, flush=True)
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
            t_s = now - began
            if manoeuvre and t_s > scenario.duration_s:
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
    if manoeuvre:
        print(f'{say}: recorded {out / "bag"} (robosalmon fit {out / "bag"})')
    return EXIT_OK  # a signal is how the vehicle side ends

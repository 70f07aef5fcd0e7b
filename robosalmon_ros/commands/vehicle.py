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
import sys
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


def cmd_vehicle(args: argparse.Namespace) -> int:
    stop = StopFlag()
    stop.install()
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.hardware.serial_port import missing_ports
    from robosalmon_ros.interface.config import load_scenario
    from robosalmon_ros.missions.realtime import HilPorts, hil_input_problem
    from robosalmon_ros.missions.vehicle import is_manoeuvre, run_vehicle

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
    manoeuvre = is_manoeuvre(scenario)
    ports = HilPorts(args.pololu_port, args.pic_port,
                     calibration_file=args.calibration_file or '')
    problem = hil_input_problem(ports)
    if problem:
        print(f'{say}: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for note in missing_ports(pololu_port=ports.pololu_port, pic_port=ports.pic_port):
        print(f'{say}: note: {note}', file=sys.stderr)
    out = Path(args.out) if args.out else default_run_dir('vehicle')
    problem = out_dir_problem(out, overwrite=args.overwrite)
    if problem:
        print(f'{say}: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    network = ('' if args.discovery or args.peers else
               '; DDS on loopback: give --discovery subnet or --peers for a shore on '
               'another host')

    def line(text: str) -> None:
        print(f'{say}: {text}', file=sys.stderr, flush=True)

    def announce() -> None:
        line(f'{scenario.namespace} running ('
             + (f'the manoeuvre of {path}, {scenario.duration_s:g} s from the first heading, '
                f'recorded to {out / "bag"}' if manoeuvre else
                f'waiting for the shore: robosalmon mission FILE --hil --remote-vehicle{network}')
             + '); Ctrl-C stops it')

    outcome = run_vehicle(scenario, ports, out, args.domain_id, stop, line, announce)
    for note in outcome.notes:
        print(f'{say}: note: {note}', file=sys.stderr)
    if outcome.failure:
        print(f'{say}: FAILED: {outcome.failure}', file=sys.stderr)
        return EXIT_FAILED
    if manoeuvre and stop.stop:
        ran = outcome.manoeuvre_s or 0.0
        print(f'{say}: interrupted by {stop.signal_name} after {ran:.1f} s of the '
              f'{scenario.duration_s:g} s manoeuvre; {out / "bag"} holds what ran',
              file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    if manoeuvre:
        print(f'{say}: recorded {out / "bag"} (robosalmon fit {out / "bag"})')
    return EXIT_OK  # a signal is how the vehicle side ends

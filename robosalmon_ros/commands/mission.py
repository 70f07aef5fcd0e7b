"""``robosalmon mission``: run a mission on the ROS 2 node graph and write the run.

Parses the command line and dispatches: one fish in lock-step (missions/lockstep.py), on the
wall clock with or without the servo in the loop (missions/realtime.py), several fish in one
world (commands/fleet.py); then writes the same outputs as ``robosalmon sim``.
"""

import argparse
import sys
import time
from pathlib import Path

from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    OutputError,
    Progress,
    default_run_dir,
    live_view_port,
    model_file_arg,
    no_run_exit,
    out_dir_problem,
    print_summary,
    write_run_outputs,
)
from robosalmon_ros.runtime.signals import StopFlag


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


def cmd_mission(args: argparse.Namespace) -> int:
    """robosalmon mission [FILE] [--out DIR] [--overwrite] [--single-process] [--no-plot]
    [--domain-id N]
    [--hil ...] [--realtime] [--foxglove [--foxglove-port N]]:
    exit 0, or 1 (failed), 2 (bad input), 130/143 (SIGINT/SIGTERM, after writing the ticks
    run)."""
    stop = StopFlag()
    stop.install()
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
        from robosalmon_ros.missions.realtime import run_hil_mission

        outcome = run_hil_mission(scenario, out, None, domain_id=args.domain_id,
                                  progress=progress, stop=stop, live_view_port=live_port)
    elif args.hil and args.remote_vehicle:
        from robosalmon_ros.missions.realtime import run_hil_mission

        outcome = run_hil_mission(scenario, out, None, domain_id=args.domain_id,
                                  progress=progress, stop=stop, live_view_port=live_port,
                                  remote_vehicle=True)
    elif args.hil:
        from robosalmon_ros.hardware.serial_port import missing_ports
        from robosalmon_ros.missions.realtime import HilPorts, hil_input_problem, run_hil_mission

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
        for note in missing_ports(pololu_port=ports.pololu_port, pic_port=ports.pic_port):
            print(f'robosalmon mission: note: {note}', file=sys.stderr)
        outcome = run_hil_mission(scenario, out, ports, domain_id=args.domain_id,
                                  progress=progress, stop=stop, live_view_port=live_port)
    else:
        from robosalmon_ros.missions.lockstep import run_mission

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

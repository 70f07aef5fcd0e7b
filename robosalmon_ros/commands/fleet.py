"""``robosalmon mission FILE`` for a file with ``vehicles:``: several fish in one world on the
node graph (missions/world.py runs them), and their outputs: a folder per vehicle beside the
world's own files.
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
    world_outputs,
    write_world_outputs,
)
from robosalmon_ros.runtime.signals import StopFlag


def cmd_world_mission(args: argparse.Namespace, path: Path, stop: StopFlag) -> int:
    """``robosalmon mission FILE`` for a file with ``vehicles:``: exit 0 when every vehicle
    completes its mission (or, without waypoints, reaches the end); 1 names each vehicle that
    timed out, stalled or failed; 2 bad input; 130/143 on a signal."""
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.interface.config import load_world
    from robosalmon_ros.missions.world import run_world_mission

    try:
        world = load_world(path, model_file_arg(args.model))
    except RoboSalmonError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.hil or args.realtime:
        print('robosalmon mission: several vehicles run in lock-step on the simulator '
              '(not with --hil or --realtime)', file=sys.stderr)
        return EXIT_BAD_INPUT
    live_port = live_view_port(args)  # (free: mission_args_problem checked it)
    out = Path(args.out) if args.out else default_run_dir('mission')
    problem = out_dir_problem(out, overwrite=args.overwrite, outputs=world_outputs(world.names))
    if problem:
        print(f'robosalmon mission: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = Progress(f'{path.stem} ({len(world.vehicles)} fish)')
    wall = time.monotonic()
    try:
        outcome = run_world_mission(world, out, domain_id=args.domain_id, progress=progress,
                                    stop=stop, live_view_port=live_port,
                                    single_process=args.single_process)
    except OSError as exc:
        progress.close()
        print(f'robosalmon mission: cannot write to {exc.filename or out}: '
              f'{exc.strerror or exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    progress.close()
    wall = time.monotonic() - wall
    if all(len(r.log) == 0 for r in outcome.results):
        return no_run_exit(stop, outcome.failure)
    try:
        summaries = write_world_outputs(
            outcome.results, world.names, out, f'{path.stem} (ROS graph)',
            {'scenario_file': str(path), 'model_file': args.model, 'wall_time_s': wall,
             'graph': 'world_single_process' if args.single_process else 'world',
             'live_view_port': live_port, 'failure': outcome.failure,
             'node_exit_codes': outcome.exit_codes, 'notes': outcome.notes,
             'interrupted_by': stop.signal_name or None,
             'phase_wall_time_s': {k: round(v, 3) for k, v in outcome.timing_s.items()}},
            args.command_line, ends=outcome.failures, plot=not args.no_plot,
            stopped_by=outcome.stopped_by)
    except OutputError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    for name, summary in zip(world.names, summaries, strict=True):
        print_summary(f'{path.stem}/{name}', summary, wall, out / name)
    for note in outcome.notes:
        print(f'robosalmon mission: note: {note}', file=sys.stderr)
    interrupted = any(r.end_reason == 'interrupted' for r in outcome.results)
    if stop.exit_code is not None and interrupted:
        return stop.exit_code
    if outcome.failure:
        print(f'robosalmon mission: FAILED: {outcome.failure}', file=sys.stderr)
        return EXIT_FAILED
    late = [sc.namespace for sc, r in zip(world.vehicles, outcome.results, strict=True)
            if sc.waypoints and not r.mission_completed]
    if late:
        print(f'robosalmon mission: timed out before the last waypoint: {", ".join(late)}',
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK

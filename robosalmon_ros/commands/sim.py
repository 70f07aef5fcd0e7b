"""``robosalmon sim FILE [--out DIR]``: a scenario on the pure core."""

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
    model_file_arg,
    out_dir_problem,
    print_summary,
    world_outputs,
    write_run_outputs,
    write_world_outputs,
)
from robosalmon_ros.interface.config import is_world
from robosalmon_ros.runtime.signals import StopFlag


def cmd_sim(args: argparse.Namespace) -> int:
    """robosalmon sim FILE [--out DIR] [--overwrite] [--no-plot]: exit 0, or 1 (run failed),
    2 (bad input), 130/143 (SIGINT/SIGTERM: the ticks run so far are written)."""
    stop = StopFlag()
    stop.install()
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.interface.config import load_scenario

    path = Path(args.file)
    if is_world(path):
        return sim_world(args, path, stop)
    try:
        scenario = load_scenario(path, model_file_arg(args.model))
    except RoboSalmonError as exc:
        print(f'robosalmon sim: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else default_run_dir('sim')
    problem = out_dir_problem(out, overwrite=args.overwrite)
    if problem:
        print(f'robosalmon sim: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = Progress(path.stem)
    wall = time.monotonic()
    try:
        result = run_scenario(scenario, progress=progress, should_stop=lambda: stop.stop)
    except RoboSalmonError as exc:
        progress.close()
        print(f'robosalmon sim: run failed: {exc}', file=sys.stderr)
        return EXIT_FAILED
    progress.close()
    wall = time.monotonic() - wall
    try:
        summary = write_run_outputs(
            result, out, f'{path.stem} ({scenario.controller.controller})',
            {'scenario_file': str(path), 'model_file': args.model, 'wall_time_s': wall,
             'interrupted_by': stop.signal_name or None}, args.command_line,
            plot=not args.no_plot)
    except OutputError as exc:
        print(f'robosalmon sim: {exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    print_summary(path.stem, summary, wall, out)
    if stop.exit_code is not None and result.end_reason == 'interrupted':
        print(f'robosalmon sim: interrupted by {stop.signal_name} at t = '
              f'{result.log[-1, 0]:.2f} s; the outputs hold the ticks run', file=sys.stderr)
        return stop.exit_code
    return EXIT_OK


def sim_world(args: argparse.Namespace, path: Path, stop: StopFlag) -> int:
    """Several fish (``vehicles:``): each vehicle's merged scenario on the pure core, one
    after the other (the vehicles do not touch, and the current is one field of seed and
    tick), into ``DIR/<name>/``, with the combined plot and world.json."""
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.core.runner import RunResult, run_scenario
    from robosalmon_ros.interface.config import load_world

    try:
        world = load_world(path, model_file_arg(args.model))
    except RoboSalmonError as exc:
        print(f'robosalmon sim: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else default_run_dir('sim')
    problem = out_dir_problem(out, overwrite=args.overwrite, outputs=world_outputs(world.names))
    if problem:
        print(f'robosalmon sim: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    wall = time.monotonic()
    results: list[RunResult] = []
    walls: list[float] = []
    for name, scenario in zip(world.names, world.vehicles, strict=True):
        if stop.stop:
            break
        progress = Progress(f'{path.stem}/{name}')
        began = time.monotonic()
        try:
            results.append(run_scenario(scenario, progress=progress,
                                        should_stop=lambda: stop.stop))
        except RoboSalmonError as exc:
            progress.close()
            print(f'robosalmon sim: {scenario.namespace}: run failed: {exc}', file=sys.stderr)
            return EXIT_FAILED
        progress.close()
        walls.append(time.monotonic() - began)
    wall = time.monotonic() - wall
    names = world.names[:len(results)]
    if not results:  # a signal before the first vehicle ran
        return stop.exit_code or EXIT_FAILED
    try:
        summaries = write_world_outputs(
            results, names, out, path.stem,
            {'scenario_file': str(path), 'model_file': args.model, 'wall_time_s': wall,
             'interrupted_by': stop.signal_name or None}, args.command_line,
            plot=not args.no_plot)
    except OutputError as exc:
        print(f'robosalmon sim: {exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    for name, summary, own_wall in zip(names, summaries, walls, strict=True):
        print_summary(f'{path.stem}/{name}', summary, own_wall, out / name)
    if stop.exit_code is not None:
        print(f'robosalmon sim: interrupted by {stop.signal_name}; the outputs hold the '
              'ticks run', file=sys.stderr)
        return stop.exit_code
    return EXIT_OK

"""``robosalmon fit BAG... [--params KEYS] [--segments auto|FILE] [--namespace NS] [--model FILE]
[--out DIR] [--overwrite] [--no-plot]``: fit model parameters to recorded runs; writes
DIR/fit.yaml (a model file) and DIR/report.html (with --no-plot, its tables alone).

Exit codes: 0 fitted; 1 no usable segment (or the fit failed); 2 bad input (a bag without the
needed topics, an unknown key, a malformed segments file, a non-empty --out); 130/143 on
SIGINT/SIGTERM before the outputs are in place (nothing is written: a fit cut short is no
estimate; a signal after that changes nothing).
"""

import argparse
import contextlib
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    default_run_dir,
    model_file_arg,
    out_dir_problem,
)
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.runtime.signals import StopFlag, process_stat

if TYPE_CHECKING:
    from robosalmon_ros.core.scenario import Scenario
    from robosalmon_ros.fit.estimate import FitParameter
    from robosalmon_ros.fit.recording import Recording

class FitInterruptedError(RoboSalmonError):
    """A stop signal came during the fit."""


def _say(text: str) -> None:
    print(f'robosalmon fit: {text}', file=sys.stderr)


def _write_atomically(path: Path, write: Callable[[Path], None]) -> Path:
    """Write ``path`` through a temporary file beside it; returns the temporary file (renamed
    into place by the caller once every output is written)."""
    partial = path.with_name(f'.{path.name}.{os.getpid()}.partial')
    write(partial)
    return partial


def remove_dead_partials(out: Path) -> list[Path]:
    """The temporary outputs (``.NAME.PID.partial``) of fits that died (SIGKILL) before
    renaming them, removed from ``out``; a live process's are left alone."""
    removed = []
    with contextlib.suppress(OSError):
        for path in out.glob('.*.partial'):
            pid = path.name.rsplit('.', 2)[-2]
            if pid.isdigit() and int(pid) != os.getpid() and process_stat(int(pid)) is None:
                with contextlib.suppress(OSError):
                    path.unlink()
                    removed.append(path)
    return removed


def cmd_fit(args: argparse.Namespace) -> int:
    """robosalmon fit: see the module docstring."""
    stop = StopFlag()
    stop.install()
    code = _fit(args, stop)
    if code == EXIT_OK:  # the outputs are in place: a signal after that changes nothing
        return code
    # a stop signal wins over whatever else the fit got to (it wrote nothing)
    return stop.exit_code if stop.exit_code is not None else code


def _fit(args: argparse.Namespace, stop: StopFlag) -> int:
    from robosalmon_ros.core.errors import ScenarioError
    from robosalmon_ros.core.scenario import Scenario
    from robosalmon_ros.fit.estimate import fit_parameters
    from robosalmon_ros.fit.recording import FitInputError, bag_path, load_recording
    from robosalmon_ros.interface.config import load_scenario

    keys = [k.strip() for k in args.params.split(',') if k.strip()]
    bad_path = next((name for name, value in (('--out', args.out),
                                              ('--segments', args.segments))
                     if value is not None and not value.strip()), None)
    if bad_path:
        _say(f'{bad_path}: an empty path names nothing')
        return EXIT_BAD_INPUT
    if not args.bags or any(not b.strip() for b in args.bags):
        _say('name one or more bags (an empty path names none)')
        return EXIT_BAD_INPUT
    # (a run folder and its bag folder are one bag)
    resolved_bags = [str(bag_path(Path(b)).resolve()) for b in args.bags]
    twice = next((b for i, b in enumerate(args.bags) if resolved_bags[i] in resolved_bags[:i]),
                 None)
    if twice is not None:
        _say(f'{twice} is given twice: its data would count twice')
        return EXIT_BAD_INPUT
    namespace = args.namespace
    if namespace is not None:
        namespace = '/' + namespace.strip('/')
        if namespace == '/':
            _say("--namespace: an empty namespace names none (leave it out for the bag's own)")
            return EXIT_BAD_INPUT
    try:
        base: Scenario = load_scenario(None, model_file_arg(args.model))
    except ScenarioError as exc:
        _say(str(exc))
        return EXIT_BAD_INPUT
    try:
        params = fit_parameters(keys, base.resolved)
        recordings = []
        for bag in args.bags:
            if stop.stop:
                return EXIT_FAILED
            recordings.append(load_recording(Path(bag), namespace))
    except FitInputError as exc:
        _say(str(exc))
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else default_run_dir('fit')
    existed = out.exists()
    # nothing is removed now: the outputs are replaced only once the new ones are written
    problem_text = out_dir_problem(out, overwrite=args.overwrite, outputs=())
    if problem_text:
        _say(problem_text)
        return EXIT_BAD_INPUT
    try:
        return _fit_into(out, args, stop, base, params, recordings, namespace)
    finally:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a fit that wrote nothing leaves no folder


def _fit_into(out: Path, args: argparse.Namespace, stop: StopFlag, base: 'Scenario',
              params: 'list[FitParameter]', recordings: 'list[Recording]',
              namespace: str | None) -> int:
    from robosalmon_ros.bag.run_output import provenance
    from robosalmon_ros.core.errors import ScenarioError
    from robosalmon_ros.fit.estimate import FitProblem, diverging_segments, fit, prepare_segments
    from robosalmon_ros.fit.recording import FitInputError
    from robosalmon_ros.fit.report import fit_document, write_fit_yaml, write_report_html
    from robosalmon_ros.fit.segments import auto_segments, file_segments
    from robosalmon_ros.interface.config import load_model_overlay

    problems: list[str] = []
    for rec in recordings:
        for line in rec.problems:
            problems.append(f'{rec.path}: {line}')
            _say(f'{rec.path}: damage, read around: {line}')
    limit = base.vehicle.max_servo_angle_rad
    try:
        if args.segments == 'auto':
            segments = [s for i, rec in enumerate(recordings)
                        for s in auto_segments(rec, i, limit)]
        else:
            segments = file_segments(Path(args.segments), recordings, limit)
    except FitInputError as exc:
        _say(str(exc))
        return EXIT_BAD_INPUT
    if any(p.section == 'servo' for p in params):
        no_setpoint = [rec.name for rec in recordings
                       if not np.isfinite(rec.column('servo_cmd_rad')).any()]
        if no_setpoint:
            _say(f'fitting the servo needs its setpoint (tail/servo_setpoint or tail/state); '
                 f'{", ".join(no_setpoint)} has none')
            return EXIT_BAD_INPUT
    problem = FitProblem(prepare_segments(recordings, [s for s in segments if s.used]),
                         params, base.resolved, base.thrust_model, base.dt_s)
    segments = diverging_segments(problem, segments)
    for i, seg in enumerate(segments):
        if not seg.used:
            _say(f'segment {i} ({recordings[seg.bag].name}, {seg.kind}, {seg.t_start_s:.1f}-'
                 f'{seg.t_end_s:.1f} s) skipped: {seg.reason}')
    used = [s for s in segments if s.used]
    if not used:
        _say(f'no usable segment in {len(segments)} found: nothing to fit')
        return EXIT_FAILED

    def check_stop() -> None:
        if stop.stop:
            raise FitInterruptedError

    problem.before_evaluation = check_stop
    started = time.monotonic()
    try:
        result = fit(problem, log=_say)
    except FitInterruptedError:
        _say(f'interrupted by {stop.signal_name}: nothing written')
        return EXIT_FAILED
    except (ValueError, ScenarioError) as exc:
        _say(f'the fit failed: {exc}')
        return EXIT_FAILED
    wall = time.monotonic() - started
    prov = provenance({'model': base.resolved['model'], 'servo': base.resolved['servo']},
                      args.command_line,
                      {'wall_time_s': wall, 'namespace': namespace, 'model_file': args.model,
                       'segments_file': None if args.segments == 'auto' else args.segments})
    start = load_model_overlay(Path(args.model)) if args.model else None
    document = fit_document(result, recordings, segments, prov,
                            (problem.servo_delay_s, problem.servo_offset_rad)
                            if problem.fits_servo else None, start)
    remove_dead_partials(out)
    partials: list[tuple[Path, Path]] = []
    try:
        for name, write in (
                ('fit.yaml', lambda path: write_fit_yaml(path, document)),
                ('report.html', lambda path: write_report_html(
                    path, document, result, recordings, segments, problems,
                    plots=not args.no_plot))):
            if stop.stop:
                break
            partials.append((_write_atomically(out / name, write), out / name))
        if stop.stop:
            _say(f'interrupted by {stop.signal_name}: nothing written')
            return EXIT_FAILED
        for partial, target in partials:
            os.replace(partial, target)
        partials = []
    except OSError as exc:
        _say(f'cannot write the outputs ({exc.filename or out}): {exc.strerror or exc}')
        return EXIT_FAILED
    finally:
        for partial, _ in partials:
            with contextlib.suppress(OSError):
                partial.unlink()
    print(f'fit: {len(used)} of {len(segments)} segments, {result.evaluations} evaluations, '
          f'{wall:.1f} s')
    for p in result.parameters:
        if p.identifiable:
            low, high = p.ci95
            print(f'  {p.key:18s} {p.value:10.5g}  95 % [{low:.5g}, {high:.5g}]  '
                  f'(from {p.initial:g}){"  " + p.note if p.note else ""}')
        else:
            print(f'  {p.key:18s} unidentifiable: {p.reason}')
    for name, value in result.rms_fitted.items():
        print(f'  rms {name:14s} {value:8.4g} (was {result.rms_initial.get(name, 0.0):.4g})')
    if problem.fits_servo:
        print(f'  servo delay        {1000 * problem.servo_delay_s:.0f} ms (setpoint to '
              "measured angle, besides the servo's own lag), pot offset "
              f'{math.degrees(problem.servo_offset_rad):+.2f} deg')
    if not result.converged:
        _say(f'the optimizer stopped before converging ({result.message}): the estimates are '
             'where it stopped')
    if not any(p.identifiable for p in result.parameters):
        _say("no parameter is identifiable from these segments: fit.yaml's model: is empty")
    print(f'  outputs in {out}')
    return EXIT_OK

"""``robosalmon study FILE [--out DIR] [--workers N] [--scheduler ADDRESS [--scheduler-wait S]]
[--resume]``."""

import argparse
import sys
import time
from pathlib import Path

from robosalmon_ros.commands.common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, out_dir_problem
from robosalmon_ros.runtime.signals import StopFlag


def cmd_study(args: argparse.Namespace) -> int:
    """Exit 0 (every case ran; a case's own error is in its row), 1 (the study could not run:
    a cluster that cannot be reached, a full disk), 2 (bad input: a study key or value, a
    non-empty --out without --resume or --overwrite), 130/143 (SIGINT/SIGTERM: every finished
    case is in results.csv; --resume goes on)."""
    stop = StopFlag()
    stop.install()
    from robosalmon_ros.core.errors import ScenarioError
    from robosalmon_ros.study.run import StudyError, StudyInputError, default_workers, run
    from robosalmon_ros.study.spec import StudyStoppedError, load_study

    try:
        spec = load_study(Path(args.file), should_stop=lambda: stop.stop)
    except ScenarioError as exc:
        print(f'robosalmon study: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except StudyStoppedError:
        print(f'robosalmon study: interrupted by {stop.signal_name or "SIGINT"} while its grid '
              'was checked: no case ran', file=sys.stderr)
        return stop.exit_code or 130
    out = Path(args.out) if args.out else Path('runs') / (
        f'study-{spec.name}-{time.strftime("%Y%m%d-%H%M%S")}')
    if args.resume:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f'robosalmon study: cannot use {out}: {exc.strerror or exc}', file=sys.stderr)
            return EXIT_BAD_INPUT
    else:
        # with --overwrite, run() removes the earlier outputs once the executor is up (a refused
        # or unreachable scheduler leaves them in place); here the folder is only created
        problem = out_dir_problem(out, overwrite=args.overwrite, outputs=())
        if problem:
            print(f'robosalmon study: {problem.replace("--overwrite", "--resume or --overwrite")}',
                  file=sys.stderr)
            return EXIT_BAD_INPUT
    if args.workers is not None and args.workers > default_workers():
        print(f'robosalmon study: note: {args.workers} workers on {default_workers()} cores: '
              'they share the cores', file=sys.stderr)
    if args.scheduler is not None:
        from robosalmon_ros.study.executors import quiet_dask_logging

        quiet_dask_logging()
    started = time.monotonic()
    waits = {} if args.scheduler_wait is None else {'scheduler_wait_s': args.scheduler_wait}
    try:
        frame = run(spec, out, workers=args.workers, scheduler=args.scheduler,
                    resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress,
                    should_stop=lambda: stop.stop, **waits)
    except StudyError as exc:
        print(f'robosalmon study: {exc}', file=sys.stderr)
        if stop.exit_code:  # a signal while it waited for the scheduler's workers
            return stop.exit_code
        return EXIT_BAD_INPUT if isinstance(exc, StudyInputError) else EXIT_FAILED
    except OSError as exc:
        print(f'robosalmon study: cannot write the outputs ({exc.filename or out}): '
              f'{exc.strerror or exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    wall = time.monotonic() - started
    counts = frame['status'].value_counts().to_dict()
    done = ', '.join(f'{n} {s}' for s, n in sorted(counts.items()))
    print(f'{spec.name}: {len(frame)} cases ({done}); ran {frame.attrs["ran"]}, '
          f'{frame.attrs["skipped"]} from an earlier run, in {wall:.1f} s')
    for row in [] if frame.attrs['interrupted'] else frame.attrs['thresholds']:
        print('  threshold ' + ', '.join(f'{k} {v}' for k, v in row.items()))
    print(f'  outputs in {out}')
    if frame.attrs['interrupted']:
        print(f'robosalmon study: interrupted by {stop.signal_name or "SIGINT"}: the finished '
              f'cases are in {out / "results.csv"}; --resume goes on', file=sys.stderr)
        return stop.exit_code or 130
    return EXIT_OK

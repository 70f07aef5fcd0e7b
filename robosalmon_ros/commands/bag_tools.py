"""``robosalmon record``, ``replay``, ``recover``, ``report`` and ``replay-check``."""

import argparse
import json
import os
import sys
from pathlib import Path

from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    REPLAY_CHECK_OUTPUTS,
    REPORT_OUTPUTS,
    default_run_dir,
    out_dir_problem,
    print_values,
)
from robosalmon_ros.interface.parameters import yaml_quoted, yaml_string_list


def _node_command(name: str, params: list[str], domain_id: int | None) -> int:
    """Run a node executable in the foreground; SIGINT/SIGTERM go on to it (it finalizes and
    exits) and its exit code is returned. It dies with this command: a SIGKILL to
    ``record`` or ``replay`` leaves no recorder or replayer running."""
    import signal
    import subprocess

    from robosalmon_ros.runtime.supervisor import (
        dies_with_this_process,
        executable,
        hold_to_loopback,
    )

    env = dies_with_this_process(dict(os.environ))
    hold_to_loopback(env)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    args = ['--ros-args']
    for p in params:
        args += ['-p', p]
    proc = subprocess.Popen([*executable(name), *args], env=env)

    def forward(signum: int, _frame: object) -> None:
        # a signal to this process alone (kill, a supervisor) reaches the node too
        if proc.poll() is None:
            proc.send_signal(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    return proc.wait()


def cmd_record(args: argparse.Namespace) -> int:
    """robosalmon record [--out DIR] [--topics T ...] [--use-sim-time] [--domain-id N]."""
    out = Path(args.out) if args.out else default_run_dir('record') / 'bag'
    params = [f'output:={yaml_quoted(str(out))}']
    if args.topics:
        params.append(f'topics:={yaml_string_list(args.topics)}')
    if args.use_sim_time:
        params.append('use_sim_time:=true')
    if args.namespace:
        params.append(f'namespaces:={yaml_string_list([args.namespace])}')
    print(f'recording to {out} (Ctrl-C stops and finalizes the bag)', file=sys.stderr)
    code = _node_command('mcap_recorder', params, args.domain_id)
    return EXIT_BAD_INPUT if code == 2 else code


def cmd_replay(args: argparse.Namespace) -> int:
    """robosalmon replay BAG [--rate R] [--start-offset S] [--topics ...] [--clock] [--loop]."""
    if not Path(args.bag).exists():
        print(f'robosalmon replay: no bag at {args.bag}', file=sys.stderr)
        return EXIT_BAD_INPUT
    params = [f'bag:={yaml_quoted(str(Path(args.bag).resolve()))}', f'rate:={float(args.rate)}',
              f'start_offset_s:={float(args.start_offset)}',
              f'clock:={str(args.clock).lower()}', f'loop:={str(args.loop).lower()}',
              f'wait_for_subscribers_s:={float(args.wait)}']
    if args.topics:
        params.append(f'topics:={yaml_string_list(args.topics)}')
    if args.remap:
        params.append(f'remap:={yaml_string_list(args.remap)}')
    if args.namespace:
        params.append(f'namespaces:={yaml_string_list([args.namespace])}')
    return _node_command('mcap_replayer', params, args.domain_id)


def cmd_recover(args: argparse.Namespace) -> int:
    """robosalmon recover BAG [--out DIR]: a finalized, indexed copy of a killed bag."""
    from robosalmon_ros.bag.recover import default_destination, recover
    from robosalmon_ros.bag.writer import BagError

    source = Path(args.bag)
    out = Path(args.out) if args.out else default_destination(source)
    try:
        done = recover(source, out)
    except BagError as exc:
        print(f'robosalmon recover: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for problem in done.problems:
        print(f'  {problem}', file=sys.stderr)
    print(f'recovered {done.messages} messages on {done.topics} topics into {done.directory}')
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    """robosalmon report BAG [--out DIR]: plots, summary.json, trajectory.csv, report.html."""
    from robosalmon_ros.bag.report import ReportError, write_report
    from robosalmon_ros.bag.writer import BagError

    source = Path(args.bag)
    out = Path(args.out) if args.out else source.parent / f'{source.stem}_report'
    problem = out_dir_problem(out, args.overwrite, REPORT_OUTPUTS)
    if problem:
        print(f'robosalmon report: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        report = write_report(source, out, args.command_line, args.namespace)
    except ReportError as exc:  # the bag was fine; its report did not fit (README Exit codes)
        print(f'robosalmon report: {exc}', file=sys.stderr)
        return EXIT_FAILED
    except BagError as exc:
        print(f'robosalmon report: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for problem in report.problems:
        print(f'  {problem}', file=sys.stderr)
    vehicle = f' ({report.namespace})' if report.namespace else ''
    print(f'{source}{vehicle}: {report.rows} rows, plots: {", ".join(report.plots) or "none"}')
    print_values(report.summary, (
        'mission_completed', 'mission_time_s', 'waypoints_reached', 'cross_track_mean_m',
        'cross_track_max_m', 'mean_surge_m_s', 'servo_energy_j'))
    print(f'  report in {out / "report.html"}')
    return EXIT_OK


def cmd_replay_check(args: argparse.Namespace) -> int:
    """robosalmon replay-check BAG: guidance and controller against the replayed bag."""

    from robosalmon_ros.bag.writer import BagError
    from robosalmon_ros.commands.replay_check import run_replay_check
    from robosalmon_ros.interface.config import config_dir

    source = Path(args.bag)
    params = Path(args.params) if args.params else source.resolve().parent / 'node_params.yaml'
    if not params.is_file():
        params = config_dir() / 'sim.yaml'
    out = Path(args.out) if args.out else source.parent / f'{source.stem}_replay_check'
    problem = out_dir_problem(out, args.overwrite, REPLAY_CHECK_OUTPUTS)
    if problem:
        print(f'robosalmon replay-check: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        result = run_replay_check(source, params, out, args.rate, args.domain_id,
                                  namespace=args.namespace)
    except BagError as exc:
        print(f'robosalmon replay-check: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    document = {'bag': str(source), 'params_file': str(result.params_file or params),
                'vehicle': result.vehicle, 'passed': result.passed,
                'failure': result.failure, 'tolerance': result.tolerance,
                'bag_problems': result.bag_problems,
                'topics': {t.topic: t.as_dict() for t in result.topics}}
    try:
        (out / 'replay_check.json').write_text(json.dumps(document, indent=2) + '\n')
    except OSError as exc:  # a full disk
        print(f'robosalmon replay-check: cannot write {out / "replay_check.json"}: '
              f'{exc.strerror or exc}', file=sys.stderr)
        return EXIT_FAILED
    print(f'replay check of {source} (node parameters {result.params_file or params}):')
    for t in result.topics:
        miss = '' if t.first_miss_s is None else f'  first miss at t = {t.first_miss_s:.2f} s'
        print(f'  {t.topic:28s} recorded {t.recorded:6d}  replayed {t.replayed:6d}  '
              f'matched {t.matched:6d}  max |diff| {t.max_abs_diff:.3g}{miss}')
    for problem in result.bag_problems:
        print(f'robosalmon replay-check: note: the bag is damaged: {problem}', file=sys.stderr)
    if result.failure:
        print(f'robosalmon replay-check: FAILED: {result.failure}', file=sys.stderr)
    damaged = (f' (the bag is damaged: {len(result.bag_problems)} problem(s) noted above; '
               'what the damage took is missing from both)') if result.bag_problems else ''
    print('PASS' + damaged if result.passed else
          'FAIL: the replayed outputs differ from the recording' + damaged)
    return EXIT_OK if result.passed else EXIT_FAILED

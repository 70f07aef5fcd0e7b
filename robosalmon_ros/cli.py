"""The ``robosalmon`` command (architecture.md §6).

Exit codes: 0 success (run reached its end); 1 a run failed; 2 bad input (file, key or value).
"""

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robosalmon_ros.core.runner import RunResult

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


def default_run_dir(kind: str) -> Path:
    """A new folder under runs/ named by time and process id."""
    stamp = time.strftime('%Y%m%d-%H%M%S')
    return Path('runs') / f'{kind}-{stamp}-{os.getpid()}'


class Progress:
    """Progress on stderr: a rewritten line on a terminal, a line per quarter otherwise."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.tty = sys.stderr.isatty()
        self.next_fraction = 0.25
        self.started = time.monotonic()

    def __call__(self, t_s: float, duration_s: float, active: int, n_waypoints: int) -> None:
        wp = f'  waypoint {min(active + 1, n_waypoints)} of {n_waypoints}' if n_waypoints else ''
        line = f'{self.label}: sim t = {t_s:7.1f} / {duration_s:.1f} s{wp}'
        if self.tty:
            sys.stderr.write('\r' + line)
            sys.stderr.flush()
        elif duration_s > 0 and t_s / duration_s >= self.next_fraction:
            self.next_fraction += 0.25
            sys.stderr.write(line + '\n')

    def close(self) -> None:
        if self.tty:
            sys.stderr.write('\n')


def cmd_sim(args: argparse.Namespace) -> int:
    """robosalmon sim FILE [--out DIR]."""
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.interface.config import load_scenario

    path = Path(args.file)
    try:
        scenario = load_scenario(path)
    except RoboSalmonError as exc:
        print(f'robosalmon sim: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else default_run_dir('sim')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f'robosalmon sim: cannot create {out}: {exc.strerror}', file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = Progress(path.stem)
    wall = time.monotonic()
    try:
        result = run_scenario(scenario, progress=progress)
    except RoboSalmonError as exc:
        progress.close()
        print(f'robosalmon sim: run failed: {exc}', file=sys.stderr)
        return EXIT_FAILED
    progress.close()
    wall = time.monotonic() - wall
    summary = write_run_outputs(
        result, out, f'{path.stem} ({scenario.controller.controller})',
        {'scenario_file': str(path), 'wall_time_s': wall}, args.command_line)
    print_summary(path.stem, summary, wall, out)
    return EXIT_OK


def write_run_outputs(result: 'RunResult', out: Path, title: str, extra: dict[str, object],
                      command_line: list[str]) -> dict[str, object]:
    """trajectory.csv, summary.json (with provenance) and plot.png of a run."""
    from robosalmon_ros.bag.run_output import provenance, write_csv, write_plot, write_summary
    from robosalmon_ros.core.metrics import summarize
    from robosalmon_ros.interface.config import load_identified

    scenario = result.scenario
    summary = summarize(result)
    identified = load_identified()
    prov = provenance(scenario.resolved, command_line, {
        'identified_model': {
            'nomoto_k': identified.nomoto_k, 'nomoto_t_s': identified.nomoto_t,
            'a_matrix': [list(r) for r in identified.a_matrix],
            'b_vector': list(identified.b_vector),
        },
        'smc_design': {
            'k': list(scenario.controller.smc.k), 'h': list(scenario.controller.smc.h),
            'hb': scenario.controller.smc.hb,
        },
        **extra,
    })
    write_csv(out / 'trajectory.csv', result.output_rows)
    write_summary(out / 'summary.json', summary, prov)
    write_plot(out / 'plot.png', result, title)
    return summary


def print_summary(label: str, summary: dict[str, object], wall: float, out: Path) -> None:
    sim_t = float(summary['end_time_s'])  # type: ignore[arg-type]
    print(f'{label}: {summary["end_reason"]} at t = {sim_t:.2f} s '
          f'({sim_t / max(wall, 1e-9):.0f}x real time)')
    print_values(summary, (
        'mean_surge_m_s', 'strouhal', 'turning_diameter_m', 'overshoot_deg', 'settling_time_s',
        'mission_completed', 'mission_time_s', 'waypoints_reached', 'cross_track_mean_m',
        'cross_track_max_m', 'servo_energy_j'))
    print(f'  outputs in {out}')


def print_values(summary: dict[str, object], keys: tuple[str, ...]) -> None:
    """One line per summary value; a missing, null or NaN value (not applicable or not
    measured) is left out."""
    for key in keys:
        value = summary.get(key)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            continue
        text = f'{value:.4g}' if isinstance(value, float) else str(value)
        print(f'  {key:20s} {text}')


def cmd_mission(args: argparse.Namespace) -> int:
    """robosalmon mission [FILE] [--out DIR] [--single-process] [--domain-id N]."""
    from robosalmon_ros.commands.mission import run_mission
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.interface.config import config_dir, load_scenario

    path = Path(args.file) if args.file else config_dir() / 'scenarios' / 'square_mission.yaml'
    try:
        scenario = load_scenario(path)
    except RoboSalmonError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        print('robosalmon mission: --domain-id must lie in 0..101', file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else default_run_dir('mission')
    progress = Progress(path.stem)
    wall = time.monotonic()
    if args.hil:
        from robosalmon_ros.commands.hil import HilPorts, run_hil_mission

        if not (args.pololu_port and args.pic_port):
            print('robosalmon mission: --hil needs --pololu-port and --pic-port',
                  file=sys.stderr)
            return EXIT_BAD_INPUT
        outcome = run_hil_mission(scenario, out, HilPorts(
            args.pololu_port, args.pic_port, calibration_file=args.calibration_file or ''),
            domain_id=args.domain_id, progress=progress)
    else:
        outcome = run_mission(scenario, out, single_process=args.single_process,
                              domain_id=args.domain_id, progress=progress)
    progress.close()
    wall = time.monotonic() - wall
    if len(outcome.result.log) == 0:
        print(f'robosalmon mission: failed before tick 0: {outcome.failure}', file=sys.stderr)
        return EXIT_FAILED
    summary = write_run_outputs(
        outcome.result, out, f'{path.stem} ({scenario.controller.controller}, ROS graph)',
        {'scenario_file': str(path), 'wall_time_s': wall, 'graph': 'hil' if args.hil else (
             'single_process' if args.single_process else 'processes'), 'failure': outcome.failure,
         'node_exit_codes': outcome.exit_codes, 'notes': outcome.notes,
         'phase_wall_time_s': {k: round(v, 3) for k, v in outcome.timing_s.items()}},
        args.command_line)
    print_summary(path.stem, summary, wall, out)
    for note in outcome.notes:
        print(f'robosalmon mission: note: {note}', file=sys.stderr)
    if outcome.failure:
        print(f'robosalmon mission: FAILED: {outcome.failure}', file=sys.stderr)
        return EXIT_FAILED
    if scenario.waypoints and not outcome.result.mission_completed:
        print('robosalmon mission: timed out before the last waypoint', file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def parse_param_value(text: str) -> object:
    """A parameter value from the shell: YAML scalars and lists (true, 3, 0.5, [-1, -2], pid)."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError):
        return text
    if isinstance(value, list) and all(isinstance(v, int | float) for v in value):
        return [float(v) for v in value]
    return value if value is not None else text


def cmd_param(args: argparse.Namespace) -> int:
    """robosalmon param NODE NAME VALUE: set a parameter through the parameter service."""
    from robosalmon_ros.runtime.param_client import (
        ParamClientError,
        ParamValueError,
        set_remote_parameter,
    )

    try:
        reason = set_remote_parameter(args.node, args.name, parse_param_value(args.value),
                                      timeout_s=args.timeout, domain_id=args.domain_id)
    except ParamValueError as exc:
        print(f'robosalmon param: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except ParamClientError as exc:
        print(f'robosalmon param: {exc}', file=sys.stderr)
        return EXIT_FAILED
    if reason is not None:
        print(f'robosalmon param: rejected: {reason}', file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f'set {args.node} {args.name} = {args.value}')
    return EXIT_OK


def cmd_identify(args: argparse.Namespace) -> int:
    """robosalmon identify [--write]: identify the steering model and design the gains."""
    from robosalmon_ros.core.identify import design_defaults, identify_cruise_model
    from robosalmon_ros.interface.config import config_dir

    model = identify_cruise_model()
    design = design_defaults(model)
    print(f'cruise speed        {model.speed_m_s:.4f} m/s')
    print(f'Nomoto K            {model.nomoto_k:.4f} 1/s')
    print(f'Nomoto T            {model.nomoto_t:.4f} s')
    print('A (x = [v, r, psi])')
    for row in model.a_matrix:
        print('   ' + '  '.join(f'{v:9.4f}' for v in row))
    print('b                   ' + '  '.join(f'{v:.4f}' for v in model.b_vector))
    print(f'PID design          kp = {design.pid.kp:.4f}, ki = {design.pid.ki:.4f}, '
          f'kd = {design.pid.kd:.4f}')
    smc = design.smc
    print(f'SMC design          k = [{smc.k[0]:.4f}, {smc.k[1]:.4f}, 0], '
          f'h = [{smc.h[0]:.4f}, {smc.h[1]:.4f}, 1], h^T b = {smc.hb:.4f}')
    if args.write:
        from robosalmon_ros.commands.identify import write_identified_yaml

        target = Path(args.write) if args.write != '-' else config_dir() / 'identified_model.yaml'
        write_identified_yaml(target, model, design)
        print(f'wrote {target}')
    return EXIT_OK


def _node_command(name: str, params: list[str], domain_id: int | None) -> int:
    """Run a node executable in the foreground; SIGINT/SIGTERM go on to it (it finalizes and
    exits) and its exit code is returned."""
    import signal
    import subprocess

    from robosalmon_ros.runtime.supervisor import executable, hold_to_loopback

    env = dict(os.environ)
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


def _yaml_list(items: Sequence[str]) -> str:
    return '[' + ', '.join("'" + i.replace("'", "''") + "'" for i in items) + ']'


def cmd_record(args: argparse.Namespace) -> int:
    """robosalmon record [--out DIR] [--topics T ...] [--use-sim-time] [--domain-id N]."""
    out = Path(args.out) if args.out else default_run_dir('record') / 'bag'
    params = [f'output:={out}']
    if args.topics:
        params.append(f'topics:={_yaml_list(args.topics)}')
    if args.use_sim_time:
        params.append('use_sim_time:=true')
    print(f'recording to {out} (Ctrl-C stops and finalizes the bag)', file=sys.stderr)
    code = _node_command('mcap_recorder', params, args.domain_id)
    return EXIT_BAD_INPUT if code == 2 else code


def cmd_replay(args: argparse.Namespace) -> int:
    """robosalmon replay BAG [--rate R] [--start-offset S] [--topics ...] [--clock] [--loop]."""
    if not Path(args.bag).exists():
        print(f'robosalmon replay: no bag at {args.bag}', file=sys.stderr)
        return EXIT_BAD_INPUT
    params = [f'bag:={Path(args.bag).resolve()}', f'rate:={float(args.rate)}',
              f'start_offset_s:={float(args.start_offset)}',
              f'clock:={str(args.clock).lower()}', f'loop:={str(args.loop).lower()}',
              f'wait_for_subscribers_s:={float(args.wait)}']
    if args.topics:
        params.append(f'topics:={_yaml_list(args.topics)}')
    if args.remap:
        params.append(f'remap:={_yaml_list(args.remap)}')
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
    from robosalmon_ros.bag.report import write_report
    from robosalmon_ros.bag.writer import BagError

    source = Path(args.bag)
    out = Path(args.out) if args.out else source.parent / f'{source.stem}_report'
    try:
        report = write_report(source, out, args.command_line)
    except BagError as exc:
        print(f'robosalmon report: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for problem in report.problems:
        print(f'  {problem}', file=sys.stderr)
    print(f'{source}: {report.rows} rows, plots: {", ".join(report.plots) or "none"}')
    print_values(report.summary, (
        'mission_completed', 'mission_time_s', 'waypoints_reached', 'cross_track_mean_m',
        'cross_track_max_m', 'mean_surge_m_s', 'servo_energy_j'))
    print(f'  report in {out / "report.html"}')
    return EXIT_OK


def cmd_replay_check(args: argparse.Namespace) -> int:
    """robosalmon replay-check BAG: guidance and controller against the replayed bag."""
    import json

    from robosalmon_ros.bag.writer import BagError
    from robosalmon_ros.commands.replay_check import run_replay_check
    from robosalmon_ros.interface.config import config_dir

    source = Path(args.bag)
    params = Path(args.params) if args.params else source.resolve().parent / 'node_params.yaml'
    if not params.is_file():
        params = config_dir() / 'sim.yaml'
    out = Path(args.out) if args.out else source.parent / f'{source.stem}_replay_check'
    try:
        result = run_replay_check(source, params, out, args.rate, args.domain_id)
    except BagError as exc:
        print(f'robosalmon replay-check: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    document = {'bag': str(source), 'params_file': str(params), 'passed': result.passed,
                'failure': result.failure, 'tolerance': result.tolerance,
                'topics': {t.topic: t.as_dict() for t in result.topics}}
    (out / 'replay_check.json').write_text(json.dumps(document, indent=2) + '\n')
    print(f'replay check of {source} (node parameters {params}):')
    for t in result.topics:
        print(f'  {t.topic:28s} recorded {t.recorded:6d}  replayed {t.replayed:6d}  '
              f'matched {t.matched:6d}  max |diff| {t.max_abs_diff:.3g}')
    if result.failure:
        print(f'robosalmon replay-check: FAILED: {result.failure}', file=sys.stderr)
    print('PASS' if result.passed else 'FAIL: the replayed outputs differ from the recording')
    return EXIT_OK if result.passed else EXIT_FAILED


def cmd_fake_board(args: argparse.Namespace) -> int:
    """robosalmon fake-board [--link-dir DIR]: the board emulator on two pseudo-terminals."""
    import signal
    import threading

    from robosalmon_ros.hardware.fake_board import BoardModel, FakeBoard

    model = BoardModel(telemetry_hz=args.telemetry_hz, heading=args.heading,
                       yaw_deg=args.yaw_deg, yaw_rate_deg_s=args.yaw_rate_deg_s)
    board = FakeBoard(model, Path(args.link_dir) if args.link_dir else None)
    board.start()
    link = Path(args.link_dir) if args.link_dir else None
    print(f'pololu: {link / "pololu" if link else board.pololu_path}')
    print(f'pic: {link / "pic" if link else board.pic_path}', flush=True)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _s, _f: done.set())
    done.wait()
    board.stop()
    print(f'fake-board: {len(board.log.commands)} Pololu commands, '
          f'{board.log.frames_sent} telemetry frames', file=sys.stderr)
    return EXIT_OK


def cmd_calibrate_servo(args: argparse.Namespace) -> int:
    """robosalmon calibrate-servo --pololu-port P --pic-port Q [--out FILE]."""
    from robosalmon_ros.board.servo_calibration import CalibrationError
    from robosalmon_ros.hardware.calibrate import Sweep, run_calibration, write_calibration
    from robosalmon_ros.interface.config import config_dir, load_calibration

    try:
        adc_per_rad = args.adc_per_rad or load_calibration().adc_per_rad
        sweep = Sweep(args.from_us, args.to_us, args.step_us, args.dwell_s, args.margin_us)
    except CalibrationError as exc:
        print(f'robosalmon calibrate-servo: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT

    def progress(pulse: float, adc: float) -> None:
        print(f'  {pulse:7.1f} us -> {adc:7.1f} counts', file=sys.stderr)

    try:
        run = run_calibration(args.pololu_port, args.pic_port, adc_per_rad, args.servo_channel,
                              args.pololu_baud, args.pic_baud, sweep, progress)
    except CalibrationError as exc:
        print(f'robosalmon calibrate-servo: {exc}', file=sys.stderr)
        return EXIT_FAILED
    out = Path(args.out) if args.out else config_dir() / 'servo_calibration.yaml'
    write_calibration(out, run, f'{args.pololu_port}, {args.pic_port}')
    cal = run.calibration
    print(f'neutral {cal.neutral_us:.1f} us, {cal.us_per_rad:.1f} us/rad, limits '
          f'{cal.min_us:.0f}..{cal.max_us:.0f} us, pot {cal.adc_at_neutral:.1f} counts at '
          f'neutral, {cal.adc_per_rad:.1f} counts/rad')
    print(f'wrote {out}')
    return EXIT_OK


def domain_id(text: str) -> int:
    """A ROS domain id from the command line (0..232, what Fast DDS's ports allow)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if not 0 <= value <= 232:
        raise argparse.ArgumentTypeError(f'{value} is outside 0..232')
    return value


def graph_tool(prog: str, call: Callable[[Any], int]) -> int:
    """Run one of commands/graph_tools.py's tools with its errors as one line."""
    from robosalmon_ros.commands import graph_tools

    return graph_tools.run_tool(lambda: call(graph_tools), f'robosalmon {prog}')


def cmd_waypoints(args: argparse.Namespace) -> int:
    """robosalmon waypoints FILE | --point X,Y ...: send a mission and follow its status."""
    from robosalmon_ros.commands import graph_tools as g

    def send() -> int:
        if bool(args.file) == bool(args.point):
            raise g.ToolError('give a FILE or --point X,Y ..., not both or neither',
                              g.EXIT_BAD_INPUT)
        records = (g.waypoints_of_file(Path(args.file)) if args.file
                   else g.parse_points(args.point, args.frame))
        return g.send_waypoints(g.checked_waypoints(records), args.namespace, args.domain_id,
                                args.timeout)

    return g.run_tool(send, 'robosalmon waypoints')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='robosalmon', description='RoboSalmon biomimetic AUV: simulation and tools.'
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    sim = sub.add_parser('sim', help='run a scenario on the pure core (no ROS)')
    sim.add_argument('file', help='scenario YAML (architecture.md §7 schema)')
    sim.add_argument('--out', help='output directory (default: runs/sim-<time>-<pid>)')
    sim.set_defaults(func=cmd_sim)
    mission = sub.add_parser('mission', help='run a mission on the ROS 2 node graph')
    mission.add_argument('file', nargs='?', help='mission YAML (default: the square mission)')
    mission.add_argument('--out', help='output directory (default: runs/mission-<time>-<pid>)')
    mission.add_argument('--single-process', action='store_true',
                         help='compose all nodes in one process and executor')
    mission.add_argument('--domain-id', type=domain_id, help='ROS domain of this run')
    mission.add_argument('--hil', action='store_true',
                         help='hardware in the loop: the real servo through hardware_bridge '
                         '(real time)')
    mission.add_argument('--pololu-port', help="--hil: the Pololu board's serial port")
    mission.add_argument('--pic-port', help="--hil: the PIC's serial port")
    mission.add_argument('--calibration-file', help='--hil: servo_calibration.yaml')
    mission.set_defaults(func=cmd_mission)
    record = sub.add_parser('record', help='record topics to an MCAP bag (mcap_recorder)')
    record.add_argument('--out', help='bag folder to create (default: runs/record-<time>/bag)')
    record.add_argument('--topics', nargs='+', metavar='TOPIC', help='topics (default: all)')
    record.add_argument('--use-sim-time', action='store_true',
                        help='log times from /clock (recording a simulation)')
    record.add_argument('--domain-id', type=domain_id, help='ROS domain')
    record.set_defaults(func=cmd_record)
    replay = sub.add_parser('replay', help='play a bag onto the graph (mcap_replayer)')
    replay.add_argument('bag', help='bag folder or .mcap file')
    replay.add_argument('--rate', type=float, default=1.0, help='rate factor (default 1)')
    replay.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds')
    replay.add_argument('--topics', nargs='+', metavar='TOPIC', help='topics (default: all)')
    replay.add_argument('--remap', nargs='+', metavar='OLD:=NEW', help='rename topics')
    replay.add_argument('--clock', action='store_true', help='publish /clock from the bag')
    replay.add_argument('--loop', action='store_true', help='play again and again')
    replay.add_argument('--wait', type=float, default=10.0, metavar='S',
                        help='longest wait for subscribers (default 10 s)')
    replay.add_argument('--domain-id', type=domain_id, help='ROS domain')
    replay.set_defaults(func=cmd_replay)
    recover_p = sub.add_parser('recover', help='a finalized, indexed copy of a killed bag')
    recover_p.add_argument('bag', help='bag folder or .mcap file')
    recover_p.add_argument('--out', help='new bag folder (default: BAG_recovered)')
    recover_p.set_defaults(func=cmd_recover)
    report = sub.add_parser('report', help='plots, summary, CSV and an HTML page from a bag')
    report.add_argument('bag', help='bag folder or .mcap file')
    report.add_argument('--out', help='output folder (default: BAG_report)')
    report.set_defaults(func=cmd_report)
    check = sub.add_parser('replay-check',
                           help='replay regression: guidance and controller against a bag')
    check.add_argument('bag', help='a mission bag (DIR/bag)')
    check.add_argument('--params', help='node parameters (default: DIR/node_params.yaml)')
    check.add_argument('--rate', type=float, default=5.0, help='replay rate (default 5)')
    check.add_argument('--out', help='output folder (default: BAG_replay_check)')
    check.add_argument('--domain-id', type=domain_id, help='ROS domain')
    check.set_defaults(func=cmd_replay_check)
    fake = sub.add_parser('fake-board', help='the board emulator (Pololu + PIC on two PTYs)')
    fake.add_argument('--link-dir', help='also make DIR/pololu and DIR/pic symlinks')
    fake.add_argument('--telemetry-hz', type=float, default=100.0, help='POT_SAMPLE rate')
    fake.add_argument('--heading', action='store_true', help='send HEADING frames too')
    fake.add_argument('--yaw-deg', type=float, default=30.0, help='emulated heading, NED deg')
    fake.add_argument('--yaw-rate-deg-s', type=float, default=0.0, help='its turn rate')
    fake.set_defaults(func=cmd_fake_board)
    calib = sub.add_parser('calibrate-servo',
                           help='sweep the servo against the pot; write servo_calibration.yaml')
    calib.add_argument('--pololu-port', required=True)
    calib.add_argument('--pic-port', required=True)
    calib.add_argument('--pololu-baud', type=int, default=9600)
    calib.add_argument('--pic-baud', type=int, default=115200)
    calib.add_argument('--servo-channel', type=int, default=0)
    calib.add_argument('--from-us', type=float, default=900.0)
    calib.add_argument('--to-us', type=float, default=2100.0)
    calib.add_argument('--step-us', type=float, default=25.0)
    calib.add_argument('--dwell-s', type=float, default=0.2)
    calib.add_argument('--margin-us', type=float, default=50.0)
    calib.add_argument('--adc-per-rad', type=float,
                       help="the pot's counts per radian (default: the current calibration's)")
    calib.add_argument('--out', help='file to write (default: config/servo_calibration.yaml)')
    calib.set_defaults(func=cmd_calibrate_servo)
    param = sub.add_parser('param', help='set, get or list node parameters (ros2 param)')
    param_sub = param.add_subparsers(dest='param_command', required=True, metavar='ACTION')
    pset = param_sub.add_parser('set', help='set a parameter (also: param NODE NAME VALUE)')
    pset.add_argument('node', help='node name, e.g. /robosalmon/heading_controller')
    pset.add_argument('name', help='parameter name, e.g. controller')
    pset.add_argument('value', help='new value (YAML: smc, 0.5, 1, true, [-1.0, -2.0])')
    pget = param_sub.add_parser('get', help="a parameter's value")
    pget.add_argument('node', help='node name')
    pget.add_argument('name', help='parameter name')
    plist = param_sub.add_parser('list', help='every parameter of a node, with its value')
    plist.add_argument('node', help='node name')
    for action in (pset, pget, plist):
        action.add_argument('--timeout', type=float, default=10.0,
                            help='seconds to find the node')
        action.add_argument('--domain-id', type=domain_id, help='ROS domain')
    pset.set_defaults(func=cmd_param)
    pget.set_defaults(func=lambda a: graph_tool('param', lambda g: g.param_get(
        a.node, a.name, a.domain_id, a.timeout)))
    plist.set_defaults(func=lambda a: graph_tool('param', lambda g: g.param_list(
        a.node, a.domain_id, a.timeout)))
    start = sub.add_parser('start', help='start a waiting plant (calls sim/start)')
    start.add_argument('--namespace', default='/robosalmon', help='the graph (default '
                       '/robosalmon; relative names are made absolute)')
    start.add_argument('--timeout', type=float, default=10.0, help='seconds to find the plant')
    start.add_argument('--domain-id', type=domain_id, help='ROS domain')
    start.set_defaults(func=lambda a: graph_tool('start', lambda g: g.start(
        a.namespace, a.domain_id, a.timeout)))
    wps = sub.add_parser('waypoints', help='send a mission to los_guidance (latched)')
    wps.add_argument('file', nargs='?', help='a mission file (its waypoints:) or a YAML list '
                     'of {north_m, east_m}')
    wps.add_argument('--point', nargs='+', metavar='X,Y', default=[],
                     help='waypoints: north,east (--frame ned) or east,north (enu)')
    wps.add_argument('--frame', choices=('ned', 'enu'), default='ned')
    wps.add_argument('--namespace', default='/robosalmon', help='the graph (default /robosalmon)')
    wps.add_argument('--timeout', type=float, default=10.0,
                     help='seconds to wait for guidance (default 10)')
    wps.add_argument('--domain-id', type=domain_id, help='ROS domain')
    wps.set_defaults(func=cmd_waypoints)
    topic = sub.add_parser('topic', help='list, echo or measure the rate of topics')
    topic_sub = topic.add_subparsers(dest='topic_command', required=True, metavar='ACTION')
    tlist = topic_sub.add_parser('list', help='the topics on the graph, with their types')
    techo = topic_sub.add_parser('echo', help="print a topic's messages")
    techo.add_argument('topic', help='full topic name, e.g. /robosalmon/guidance/status')
    techo.add_argument('--once', action='store_true', help='print one message and exit')
    techo.add_argument('--count', type=int, default=0, help='exit after N messages')
    thz = topic_sub.add_parser('hz', help="a topic's rate (wall clock), once a second")
    thz.add_argument('topic', help='full topic name')
    thz.add_argument('--window', type=float, default=5.0, help='seconds averaged (default 5)')
    for action in (tlist, techo, thz):
        action.add_argument('--wait', type=float, default=2.0,
                            help='seconds of discovery before giving up (default 2)')
        action.add_argument('--domain-id', type=domain_id, help='ROS domain')
    tlist.set_defaults(func=lambda a: graph_tool('topic', lambda g: g.topic_list(
        a.domain_id, a.wait)))
    techo.set_defaults(func=lambda a: graph_tool('topic', lambda g: g.topic_echo(
        a.topic, a.domain_id, 1 if a.once else a.count, a.wait)))
    thz.set_defaults(func=lambda a: graph_tool('topic', lambda g: g.topic_hz(
        a.topic, a.domain_id, a.window, a.wait)))
    ident = sub.add_parser(
        'identify', help='identify Nomoto K, T and the sway-yaw model; design the default gains'
    )
    ident.add_argument(
        '--write', nargs='?', const='-', metavar='FILE',
        help='write the identified model (default: config/identified_model.yaml)',
    )
    ident.set_defaults(func=cmd_identify)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robosalmon`` console script."""
    parser = build_parser()
    words = list(sys.argv[1:] if argv is None else argv)
    # `robosalmon param NODE NAME VALUE` (the first form) is `param set`
    if len(words) >= 2 and words[0] == 'param' and words[1] not in (
            'set', 'get', 'list', '-h', '--help'):
        words.insert(1, 'set')
    args = parser.parse_args(words)
    args.command_line = ['robosalmon', *words]
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())

"""The ``robosalmon`` command (architecture.md §6).

Exit codes: 0 success (run reached its end); 1 a run failed; 2 bad input (file, key or value).
"""

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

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
    from robosalmon_ros.config import load_identified, load_scenario
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.core.metrics import summarize
    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.sim_output import provenance, write_csv, write_plot, write_summary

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
    summary = summarize(result)
    identified = load_identified()
    prov = provenance(scenario.resolved, args.command_line, {
        'scenario_file': str(path),
        'identified_model': {
            'nomoto_k': identified.nomoto_k, 'nomoto_t_s': identified.nomoto_t,
            'a_matrix': [list(r) for r in identified.a_matrix],
            'b_vector': list(identified.b_vector),
        },
        'smc_design': {
            'k': list(scenario.controller.smc.k), 'h': list(scenario.controller.smc.h),
            'hb': scenario.controller.smc.hb,
        },
        'wall_time_s': wall,
    })
    write_csv(out / 'trajectory.csv', result.output_rows)
    write_summary(out / 'summary.json', summary, prov)
    write_plot(out / 'plot.png', result, f'{path.stem} ({scenario.controller.controller})')
    sim_t = summary['end_time_s']
    print(f'{path.stem}: {result.end_reason} at t = {sim_t:.2f} s '
          f'({sim_t / max(wall, 1e-9):.0f}x real time)')
    for key in ('mean_surge_m_s', 'strouhal', 'turning_diameter_m', 'overshoot_deg',
                'settling_time_s', 'mission_completed', 'mission_time_s', 'waypoints_reached',
                'cross_track_mean_m', 'cross_track_max_m', 'servo_energy_j'):
        value = summary[key]
        if value is None:
            continue
        text = f'{value:.4g}' if isinstance(value, float) and math.isfinite(value) else str(value)
        print(f'  {key:20s} {text}')
    print(f'  outputs in {out}')
    return EXIT_OK


def cmd_identify(args: argparse.Namespace) -> int:
    """robosalmon identify [--write]: identify the steering model and design the gains."""
    from robosalmon_ros.config import config_dir
    from robosalmon_ros.core.identify import design_defaults, identify_cruise_model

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
        from robosalmon_ros.core.identify import write_identified_yaml

        target = Path(args.write) if args.write != '-' else config_dir() / 'identified_model.yaml'
        write_identified_yaml(target, model, design)
        print(f'wrote {target}')
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='robosalmon', description='RoboSalmon biomimetic AUV: simulation and tools.'
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    sim = sub.add_parser('sim', help='run a scenario on the pure core (no ROS)')
    sim.add_argument('file', help='scenario YAML (architecture.md §7 schema)')
    sim.add_argument('--out', help='output directory (default: runs/sim-<time>-<pid>)')
    sim.set_defaults(func=cmd_sim)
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
    args = parser.parse_args(words)
    args.command_line = ['robosalmon', *words]
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())

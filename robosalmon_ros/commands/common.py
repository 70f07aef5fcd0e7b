"""What the `robosalmon` subcommands share: exit codes, run folders, progress and the
summary lines.

Exit codes: 0 success (the run reached its end); 1 a run failed; 2 bad input (file, key or
value, a non-empty --out); 128 + N ended by signal N after writing what it had: 130 SIGINT,
143 SIGTERM (runtime/signals.py).
"""

import argparse
import math
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.runtime.signals import StopFlag

if TYPE_CHECKING:
    from robosalmon_ros.core.runner import RunResult


EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


# what a run writes into its --out folder (sim, mission, mission --hil); --overwrite removes
# these and nothing else
RUN_OUTPUTS = ('trajectory.csv', 'summary.json', 'plot.png', 'node_params.yaml', '*.log', 'log',
               'bag')
# several fish: the world's own files beside a folder per vehicle, and what each holds
WORLD_OUTPUTS = ('world.json',)
VEHICLE_OUTPUTS = ('trajectory.csv', 'summary.json', 'plot.png', 'scenario.yaml', '*.log')
REPORT_OUTPUTS = ('*.png', 'summary.json', 'trajectory.csv', 'report.html')
REPLAY_CHECK_OUTPUTS = ('replay_check.json', 'node_params.yaml', '*.log', 'log')


def model_file_arg(value: str | None) -> Path | None:
    """--model FILE as a path (None: not given).

    Raises:
        ScenarioError: an empty path (``--model ''`` named no file; it was silently ignored).
    """
    from robosalmon_ros.core.errors import ScenarioError

    if value is None:
        return None
    if not value.strip():
        raise ScenarioError('', '--model: an empty path names no model file')
    return Path(value)


def out_dir_problem(out: Path, overwrite: bool = False,
                    outputs: Sequence[str] = RUN_OUTPUTS) -> str | None:
    """Creates the output folder; the reason when it cannot be (None when it is ready).

    A folder that holds anything already is refused (an earlier run's outputs and logs would be
    overwritten, or mixed with this run's) unless ``overwrite``: then what matches ``outputs``
    (glob patterns) is removed first, and nothing else is touched.
    """
    try:
        if out.is_dir() and any(out.iterdir()):
            if not overwrite:
                return (f'{out} is not empty (an earlier run?): give --overwrite to replace its '
                        'outputs, or another --out')
            for pattern in outputs:
                for path in out.glob(pattern):
                    if path.is_dir() and not path.is_symlink():
                        shutil.rmtree(path)
                    else:
                        path.unlink()
    except OSError as exc:
        return f'cannot use {out}: {exc.strerror or exc}'
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f'cannot create {out}: {exc.strerror or exc}'
    return None


def default_run_dir(kind: str) -> Path:
    """A new folder under runs/ named by time and process id."""
    stamp = time.strftime('%Y%m%d-%H%M%S')
    return Path('runs') / f'{kind}-{stamp}-{os.getpid()}'


class Progress:
    """Progress on stderr: a rewritten line on a terminal; otherwise a line when the run starts
    (a log shows at once that it runs, not a quarter of the run later) and one per quarter."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.tty = sys.stderr.isatty()
        self.next_fraction = 0.0
        self.started = time.monotonic()

    def __call__(self, t_s: float, duration_s: float, active: int, n_waypoints: int) -> None:
        wp = f'  waypoint {min(active + 1, n_waypoints)} of {n_waypoints}' if n_waypoints else ''
        line = f'{self.label}: sim t = {t_s:7.1f} / {duration_s:.1f} s{wp}'
        if self.tty:
            sys.stderr.write('\r' + line)
            sys.stderr.flush()
        elif duration_s > 0 and t_s / duration_s >= self.next_fraction:
            self.next_fraction = math.floor(t_s / duration_s * 4.0 + 1.0) / 4.0
            sys.stderr.write(line + '\n')

    def close(self) -> None:
        if self.tty:
            sys.stderr.write('\n')


class OutputError(RoboSalmonError):
    """The run's outputs could not be written (a full disk, a folder that went away)."""


def write_run_outputs(result: 'RunResult', out: Path, title: str, extra: dict[str, object],
                      command_line: list[str], plot: bool = True) -> dict[str, object]:
    """trajectory.csv, summary.json (with provenance) and, unless ``plot`` is False,
    plot.png of a run.

    Raises:
        OutputError: a file could not be written (its reason names the file).
    """
    try:
        return _write_run_outputs(result, out, title, extra, command_line, plot)
    except OSError as exc:
        where = exc.filename or out
        raise OutputError(f'cannot write the outputs ({where}): {exc.strerror or exc}') from None


def _write_run_outputs(result: 'RunResult', out: Path, title: str, extra: dict[str, object],
                       command_line: list[str], plot: bool) -> dict[str, object]:
    from robosalmon_ros.bag.run_output import provenance, write_csv, write_summary
    from robosalmon_ros.core.metrics import summarize
    from robosalmon_ros.core.scenario import steering_model
    from robosalmon_ros.interface.config import load_identified

    scenario = result.scenario
    summary = summarize(result)
    # the model the controllers were designed on: the scenario's own, or the shipped one
    identified = steering_model(scenario.resolved['controller']['steering'], load_identified())
    prov = provenance(scenario.resolved, command_line, {
        'identified_model': {
            'nomoto_k': identified.nomoto_k, 'nomoto_t_s': identified.nomoto_t,
            'a_matrix': [list(r) for r in identified.a_matrix],
            'b_vector': list(identified.b_vector), 'e_vector': list(identified.e_vector),
        },
        'smc_design': {
            'k': list(scenario.controller.smc.k), 'h': list(scenario.controller.smc.h),
            'hb': scenario.controller.smc.hb,
        },
        **extra,
    })
    write_csv(out / 'trajectory.csv', result.output_rows)
    write_summary(out / 'summary.json', summary, prov)
    if plot:
        from robosalmon_ros.bag.run_output import write_plot

        write_plot(out / 'plot.png', result, title)
    return summary


def world_outputs(names: Sequence[str]) -> tuple[str, ...]:
    """What a run of several fish writes into its --out folder (``names``: the vehicles'):
    its own files and, in each vehicle's folder, only what a run writes there (a user's file
    in a folder that happens to bear a vehicle's name stays)."""
    return (*RUN_OUTPUTS, *WORLD_OUTPUTS,
            *(f'{name}/{pattern}' for name in names for pattern in VEHICLE_OUTPUTS))


def write_world_outputs(results: Sequence['RunResult'], names: Sequence[str], out: Path,
                        title: str, extra: dict[str, object], command_line: list[str],
                        ends: Sequence[str | None] = (), plot: bool = True,
                        stopped_by: Sequence[Sequence[str]] = ()
                        ) -> list[dict[str, object]]:
    """Each vehicle's outputs in ``out/<name>/`` (trajectory.csv, summary.json, plot.png, and
    scenario.yaml: its merged scenario, which ``robosalmon sim`` runs alone), the combined
    plot.png and world.json (each vehicle's end; ``ends``: a failure per vehicle, or None;
    ``stopped_by``: per vehicle, the vehicles whose failure stopped it).

    Raises:
        OutputError: a file could not be written.
    """
    import json

    from robosalmon_ros.bag.run_output import json_safe, provenance, write_world_plot
    from robosalmon_ros.interface.config import document_yaml

    summaries = []
    vehicles = []
    try:
        for i, (name, result) in enumerate(zip(names, results, strict=True)):
            folder = out / name
            folder.mkdir(parents=True, exist_ok=True)
            failure = ends[i] if i < len(ends) else None
            stoppers = list(stopped_by[i]) if i < len(stopped_by) else []
            summary = _write_run_outputs(
                result, folder, f'{title}: {result.scenario.namespace}',
                {**extra, 'vehicle': result.scenario.namespace, 'failure': failure,
                 'stopped_by': stoppers or None},
                command_line, plot)
            (folder / 'scenario.yaml').write_text(document_yaml(dict(result.scenario.resolved)))
            summaries.append(summary)
            vehicles.append({
                'namespace': result.scenario.namespace, 'folder': name,
                **{key: summary.get(key) for key in (
                    'end_reason', 'end_time_s', 'mission_completed', 'mission_time_s',
                    'waypoints_reached', 'cross_track_mean_m', 'servo_energy_j')},
                'failure': failure, 'stopped_by': stoppers or None})
        if plot:
            write_world_plot(out / 'plot.png', list(zip(names, results, strict=True)), title)
        first = results[0].scenario.resolved
        world = {'vehicles': vehicles, 'provenance': provenance(
            {key: first[key] for key in ('duration_s', 'dt_s', 'tick_hz', 'current')},
            command_line, extra)}
        (out / 'world.json').write_text(json.dumps(json_safe(world), indent=2) + '\n')
    except OSError as exc:
        where = exc.filename or out
        raise OutputError(f'cannot write the outputs ({where}): {exc.strerror or exc}') from None
    return summaries


def print_summary(label: str, summary: dict[str, object], wall: float, out: Path) -> None:
    sim_t = float(summary['end_time_s'])  # type: ignore[arg-type]
    factor = sim_t / max(wall, 1e-9)
    # (two digits below 10: a short or real-time run is 0.16x or 1.0x, not "0x")
    print(f'{label}: {summary["end_reason"]} at t = {sim_t:.2f} s '
          f'({factor:.2g}x real time)' if factor < 10 else
          f'{label}: {summary["end_reason"]} at t = {sim_t:.2f} s ({factor:.0f}x real time)')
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


# ---- the mission commands (one fish, a world) -------------------------------------------
def live_view_port(args: argparse.Namespace) -> int | None:
    """The live view's port of ``mission --foxglove [--foxglove-port N]`` (None: no live
    view)."""
    from robosalmon_ros.interface.graph import DEFAULT_LIVE_VIEW_PORT

    return (args.foxglove_port or DEFAULT_LIVE_VIEW_PORT) if args.foxglove else None


def no_run_exit(stop: StopFlag, failure: str | None) -> int:
    """Say why a mission ended before tick 0 (so with no run to write); its exit code."""
    if stop.exit_code is not None:
        print(f'robosalmon mission: interrupted by {stop.signal_name} before tick 0',
              file=sys.stderr)
        return stop.exit_code
    print(f'robosalmon mission: failed before tick 0: {failure}', file=sys.stderr)
    return EXIT_FAILED

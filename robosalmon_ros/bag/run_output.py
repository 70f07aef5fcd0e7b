"""Writing a run's outputs: trajectory.csv, summary.json (with provenance) and plot.png."""

import json
import math
import platform
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros import __version__
from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.runner import COLUMN, COLUMNS, RunResult

INTEGER_COLUMNS = frozenset({'waypoint_index'})
# a plotted value beyond this (m, deg, s) is off any run's scale: matplotlib overflows or stalls
# on such limits, so it is left out of the plot (and the count said on it)
PLOT_LIMIT = 1e9
ANGLE_WRAPPED_COLUMNS = frozenset({'yaw_rad', 'yaw_ref_rad'})


def format_rows(rows: NDArray[np.float64], columns: Sequence[str] = COLUMNS) -> list[str]:
    """CSV lines (no header): NaN as an empty field, yaw wrapped to (-pi, pi]."""
    lines = []
    wrap = [name in ANGLE_WRAPPED_COLUMNS for name in columns]
    integer = [name in INTEGER_COLUMNS for name in columns]
    for row in rows:
        fields = []
        for j, value in enumerate(row):
            v = float(value)
            if math.isnan(v):
                fields.append('')
            elif integer[j]:
                fields.append(str(int(v)))
            else:
                fields.append(f'{ssa(v) if wrap[j] else v:.12g}')
        lines.append(','.join(fields))
    return lines


def write_csv(path: Path, rows: NDArray[np.float64], columns: Sequence[str] = COLUMNS) -> None:
    """trajectory.csv: a header of column names, then one row per output sample."""
    with path.open('w', encoding='utf-8') as out:
        out.write(','.join(columns) + '\n')
        for line in format_rows(rows, columns):
            out.write(line + '\n')


def git_commit() -> str | None:
    """The commit of the source checkout this package runs from, when it is one."""
    root = Path(__file__).resolve().parents[2]
    if not (root / '.git').exists():
        return None
    try:
        out = subprocess.run(
            ['git', '-C', str(root), 'rev-parse', 'HEAD'], capture_output=True, text=True,
            timeout=5, check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else None


def provenance(
    resolved: Mapping[str, Any], command_line: Sequence[str],
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Package version, git commit, resolved parameters, seeds and the command line."""
    current = resolved.get('current', {})
    block: dict[str, Any] = {
        'package': 'robosalmon_ros',
        'version': __version__,
        'git_commit': git_commit(),
        'command_line': list(command_line),
        'python': platform.python_version(),
        'seeds': {'current': current.get('seed')},
        'parameters': dict(resolved),
    }
    if extra:
        block.update(extra)
    return block


def json_safe(value: Any) -> Any:
    """``value`` for json.dumps: non-finite floats as None, numpy scalars as Python ones,
    mapping keys as strings."""
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def write_summary(path: Path, summary: Mapping[str, Any], prov: Mapping[str, Any]) -> None:
    """summary.json: the metrics plus a ``provenance`` block (non-finite numbers as null)."""
    document = {**summary, 'provenance': prov}
    path.write_text(json.dumps(json_safe(document), indent=2, sort_keys=False) + '\n')


def plottable(values: Any) -> NDArray[np.float64]:
    """The values as floats, NaN where beyond PLOT_LIMIT (or not finite)."""
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        return np.where(np.abs(v) <= PLOT_LIMIT, v, np.nan)


def off_scale(*arrays: Any) -> int:
    """How many finite values of ``arrays`` plottable() leaves out."""
    count = 0
    for values in arrays:
        v = np.asarray(values, dtype=np.float64)
        count += int(np.count_nonzero(np.isfinite(v) & ~(np.abs(v) <= PLOT_LIMIT)))
    return count


def note_off_scale(ax: Any, count: int) -> None:
    if count:
        ax.text(0.01, 0.01, f'{count} values beyond {PLOT_LIMIT:.0e} not drawn', fontsize=7,
                transform=ax.transAxes, color='C3')


def draw_track(ax: Any, east_m: Any, north_m: Any, start_ne: tuple[float, float],
               waypoints_ne: Sequence[tuple[float, float]], radius_m: float | None,
               vehicle: str = '', color: str | None = None) -> None:
    """The track, the legs from ``start_ne`` through the waypoints (north, east), the
    waypoints and, with ``radius_m``, their acceptance circles: one artist each, so many
    waypoints draw as fast as a few (one patch per circle takes minutes for 10^5).
    ``vehicle`` names them in the legend and ``color`` draws them (several fish on one plot)."""
    from matplotlib.collections import EllipseCollection

    prefix = f'{vehicle} ' if vehicle else ''
    mark = color or 'C3'
    ax.plot(plottable(east_m), plottable(north_m), lw=1.0, label=f'{prefix}track', color=color)
    hidden = off_scale(east_m, north_m)
    if waypoints_ne:
        north = np.array([start_ne[0]] + [w[0] for w in waypoints_ne], dtype=np.float64)
        east = np.array([start_ne[1]] + [w[1] for w in waypoints_ne], dtype=np.float64)
        hidden += off_scale(north, east)
        north, east = plottable(north), plottable(east)
        ax.plot(east, north, '--', color=color or 'k', lw=0.8, label=f'{prefix}legs')
        ax.plot(east[1:], north[1:], 'o', color=mark, label=f'{prefix}waypoints')
        shown = np.isfinite(east[1:]) & np.isfinite(north[1:])
        if radius_m is not None and math.isfinite(radius_m) and 0 < radius_m <= PLOT_LIMIT:
            ax.add_collection(EllipseCollection(
                2 * radius_m, 2 * radius_m, 0.0, units='xy',
                offsets=np.column_stack((east[1:][shown], north[1:][shown])),
                offset_transform=ax.transData, facecolors='none', edgecolors=mark,
                linestyles=':'))
    note_off_scale(ax, hidden)
    ax.set_xlabel('east (m)')
    ax.set_ylabel('north (m)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend(loc='best', fontsize=8)
    ax.set_title('trajectory (NED, seen from above)')


def plot_lines(ax: Any, t: Any, series: Sequence[tuple[Any, str, dict[str, Any]]]) -> None:
    """Lines of (values, label, style) against ``t``, off-scale values left out and counted."""
    tt = plottable(t)
    for values, label, style in series:
        ax.plot(tt, plottable(values), label=label, **style)
    note_off_scale(ax, off_scale(t, *(values for values, _, _ in series)))


def write_plot(path: Path, result: RunResult, title: str) -> None:
    """plot.png: trajectory with waypoints, heading against reference, tail angles."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    log = result.log
    t = log[:, COLUMN['t_s']]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    scenario = result.scenario
    draw_track(axes[0], log[:, COLUMN['east_m']], log[:, COLUMN['north_m']],
               (scenario.initial_north_m, scenario.initial_east_m),
               [(w.north_m, w.east_m) for w in scenario.waypoints],
               scenario.guidance.acceptance_radius_m)
    ax = axes[1]
    with np.errstate(invalid='ignore', over='ignore'):
        yaw_unwrapped = np.unwrap(log[:, COLUMN['yaw_rad']])
    lines: list[tuple[Any, str, dict[str, Any]]] = [
        (np.degrees(yaw_unwrapped), 'yaw', {'lw': 0.8})]
    ref = log[:, COLUMN['yaw_ref_rad']]
    if np.isfinite(ref).any():
        ref_near = yaw_unwrapped + np.array(
            [ssa(float(r) - float(y)) if math.isfinite(r - y) else math.nan
             for r, y in zip(ref, yaw_unwrapped, strict=True)]
        )
        lines.append((np.degrees(ref_near), 'reference', {'color': 'k', 'ls': '--', 'lw': 1.0}))
    plot_lines(ax, t, lines)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('heading (deg, NED, unwrapped)')
    ax.legend(loc='best', fontsize=8)
    ax.set_title('heading')
    ax = axes[2]
    plot_lines(ax, t, [
        (np.degrees(log[:, COLUMN['servo_cmd_rad']]), 'servo setpoint', {'lw': 0.6}),
        (np.degrees(log[:, COLUMN['servo_rad']]), 'servo angle', {'lw': 0.6}),
        (np.degrees(log[:, COLUMN['tail_offset_rad']]), 'tail offset', {'lw': 1.2})])
    ax.set_xlabel('t (s)')
    ax.set_ylabel('angle (deg)')
    ax.legend(loc='best', fontsize=8)
    ax.set_title('tail')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_world_plot(path: Path, results: Sequence[tuple[str, RunResult]], title: str) -> None:
    """plot.png of several fish: every track with its waypoints on one map, and the headings."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(14, 6))
    for i, (name, result) in enumerate(results):
        log = result.log
        sc = result.scenario
        color = f'C{i % 10}'
        draw_track(axes[0], log[:, COLUMN['east_m']], log[:, COLUMN['north_m']],
                   (sc.initial_north_m, sc.initial_east_m),
                   [(w.north_m, w.east_m) for w in sc.waypoints],
                   sc.guidance.acceptance_radius_m, vehicle=name, color=color)
        with np.errstate(invalid='ignore', over='ignore'):
            yaw = np.degrees(np.unwrap(log[:, COLUMN['yaw_rad']]))
        plot_lines(axes[1], log[:, COLUMN['t_s']], [(yaw, name, {'lw': 0.8, 'color': color})])
    axes[1].set_xlabel('t (s)')
    axes[1].set_ylabel('heading (deg, NED, unwrapped)')
    axes[1].legend(loc='best', fontsize=8)
    axes[1].set_title('heading')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

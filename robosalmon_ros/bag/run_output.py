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


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_summary(path: Path, summary: Mapping[str, Any], prov: Mapping[str, Any]) -> None:
    """summary.json: the metrics plus a ``provenance`` block (non-finite numbers as null)."""
    document = {**summary, 'provenance': prov}
    path.write_text(json.dumps(_json_safe(document), indent=2, sort_keys=False) + '\n')


def write_plot(path: Path, result: RunResult, title: str) -> None:
    """plot.png: trajectory with waypoints, heading against reference, tail angles."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    log = result.log
    t = log[:, COLUMN['t_s']]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    ax = axes[0]
    ax.plot(log[:, COLUMN['east_m']], log[:, COLUMN['north_m']], lw=1.0, label='track')
    wps = result.scenario.waypoints
    if wps:
        east = [result.scenario.initial_east_m] + [w.east_m for w in wps]
        north = [result.scenario.initial_north_m] + [w.north_m for w in wps]
        ax.plot(east, north, 'k--', lw=0.8, label='legs')
        radius = result.scenario.guidance.acceptance_radius_m
        for w in wps:
            ax.add_patch(Circle((w.east_m, w.north_m), radius, fill=False, ls=':', color='C3'))
        ax.plot([w.east_m for w in wps], [w.north_m for w in wps], 'o', color='C3',
                label='waypoints')
    ax.set_xlabel('east (m)')
    ax.set_ylabel('north (m)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend(loc='best', fontsize=8)
    ax.set_title('trajectory (NED, seen from above)')
    ax = axes[1]
    ax.plot(t, np.degrees(np.unwrap(log[:, COLUMN['yaw_rad']])), lw=0.8, label='yaw')
    ref = log[:, COLUMN['yaw_ref_rad']]
    if np.isfinite(ref).any():
        yaw_unwrapped = np.unwrap(log[:, COLUMN['yaw_rad']])
        ref_near = yaw_unwrapped + np.array(
            [ssa(float(r) - float(y)) if math.isfinite(r) else math.nan
             for r, y in zip(ref, yaw_unwrapped, strict=True)]
        )
        ax.plot(t, np.degrees(ref_near), 'k--', lw=1.0, label='reference')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('heading (deg, NED, unwrapped)')
    ax.legend(loc='best', fontsize=8)
    ax.set_title('heading')
    ax = axes[2]
    ax.plot(t, np.degrees(log[:, COLUMN['servo_cmd_rad']]), lw=0.6, label='servo setpoint')
    ax.plot(t, np.degrees(log[:, COLUMN['servo_rad']]), lw=0.6, label='servo angle')
    ax.plot(t, np.degrees(log[:, COLUMN['tail_offset_rad']]), lw=1.2, label='tail offset')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('angle (deg)')
    ax.legend(loc='best', fontsize=8)
    ax.set_title('tail')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

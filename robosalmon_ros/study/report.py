"""A study's summary.json (statistics per grid combination across seeds), plots and a
self-contained report.html.

Statistics of each numeric summary scalar over a group's cases that completed or timed out:
the count, mean, standard deviation (ddof 1) and the 95 % confidence interval of the mean
(Student's t with n - 1 degrees of freedom; none for a single case). Booleans count as 0/1,
so the mean of ``mission_completed`` is the share of missions completed. A search's
thresholds get the same statistics across seeds.
"""

import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robosalmon_ros.bag.run_output import json_safe
from robosalmon_ros.core.metrics import SUMMARY_SCALARS
from robosalmon_ros.study.spec import StudySpec

if TYPE_CHECKING:
    import pandas as pd

# the metric a heat map and the first plot show, by what the study runs
PRIMARY_METRICS = ('mission_time_s', 'settling_time_s', 'turning_diameter_m', 'mean_surge_m_s')
NUMERIC_METRICS = tuple(m for m in SUMMARY_SCALARS if m != 'end_reason')


def statistics(values: Sequence[float]) -> dict[str, float | int | None]:
    """n, mean, std and the 95 % confidence interval of the mean of the finite values."""
    from scipy import stats

    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    n = int(v.size)
    if n == 0:
        return {'n': 0, 'mean': None, 'std': None, 'ci95_low': None, 'ci95_high': None}
    mean = float(np.mean(v))
    if n == 1:
        return {'n': 1, 'mean': mean, 'std': None, 'ci95_low': None, 'ci95_high': None}
    std = float(np.std(v, ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n)
    return {'n': n, 'mean': mean, 'std': std, 'ci95_low': mean - half, 'ci95_high': mean + half}


def _numbers(column: 'pd.Series') -> list[float]:
    out = []
    for value in column:
        if value is None or isinstance(value, str):
            continue
        number = float(value)
        if math.isfinite(number):
            out.append(number)
    return out


def case_group(case_id: str) -> int:
    """The grid combination of a case id (``c<group>[-s<seed>][-p<probe>]``)."""
    return int(case_id[1:].split('-')[0])


def group_summary(spec: StudySpec, frame: 'pd.DataFrame',
                  thresholds: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """summary.json: the study, a block per grid combination, and the thresholds."""
    groups = []
    # a case's group is in its id (c<group>-...): grid values may be lists, which a
    # column comparison cannot match
    group_of = frame['case_id'].map(case_group) if len(frame) else frame['case_id']
    for index, combo in enumerate(spec.combinations()):
        rows = frame[group_of == index]
        ran = rows[rows['status'] != 'error']
        block: dict[str, Any] = {
            'grid': dict(combo), 'cases': len(rows),
            'status': {s: int((rows['status'] == s).sum())
                       for s in ('completed', 'timed_out', 'error')},
            'metrics': {m: statistics(numbers) for m in NUMERIC_METRICS
                        if (numbers := _numbers(ran[m]))},
        }
        mine = [t for t in thresholds if all(t.get(k) == v for k, v in combo)]
        if mine:
            block['threshold'] = statistics([float(t['threshold']) for t in mine])
        groups.append(block)
    return {'study': spec.name, 'cases': len(frame),
            'search': None if spec.search is None else spec.search.key,
            'seeds': spec.seeds, 'groups': groups}


def _label(combo: Sequence[tuple[str, Any]]) -> str:
    return ', '.join(f'{k.split(".")[-1]}={v}' for k, v in combo) or 'all'


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def plot_metrics(spec: StudySpec, summary: Mapping[str, Any], path: Path) -> bool:
    """Each metric against the first numeric grid key, a line per combination of the other
    keys (mean and 95 % CI across seeds). False when there is no numeric grid key."""
    import matplotlib.pyplot as plt

    numeric = [k for k, v in spec.grid if _numeric(v) and len(v) > 1]
    if not numeric:
        return False
    x_key = numeric[0]
    metrics = [m for m in NUMERIC_METRICS
               if any(m in g['metrics'] for g in summary['groups'])][:6]
    if not metrics:
        return False
    fig, axes = plt.subplots(len(metrics), 1, figsize=(7, 2.4 * len(metrics)), squeeze=False)
    lines: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    for group in summary['groups']:
        others = [(k, v) for k, v in group['grid'].items() if k != x_key]
        lines.setdefault(_label(others), []).append((group['grid'][x_key], group['metrics']))
    for ax, metric in zip(axes[:, 0], metrics, strict=True):
        for label, points in lines.items():
            points.sort(key=lambda p: p[0])
            xs = [p[0] for p in points if metric in p[1] and p[1][metric]['mean'] is not None]
            st = [p[1][metric] for p in points
                  if metric in p[1] and p[1][metric]['mean'] is not None]
            if not xs:
                continue
            means = [s['mean'] for s in st]
            ax.plot(xs, means, marker='o', label=label)
            low = [s['ci95_low'] if s['ci95_low'] is not None else s['mean'] for s in st]
            high = [s['ci95_high'] if s['ci95_high'] is not None else s['mean'] for s in st]
            ax.fill_between(xs, low, high, alpha=0.2)
        ax.set_ylabel(metric, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel(x_key)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_title(f'{spec.name}: mean and 95 % CI across seeds')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def plot_heatmap(spec: StudySpec, summary: Mapping[str, Any], path: Path) -> bool:
    """The primary metric (or the threshold) over a 2-D grid. False for other grids."""
    import matplotlib.pyplot as plt

    if len(spec.grid) != 2:
        return False
    (key_y, values_y), (key_x, values_x) = spec.grid
    source = 'threshold' if spec.search is not None else next(
        (m for m in PRIMARY_METRICS if any(m in g['metrics'] for g in summary['groups'])),
        None)
    if source is None:
        return False
    grid = np.full((len(values_y), len(values_x)), np.nan)
    for group in summary['groups']:
        stats = group.get('threshold') if source == 'threshold' else group['metrics'].get(source)
        if stats and stats['mean'] is not None:
            i = list(values_y).index(group['grid'][key_y])
            j = list(values_x).index(group['grid'][key_x])
            grid[i, j] = stats['mean']
    fig, ax = plt.subplots(figsize=(6, 4))
    image = ax.imshow(grid, cmap='viridis', aspect='auto', origin='lower')
    ax.set_xticks(range(len(values_x)), [str(v) for v in values_x])
    ax.set_yticks(range(len(values_y)), [str(v) for v in values_y])
    ax.set_xlabel(key_x)
    ax.set_ylabel(key_y)
    for (i, j), value in np.ndenumerate(grid):
        if math.isfinite(value):
            ax.text(j, i, f'{value:.3g}', ha='center', va='center', color='w', fontsize=8)
    fig.colorbar(image, ax=ax, label=source)
    ax.set_title(f'{spec.name}: {source} (mean)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def plot_thresholds(spec: StudySpec, summary: Mapping[str, Any], path: Path) -> bool:
    """The threshold of each grid combination (mean and 95 % CI across seeds)."""
    import matplotlib.pyplot as plt

    if spec.search is None:
        return False
    groups = [g for g in summary['groups'] if g.get('threshold')]
    if not groups:
        return False
    labels = [_label(list(g['grid'].items())) for g in groups]
    means = [g['threshold']['mean'] if g['threshold']['mean'] is not None else math.nan
             for g in groups]
    errors = [0.0 if g['threshold']['ci95_high'] is None
              else g['threshold']['ci95_high'] - g['threshold']['mean'] for g in groups]
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(groups) + 1.5))
    ax.barh(range(len(groups)), means, xerr=errors, color='tab:blue', alpha=0.8)
    ax.set_yticks(range(len(groups)), labels, fontsize=8)
    ax.set_xlabel(f'threshold: {spec.search.key}')
    ax.grid(True, axis='x', alpha=0.3)
    ax.set_title(f'{spec.name}: threshold per combination')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(value: Any) -> str:
        if isinstance(value, float):
            return '' if not math.isfinite(value) else f'{value:.4g}'
        return html.escape('' if value is None else str(value))

    head = ''.join(f'<th>{html.escape(c)}</th>' for c in columns)
    body = ''.join('<tr>' + ''.join(f'<td>{cell(v)}</td>' for v in row) + '</tr>'
                   for row in rows)
    return f'<table><tr>{head}</tr>{body}</table>'


def summary_table(spec: StudySpec, summary: Mapping[str, Any]
                  ) -> tuple[list[str], list[list[Any]]]:
    """The grid combinations with the mean of each metric that has one (and the threshold)."""
    metrics = [m for m in NUMERIC_METRICS if any(m in g['metrics'] for g in summary['groups'])]
    threshold = spec.search is not None
    columns = [*spec.grid_keys, 'cases', 'completed', *(['threshold'] if threshold else []),
               *metrics]
    rows = []
    for g in summary['groups']:
        row: list[Any] = [g['grid'][k] for k in spec.grid_keys]
        row += [g['cases'], g['status']['completed']]
        if threshold:
            row.append(g['threshold']['mean'] if g.get('threshold') else None)
        row += [g['metrics'][m]['mean'] if m in g['metrics'] else None for m in metrics]
        rows.append(row)
    return columns, rows


def write_report(spec: StudySpec, frame: 'pd.DataFrame',
                 thresholds: Sequence[Mapping[str, Any]], out: Path) -> dict[str, Any]:
    """summary.json, the plots and report.html in ``out``; returns the summary."""
    summary = group_summary(spec, frame, thresholds)
    (out / 'summary.json').write_text(json.dumps(json_safe(summary), indent=2) + '\n')
    plots = []
    for name, draw in (('metrics.png', plot_metrics), ('heatmap.png', plot_heatmap),
                       ('thresholds.png', plot_thresholds)):
        if draw(spec, summary, out / name):
            plots.append(name)
    columns, rows = summary_table(spec, summary)
    parts = [f'<h1>Study {html.escape(spec.name)}</h1>',
             f'<p>{len(frame)} cases from {html.escape(spec.source)}; '
             f'grid {html.escape(", ".join(spec.grid_keys) or "(none)")}; '
             f'seeds {spec.seeds or "(the scenario seed)"}.</p>',
             '<h2>Per grid combination (means across seeds)</h2>', _table(columns, rows)]
    if thresholds:
        keys = list(thresholds[0])
        parts += ['<h2>Thresholds</h2>', _table(keys, [[t[k] for k in keys] for t in thresholds])]
    for name in plots:
        data = base64.b64encode((out / name).read_bytes()).decode('ascii')
        parts.append(f'<h2>{html.escape(name)}</h2><img src="data:image/png;base64,{data}">')
    style = ('body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}'
             'td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px;text-align:right}')
    page = (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(spec.name)}'
            f'</title><style>{style}</style></head><body>{"".join(parts)}</body></html>\n')
    (out / 'report.html').write_text(page, encoding='utf-8')
    return summary

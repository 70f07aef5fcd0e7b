"""What ``robosalmon fit`` writes: ``fit.yaml`` (a model file) and a self-contained
``report.html`` with the estimates, the correlations, the residuals and, per segment, the
measured signals against the replays with the initial and the fitted values."""

import base64
import html
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from robosalmon_ros.bag.run_output import json_safe
from robosalmon_ros.core.replay import R_EAST, R_NORTH, R_R, R_U, R_YAW
from robosalmon_ros.fit.estimate import SIGNALS, FitResult
from robosalmon_ros.fit.recording import Recording
from robosalmon_ros.fit.segments import Segment

MAX_PLOTTED_SEGMENTS = 40  # the page stays a few MB; the rest are in the tables
SIGNIFICANT = 6


def _round(value: float) -> float:
    return float(f'{value:.{SIGNIFICANT}g}') if math.isfinite(value) else value


def _rms_keys(rms: dict[str, float]) -> dict[str, float | None]:
    return {f'{name}_{SIGNALS[name][0].replace("/", "_")}': json_safe(_round(value))
            for name, value in rms.items()}


def fit_document(result: FitResult, recordings: Sequence[Recording],
                 segments: Sequence[Segment], provenance: dict[str, Any],
                 servo_calibration: tuple[float, float] | None = None,
                 start: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """fit.yaml as data: ``model:`` (the identifiable estimates), ``servo:`` (the same, when
    servo gains were fitted) and ``fit:``. ``start`` (the ``--model`` file's sections) adds the
    keys the fit started from and did not fit: they are what the estimates assume."""
    fitted = {p.key for p in result.parameters}
    start = start or {}
    model = {k: v for k, v in start.get('model', {}).items() if k not in fitted}
    servo = {k: v for k, v in start.get('servo', {}).items() if f'servo.{k}' not in fitted}
    model.update({p.name: _round(p.value) for p in result.parameters
                  if p.identifiable and p.section == 'model'})
    servo.update({p.name: _round(p.value) for p in result.parameters
                  if p.identifiable and p.section == 'servo'})
    parameters: dict[str, Any] = {}
    for p in result.parameters:
        low, high = p.ci95
        entry: dict[str, Any] = {
            'estimate': _round(p.value) if p.identifiable else None,
            'ci95': [_round(low), _round(high)] if p.identifiable else None,
            'std': _round(p.std) if math.isfinite(p.std) else None,
            'identifiable': p.identifiable,
            'initial': p.initial,
            'unit': p.unit,
        }
        if not p.identifiable:
            entry['reason'] = p.reason
            entry['ended_at'] = _round(p.value)
        elif p.note:
            entry['note'] = p.note
        parameters[p.key] = entry
    keys = [p.key for p in result.parameters]
    correlation = {a: {b: _round(float(result.correlation[i, j])) for j, b in enumerate(keys)
                       if j != i} for i, a in enumerate(keys)}
    used = [s for s in segments if s.used]
    per_segment = []
    for seg_result in result.segments:
        seg = seg_result.prepared.segment
        per_segment.append({'segment': _index_of(segments, seg),
                            'bag': recordings[seg.bag].name, 'kind': seg.kind,
                            **_rms_keys(seg_result.rms_fitted)})
    sections: dict[str, Any] = {'model': model}
    if servo or any(p.section == 'servo' for p in result.parameters):
        sections['servo'] = servo
    extra: dict[str, Any] = {}
    if servo_calibration is not None:  # found with the servo gains, not fitted with them
        extra['servo_delay_s'] = _round(servo_calibration[0])
        extra['servo_pot_offset_deg'] = _round(math.degrees(servo_calibration[1]))
    return {
        **sections,
        'fit': {
            **extra,
            'parameters': parameters,
            'correlation': correlation,
            'residual_rms': {
                'per_signal': _rms_keys(result.rms_fitted),
                'per_signal_initial': _rms_keys(result.rms_initial),
                'per_segment': per_segment,
            },
            'covariance': 'cluster-robust, the segments as clusters',
            'converged': result.converged,
            'bags': [str(r.path) for r in recordings],
            'segments': [{
                'bag': str(recordings[s.bag].path), 'kind': s.kind,
                't_start_s': _round(s.t_start_s), 't_end_s': _round(s.t_end_s),
                'used': s.used, 'reason': s.reason or None,
            } for s in segments],
            'segments_used': len(used),
            'evaluations': result.evaluations,
            'optimizer': result.message,
            'provenance': json_safe(provenance),
        },
    }


def write_fit_yaml(path: Path, document: dict[str, Any]) -> None:
    header = ('# A model file written by `robosalmon fit`: model: holds the identifiable fitted '
              "values (and the\n# keys of the --model file it started from that it did not fit), "
              "for robosalmon sim/mission\n# --model and a study's base_model:; fit: says how "
              'they were found.\n')
    path.write_text(header + yaml.safe_dump(json_safe(document), sort_keys=False, width=99,
                                            default_flow_style=None), encoding='utf-8')


def _index_of(segments: Sequence[Segment], seg: Segment) -> int:
    """The segment's number in the list (the one the command's lines and fit.yaml use)."""
    return next(i for i, s in enumerate(segments) if s is seg or s == seg)


def _segment_plot(result_index: int, result: FitResult, recordings: Sequence[Recording],
                  number: int) -> str:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    seg_result = result.segments[result_index]
    prep = seg_result.prepared
    seg = prep.segment
    t = prep.t_s + seg.t_start_s
    idx = prep.compared
    meas = prep.measured
    panels: list[tuple[str, Any, int, float]] = [
        ('heading (deg)', meas['yaw'], R_YAW, math.degrees(1.0)),
        ('yaw rate (deg/s)', meas['r'], R_R, math.degrees(1.0)),
    ]
    if prep.has_pose:
        panels.insert(0, ('surge (m/s)', meas['u'], R_U, 1.0))
    fig, axes = plt.subplots(1, len(panels) + (1 if prep.has_pose else 0),
                             figsize=(4.0 * (len(panels) + 1), 3.0))
    for ax, (label, measured, column, scale) in zip(axes, panels, strict=False):
        ax.plot(t[idx], measured * scale, '.', ms=2, color='0.4', label='measured')
        ax.plot(t, seg_result.initial_replay[:, column] * scale, color='tab:red', lw=1,
                label='initial')
        ax.plot(t, seg_result.fitted_replay[:, column] * scale, color='tab:blue', lw=1.2,
                label='fitted')
        ax.set_xlabel('t (s)')
        ax.set_title(label, fontsize=9)
    if prep.has_pose:
        ax = axes[-1]
        ax.plot(meas['east'], meas['north'], '.', ms=2, color='0.4', label='measured')
        ax.plot(seg_result.initial_replay[:, R_EAST], seg_result.initial_replay[:, R_NORTH],
                color='tab:red', lw=1, label='initial')
        ax.plot(seg_result.fitted_replay[:, R_EAST], seg_result.fitted_replay[:, R_NORTH],
                color='tab:blue', lw=1.2, label='fitted')
        ax.set_xlabel('east (m)')
        ax.set_ylabel('north (m)')
        ax.set_title('track', fontsize=9)
        ax.set_aspect('equal', adjustable='datalim')
    axes[0].legend(fontsize=7)
    fig.suptitle(f'segment {number}, {recordings[seg.bag].name}: {seg.kind} '
                 f'{seg.t_start_s:.1f}-{seg.t_end_s:.1f} s', fontsize=10)
    # fixed margins, not tight_layout: that draws the figure once more to measure it, a third
    # of a plot's time
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.17, top=0.83, wspace=0.3)
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=80)
    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode('ascii')


def write_report_html(path: Path, document: dict[str, Any], result: FitResult,
                      recordings: Sequence[Recording], segments: Sequence[Segment],
                      problems: Sequence[str], plots: bool = True) -> None:
    """report.html: tables and the per-segment plots, images inline (``plots`` False: the
    tables alone, and a line saying so)."""
    esc = html.escape
    fit_block = document['fit']
    rows = []
    for key, p in fit_block['parameters'].items():
        if p['identifiable']:
            shown = f'{p["estimate"]:.5g} [{p["ci95"][0]:.5g}, {p["ci95"][1]:.5g}]'
        else:
            shown = f'unidentifiable: {esc(p["reason"])}'
        rows.append(f'<tr><td>{esc(key)}</td><td>{esc(p["unit"])}</td><td>{p["initial"]:.5g}'
                    f'</td><td>{shown}</td></tr>')
    keys = list(fit_block['parameters'])
    corr_rows = ''.join(
        f'<tr><th>{esc(a)}</th>' + ''.join(
            f'<td>{1.0 if a == b else fit_block["correlation"][a][b]:.3f}</td>' for b in keys)
        + '</tr>' for a in keys)
    signal_rows = ''.join(
        f'<tr><td>{esc(name)}</td><td>{fit_block["residual_rms"]["per_signal_initial"].get(name)}'
        f'</td><td>{value}</td></tr>'
        for name, value in fit_block['residual_rms']['per_signal'].items())
    seg_rows = ''.join(
        f'<tr><td>{i}</td><td>{esc(str(s["bag"]))}</td><td>{esc(s["kind"])}</td>'
        f'<td>{s["t_start_s"]:.2f}</td><td>{s["t_end_s"]:.2f}</td>'
        f'<td>{"yes" if s["used"] else "no"}</td><td>{esc(s["reason"] or "")}</td></tr>'
        for i, s in enumerate(fit_block['segments']))
    rms_names = list(fit_block['residual_rms']['per_signal'])
    rms_rows = ''.join(
        f'<tr><td>{r["segment"]}</td><td>{esc(r["kind"])}</td>'
        + ''.join(f'<td>{r.get(name)}</td>' for name in rms_names) + '</tr>'
        for r in fit_block['residual_rms']['per_segment'])
    images = []
    for i in range(min(len(result.segments), MAX_PLOTTED_SEGMENTS) if plots else 0):
        number = _index_of(segments, result.segments[i].prepared.segment)
        images.append(f'<img alt="segment {number}" src="data:image/png;base64,'
                      f'{_segment_plot(i, result, recordings, number)}">')
    left = len(result.segments) - len(images)
    more = f'<p>{left} more segments are not plotted (see the tables).</p>' if left > 0 else ''
    if not plots:
        more = '<p>Plots left out (--no-plot).</p>'
    damage = ''.join(f'<li>{esc(p)}</li>' for p in problems)
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>robosalmon fit</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;font-size:90%}}img{{max-width:100%}}</style>
</head><body><h1>robosalmon fit</h1>
<p>{len(recordings)} bag(s), {fit_block["segments_used"]} segment(s) used,
{fit_block["evaluations"]} evaluations; {esc(fit_block["optimizer"])}</p>
<h2>Parameters (95 % interval)</h2>
<table><tr><th>key</th><th>unit</th><th>initial</th><th>fitted</th></tr>{"".join(rows)}</table>
<h2>Correlation</h2><table><tr><th></th>{"".join(f"<th>{esc(k)}</th>" for k in keys)}</tr>
{corr_rows}</table>
<h2>Residual RMS</h2><table><tr><th>signal</th><th>initial</th><th>fitted</th></tr>
{signal_rows}</table>
<p>Intervals from the cluster-robust covariance (the segments as clusters).</p>
<h2>Residual RMS per segment (fitted)</h2><table><tr><th>#</th><th>kind</th>
{"".join(f"<th>{esc(n)}</th>" for n in rms_names)}</tr>{rms_rows}</table>
<h2>Segments</h2><table><tr><th>#</th><th>bag</th><th>kind</th><th>start (s)</th>
<th>end (s)</th><th>used</th><th>why not</th></tr>{seg_rows}</table>
{"<h2>Damage and problems</h2><ul>" + damage + "</ul>" if damage else ""}
<h2>Measured against replayed</h2>
{"".join(images)}{more}
</body></html>
"""
    path.write_text(page, encoding='utf-8')


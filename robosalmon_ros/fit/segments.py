"""Cutting recordings into the segments the fit replays: found in the signals, or given as
time windows in a YAML file.

Automatic cuts: a jump of the heading reference (or, open loop, of the commanded offset) starts
a heading-step segment of up to ``STEP_WINDOW_S``; the rest is cut into pieces of at most
``MAX_SEGMENT_S``, each called straight (the tail's centre line, the servo angle averaged over a
beat, stays within ``STRAIGHT_OFFSET_DEG`` of zero, or steady with the heading held: a bias
trimmed), turn (a steady offset that turns the fish) or mission (an offset that moves). A
segment shorter than ``MIN_SEGMENT_S``, or with the servo at its limit for more than
``SATURATED_FRACTION`` of it, is kept in the list but not used, with the reason.
"""

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.angles import ssa_array
from robosalmon_ros.fit.recording import STATE_COLUMNS, FitInputError, Recording

Array = NDArray[np.float64]

MIN_SEGMENT_S = 4.0
MAX_SEGMENT_S = 15.0
STEP_WINDOW_S = 15.0
STEP_MIN_DEG = 1.0  # a jump of the reference (or the commanded offset) larger than this
STRAIGHT_OFFSET_DEG = 1.5
STRAIGHT_RATE_DEG_S = 1.0  # a mean yaw rate below this holds the heading
STEADY_OFFSET_STD_DEG = 1.5
SATURATION_MARGIN_DEG = 0.5  # this close to the arm's limit counts as saturated
SATURATED_FRACTION = 0.05
KINDS = ('straight', 'turn', 'step', 'mission')


@dataclass(frozen=True)
class Segment:
    """A stretch of one recording: samples ``[start, stop)`` of recording ``bag``."""

    bag: int
    kind: str
    start: int
    stop: int
    t_start_s: float
    t_end_s: float
    used: bool = True
    reason: str = ''

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s


def needed_finite(rec: Recording) -> NDArray[np.bool_]:
    """The samples holding everything a replay needs (pose too when the bag has it)."""
    names = ['yaw_rad', 'r_rad_s', 'servo_rad']
    if rec.has_pose:
        names = [*STATE_COLUMNS, 'servo_rad']
    ok = np.ones(rec.n, dtype=bool)
    for name in names:
        ok &= np.isfinite(rec.column(name))
    return ok


def beat_period_samples(rec: Recording) -> int:
    """The tail beat's period in samples: the servo angle's strongest frequency in 0.2-3 Hz
    (1 Hz when the angle does not oscillate)."""
    raw = rec.column('servo_rad')
    if raw.size < 16 or not np.isfinite(raw).any():
        return max(1, round(1.0 / rec.tick_s))
    servo = np.nan_to_num(raw - np.nanmean(raw))
    spectrum = np.abs(np.fft.rfft(servo))
    freqs = np.fft.rfftfreq(servo.size, rec.tick_s)
    band = (freqs >= 0.2) & (freqs <= 3.0)
    if not band.any() or spectrum[band].max() <= 0.0:
        return max(1, round(1.0 / rec.tick_s))
    f_hz = float(freqs[band][np.argmax(spectrum[band])])
    return max(1, round(1.0 / (f_hz * rec.tick_s)))


def tail_offset_rad(rec: Recording) -> Array:
    """The tail's centre line: the servo angle averaged over one beat (centred)."""
    period = beat_period_samples(rec)
    servo = rec.column('servo_rad')
    filled = np.where(np.isfinite(servo), servo, 0.0)
    weight = np.isfinite(servo).astype(float)
    kernel = np.ones(period) / period
    num = np.convolve(filled, kernel, mode='same')
    den = np.convolve(weight, kernel, mode='same')
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(den > 0.5, num / np.maximum(den, 1e-12), np.nan)


def step_starts(rec: Recording) -> list[int]:
    """Samples where the heading reference or the commanded offset jumps; a jump within
    MIN_SEGMENT_S of the last one kept belongs to its step (a reference that moves on over a
    few ticks, as guidance's does at a waypoint)."""
    jumps: set[int] = set()
    for name in ('yaw_ref_rad', 'tail_offset_rad'):
        values = rec.column(name)
        jump = np.abs(ssa_array(np.diff(values)))
        with np.errstate(invalid='ignore'):
            jumps.update(int(i) + 1 for i in np.nonzero(jump > math.radians(STEP_MIN_DEG))[0])
    starts: list[int] = []
    for i in sorted(jumps):
        if not starts or (i - starts[-1]) * rec.tick_s >= MIN_SEGMENT_S:
            starts.append(i)
    return starts


def _label(offset: Array, yaw_rate: Array) -> str:
    """straight (a steady offset that holds the heading: near zero, or trimming a bias), turn
    (a steady offset that turns the fish) or mission (an offset that moves)."""
    ok = offset[np.isfinite(offset)]
    rate = yaw_rate[np.isfinite(yaw_rate)]
    if ok.size == 0 or float(np.std(ok)) > math.radians(STEADY_OFFSET_STD_DEG):
        return 'mission'
    turning = rate.size and abs(float(np.mean(rate))) >= math.radians(STRAIGHT_RATE_DEG_S)
    if abs(float(np.mean(ok))) < math.radians(STRAIGHT_OFFSET_DEG) or not turning:
        return 'straight'
    return 'turn'


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) of each stretch of True."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.nonzero(edges == 1)[0].tolist(), np.nonzero(edges == -1)[0].tolist(),
                    strict=True))


def checked(rec: Recording, seg: Segment, limit_rad: float) -> Segment:
    """The segment, marked unused (with why) when it is too short or saturated."""
    if seg.duration_s < MIN_SEGMENT_S - 1e-9:
        return replace(seg, used=False,
                       reason=f'too short ({seg.duration_s:.1f} s < {MIN_SEGMENT_S:g} s)')
    servo = np.abs(rec.column('servo_rad')[seg.start:seg.stop])
    with np.errstate(invalid='ignore'):
        fraction = float(np.mean(servo >= limit_rad - math.radians(SATURATION_MARGIN_DEG)))
    if fraction > SATURATED_FRACTION:
        return replace(seg, used=False, reason=(
            f'saturated: the servo at its limit ({math.degrees(limit_rad):.1f} deg) '
            f'{100 * fraction:.0f} % of the time'))
    ok = needed_finite(rec)[seg.start:seg.stop]
    if not ok.all():
        gap = seg.t_start_s + rec.tick_s * int(np.argmin(ok))
        return replace(seg, used=False, reason=f'a signal is missing at t = {gap:.2f} s')
    return seg


def auto_segments(rec: Recording, bag: int, limit_rad: float) -> list[Segment]:
    """The segments found in one recording (see the module docstring)."""
    t = rec.t_s
    offset = tail_offset_rad(rec)
    steps = set(step_starts(rec))
    max_len = max(2, round(MAX_SEGMENT_S / rec.tick_s))
    step_len = max(2, round(STEP_WINDOW_S / rec.tick_s))
    segments: list[Segment] = []

    def add(kind: str, start: int, stop: int, run_stop: int) -> None:
        # the segment's last sample is its end time (the next one's first, within a run)
        last = min(stop, run_stop - 1)
        if last <= start:
            return
        seg = Segment(bag, kind, start, last + 1, float(t[start]), float(t[last]))
        segments.append(checked(rec, seg, limit_rad))

    for run_start, run_stop in _runs(needed_finite(rec)):
        cuts = sorted({run_start, *[s for s in steps if run_start < s < run_stop]})
        for i, start in enumerate(cuts):
            stop = cuts[i + 1] if i + 1 < len(cuts) else run_stop
            if start in steps:
                end = min(stop, start + step_len)
                add('step', start, end, run_stop)
                start = end
            if stop - start <= 1:
                continue
            pieces = math.ceil((stop - start) / max_len)
            bounds = np.linspace(start, stop, pieces + 1).round().astype(int)
            for a, b in itertools.pairwise(bounds):
                add(_label(offset[a:b], rec.column('r_rad_s')[a:b]), int(a), int(b), run_stop)
    return segments


def _number(entry: dict[str, Any], key: str, where: str) -> float:
    value = entry.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FitInputError(f'{where}: {key} must be a finite number of seconds, got {value!r}')
    return float(value)


def _bag_index(value: Any, recordings: Sequence[Recording], where: str) -> int:
    if value is None:
        if len(recordings) == 1:
            return 0
        raise FitInputError(f'{where}: bag: is needed with several bags (an index from 0, or a '
                            'bag path as given)')
    if isinstance(value, int) and not isinstance(value, bool):
        if 0 <= value < len(recordings):
            return value
        raise FitInputError(f'{where}: bag {value} is not one of the {len(recordings)} bags')
    if isinstance(value, str):
        for i, rec in enumerate(recordings):
            if value in (str(rec.path), rec.path.name, rec.name):
                return i
    raise FitInputError(f'{where}: bag {value!r} is not one of the bags given')


def file_segments(path: Path, recordings: Sequence[Recording], limit_rad: float
                  ) -> list[Segment]:
    """Segments from a YAML file: a list (or ``segments:``) of ``{bag, t_start_s, t_end_s,
    kind}`` mappings, times from each bag's first sample; ``bag`` may be left out with one bag,
    ``kind`` defaults to mission.

    Raises:
        FitInputError: the file cannot be read or an entry is malformed (named by its index).
    """
    from robosalmon_ros.core.errors import ScenarioError
    from robosalmon_ros.interface.config import load_yaml

    try:
        data = load_yaml(path)
    except ScenarioError as exc:
        raise FitInputError(str(exc)) from None
    if isinstance(data, dict) and set(data) == {'segments'}:
        data = data['segments']
    if not isinstance(data, list) or not data:
        raise FitInputError(f'{path}: a segments file holds a non-empty list of '
                            '{bag, t_start_s, t_end_s, kind} windows (or segments: that list)')
    segments = []
    for i, entry in enumerate(data):
        where = f'{path}: segment {i}'
        if not isinstance(entry, dict):
            raise FitInputError(f'{where}: expected a mapping, got {entry!r}')
        unknown = sorted(str(k) for k in entry if k not in ('bag', 't_start_s', 't_end_s',
                                                                 'kind'))
        if unknown:
            raise FitInputError(f'{where}: unknown key {unknown[0]}')
        bag = _bag_index(entry.get('bag'), recordings, where)
        start_s, end_s = _number(entry, 't_start_s', where), _number(entry, 't_end_s', where)
        kind = entry.get('kind', 'mission')
        if kind not in KINDS:
            raise FitInputError(f'{where}: kind {kind!r} is not one of {", ".join(KINDS)}')
        if end_s <= start_s:
            raise FitInputError(f'{where}: t_end_s must be after t_start_s')
        rec = recordings[bag]
        t = rec.t_s
        start = int(np.searchsorted(t, start_s, side='left'))
        last = int(np.searchsorted(t, end_s, side='right')) - 1
        if start >= rec.n or last <= start:
            segments.append(Segment(bag, kind, min(start, rec.n), min(start, rec.n), start_s,
                                    end_s, False, f'outside the recording (0 to {t[-1]:.1f} s)'))
            continue
        seg = Segment(bag, kind, start, last + 1, float(t[start]), float(t[last]))
        overlap = next((j for j, other in enumerate(segments) if other.used
                        and other.bag == bag and other.start < seg.stop - 1
                        and seg.start < other.stop - 1), None)
        if overlap is not None:  # the same samples twice would count as twice the data
            raise FitInputError(f'{where}: overlaps segment {overlap} (its samples would count '
                                'twice)')
        segments.append(checked(rec, seg, limit_rad))
    return segments

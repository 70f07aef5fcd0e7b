"""Fitting model parameters to recorded segments by bounded least squares.

Each used segment is replayed from its initial state (the recorded state, smoothed over
``STATE_SMOOTH_S``) with the recorded servo angle (smoothed over ``SERVO_SMOOTH_S``: measurement
noise on the angle would otherwise add tail-beat power, hence thrust) through the kernel's
trajectory mode (core/replay.py). Residuals, every ``COMPARE_EVERY_S`` and each divided
by its signal's scale: surge speed, yaw rate, heading and track (north and east), the first
and the last only when the bag holds odom. Without odom the segment's initial surge comes from a
run-in: the replay of up to ``RUN_IN_S`` of the recording before it, from rest.

Uncertainty: a cluster-robust (sandwich) covariance with the segments as clusters,
(J^T J)^-1 (sum_s J_s^T r_s r_s^T J_s) (J^T J)^-1 S / (S - p) at the solution (scipy's Jacobian
J, residuals r, S segments, p parameters): the residuals of one segment are correlated (an
error in its initial state or its servo input runs through all of it), those of two segments are
not. The 95 % interval is the estimate +- t standard deviations, t Student's with S - p degrees
of freedom (:func:`t95`). A parameter is reported unidentifiable, without a value, when the
signals do not depend on it (moving it across its whole range changes the residuals by less
than ``MIN_SENSITIVITY`` noise units), when the problem is rank-deficient in it, when it ends
on a bound, when there are no more segments than parameters, or when its 95 % interval is wider
than ``MAX_CI_HALF_RELATIVE`` of its value (or, for a parameter whose range spans zero,
``MAX_CI_HALF_OF_RANGE`` of its allowed range). A strong correlation with another parameter
(over ``MAX_CORRELATION``) is named either way.
"""

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core import kernel as k
from robosalmon_ros.core.angles import ssa_array
from robosalmon_ros.core.errors import ParameterError
from robosalmon_ros.core.plant import PlantModel, PlantState, build_plant_model, substeps
from robosalmon_ros.core.replay import R_EAST, R_NORTH, R_R, R_U, R_YAW, replay_servo
from robosalmon_ros.core.scenario import SERVO_GAIN_KEYS, servo_from_section, vehicle_from_model
from robosalmon_ros.core.servo import ServoParams, servo_advance
from robosalmon_ros.fit.recording import (
    CURRENT_COLUMNS,
    STATE_COLUMNS,
    FitInputError,
    Recording,
)
from robosalmon_ros.fit.segments import Segment
from robosalmon_ros.interface.parameters import SCENARIO
from robosalmon_ros.interface.schema import Spec

Array = NDArray[np.float64]

DEFAULT_PARAMS = ('eta_t', 'k_d', 'tendon_bias_deg')
SERVO_SMOOTH_S = 0.18
STATE_SMOOTH_S = 0.2
COMPARE_EVERY_S = 0.1
RUN_IN_S = 30.0
MAX_DELAY_S = 0.2  # the servo's transport delay is looked for up to this
DELAY_STEP_S = 0.005
SERVO_STEP_S = 0.0005  # the servo model's integration step in a servo replay
MAX_CI_HALF_RELATIVE = 0.25
MAX_CI_HALF_OF_RANGE = 0.1
MIN_SENSITIVITY = 1e-3
MAX_CONDITION = 1e10  # of the scaled J^T J: beyond it, the problem is rank-deficient
MAX_CORRELATION = 0.95  # beyond it an unidentifiable parameter's partner is named
DIVERGED_RESIDUAL = 1e3  # a replay that left the finite numbers, in signal scales
MAX_EVALUATIONS = 200
DIFF_STEP = 1e-3  # the Jacobian's step, relative to a parameter's size (see fit_jacobian)
# (unit, scale in SI, SI -> unit shown): each residual is divided by its scale
SIGNALS: dict[str, tuple[str, float, float]] = {
    'surge': ('m/s', 0.01, 1.0),
    'yaw_rate': ('deg/s', math.radians(2.0), math.degrees(1.0)),
    'heading': ('deg', math.radians(1.0), math.degrees(1.0)),
    'track': ('m', 0.05, 1.0),
    'servo': ('deg', math.radians(0.5), math.degrees(1.0)),
}


class FittedKey:
    """What a fitted key names: a key of the ``model:`` section (``eta_t``) or a servo gain
    (``servo.kp``)."""

    key: str

    @property
    def section(self) -> str:
        return 'servo' if self.key.startswith('servo.') else 'model'

    @property
    def name(self) -> str:
        """The key within its section."""
        return self.key.split('.', 1)[1] if self.section == 'servo' else self.key


@dataclass(frozen=True)
class FitParameter(FittedKey):
    """A scenario key the fit varies, with the schema's range as its bounds: a key of the
    ``model:`` section (named as it is there: ``eta_t``) or a servo gain (``servo.kp``)."""

    key: str
    spec: Spec
    initial: float

    @property
    def bounds(self) -> tuple[float, float]:
        low = -math.inf if self.spec.low is None else float(self.spec.low)
        high = math.inf if self.spec.high is None else float(self.spec.high)
        return low, high


def fit_parameters(keys: Sequence[str], resolved: Mapping[str, Any]) -> list[FitParameter]:
    """The parameters named (keys of the scenario's model: section, or servo.kp, servo.kd,
    servo.ki), starting from the resolved scenario's values (a servo gain left null: the
    profile's).

    Raises:
        FitInputError: an unknown key, one given twice, or one that is not a number.
    """
    numeric = sorted([key.split('.', 1)[1] for key, spec in SCENARIO.items()
                      if key.startswith('model.') and spec.kind == 'double']
                     + [f'servo.{gain}' for gain in SERVO_GAIN_KEYS])
    servo = servo_from_section(resolved['servo'])
    out: list[FitParameter] = []
    for key in keys:
        full = key if key.startswith('servo.') else f'model.{key}'
        spec = SCENARIO.get(full)
        if spec is None or (key.startswith('servo.') and key[6:] not in SERVO_GAIN_KEYS):
            raise FitInputError(f'--params: {key!r} is not a key of the model: section or a '
                                f'servo gain; one of {", ".join(numeric)}')
        if spec.kind != 'double':
            raise FitInputError(f'--params: model.{key} is a {spec.kind}, not a number to fit; '
                                f'one of {", ".join(numeric)}')
        if any(p.key == key for p in out):
            raise FitInputError(f'--params: {key} given twice')
        if key.startswith('servo.'):
            initial = servo.gains[list(SERVO_GAIN_KEYS).index(key[6:])]  # (K_p, K_d, K_i)
        else:
            initial = float(resolved['model'][key])
        out.append(FitParameter(key, spec, float(initial)))
    if not out:
        raise FitInputError('--params: name at least one model key')
    return out


def savgol_window(seconds: float, tick_s: float) -> int:
    """An odd Savitzky-Golay window of about ``seconds`` (at least 5 samples)."""
    n = max(5, round(seconds / tick_s))
    return n if n % 2 else n + 1


def _smooth(values: Array, seconds: float, tick_s: float) -> Array:
    from scipy.signal import savgol_filter

    window = savgol_window(seconds, tick_s)
    if values.size < window:
        return values.copy()
    return np.asarray(savgol_filter(values, window, 3), dtype=np.float64)


def smoothed_at(values: Array, i: int, seconds: float, tick_s: float) -> float:
    """values[i] smoothed by a centred Savitzky-Golay window of about ``seconds``; the raw
    value where the window does not fit in finite samples (0 for NaN)."""
    half = savgol_window(seconds, tick_s) // 2
    window = values[max(0, i - half):i + half + 1]
    if not math.isfinite(values[i]):
        return 0.0
    if window.size < 2 * half + 1 or not np.isfinite(window).all():
        return float(values[i])
    return float(_smooth(window, seconds, tick_s)[half])


def _bridged(values: Array) -> Array:
    """NaN gaps bridged linearly (so that smoothing beside a gap does not pull the samples
    towards zero; the segments leave the gaps themselves out)."""
    ok = np.isfinite(values)
    if ok.all() or not ok.any():
        return np.nan_to_num(values)
    index = np.arange(values.size)
    return np.interp(index, index[ok], values[ok])


@dataclass(frozen=True)
class PreparedSegment:
    """A segment's inputs and measurements, ready to replay."""

    segment: Segment
    has_pose: bool
    tick_s: float
    x0: Array = field(repr=False)
    servo_rad: Array = field(repr=False)
    current_ned: Array = field(repr=False)
    run_in_servo_rad: Array | None = field(repr=False)
    run_in_current: Array | None = field(repr=False)
    measured: dict[str, Array] = field(repr=False)  # REPLAY signals at the compared samples
    compared: NDArray[np.int64] = field(repr=False)  # sample indices within the segment
    t_s: Array = field(repr=False)
    # the servo alone, on its own streams (s from the segment's start): the measured angle's
    # compared stamps, the setpoints from MAX_DELAY_S before the start, the arm at the start
    servo_compare_t_s: Array = field(repr=False)
    setpoint_t_s: Array = field(repr=False)
    setpoint_rad: Array = field(repr=False)
    servo_angle0_rad: float = 0.0
    servo_rate_rad_s: float = 0.0


def recording_inputs(rec: Recording) -> tuple[Array, Array]:
    """The replay's inputs over the whole recording: the smoothed servo angle (rad) and the
    current (NED, m/s; none recorded: still water)."""
    servo_all = _smooth(_bridged(rec.column('servo_rad')), SERVO_SMOOTH_S, rec.tick_s)
    current_all = np.nan_to_num(np.stack([rec.column(c) for c in CURRENT_COLUMNS], axis=1))
    return servo_all, current_all


def prepare_segments(recordings: Sequence[Recording], segments: Sequence[Segment]
                     ) -> list[PreparedSegment]:
    """:func:`prepare` of each segment, in order, each recording's inputs smoothed once."""
    inputs: dict[int, tuple[Array, Array]] = {}
    prepared = []
    for seg in segments:
        rec = recordings[seg.bag]
        if seg.bag not in inputs:
            inputs[seg.bag] = recording_inputs(rec)
        prepared.append(prepare(rec, seg, inputs[seg.bag]))
    return prepared


def prepare(rec: Recording, seg: Segment, inputs: tuple[Array, Array] | None = None
            ) -> PreparedSegment:
    """Smooth the inputs of one segment and pick its compared samples (``inputs``: the
    recording's :func:`recording_inputs`, when already made)."""
    sl = slice(seg.start, seg.stop)
    servo_all, current_all = inputs if inputs is not None else recording_inputs(rec)
    x0 = np.zeros(k.N_STATE)
    for j, name in enumerate(STATE_COLUMNS):
        x0[j] = smoothed_at(rec.column(name), seg.start, STATE_SMOOTH_S, rec.tick_s)
    if not rec.has_pose:
        x0[0] = x0[1] = x0[2] = 0.0
        x0[6:9] = 0.0  # surge from the run-in
    x0[k.S_BETA] = servo_all[seg.start]
    every = max(1, round(COMPARE_EVERY_S / rec.tick_s))
    compared = np.arange(every, seg.stop - seg.start, every)
    idx = seg.start + compared
    measured = {
        'yaw': rec.column('yaw_rad')[idx], 'r': rec.column('r_rad_s')[idx],
        'u': rec.column('u_m_s')[idx], 'north': rec.column('north_m')[idx],
        'east': rec.column('east_m')[idx],
    }
    run_in_servo = run_in_current = None
    if not rec.has_pose:
        first = max(0, seg.start - round(RUN_IN_S / rec.tick_s))
        if seg.start - first >= 2:
            run_in_servo = servo_all[first:seg.start + 1]
            run_in_current = current_all[first:seg.start + 1]
    # the servo alone, on its own streams: the measured angle every COMPARE_EVERY_S
    pot_t, pot_v = rec.servo_series
    t0, t1 = float(rec.t_s[seg.start]), float(rec.t_s[seg.stop - 1])
    inside = np.nonzero((pot_t > t0) & (pot_t <= t1))[0]
    picked = inside[np.unique(np.floor((pot_t[inside] - t0) / COMPARE_EVERY_S),
                              return_index=True)[1]] if inside.size else inside
    measured['servo'] = pot_v[picked]
    sp_t, sp_v = rec.setpoint_series
    keep = (sp_t >= t0 - MAX_DELAY_S - 1.0) & (sp_t <= t1)
    if pot_t.size >= 2:
        angle0 = float(np.interp(t0, pot_t, pot_v))
        rate = float((np.interp(t0 + rec.tick_s, pot_t, pot_v) - angle0) / rec.tick_s)
    else:
        angle0, rate = float(servo_all[seg.start]), 0.0
    return PreparedSegment(
        segment=seg, has_pose=rec.has_pose, tick_s=rec.tick_s, x0=x0,
        servo_rad=servo_all[sl], current_ned=current_all[sl], run_in_servo_rad=run_in_servo,
        run_in_current=run_in_current, measured=measured, compared=compared,
        t_s=rec.t_s[sl] - rec.t_s[seg.start], servo_compare_t_s=pot_t[picked] - t0,
        setpoint_t_s=sp_t[keep] - t0, setpoint_rad=sp_v[keep], servo_angle0_rad=angle0,
        servo_rate_rad_s=rate,
    )


def replay_servo_alone(servo: ServoParams, prep: PreparedSegment, delay_s: float,
                       offset_rad: float = 0.0) -> Array:
    """The measured angle (rad) the servo model predicts at the segment's compared stamps: the
    servo alone (core/servo.py, the board emulator's) driven by the recorded setpoints, each
    from its stamp plus ``delay_s`` until the next, from the measured angle and rate; the pot
    reads the arm ``offset_rad`` high (the calibration's residual error)."""
    kp, kd, ki = servo.gains
    consts = (kp, kd, ki, servo.supply_v, servo.gear_ratio, servo.k_e_v_s_rad,
              servo.resistance_ohm, servo.total_inertia_kg_m2, servo.viscous_n_m_s_rad)
    changes = prep.setpoint_t_s + delay_s
    # the times the held setpoint changes or an angle is compared, in order
    events = np.union1d(changes[changes > 0.0], prep.servo_compare_t_s)
    angle, rate = prep.servo_angle0_rad - offset_rad, prep.servo_rate_rad_s
    integral = energy = 0.0
    out = np.full(prep.servo_compare_t_s.size, math.nan)
    compare = {float(t): i for i, t in enumerate(prep.servo_compare_t_s)}
    before = int(np.searchsorted(changes, 0.0, side='right')) - 1
    setpoint = float(prep.setpoint_rad[before]) if before >= 0 else angle
    t = 0.0
    for event in events:
        span = float(event) - t
        if span > 0.0:
            n_sub = max(1, math.ceil(span / SERVO_STEP_S))
            angle, rate, integral, energy = servo_advance(
                *consts, angle, rate, integral, energy, setpoint, False, span / n_sub, n_sub,
                -math.inf, math.inf)
            t = float(event)
        index = compare.get(float(event))
        if index is not None:
            out[index] = angle + offset_rad
        j = int(np.searchsorted(changes, t, side='right')) - 1
        if j >= 0:
            setpoint = float(prep.setpoint_rad[j])
    return out


def replay_substeps(tick_s: float, dt_s: float) -> int:
    """RK4 sub-steps of a recorded tick: ``dt_s``'s when it divides the tick (a simulated run),
    else the fewest whose step is no longer than ``dt_s`` (a real-time bag's tick is the
    measured rate of its fastest stream, 0.0099 s for a PIC at 101 Hz)."""
    try:
        return substeps(tick_s, dt_s)
    except ParameterError:
        return max(1, math.ceil(tick_s / dt_s - 1e-9))


def replay_segment(model: PlantModel, prep: PreparedSegment, n_sub: int) -> Array:
    """The replayed REPLAY_COLUMNS over the segment's samples."""
    x0 = prep.x0.copy()
    if prep.run_in_servo_rad is not None and prep.run_in_current is not None:
        run_in = replay_servo(model, PlantState(0.0, np.zeros(k.N_STATE)),
                              prep.run_in_servo_rad, prep.run_in_current, prep.tick_s, n_sub)
        if np.isfinite(run_in[-1]).all():
            x0[6], x0[7] = run_in[-1, R_U], run_in[-1, 4]
    return replay_servo(model, PlantState(0.0, x0), prep.servo_rad, prep.current_ned,
                        prep.tick_s, n_sub)


def signal_errors(prep: PreparedSegment, replay: Array, servo_replay: Array | None = None
                  ) -> dict[str, Array]:
    """Replayed minus measured, per signal, in SI (track: north then east; servo: only with
    a servo replay)."""
    sim = replay[prep.compared]
    m = prep.measured
    errors = {
        'heading': ssa_array(sim[:, R_YAW] - m['yaw']),
        'yaw_rate': sim[:, R_R] - m['r'],
    }
    if prep.has_pose:
        errors['surge'] = sim[:, R_U] - m['u']
        errors['track'] = np.concatenate((sim[:, R_NORTH] - m['north'],
                                          sim[:, R_EAST] - m['east']))
    if servo_replay is not None:
        errors['servo'] = servo_replay - m['servo']
    return errors


def weighted_residuals(errors: Mapping[str, Array]) -> Array:
    parts = [errors[name] / SIGNALS[name][1] for name in SIGNALS if name in errors]
    r = np.concatenate(parts) if parts else np.zeros(0)
    return np.where(np.isfinite(r), r, DIVERGED_RESIDUAL)


@dataclass(frozen=True)
class ParameterEstimate(FittedKey):
    """A fitted parameter: its estimate (None when unidentifiable), 95 % interval, standard
    deviation, and why it is not identifiable."""

    key: str
    unit: str
    initial: float
    value: float  # where the fit ended, identifiable or not
    std: float
    identifiable: bool
    reason: str = ''
    note: str = ''  # a strong correlation of an identifiable parameter
    t95: float = 1.96  # the interval's half-width in standard deviations

    @property
    def estimate(self) -> float | None:
        return self.value if self.identifiable else None

    @property
    def ci95(self) -> tuple[float, float]:
        return self.value - self.t95 * self.std, self.value + self.t95 * self.std


def t95(clusters: int, n_params: int) -> float:
    """The 97.5 % quantile of Student's t with G - p degrees of freedom (G segments, p
    parameters), the degrees the covariance's factor G / (G - p) counts: with few clusters
    the normal's 1.96 gives intervals too narrow (Cameron and Miller, "A practitioner's guide
    to cluster-robust inference", 2015, sec. VI, recommend t critical values). Infinite when
    G <= p."""
    from scipy.special import stdtrit

    df = clusters - n_params
    return float(stdtrit(df, 0.975)) if df > 0 else math.inf


@dataclass(frozen=True)
class SegmentResult:
    """A used segment's replay with the initial and the fitted values, and its RMS errors."""

    prepared: PreparedSegment
    initial_replay: Array = field(repr=False)
    fitted_replay: Array = field(repr=False)
    rms_initial: dict[str, float]
    rms_fitted: dict[str, float]


@dataclass(frozen=True)
class FitResult:
    parameters: list[ParameterEstimate]
    correlation: Array
    segments: list[SegmentResult]
    rms_initial: dict[str, float]  # per signal, in the signal's unit
    rms_fitted: dict[str, float]
    evaluations: int
    message: str
    converged: bool


def rms_by_signal(errors: Sequence[Mapping[str, Array]]) -> dict[str, float]:
    """RMS of each signal over the given segments' errors, in the signal's shown unit."""
    out: dict[str, float] = {}
    for name, (_, _, shown) in SIGNALS.items():
        parts = [e[name] for e in errors if name in e]
        if parts:
            values = np.concatenate(parts)
            values = values[np.isfinite(values)]
            out[name] = float(np.sqrt(np.mean(values**2)) * shown) if values.size else math.nan
    return out


class FitProblem:
    """The model of a set of parameter values, and the residuals of the prepared segments."""

    def __init__(self, prepared: Sequence[PreparedSegment], params: Sequence[FitParameter],
                 resolved: Mapping[str, Any], thrust_model: str, dt_s: float) -> None:
        self.prepared = list(prepared)
        self.params = list(params)
        self.model_doc = dict(resolved['model'])
        self.servo_doc = dict(resolved['servo'])
        self.thrust_model = thrust_model
        self.dt_s = dt_s
        self.evaluations = 0
        # called before each evaluation (a stop request raises from it)
        self.before_evaluation: Callable[[], None] | None = None
        self.fits_servo = any(p.section == 'servo' for p in self.params)
        self.servo_delay_s = 0.0
        self.servo_offset_rad = 0.0
        self._residual_size: int | None = None  # known after the first evaluation
        self._last: tuple[tuple[float, ...], Array] | None = None  # the last residuals
        if self.fits_servo and self.prepared:
            self.calibrate_servo([p.initial for p in self.params])

    def parts(self, values: Sequence[float]) -> tuple[PlantModel, ServoParams]:
        model_doc = copy.deepcopy(self.model_doc)
        servo_doc = dict(self.servo_doc)
        for param, value in zip(self.params, values, strict=True):
            (servo_doc if param.section == 'servo' else model_doc)[param.name] = float(value)
        servo = servo_from_section(servo_doc)
        return build_plant_model(vehicle_from_model(model_doc), servo, self.thrust_model,
                                 replayed_servo=True), servo

    def calibrate_servo(self, values: Sequence[float]) -> None:
        """Set the transport delay (s) from setpoint to measured angle (the bridge, the serial
        line, the telemetry's sampling; on a grid of DELAY_STEP_S up to MAX_DELAY_S) and the
        pot's offset from the arm (rad) that fit best at ``values``."""
        _, servo = self.parts(values)

        def errors(delay: float, offset: float) -> Array:
            return np.concatenate([replay_servo_alone(servo, p, delay, offset)
                                   - p.measured['servo'] for p in self.prepared])

        delays = np.arange(0.0, MAX_DELAY_S + 1e-9, DELAY_STEP_S)
        offset = delay = 0.0
        for _ in range(2):  # the offset moves the replay's start a little: twice is enough
            costs, means = [], []
            for candidate in delays:
                e = errors(float(candidate), offset)
                means.append(float(np.nanmean(e)))
                costs.append(float(np.nansum((e - means[-1])**2)))
            best = int(np.argmin(costs))
            delay = float(delays[best])
            offset -= means[best]
        self.servo_delay_s, self.servo_offset_rad = delay, offset

    def replays(self, values: Sequence[float]) -> list[Array]:
        model, _ = self.parts(values)
        return [replay_segment(model, p, replay_substeps(p.tick_s, self.dt_s))
                for p in self.prepared]

    def servo_replays(self, values: Sequence[float]) -> list[Array] | None:
        if not self.fits_servo:
            return None
        _, servo = self.parts(values)
        return [replay_servo_alone(servo, p, self.servo_delay_s, self.servo_offset_rad)
                for p in self.prepared]

    def evaluate(self, values: Sequence[float]) -> tuple[list[Array], list[dict[str, Array]]]:
        """The body replays and the signal errors of every segment at ``values``."""
        replays = self.replays(values)
        servo_replays = self.servo_replays(values)
        servo: list[Array | None] = (list(servo_replays) if servo_replays is not None
                                     else [None] * len(self.prepared))
        return replays, [signal_errors(p, r, sr)
                         for p, r, sr in zip(self.prepared, replays, servo, strict=True)]

    def errors(self, values: Sequence[float]) -> list[dict[str, Array]]:
        return self.evaluate(values)[1]

    def residuals(self, values: Array) -> Array:
        self.evaluations += 1
        if self.before_evaluation is not None:
            self.before_evaluation()
        try:
            errors = self.errors([float(v) for v in values])
        except ParameterError:  # values the vehicle refuses: as bad as a diverged replay
            if self._residual_size is None:
                self._residual_size = sum(weighted_residuals(e).size for e in self.errors(
                    [p.initial for p in self.params]))
            return np.full(self._residual_size, DIVERGED_RESIDUAL)
        residual = np.concatenate([weighted_residuals(e) for e in errors])
        self._residual_size = residual.size
        self._last = (tuple(float(v) for v in values), residual)
        return residual

    def jacobian(self, values: Array) -> Array:
        """Forward differences of the residuals, each parameter's step DIFF_STEP times its
        size: its value, but never less than its typical size (1 % of its range, or its initial
        value). A purely relative step (scipy's ``diff_step``) shrinks to nothing at zero, and
        a parameter that crosses zero (``tendon_bias_deg``) then looks insensitive there and the
        fit stops on it."""
        x = np.asarray(values, dtype=np.float64)
        last = self._last
        f0 = last[1] if last is not None and last[0] == tuple(float(v) for v in x) \
            else self.residuals(x)
        jac = np.empty((f0.size, x.size))
        for i, param in enumerate(self.params):
            low, high = param.bounds
            span = high - low
            typical = 0.01 * span if math.isfinite(span) else max(abs(param.initial), 1.0)
            step = DIFF_STEP * max(abs(float(x[i])), typical)
            if x[i] + step > high:  # step back from an upper bound
                step = -step
            moved = x.copy()
            moved[i] += step
            jac[:, i] = (self.residuals(moved) - f0) / step
        return jac


def diverging_segments(problem: FitProblem, segments: Sequence[Segment]) -> list[Segment]:
    """``segments`` with those whose replay leaves the finite numbers at the initial values
    marked unused (their fixed penalty would swamp every estimate); the problem keeps the
    others."""
    replays = problem.replays([p.initial for p in problem.params])
    bad = {id(p.segment) for p, r in zip(problem.prepared, replays, strict=True)
           if not np.isfinite(r).all()}
    problem.prepared = [p for p in problem.prepared if id(p.segment) not in bad]
    return [replace(s, used=False, reason='its replay leaves the finite numbers at the initial '
                    'values') if id(s) in bad else s for s in segments]


def _identifiability(param: FitParameter, value: float, std: float, sensitivity: float,
                     clusters: int, n_params: int, rank_deficient: bool, t: float) -> str:
    """Why a parameter is not identifiable ('' when it is)."""
    low, high = param.bounds
    span = high - low
    if sensitivity < MIN_SENSITIVITY:
        return 'the recorded signals do not depend on it'
    if rank_deficient:
        return 'the signals cannot tell it from the other parameters (J^T J is singular)'
    if clusters <= n_params:
        return (f'{clusters} segment(s) for {n_params} parameter(s): too few to estimate its '
                'uncertainty')
    if min(value - low, high - value) <= 1e-6 * span:
        return f'it ends on a bound of its range ({low:g} to {high:g})'
    if not math.isfinite(std):
        return 'its uncertainty is not finite'
    half = t * std
    if low < 0.0 < high:
        if half > MAX_CI_HALF_OF_RANGE * span:
            return (f'its 95 % interval (+-{half:.3g}) spans more than '
                    f'{100 * MAX_CI_HALF_OF_RANGE:.0f} % of its range')
    elif half > MAX_CI_HALF_RELATIVE * abs(value):
        return (f'its 95 % interval (+-{half:.3g}) is wider than '
                f'{100 * MAX_CI_HALF_RELATIVE:.0f} % of the estimate')
    return ''


def cluster_covariance(jac: Array, residual: Array, sizes: Sequence[int]
                       ) -> tuple[Array, bool]:
    """The sandwich covariance with each block of ``sizes`` rows a cluster (see the module
    docstring), and whether J^T J is rank-deficient."""
    n = jac.shape[1]
    jtj = jac.T @ jac
    scale = np.sqrt(np.clip(np.diag(jtj), 1e-300, None))
    scaled = jtj / np.outer(scale, scale)
    rank_deficient = bool(np.linalg.cond(scaled) > MAX_CONDITION)
    bread = np.linalg.pinv(jtj)
    meat = np.zeros((n, n))
    row = 0
    for size in sizes:
        g = jac[row:row + size].T @ residual[row:row + size]
        meat += np.outer(g, g)
        row += size
    clusters = len(sizes)
    factor = clusters / (clusters - n) if clusters > n else math.inf
    with np.errstate(invalid='ignore'):
        cov = bread @ meat @ bread * factor
    return cov, rank_deficient


def fit(problem: FitProblem, log: Callable[[str], None] = lambda _: None) -> FitResult:
    """Fit the problem's parameters; the result holds every statistic the report shows."""
    from scipy.optimize import least_squares

    params = problem.params
    x0 = np.array([p.initial for p in params])
    lows = np.array([p.bounds[0] for p in params])
    highs = np.array([p.bounds[1] for p in params])
    initial_replays, initial_errors = problem.evaluate(list(x0))
    x_start = np.clip(x0, lows, highs)
    log(f'fitting {", ".join(p.key for p in params)} on {len(problem.prepared)} segments')
    sol = least_squares(problem.residuals, x_start, jac=problem.jacobian,
                        bounds=(lows, highs), x_scale='jac', max_nfev=MAX_EVALUATIONS)
    values = [float(v) for v in sol.x]
    fitted_replays, fitted_errors = problem.evaluate(values)
    residual = np.asarray(sol.fun)
    sizes = [weighted_residuals(e).size for e in fitted_errors]
    jac = np.asarray(sol.jac, dtype=np.float64)
    cov, rank_deficient = cluster_covariance(jac, residual, sizes)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # the residual change (noise units) for the parameter moved across its range
    spans = np.array([min(p.bounds[1] - p.bounds[0], 1e6) for p in params])
    sensitivity = np.linalg.norm(jac, axis=0) * spans
    with np.errstate(invalid='ignore', divide='ignore'):
        corr = cov / np.outer(std, std)
    corr = np.where(np.isfinite(corr), np.clip(corr, -1.0, 1.0), 0.0)
    np.fill_diagonal(corr, 1.0)
    estimates = []
    t = t95(len(sizes), len(params))
    for i, param in enumerate(params):
        reason = _identifiability(param, values[i], float(std[i]), float(sensitivity[i]),
                                  len(sizes), len(params), rank_deficient, t)
        partners = [f'{other.key} ({corr[i, j]:+.3f})' for j, other in enumerate(params)
                    if j != i and abs(corr[i, j]) > MAX_CORRELATION]
        note = f'correlated with {", ".join(partners)}' if partners else ''
        if reason and note:
            reason += f'; {note}: only their combination is determined'
        estimates.append(ParameterEstimate(
            key=param.key, unit=param.spec.unit, initial=param.initial, value=values[i],
            std=float(std[i]), identifiable=not reason, reason=reason,
            note='' if reason else note, t95=t))
    segments = [
        SegmentResult(p, ri, rf, rms_by_signal([ei]), rms_by_signal([ef]))
        for p, ri, rf, ei, ef in zip(problem.prepared, initial_replays, fitted_replays,
                                     initial_errors, fitted_errors, strict=True)
    ]
    return FitResult(
        parameters=estimates, correlation=corr, segments=segments,
        rms_initial=rms_by_signal(initial_errors), rms_fitted=rms_by_signal(fitted_errors),
        evaluations=problem.evaluations, message=str(sol.message), converged=sol.status > 0,
    )

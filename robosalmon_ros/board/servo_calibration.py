"""Tail-servo calibration: pulse width (us) <-> servo angle (rad) <-> pot reading (ADC counts).

Angle convention: the servo angle of robosalmon_msgs/TailState (``servo_angle_rad``), rad,
positive = starboard tendon pulled. Both maps are linear about neutral::

    pulse_us = neutral_us + us_per_rad * angle_rad        (clamped to [min_us, max_us])
    adc      = adc_at_neutral + adc_per_rad * angle_rad

``us_per_rad`` and ``adc_per_rad`` carry the directions: either may be negative (a servo or a
pot mounted the other way round).

:func:`fit_calibration` derives one from a bench sweep (hardware.md §3): commanded pulses and
the pot readings at each, and the pot's own counts per radian (a property of the pot, not of
the sweep). The YAML form is config/servo_calibration.yaml (:func:`calibration_from_mapping`).

Pure: no I/O.
"""

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.servo import PulseMapping

PULSE_US_MIN = 500.0  # no hobby servo wants less (the Pololu board goes down to 250 us)
PULSE_US_MAX = 2500.0
ADC_MAX = 1023  # the PIC's 10-bit ADC

REQUIRED_KEYS = ('neutral_us', 'us_per_rad', 'min_us', 'max_us', 'adc_at_neutral', 'adc_per_rad')
OPTIONAL_KEYS = ('end_stop_low_us', 'end_stop_high_us', 'fitted_from')


class CalibrationError(RoboSalmonError, ValueError):
    """A servo calibration is invalid (a field out of range, a bad mapping) or cannot be fitted
    from a sweep."""


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise CalibrationError(f'{name} must be finite, got {value!r}')
    return value


@dataclass(frozen=True)
class ServoCalibration:
    """The calibrated maps of the tail servo (see the module docstring for the equations).

    Attributes:
        neutral_us: pulse width of servo angle 0 (us).
        us_per_rad: pulse-width change per radian of servo angle (us/rad, signed).
        min_us, max_us: pulse limits (us): min_us < neutral_us < max_us, inside 500..2500 us.
        adc_at_neutral: pot reading at servo angle 0 (counts).
        adc_per_rad: pot counts per radian of servo angle (counts/rad, signed).
        end_stop_low_us, end_stop_high_us: where a fit found the mechanical end stops (us;
            None when not measured); informational, the limits are min_us and max_us.
        fitted_from: free text on where the numbers come from.
    """

    neutral_us: float
    us_per_rad: float
    min_us: float
    max_us: float
    adc_at_neutral: float
    adc_per_rad: float
    end_stop_low_us: float | None = None
    end_stop_high_us: float | None = None
    fitted_from: str = ''

    def __post_init__(self) -> None:
        for name in REQUIRED_KEYS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CalibrationError(f'{name} must be a number, got {value!r}')
            _finite(name, float(value))
        for name in ('end_stop_low_us', 'end_stop_high_us'):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)
                                      or not math.isfinite(value)):
                raise CalibrationError(f'{name} must be a finite number or None, got {value!r}')
        for name in ('min_us', 'max_us', 'neutral_us'):
            value = getattr(self, name)
            if not PULSE_US_MIN <= value <= PULSE_US_MAX:
                raise CalibrationError(
                    f'{name} must be in {PULSE_US_MIN:g}..{PULSE_US_MAX:g} us, got {value:g}')
        if not self.min_us < self.neutral_us:
            raise CalibrationError(
                f'min_us ({self.min_us:g}) must be below neutral_us ({self.neutral_us:g})')
        if not self.neutral_us < self.max_us:
            raise CalibrationError(
                f'max_us ({self.max_us:g}) must be above neutral_us ({self.neutral_us:g})')
        for name in ('us_per_rad', 'adc_per_rad'):
            if getattr(self, name) == 0.0:
                raise CalibrationError(f'{name} must not be zero')
        for name in ('min_us', 'max_us'):
            adc = self.adc_of_angle(self.angle_of_pulse_rad(getattr(self, name)))
            if not 0.0 <= adc <= ADC_MAX:
                raise CalibrationError(
                    f'adc_at_neutral/adc_per_rad put {name} at {adc:.1f} counts, outside '
                    f'0..{ADC_MAX}')

    # ---- maps -----------------------------------------------------------------------------------
    def pulse_us(self, angle_rad: float) -> float:
        """The pulse width (us) for a servo angle (rad), clamped to [min_us, max_us].

        CalibrationError when ``angle_rad`` is NaN or infinite (never a silent neutral).
        """
        pulse = self.neutral_us + self.us_per_rad * _finite('angle_rad', float(angle_rad))
        return min(self.max_us, max(self.min_us, pulse))

    def angle_of_pulse_rad(self, pulse_us: float) -> float:
        """The servo angle (rad) a pulse width (us) commands; not clamped."""
        return (_finite('pulse_us', float(pulse_us)) - self.neutral_us) / self.us_per_rad

    def angle_of_adc_rad(self, adc: float) -> float:
        """The servo angle (rad) of a pot reading (counts); not clamped."""
        return (_finite('adc', float(adc)) - self.adc_at_neutral) / self.adc_per_rad

    def adc_of_angle(self, angle_rad: float) -> float:
        """The pot reading (counts, not rounded or clamped) at a servo angle (rad)."""
        return self.adc_at_neutral + self.adc_per_rad * _finite('angle_rad', float(angle_rad))

    @property
    def min_angle_rad(self) -> float:
        """The lowest angle the pulse limits allow (rad), whatever the sign of us_per_rad."""
        return min(self.angle_of_pulse_rad(self.min_us), self.angle_of_pulse_rad(self.max_us))

    @property
    def max_angle_rad(self) -> float:
        """The highest angle the pulse limits allow (rad)."""
        return max(self.angle_of_pulse_rad(self.min_us), self.angle_of_pulse_rad(self.max_us))

    def travel_angles_rad(self, margin_us: float = 50.0) -> tuple[float, float]:
        """(lowest, highest) angle the servo can physically take (rad): the mechanical end
        stops where a fit found them, else the pulse limits widened by ``margin_us`` (a
        calibration keeps its limits that far inside the stops, hardware.md §3). A pot
        reading beyond them is not a position but a fault (open pot, a glitch)."""
        low_us = self.end_stop_low_us if self.end_stop_low_us is not None else (
            self.min_us - margin_us)
        high_us = self.end_stop_high_us if self.end_stop_high_us is not None else (
            self.max_us + margin_us)
        # never narrower than the limits (a stop recorded inside them would be a bad fit)
        low_us, high_us = min(low_us, self.min_us), max(high_us, self.max_us)
        ends = (self.angle_of_pulse_rad(low_us), self.angle_of_pulse_rad(high_us))
        return min(ends), max(ends)

    def clamp_angle_rad(self, angle_rad: float) -> float:
        """``angle_rad`` limited to [min_angle_rad, max_angle_rad]; CalibrationError if NaN."""
        angle = _finite('angle_rad', float(angle_rad))
        return min(self.max_angle_rad, max(self.min_angle_rad, angle))

    def pulse_mapping(self) -> PulseMapping:
        """The pulse part as the servo model's PulseMapping (core/servo.py), for the sim."""
        return PulseMapping(self.neutral_us, self.us_per_rad, self.min_us, self.max_us)


# ---- YAML form ----------------------------------------------------------------------------------
def calibration_from_mapping(data: object) -> ServoCalibration:
    """A calibration from its YAML mapping (config/servo_calibration.yaml).

    Required keys: neutral_us, us_per_rad, min_us, max_us, adc_at_neutral, adc_per_rad (numbers).
    Optional: end_stop_low_us, end_stop_high_us (numbers), fitted_from (text). A missing or
    unknown key, or a value of the wrong type, raises CalibrationError naming the key.
    """
    if not isinstance(data, Mapping):
        raise CalibrationError(f'the calibration must be a mapping, got {type(data).__name__}')
    for key in data:
        if key not in REQUIRED_KEYS and key not in OPTIONAL_KEYS:
            raise CalibrationError(f'{key}: unknown key (known: '
                                   f'{", ".join(REQUIRED_KEYS + OPTIONAL_KEYS)})')
    numbers: dict[str, float] = {}
    for key in REQUIRED_KEYS + OPTIONAL_KEYS[:2]:
        if key not in data:
            if key in REQUIRED_KEYS:
                raise CalibrationError(f'{key}: missing')
            continue
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CalibrationError(f'{key}: must be a number, got {value!r}')
        numbers[key] = float(value)
    fitted_from = data.get('fitted_from', '')
    if fitted_from is None:
        fitted_from = ''
    if isinstance(fitted_from, Mapping | list):
        raise CalibrationError(f'fitted_from: must be text, got {fitted_from!r}')
    try:
        return ServoCalibration(
            numbers['neutral_us'], numbers['us_per_rad'], numbers['min_us'],
            numbers['max_us'], numbers['adc_at_neutral'], numbers['adc_per_rad'],
            numbers.get('end_stop_low_us'), numbers.get('end_stop_high_us'), str(fitted_from))
    except CalibrationError as exc:
        raise CalibrationError(f'servo calibration: {exc}') from None


def calibration_to_mapping(cal: ServoCalibration) -> dict[str, float]:
    """The six calibration numbers, and the end stops when known, as a YAML-ready mapping
    (``fitted_from``, being text, is left out; write it as a comment)."""
    out = {key: float(getattr(cal, key)) for key in REQUIRED_KEYS}
    for key in OPTIONAL_KEYS[:2]:
        value = getattr(cal, key)
        if value is not None:
            out[key] = float(value)
    return out


# ---- fitting a sweep ----------------------------------------------------------------------------
def _end_run(y: np.ndarray, p: np.ndarray, extreme: float, tol: float, low_end: bool) -> int:
    """How many samples from one end (sorted by pulse) sit within ``tol`` of the extreme
    reading, if they span more than one pulse (the pot flat while the pulse moves); else 0."""
    order = range(len(y)) if low_end else range(len(y) - 1, -1, -1)
    count = 0
    for i in order:
        if abs(y[i] - extreme) > tol:
            break
        count += 1
    run = p[:count] if low_end else p[len(p) - count:]
    return count if count >= 2 and float(np.ptp(run)) > 0.0 else 0


def fit_calibration(pulses_us: Sequence[float], adc: Sequence[float], angle_per_adc_rad: float,
                    margin_us: float = 50.0,
                    stall_tolerance_counts: float = 3.0) -> ServoCalibration:
    """Fit a calibration to a slow sweep: the pot reading (counts) at each commanded pulse (us).

    Method:

    1. Sort by pulse. The ADC's direction is the sign of the least-squares slope of all samples.
    2. End stops: the servo stalls against a stop, so the reading goes flat while the pulse still
       changes. The samples at the low-pulse end whose reading is within
       ``stall_tolerance_counts`` of the reading there at the extreme (the minimum for a rising
       ADC), if they span two or more pulses, are the low stop's plateau; likewise at the high
       end. The tolerance must exceed the reading's noise (peak to peak) and stay below the
       ADC change of one sweep step (with 0.38 counts/us, 25 us steps move ~9 counts).
    3. A line ``adc = a + b pulse`` is fitted by least squares to the samples strictly between
       the plateaus (all the samples when no stop was hit).
    4. A stop's pulse is where the line meets its plateau's median reading (kept between the
       fitted samples and the sweep's end). The pulse limits are
       the stop pulses moved inward by ``margin_us``, or the sweep's ends when no stop was hit
       (never outside 500..2500 us).
    5. neutral_us: with both stops hit, the pulse where the line reads the mid of the two
       plateaus (the centre of the mechanical travel); otherwise 1500 us if strictly inside the
       limits, else the mid of the limits. adc_at_neutral = a + b neutral_us.
    6. adc_per_rad = 1 / angle_per_adc_rad (the pot's counts per radian, sign included: the sign
       says which way a positive servo angle turns the pot), us_per_rad = adc_per_rad / b.

    CalibrationError when the inputs are malformed, fewer than 5 samples lie between the stops,
    or the ADC does not follow the pulse (the line's change over the fitted span below four
    tolerances, or its fit explaining less than 90 % of the variance).
    """
    p = np.asarray(pulses_us, dtype=float)
    y = np.asarray(adc, dtype=float)
    if p.ndim != 1 or y.shape != p.shape:
        raise CalibrationError(
            f'pulses_us and adc must be sequences of the same length, got {p.shape} and {y.shape}')
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(y))):
        raise CalibrationError('pulses_us and adc must be finite')
    _finite('angle_per_adc_rad', float(angle_per_adc_rad))
    if angle_per_adc_rad == 0.0:
        raise CalibrationError('angle_per_adc_rad must not be zero')
    if not (math.isfinite(margin_us) and margin_us >= 0.0):
        raise CalibrationError(f'margin_us must be finite and >= 0, got {margin_us!r}')
    if not (math.isfinite(stall_tolerance_counts) and stall_tolerance_counts > 0.0):
        raise CalibrationError(
            f'stall_tolerance_counts must be finite and > 0, got {stall_tolerance_counts!r}')
    if p.size < 5:
        raise CalibrationError(f'{p.size} samples: at least 5 are needed')
    order = np.argsort(p, kind='stable')
    p, y = p[order], y[order]
    if float(np.ptp(p)) == 0.0:
        raise CalibrationError('the sweep does not change the pulse')
    tol = float(stall_tolerance_counts)
    direction = 1.0 if np.polyfit(p, y, 1)[0] >= 0.0 else -1.0
    rising = direction * y  # increases with the pulse where the servo follows
    low_n = _end_run(rising, p, float(rising.min()), tol, low_end=True)
    high_n = _end_run(rising, p, float(rising.max()), tol, low_end=False)
    inner = slice(low_n, p.size - high_n)
    pf, yf = p[inner], y[inner]
    if pf.size < 5:
        raise CalibrationError(
            f'{pf.size} samples between the end stops (of {p.size}): at least 5 are needed')
    if float(np.ptp(pf)) == 0.0:
        raise CalibrationError('the samples between the end stops share one pulse')
    b, a = (float(v) for v in np.polyfit(pf, yf, 1))
    change = abs(b) * float(np.ptp(pf))
    residual = yf - (a + b * pf)
    variance = float(np.var(yf))
    explained = 1.0 - float(np.var(residual)) / variance if variance > 0.0 else 0.0
    if b * direction <= 0.0 or change < 4.0 * tol or explained < 0.9:
        raise CalibrationError(
            f'the ADC does not follow the pulse: slope {b:.4g} counts/us, a change of '
            f'{change:.1f} counts over {float(np.ptp(pf)):.0f} us, r^2 {explained:.3f}')

    def stop_pulse(plateau: np.ndarray, between: tuple[float, float]) -> float:
        meet = (float(np.median(plateau)) - a) / b
        return min(max(meet, min(between)), max(between))

    stop_low = stop_high = None
    low_us, high_us = float(p[0]), float(p[-1])
    if low_n:
        stop_low = stop_pulse(y[:low_n], (float(p[0]), float(pf[0])))
        low_us = stop_low + margin_us
    if high_n:
        stop_high = stop_pulse(y[p.size - high_n:], (float(pf[-1]), float(p[-1])))
        high_us = stop_high - margin_us
    low_us = max(PULSE_US_MIN, low_us)
    high_us = min(PULSE_US_MAX, high_us)
    if not low_us < high_us:
        raise CalibrationError(
            f'no travel left inside the end stops with a margin of {margin_us:g} us '
            f'(limits {low_us:.1f}..{high_us:.1f} us)')
    if stop_low is not None and stop_high is not None:
        mid_adc = 0.5 * (float(np.median(y[:low_n])) + float(np.median(y[p.size - high_n:])))
        neutral = (mid_adc - a) / b
    elif low_us < 1500.0 < high_us:
        neutral = 1500.0
    else:
        neutral = 0.5 * (low_us + high_us)
    adc_per_rad = 1.0 / float(angle_per_adc_rad)
    rms = float(np.sqrt(np.mean(residual**2)))
    stops = ', '.join(f'{name} stop {v:.1f} us' for name, v in
                      (('low', stop_low), ('high', stop_high)) if v is not None) or 'no stop hit'
    return ServoCalibration(
        neutral_us=neutral, us_per_rad=adc_per_rad / b, min_us=low_us, max_us=high_us,
        adc_at_neutral=a + b * neutral, adc_per_rad=adc_per_rad,
        end_stop_low_us=stop_low, end_stop_high_us=stop_high,
        fitted_from=(f'sweep of {p.size} samples, {float(p[0]):.0f}..{float(p[-1]):.0f} us; '
                     f'{pf.size} fitted, rms {rms:.2f} counts; {stops}'))

"""Servo calibration: pulse <-> angle <-> ADC maps, limits, YAML form, the fit of a bench sweep."""

import math
import random
from pathlib import Path

import numpy as np
import pytest
import yaml

from robosalmon_ros.board.servo_calibration import (
    CalibrationError,
    ServoCalibration,
    calibration_from_mapping,
    calibration_to_mapping,
    fit_calibration,
)

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'servo_calibration.yaml'
US_PER_RAD = 1.0 / math.radians(0.1)  # 10 us/deg
ADC_PER_RAD = 1023.0 / math.radians(270.0)  # a 270 deg pot


def default_cal(**changes: float) -> ServoCalibration:
    fields = dict(neutral_us=1500.0, us_per_rad=US_PER_RAD, min_us=1000.0, max_us=2000.0,
                  adc_at_neutral=512.0, adc_per_rad=ADC_PER_RAD)
    fields.update(changes)
    return ServoCalibration(**fields)


@pytest.mark.parametrize('signs', [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)])
def test_round_trips(signs: tuple[float, float]) -> None:
    cal = default_cal(us_per_rad=signs[0] * 600.0, adc_per_rad=signs[1] * 200.0,
                      neutral_us=1480.0, adc_at_neutral=530.0)
    assert cal.pulse_us(0.0) == 1480.0 and cal.adc_of_angle(0.0) == 530.0
    assert cal.pulse_us(0.5) == pytest.approx(1480.0 + signs[0] * 300.0)
    assert cal.adc_of_angle(0.5) == pytest.approx(530.0 + signs[1] * 100.0)
    for angle in np.linspace(cal.min_angle_rad, cal.max_angle_rad, 17):
        pulse = cal.pulse_us(angle)
        assert cal.angle_of_pulse_rad(pulse) == pytest.approx(angle, abs=1e-12)
        assert cal.angle_of_adc_rad(cal.adc_of_angle(angle)) == pytest.approx(angle, abs=1e-12)
    for adc in (400.0, 512.5, 600):
        assert cal.adc_of_angle(cal.angle_of_adc_rad(adc)) == pytest.approx(adc)
    # the limits are ordered whatever the signs, and map onto the pulse limits
    assert cal.min_angle_rad < 0.0 < cal.max_angle_rad
    ends = sorted((cal.pulse_us(cal.min_angle_rad), cal.pulse_us(cal.max_angle_rad)))
    assert ends == pytest.approx([1000.0, 2000.0])
    assert cal.min_angle_rad == pytest.approx(-(480.0 if signs[0] > 0 else 520.0) / 600.0)
    assert cal.max_angle_rad == pytest.approx((520.0 if signs[0] > 0 else 480.0) / 600.0)


def test_clamping() -> None:
    cal = default_cal()
    assert cal.pulse_us(10.0) == 2000.0 and cal.pulse_us(-10.0) == 1000.0
    assert cal.pulse_us(math.radians(45.0)) == pytest.approx(1950.0)
    assert cal.clamp_angle_rad(10.0) == pytest.approx(math.radians(50.0))
    assert cal.clamp_angle_rad(-10.0) == pytest.approx(math.radians(-50.0))
    assert cal.clamp_angle_rad(0.25) == 0.25
    flipped = default_cal(us_per_rad=-US_PER_RAD)
    assert flipped.pulse_us(10.0) == 1000.0 and flipped.pulse_us(-10.0) == 2000.0
    for bad in (math.nan, math.inf, -math.inf):
        for call in (cal.pulse_us, cal.clamp_angle_rad, cal.adc_of_angle, cal.angle_of_adc_rad,
                     cal.angle_of_pulse_rad):
            with pytest.raises(CalibrationError, match='finite'):
                call(bad)


def test_pulse_mapping_for_the_sim() -> None:
    mapping = default_cal().pulse_mapping()
    assert mapping.angle_to_pulse_us(math.radians(10.0)) == pytest.approx(1600.0)
    assert mapping.angle_limits_rad == pytest.approx((math.radians(-50), math.radians(50)))


@pytest.mark.parametrize(('changes', 'word'), [
    ({'neutral_us': math.nan}, 'neutral_us must be finite'),
    ({'us_per_rad': math.inf}, 'us_per_rad must be finite'),
    ({'adc_at_neutral': -math.inf}, 'adc_at_neutral must be finite'),
    ({'min_us': 1500.0}, 'min_us'),
    ({'max_us': 1500.0}, 'max_us'),
    ({'min_us': 2100.0, 'max_us': 900.0}, 'min_us'),
    ({'min_us': 499.0}, 'min_us must be in 500..2500'),
    ({'max_us': 2501.0}, 'max_us must be in 500..2500'),
    ({'us_per_rad': 0.0}, 'us_per_rad must not be zero'),
    ({'adc_per_rad': 0.0}, 'adc_per_rad must not be zero'),
    ({'adc_per_rad': 600.0}, 'outside 0..1023'),  # +-0.87 rad x 600 leaves 0..1023
    ({'adc_at_neutral': 900.0}, 'max_us at 1089'),
    ({'adc_at_neutral': 100.0}, 'min_us at -89'),
])
def test_validation(changes: dict[str, float], word: str) -> None:
    with pytest.raises(CalibrationError, match=word):
        default_cal(**changes)


def test_validation_types() -> None:
    with pytest.raises(CalibrationError, match='neutral_us must be a number'):
        default_cal(neutral_us='1500')  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match='end_stop_low_us'):
        ServoCalibration(1500, 573, 1000, 2000, 512, 217, end_stop_low_us=math.nan)


def test_mapping_round_trip() -> None:
    cal = default_cal(neutral_us=1490.5)
    assert calibration_from_mapping(calibration_to_mapping(cal)) == cal
    data = calibration_to_mapping(cal)
    assert list(data) == ['neutral_us', 'us_per_rad', 'min_us', 'max_us', 'adc_at_neutral',
                          'adc_per_rad']
    noted = calibration_from_mapping({**data, 'end_stop_low_us': 940, 'end_stop_high_us': 2060.5,
                                      'fitted_from': 'bench, 2024'})
    assert (noted.end_stop_low_us, noted.end_stop_high_us, noted.fitted_from) == (
        940.0, 2060.5, 'bench, 2024')
    assert calibration_to_mapping(noted) == {**data, 'end_stop_low_us': 940.0,
                                             'end_stop_high_us': 2060.5}
    # through YAML text, as calibrate-servo writes it
    text = yaml.safe_dump(calibration_to_mapping(noted), sort_keys=False)
    assert calibration_from_mapping(yaml.safe_load(text)) == ServoCalibration(
        **{**calibration_to_mapping(noted)})
    ints = calibration_from_mapping({**data, 'neutral_us': 1500, 'min_us': 1000})
    assert ints.neutral_us == 1500.0 and isinstance(ints.neutral_us, float)


def test_mapping_key_errors() -> None:
    data = calibration_to_mapping(default_cal())
    for key in data:
        with pytest.raises(CalibrationError, match=f'{key}: missing'):
            calibration_from_mapping({k: v for k, v in data.items() if k != key})
    with pytest.raises(CalibrationError, match='neutral_usx: unknown key'):
        calibration_from_mapping({**data, 'neutral_usx': 1.0})
    for key, value in (('us_per_rad', '573'), ('min_us', None), ('max_us', True),
                       ('end_stop_high_us', 'far')):
        with pytest.raises(CalibrationError, match=f'{key}: must be a number'):
            calibration_from_mapping({**data, key: value})
    with pytest.raises(CalibrationError, match='fitted_from: must be text'):
        calibration_from_mapping({**data, 'fitted_from': ['a']})
    with pytest.raises(CalibrationError, match='must be a mapping'):
        calibration_from_mapping([1, 2])
    with pytest.raises(CalibrationError, match='min_us'):
        calibration_from_mapping({**data, 'min_us': 1600.0})


def test_shipped_file() -> None:
    """config/servo_calibration.yaml is valid, and its travel covers tail_servo_driver's default
    setpoint limit (max_angle_deg) on both sides."""
    cal = calibration_from_mapping(yaml.safe_load(CONFIG.read_text()))
    assert (cal.neutral_us, cal.min_us, cal.max_us, cal.adc_at_neutral) == (
        1500.0, 1000.0, 2000.0, 512.0)
    assert cal.us_per_rad == pytest.approx(US_PER_RAD, rel=1e-5)
    assert cal.adc_per_rad == pytest.approx(ADC_PER_RAD, rel=1e-5)
    from robosalmon_ros.runtime.parameters import declared_defaults

    limit = declared_defaults('tail_servo_driver')['max_angle_deg']
    assert limit == 45.0
    assert cal.max_angle_rad >= math.radians(limit) and cal.min_angle_rad <= -math.radians(limit)
    assert cal.pulse_us(math.radians(limit)) < cal.max_us  # not clamped: inside the travel


# ---- the fit ------------------------------------------------------------------------------------
def synthetic_sweep(rng: random.Random, pulses: np.ndarray, stops_us: tuple[float, float],
                    adc_per_rad: float, us_per_rad: float = US_PER_RAD, neutral_us: float = 1500.0,
                    adc_at_neutral: float = 512.0, noise: float = 0.8) -> list[float]:
    """The pot reading at each pulse of a servo ``angle = (pulse - neutral) / us_per_rad`` that
    stalls at the end stops (given as pulses): uniform noise of +-``noise`` counts, rounded to
    integer counts like the PIC's ADC."""
    out = []
    for pulse in pulses:
        held = min(max(pulse, stops_us[0]), stops_us[1])
        value = adc_at_neutral + adc_per_rad * (held - neutral_us) / us_per_rad
        out.append(float(round(value + rng.uniform(-noise, noise))))
    return out


# Tolerances: between the stops ~40 samples at 25 us steps span ~1000 us; the reading's error is
# quantisation (sd 0.29) plus +-0.8 uniform noise (sd 0.46), sd ~0.55 counts. The slope's
# standard error is then 0.55 / (sqrt(40) x 290 us) ~ 3e-4 counts/us, 0.08 % of 0.379: 1 % is
# over ten standard errors. A stop pulse is where the line crosses the median of the 2..4
# plateau readings, which are integers: that median can be a count off (2.6 us at 0.379
# counts/us), so 5 us. Neutral is the mid of two such crossings: 4 us; adc_at_neutral is the line
# there: 1 count. (Over 300 random stop positions and seeds the worst errors were 0.2 %, 3.8 us,
# 2.3 us and 0.3 counts.)
@pytest.mark.parametrize(('pot_sign', 'servo_sign'), [(1, 1), (-1, 1), (1, -1), (-1, -1)])
def test_fit_recovers_a_synthetic_servo(pot_sign: int, servo_sign: int) -> None:
    rng = random.Random(17 + pot_sign + 3 * servo_sign)
    adc_per_rad = pot_sign * ADC_PER_RAD
    us_per_rad = servo_sign * US_PER_RAD
    stops = (962.0, 2031.0)  # asymmetric: the travel's centre is 1496.5 us
    pulses = np.arange(900.0, 2100.1, 25.0)
    adc = synthetic_sweep(rng, pulses, stops, adc_per_rad, us_per_rad)
    cal = fit_calibration(list(pulses), adc, 1.0 / adc_per_rad, margin_us=50.0)
    assert cal.adc_per_rad == pytest.approx(adc_per_rad, rel=1e-12)
    assert cal.us_per_rad == pytest.approx(us_per_rad, rel=0.01)
    assert cal.end_stop_low_us == pytest.approx(stops[0], abs=5.0)
    assert cal.end_stop_high_us == pytest.approx(stops[1], abs=5.0)
    assert cal.min_us == cal.end_stop_low_us + 50.0
    assert cal.max_us == cal.end_stop_high_us - 50.0
    assert cal.neutral_us == pytest.approx(sum(stops) / 2.0, abs=4.0)
    true_adc = 512.0 + adc_per_rad * (cal.neutral_us - 1500.0) / us_per_rad
    assert cal.adc_at_neutral == pytest.approx(true_adc, abs=1.0)
    # commanded and measured angles agree: the pot's true reading at a pulse maps back to the
    # angle that pulse commands, within a count's worth (0.26 deg)
    for pulse in np.linspace(cal.min_us, cal.max_us, 9):
        reading = 512.0 + adc_per_rad * (pulse - 1500.0) / us_per_rad
        assert cal.angle_of_adc_rad(reading) == pytest.approx(cal.angle_of_pulse_rad(pulse),
                                                              abs=1.0 / ADC_PER_RAD)
    assert cal.fitted_from.startswith('sweep of 49 samples')
    assert calibration_from_mapping(calibration_to_mapping(cal)).min_us == cal.min_us


def test_fit_without_stops_uses_the_sweep_ends() -> None:
    rng = random.Random(3)
    pulses = np.arange(1100.0, 1900.1, 50.0)
    adc = synthetic_sweep(rng, pulses, (900.0, 2100.0), ADC_PER_RAD)
    cal = fit_calibration(pulses.tolist(), adc, 1.0 / ADC_PER_RAD)
    assert (cal.min_us, cal.max_us, cal.neutral_us) == (1100.0, 1900.0, 1500.0)
    assert cal.end_stop_low_us is None and cal.end_stop_high_us is None
    assert cal.us_per_rad == pytest.approx(US_PER_RAD, rel=0.01)
    assert cal.adc_at_neutral == pytest.approx(512.0, abs=1.0)
    assert 'no stop hit' in cal.fitted_from


def test_fit_one_stop_and_unsorted_up_down_sweep() -> None:
    """A sweep up and back down (the order does not matter), hitting only the high stop."""
    rng = random.Random(8)
    up = np.arange(1200.0, 2150.1, 50.0)
    pulses = np.concatenate([up, up[::-1]])
    adc = synthetic_sweep(rng, pulses, (900.0, 2010.0), ADC_PER_RAD)
    cal = fit_calibration(pulses.tolist(), adc, 1.0 / ADC_PER_RAD, margin_us=60.0)
    assert cal.min_us == 1200.0 and cal.end_stop_low_us is None
    assert cal.end_stop_high_us == pytest.approx(2010.0, abs=5.0)
    assert cal.max_us == pytest.approx(1950.0, abs=5.0)
    assert cal.neutral_us == 1500.0


def test_fit_errors() -> None:
    pulses = [1000.0, 1100.0, 1200.0, 1300.0, 1400.0, 1500.0]
    follows = [400.0, 440.0, 480.0, 520.0, 560.0, 600.0]
    assert fit_calibration(pulses, follows, 1.0 / ADC_PER_RAD).us_per_rad == pytest.approx(
        ADC_PER_RAD / 0.4)
    with pytest.raises(CalibrationError, match='at least 5'):
        fit_calibration(pulses[:4], follows[:4], 1.0 / ADC_PER_RAD)
    with pytest.raises(CalibrationError, match='same length'):
        fit_calibration(pulses, follows[:5], 1.0 / ADC_PER_RAD)
    with pytest.raises(CalibrationError, match='finite'):
        fit_calibration(pulses, [*follows[:5], math.nan], 1.0 / ADC_PER_RAD)
    with pytest.raises(CalibrationError, match='angle_per_adc_rad'):
        fit_calibration(pulses, follows, 0.0)
    with pytest.raises(CalibrationError, match='margin_us'):
        fit_calibration(pulses, follows, 1.0, margin_us=-1.0)
    # a pot that does not move (disconnected, or the servo off): flat, or noise only
    with pytest.raises(CalibrationError, match=r'does not follow|between the end stops'):
        fit_calibration(pulses, [512.0] * 6, 1.0 / ADC_PER_RAD)
    rng = random.Random(1)
    noise = [512.0 + rng.choice((-2.0, 2.0)) * 4 for _ in range(40)]
    with pytest.raises(CalibrationError, match='does not follow'):
        fit_calibration(np.linspace(900.0, 2100.0, 40).tolist(), noise, 1.0 / ADC_PER_RAD)
    # stops so close that fewer than 5 samples remain between them
    sweep = np.arange(900.0, 2100.1, 100.0)
    with pytest.raises(CalibrationError, match='between the end stops'):
        fit_calibration(sweep.tolist(), synthetic_sweep(rng, sweep, (1350.0, 1650.0),
                                                        ADC_PER_RAD), 1.0 / ADC_PER_RAD)
    with pytest.raises(CalibrationError, match='does not change the pulse'):
        fit_calibration([1500.0] * 6, follows, 1.0 / ADC_PER_RAD)

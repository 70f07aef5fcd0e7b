"""Servo model (model.md §3.1, V3): datasheet fit and the +-30 deg steps of both gain profiles."""

import math

import numpy as np
import pytest

from robosalmon_ros.core import kernel
from robosalmon_ros.core.errors import ParameterError
from robosalmon_ros.core.plant import (
    build_plant_model,
    check_servo_step,
    initial_state,
    plant_step,
)
from robosalmon_ros.core.servo import PulseMapping, ServoParams


def test_datasheet_fit() -> None:
    servo = ServoParams()
    # HS-5645MG: 0.18 s/60 deg and 12.1 kg cm at 6 V (audit: 5.74 rad/s with b_m)
    assert servo.no_load_speed_rad_s == pytest.approx(5.74, abs=0.01)
    assert math.radians(60) / servo.no_load_speed_rad_s == pytest.approx(0.1825, abs=0.001)
    assert servo.stall_torque_n_m == pytest.approx(1.19, abs=0.01)
    low = ServoParams(supply_v=4.8)
    assert math.radians(60) / low.no_load_speed_rad_s == pytest.approx(0.225, abs=0.005)
    assert low.stall_torque_n_m / 9.81 * 100 == pytest.approx(9.7, abs=0.1)  # kg cm


def step_response(profile: str, target_deg: float, dt_s: float, seconds: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    model = build_plant_model(servo=ServoParams(profile=profile))
    state = initial_state()
    sample = 0.002
    n_sub = max(1, round(sample / dt_s))
    t, beta = [0.0], [0.0]
    target = math.radians(target_deg)
    for i in range(round(seconds / sample)):
        state = plant_step(model, state, target, np.zeros(3), sample, n_sub)
        t.append((i + 1) * sample)
        beta.append(state.x[kernel.S_BETA])
    return np.array(t), np.degrees(np.array(beta))


def metrics(t: np.ndarray, beta: np.ndarray, target: float) -> tuple[float, float, float]:
    frac = beta / target
    rise = t[np.argmax(frac >= 0.9)] - t[np.argmax(frac >= 0.1)]
    overshoot = (np.max(frac) - 1.0) * 100.0
    outside = np.nonzero(np.abs(frac - 1.0) > 0.02)[0]
    settle = t[outside[-1] + 1] if outside.size else 0.0
    return float(rise), float(overshoot), float(settle)


@pytest.mark.parametrize('target', [30.0, -30.0])
def test_default_profile_step(target: float) -> None:
    # spec (model.md §3.1 b): overshoot 1.1 %, rise 0.092 s, 2 % settling 0.15 s
    t, beta = step_response('default', target, 0.0005, 1.0)
    rise, overshoot, settle = metrics(t, beta, target)
    assert rise == pytest.approx(0.092, abs=0.01)
    assert 0.0 < overshoot < 3.0  # "slight overshoot" (V3)
    assert settle == pytest.approx(0.15, abs=0.03)
    assert beta[-1] == pytest.approx(target, rel=0.02)


@pytest.mark.parametrize('target', [30.0, -30.0])
def test_thesis_profile_step_has_the_slight_overshoot_the_thesis_describes(target: float
                                                                          ) -> None:
    # thesis Fig. 3.5: "only slight overshoot and a reasonable rise time" on +-30 deg steps
    t, beta = step_response('thesis', target, 0.001, 2.0)
    rise, overshoot, settle = metrics(t, beta, target)
    assert 0.0 <= overshoot < 10.0
    assert 0.03 < rise < 0.3  # the HS-5645MG slews 30 deg in 0.09 s at 6 V
    assert settle < 0.5
    assert beta[-1] == pytest.approx(target, abs=0.05)


@pytest.mark.parametrize('target', [30.0, -30.0])
def test_thesis_si_profile_step(target: float) -> None:
    # spec caveat (all three gains in SI): 10-90 % rise 1.10 s, peak 38.3 deg (27.5 %) at 2.85 s,
    # settles in about 8 s
    t, beta = step_response('thesis_si', target, 0.001, 12.0)
    rise, overshoot, settle = metrics(t, beta, target)
    assert rise == pytest.approx(1.10, abs=0.1)
    assert overshoot == pytest.approx(27.5, abs=2.0)
    assert t[np.argmax(np.abs(beta))] == pytest.approx(2.85, abs=0.2)
    assert 5.0 < settle < 10.0


@pytest.mark.parametrize('profile', ['thesis', 'thesis_si'])
def test_thesis_profiles_need_small_steps(profile: str) -> None:
    check_servo_step(ServoParams(profile=profile), 0.001)
    with pytest.raises(ParameterError, match=r'dt_s <= 0\.001'):
        check_servo_step(ServoParams(profile=profile), 0.002)
    with pytest.raises(ParameterError, match='unknown'):
        ServoParams(profile='fast')


def held_gait(profile: str, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The 1 Hz +-20 deg gait with the setpoint held over each 20 ms frame (as the graph
    delivers it), 12 s from rest: (setpoints, arm angles) per frame, rad."""
    model = build_plant_model(servo=ServoParams(profile=profile))
    state = initial_state()
    amp = math.radians(20.0)
    setpoints, betas = [], []
    for k in range(50 * 12):
        setpoint = amp * math.sin(2 * math.pi * k * 0.02)
        state = plant_step(model, state, setpoint, np.zeros(3), 0.02, round(0.02 / dt_s))
        setpoints.append(setpoint)
        betas.append(state.x[kernel.S_BETA])
    return np.array(setpoints), np.array(betas)


@pytest.mark.parametrize(('profile', 'dt_s', 'low', 'high'),
                         [('default', 0.005, 0.9, 1.1), ('thesis', 0.001, 0.95, 1.05),
                          ('thesis_si', 0.001, 0.05, 0.35)])
def test_sine_tracking_with_frame_held_setpoint(profile: str, dt_s: float, low: float,
                                               high: float) -> None:
    # audit: a 1 Hz +-20 deg sine held over 20 ms frames is tracked with ratio ~1.0 by the default
    # gains (and the thesis gains in the thesis's units), only ~0.15 by the thesis gains in SI
    _, betas = held_gait(profile, dt_s)
    last = betas[-250:]
    ratio = (last.max() - last.min()) / (2 * math.radians(20.0))
    assert low < ratio < high


def test_thesis_profile_tracks_the_held_gait_within_2_deg() -> None:
    """Each peak of the arm within 2 deg of the gait's 20 deg, and the arm following the
    setpoint (a frame of lag aside: the setpoint moves up to 2.5 deg a frame)."""
    setpoints, betas = held_gait('thesis', 0.001)
    last, cmd = np.degrees(betas[-250:]), np.degrees(setpoints[-250:])
    assert abs(last.max() - 20.0) <= 2.0 and abs(-last.min() - 20.0) <= 2.0
    lagged = np.degrees(setpoints[-251:-1])  # the setpoint of the frame before
    assert np.max(np.abs(last - lagged)) <= 2.0
    assert np.max(np.abs(last - cmd)) <= 3.0


def test_pulse_mapping_clamps_to_calibrated_limits() -> None:
    mapping = PulseMapping()
    assert mapping.angle_to_pulse_us(0.0) == 1500.0
    assert mapping.angle_to_pulse_us(math.radians(10.0)) == pytest.approx(1600.0)
    assert mapping.angle_to_pulse_us(math.radians(90.0)) == 1950.0
    assert mapping.angle_to_pulse_us(-10.0) == 1050.0
    assert mapping.angle_to_pulse_us(float('nan')) == 1500.0
    assert mapping.pulse_to_angle_rad(1600.0) == pytest.approx(math.radians(10.0))
    with pytest.raises(ParameterError):
        PulseMapping(min_us=1600.0)

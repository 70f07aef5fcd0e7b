"""The bridge's pure logic (core/bridge.py): packets within the calibrated limits, the watchdog,
presence, the operator's enable, telemetry to measurements on the host clock."""

import math

import pytest

from robosalmon_ros.board import pic_telemetry as pic
from robosalmon_ros.board import pololu
from robosalmon_ros.board.bridge import BridgeConfig, BridgeCore, BridgeError, ClockOffset
from robosalmon_ros.board.servo_calibration import CalibrationError, ServoCalibration

CAL = ServoCalibration(neutral_us=1500.0, us_per_rad=572.958, min_us=1000.0, max_us=2000.0,
                       adc_at_neutral=512.0, adc_per_rad=217.087)
MS = 1_000_000


def decoded(packets: bytes) -> list[pololu.PololuCommand]:
    return pololu.PololuDecoder().feed(packets)


def test_start_up_is_servo_on_then_the_calibrated_neutral() -> None:
    core = BridgeCore(CAL, BridgeConfig(servo_channel=3))
    on, neutral = decoded(core.start_packets())
    assert (on.command, on.servo, on.on) == (0, 3, True)
    assert (neutral.command, neutral.servo, neutral.half_us) == (4, 3, 3000)


@pytest.mark.parametrize(('angle', 'pulse'), [
    (0.0, 1500.0), (math.radians(20.0), 1500.0 + 572.958 * math.radians(20.0)),
    (100.0, 2000.0), (-100.0, 1000.0), (math.radians(-50.1), 1000.0)])
def test_setpoints_never_leave_the_calibrated_limits(angle: float, pulse: float) -> None:
    core = BridgeCore(CAL)
    packet = core.on_setpoint(angle, 0)
    assert packet is not None
    (command,) = decoded(packet)
    assert command.command == 4 and command.half_us == round(2 * pulse)
    assert core.clamped == (1 if abs(angle) > math.radians(50.0) else 0)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_a_non_finite_setpoint_is_an_error_not_a_packet(bad: float) -> None:
    with pytest.raises(CalibrationError):
        BridgeCore(CAL).on_setpoint(bad, 0)


def test_the_watchdog_sends_neutral_once_then_holds() -> None:
    core = BridgeCore(CAL, BridgeConfig(watchdog_ms=100.0))
    assert core.watchdog(10**12) is None  # nothing to watch before the first setpoint
    core.on_setpoint(0.3, 0)
    assert core.watchdog(99 * MS) is None
    (neutral,) = decoded(core.watchdog(101 * MS) or b'')
    assert neutral.half_us == 3000
    assert core.watchdog(500 * MS) is None  # hold
    core.on_setpoint(0.3, 600 * MS)
    assert core.watchdog(650 * MS) is None and core.watchdog(701 * MS) is not None


def test_enable_false_is_limp_and_swallows_setpoints() -> None:
    core = BridgeCore(CAL)
    (off,) = decoded(core.set_enabled(False))
    assert off.command == 0 and off.on is False
    assert core.on_setpoint(0.2, 0) is None
    assert core.watchdog(10**12) is None  # a limp tail is not driven to neutral
    on, neutral = decoded(core.set_enabled(True))
    assert on.on and neutral.half_us == 3000


def test_telemetry_becomes_measurements_and_silence_a_loss() -> None:
    core = BridgeCore(CAL, BridgeConfig(presence_timeout_ms=100.0))
    parser = pic.TelemetryParser()
    adc_20 = round(512 + 217.087 * math.radians(20.0))
    frames = parser.feed(pic.encode_hello(1, 100, 5000) + pic.encode_pot_sample(0, 1000, 512)
                         + pic.encode_pot_sample(1, 11000, adc_20)
                         + pic.encode_heading(0, 11000, -4500, 1000))
    host = 5_000_000_000
    servo, heading = core.on_frames(frames, host)
    assert core.present and core.hello is not None and core.hello.tick_hz == 100
    assert [s.adc for s in servo] == [512, adc_20]
    assert servo[0].angle_rad == 0.0
    assert servo[1].angle_rad == pytest.approx(math.radians(20.0), abs=0.005)
    # rate from the PIC's sample times (10 ms apart), not from the host's arrival
    assert servo[1].rate_rad_s == pytest.approx(servo[1].angle_rad / 0.01)
    # host stamps follow the PIC clock with the smallest delay seen: frames sampled 10 ms
    # apart and delayed 3 ms, 1 ms, 2 ms get stamps 10 ms apart once the 1 ms one was seen
    stamps = []
    for k, delay_ms in enumerate((3, 1, 2)):
        t_us = 100_000 + 10_000 * k
        (frame,) = parser.feed(pic.encode_pot_sample(2 + k, t_us, 512))
        (s,), _ = core.on_frames([frame], host + (t_us // 1000 + delay_ms) * MS)
        stamps.append(s.stamp_ns)
    assert stamps[2] - stamps[1] == 10 * MS
    assert heading[0].yaw_rad == pytest.approx(math.radians(-45.0))
    assert heading[0].yaw_rate_rad_s == pytest.approx(math.radians(10.0))
    last = host + 122 * MS  # the last frame's arrival
    assert not core.lost(last + 99 * MS)
    assert core.lost(last + 101 * MS) and not core.present
    assert not core.lost(last + 500 * MS)  # once


def test_the_clock_offset_is_the_minimum_delay() -> None:
    offset = ClockOffset(window=3)
    assert offset.host_ns(0) is None
    for host_ms, pic_ms in ((105, 0), (112, 10), (121, 20)):  # delays 5, 2, 1 ms
        offset.update(host_ms * MS, pic_ms * 1000)
    assert offset.host_ns(30_000) == 131 * MS
    offset.update(140 * MS, 30_000)  # delay 10 ms: the 5 ms one left the window
    assert offset.host_ns(30_000) == 131 * MS


def test_bad_bridge_configurations_are_refused() -> None:
    for kwargs in ({'servo_channel': 128}, {'watchdog_ms': 0.0},
                   {'presence_timeout_ms': math.nan}):
        with pytest.raises(BridgeError):
            BridgeConfig(**kwargs)  # type: ignore[arg-type]


def test_half_us_rounding_stays_inside_a_fitted_limit() -> None:
    cal = ServoCalibration(neutral_us=1500.0, us_per_rad=572.958, min_us=1000.3,
                           max_us=2000.3, adc_at_neutral=512.0, adc_per_rad=217.087)
    core = BridgeCore(cal)
    (high,) = decoded(core.on_setpoint(10.0, 0) or b'')
    (low,) = decoded(core.on_setpoint(-10.0, 0) or b'')
    assert high.half_us == 4000 and low.half_us == 2001  # 2000.0 and 1000.5 us


def test_a_periodic_hello_keeps_the_rate_and_a_boot_hello_restarts_it() -> None:
    core = BridgeCore(CAL)
    parser = pic.TelemetryParser()

    def feed(data: bytes, host_ms: int) -> list[float]:
        servo, _ = core.on_frames(parser.feed(data), host_ms * MS)
        return [s.rate_rad_s for s in servo]

    feed(pic.encode_pot_sample(0, 0, 512), 1)
    assert feed(pic.encode_hello(1, 100, 5000) + pic.encode_pot_sample(1, 10_000, 540), 12)[0] > 1
    (after_boot,) = feed(pic.encode_hello(1, 100, 5000, pic.HELLO_FLAG_BOOT)
                         + pic.encode_pot_sample(0, 20_000, 560), 23)
    assert after_boot == 0.0
    core.on_frames(parser.feed(pic.encode_error(3, 'ADC timeout')), 30 * MS)
    assert [(e.code, e.text) for e in core.pic_errors] == [(3, 'ADC timeout')]

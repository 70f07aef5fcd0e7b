"""The bridge's pure logic (core/bridge.py): packets within the calibrated limits, the watchdog,
presence, the operator's enable, telemetry to measurements on the host clock."""

import itertools
import math

import pytest

from robosalmon_ros.board import pic_telemetry as pic
from robosalmon_ros.board import pololu
from robosalmon_ros.board.bridge import (
    REANCHOR_SAMPLES,
    WARN_HOLD_NS,
    BridgeConfig,
    BridgeCore,
    BridgeError,
    ClockOffset,
    ServoMeasurement,
)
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


def test_a_host_that_was_away_reads_its_setpoints_before_the_watchdog_fires() -> None:
    """A bridge starved of CPU for 300 ms (CI, a loaded machine) looked again with the last
    setpoints still unread in its queue and centred the tail 20 ms after they were sent: the
    verdict waits for the next look, up to twice the time-out."""
    core = BridgeCore(CAL, BridgeConfig(watchdog_ms=100.0))
    core.on_setpoint(0.3, 0)
    assert core.watchdog(150 * MS, away_ns=140 * MS) is None  # away: setpoints may wait
    core.on_setpoint(0.3, 151 * MS)  # they did: read at once after that look
    assert core.watchdog(200 * MS, away_ns=10 * MS) is None
    assert core.watchdog(252 * MS, away_ns=10 * MS) is not None  # then it fires as it should
    starved = BridgeCore(CAL, BridgeConfig(watchdog_ms=100.0))
    starved.on_setpoint(0.3, 0)
    assert starved.watchdog(150 * MS, away_ns=140 * MS) is None
    # away again and again: no longer than twice the time-out
    assert starved.watchdog(201 * MS, away_ns=51 * MS) is not None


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
    # 20 deg in 50 ms: 7 rad/s, as fast as the servo goes (a faster step is a glitch)
    frames = parser.feed(pic.encode_hello(1, 100, 5000) + pic.encode_pot_sample(0, 1000, 512)
                         + pic.encode_pot_sample(1, 51000, adc_20)
                         + pic.encode_heading(0, 51000, -4500, 1000))
    host = 5_000_000_000
    servo, heading = core.on_frames(frames, host)
    assert core.present and core.hello is not None and core.hello.tick_hz == 100
    assert [s.adc for s in servo] == [512, adc_20]
    assert servo[0].angle_rad == 0.0
    assert servo[1].angle_rad == pytest.approx(math.radians(20.0), abs=0.005)
    # rate from the PIC's sample times (50 ms apart), not from the host's arrival
    assert servo[1].rate_rad_s == pytest.approx(servo[1].angle_rad / 0.05)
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


# ---- what the pot says: glitches, the travel, the PIC clock (issue 14) -------------------------
S = 1_000_000_000
BOUND = BridgeConfig().glitch_rate_rad_s


def stream(core: BridgeCore, samples: list[tuple[int, int]], host_ns: int = 10 * S,
           delay_ns: int = MS) -> list[ServoMeasurement]:
    """(t_us, adc) POT_SAMPLEs fed one frame at a time, each arriving ``delay_ns`` after its
    PIC time (counted from ``host_ns``; a time beyond 2^31 us arrives with its predecessor)."""
    parser = pic.TelemetryParser()
    out = []
    arrival = host_ns
    for seq, (t_us, adc) in enumerate(samples):
        frames = parser.feed(pic.encode_pot_sample(seq % 256, t_us % 2**32, adc))
        arrival = arrival if t_us >= 2**31 else host_ns + t_us * 1000 + delay_ns
        servo, _ = core.on_frames(frames, arrival)
        out += servo
    return out


def test_a_pot_glitch_is_dropped_kept_out_of_the_rate_and_warned_until_it_passes() -> None:
    """The HIL glitch: ADC 0 then 1023, 1 us apart, in a still servo's 100 Hz stream."""
    core = BridgeCore(CAL)
    samples = [(10_000 * k, 512) for k in range(10)]
    samples += [(90_001, 0), (90_002, 1023)]
    samples += [(10_000 * k, 512) for k in range(10, 20)]
    out = stream(core, samples)
    assert len(out) == 20  # the two glitch samples are not published
    assert all(s.adc == 512 and s.rate_rad_s == 0.0 for s in out)
    warned = core.warnings(10 * S + 190 * MS)
    assert any(w.startswith('pot glitch') for w in warned), warned
    # readings good again: the warning clears WARN_HOLD_NS after the last glitch
    assert core.warnings(10 * S + 90 * MS + WARN_HOLD_NS + 2 * MS) == []


def test_a_real_move_is_believed_after_a_few_agreeing_samples_and_no_rate_is_impossible() -> None:
    """A reference that was itself wrong (the first sample a glitch) does not lock the stream
    out: REANCHOR_SAMPLES samples that agree with each other are the servo's position."""
    core = BridgeCore(CAL)
    out = stream(core, [(0, 300)] + [(10_000 * k, 600) for k in range(1, 8)])
    assert [s.adc for s in out] == [300] + [600] * (8 - REANCHOR_SAMPLES)
    assert all(abs(s.rate_rad_s) <= BOUND for s in out)
    assert out[1].rate_rad_s == 0.0  # from the agreeing samples, not across the jump


def test_readings_beyond_the_servo_travel_are_clamped_and_warned_until_back_inside() -> None:
    core = BridgeCore(CAL)
    low, high = CAL.travel_angles_rad()
    # an open pot (0 counts) for a while, then the servo's real reading again
    samples = [(20_000 * k, 512) for k in range(5)]
    samples += [(100_000 + 20_000 * k, 0) for k in range(20)]
    samples += [(500_000 + 20_000 * k, 512) for k in range(20)]
    out = stream(core, samples)
    assert all(low <= s.angle_rad <= high and abs(s.rate_rad_s) <= BOUND for s in out)
    assert any(s.adc == 0 and s.angle_rad == low for s in out)  # published clamped
    assert out[-1].adc == 512 and out[-1].angle_rad == 0.0
    last_bad_ns = 10 * S + (100_000 + 20_000 * 19) * 1000 + MS
    assert any(w.startswith('pot reading 0 counts') for w in core.warnings(last_bad_ns))
    end_ns = 10 * S + (500_000 + 20_000 * 19) * 1000 + MS
    assert core.warnings(end_ns + WARN_HOLD_NS + MS) == []


def test_the_travel_is_the_end_stops_or_the_limits_widened_by_the_margin() -> None:
    low, high = CAL.travel_angles_rad()
    assert low == pytest.approx(-550.0 / 572.958) and high == pytest.approx(550.0 / 572.958)
    reversed_pot = ServoCalibration(1500.0, -572.958, 1000.0, 2000.0, 512.0, -217.087,
                                    end_stop_low_us=900.0, end_stop_high_us=2080.0)
    low, high = reversed_pot.travel_angles_rad()
    assert low == pytest.approx(-580.0 / 572.958) and high == pytest.approx(600.0 / 572.958)


@pytest.mark.parametrize('jump_us', [2**31 + 5_000_000, -3_000_000, 2**32 - 1_000_000,
                                     40_000_000])
def test_a_pic_clock_jump_never_sends_stamps_backwards(jump_us: int) -> None:
    """The PIC clock jumps (by a u32 step the unwrapping reads as up to 71.6 min back, or
    forward) and runs on from there: every stamp stays on the host's arrival time (within the
    serial delay), never before the previous one, and the jump is a warning."""
    core = BridgeCore(CAL)
    parser = pic.TelemetryParser()
    stamps: list[tuple[int, int]] = []  # (stamp, arrival)
    host = 100 * S
    for k in range(600):
        host += 10 * MS
        t_us = 10_000 * k + (jump_us if k >= 300 else 0)
        frames = parser.feed(pic.encode_pot_sample(k % 256, t_us % 2**32, 512))
        (s,), _ = core.on_frames(frames, host + (k % 3) * MS)
        stamps.append((s.stamp_ns, host + (k % 3) * MS))
        if k == 300:
            assert any(w.startswith('the PIC clock jumped') for w in core.warnings(host))
    assert all(b[0] >= a[0] for a, b in itertools.pairwise(stamps))
    assert all(arrival - 3 * MS <= stamp <= arrival for stamp, arrival in stamps)


def test_a_single_frame_from_another_clock_is_a_blip_not_a_shift() -> None:
    core = BridgeCore(CAL)
    samples = [(10_000 * k, 512) for k in range(100)]
    samples.insert(50, (2**31 + 123, 512))  # one frame with a wild time
    out = stream(core, samples)
    host = [10 * S + t * 1000 + MS for t, _ in samples if t < 2**31]
    stamps = [s.stamp_ns for s in out if s.stamp_ns]
    assert all(b >= a for a, b in itertools.pairwise(stamps))
    assert stamps[-1] == host[-1]  # back on the PIC clock (the delay is a constant 1 ms)


def test_random_telemetry_never_breaks_the_invariants() -> None:
    """Seeded fuzz of the pure core: random frames (valid and wild fields), random arrival
    times. Published angles stay inside the travel, rates within the bound, stamps never go
    back, nothing raises."""
    import random

    rng = random.Random(14)
    core = BridgeCore(CAL)
    parser = pic.TelemetryParser()
    low, high = CAL.travel_angles_rad()
    last = {'servo': -1, 'heading': -1}
    host = S
    t_us = 0
    for _ in range(5000):
        host += rng.choice((0, 1, 100, 10_000, 10 * MS, 2 * S))
        t_us = rng.choice((t_us + 10_000, t_us, rng.randrange(2**32), t_us - 5))
        kind = rng.random()
        if kind < 0.6:
            data = pic.encode_pot_sample(rng.randrange(256), t_us % 2**32,
                                         rng.choice((0, 1023, 512, rng.randrange(1024))),
                                         rng.randrange(8))
        elif kind < 0.8:
            data = pic.encode_heading(rng.randrange(256), t_us % 2**32,
                                      rng.randrange(-18000, 18001), rng.randrange(-2**15, 2**15))
        elif kind < 0.9:
            data = pic.encode_hello(1, 100, 5000, rng.randrange(16))
        else:
            data = pic.encode_error(rng.randrange(256), 'x' * rng.randrange(32))
        servo, heading = core.on_frames(parser.feed(data), host)
        for s in servo:
            assert low <= s.angle_rad <= high and abs(s.rate_rad_s) <= BOUND
            assert last['servo'] <= s.stamp_ns <= host
            last['servo'] = s.stamp_ns
        for h in heading:
            assert last['heading'] <= h.stamp_ns <= host
            last['heading'] = h.stamp_ns
        core.lost(host)


def test_unread_bytes_on_the_line_hold_off_a_loss_for_one_more_time_out() -> None:
    """After a stall of the bridge's process the poll may run before the reader: bytes waiting
    in the OS buffer say the board talks (the flap behind a flaky watchdog test)."""
    core = BridgeCore(CAL, BridgeConfig(presence_timeout_ms=100.0))
    core.on_frames(pic.TelemetryParser().feed(pic.encode_pot_sample(0, 0, 512)), 0)
    assert not core.lost(150 * MS, input_pending=True)
    assert core.present
    assert core.lost(201 * MS, input_pending=True)  # garbage alone keeps no board present

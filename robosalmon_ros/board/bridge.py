"""The hardware bridge's logic, without ports or ROS: setpoints to Pololu packets, telemetry to
servo measurements, board presence, the setpoint watchdog and the operator's enable.

Time is passed in (integer nanoseconds on the host's steady clock); angles are the servo angle of
``robosalmon_msgs/TailState`` (rad, positive = starboard tendon pulled). Nothing leaves the
calibrated pulse limits: every packet goes through :meth:`ServoCalibration.pulse_us`.

What the pot says is checked before it is published (the HIL plant swims with it):

* a reading beyond the servo's travel (:meth:`ServoCalibration.travel_angles_rad`) or at an ADC
  rail (0 or 1023: an open or shorted pot) is published clamped to the travel, with a warning;
* a sample implying more than ``glitch_rate_rad_s`` (a generous multiple of the servo's own
  no-load speed) since the last good one is a glitch: dropped, with a warning, and kept out of
  the rate; ``REANCHOR_SAMPLES`` consecutive samples that agree with each other are believed
  (the servo did move; the old reference was the bad one). Published rates never exceed
  ``glitch_rate_rad_s``;
* stamps never go backwards: a PIC clock that jumps restarts the clock offset (with a warning),
  and each topic's stamps are kept non-decreasing.

Passing warnings (:meth:`BridgeCore.warn`) hold for ``WARN_HOLD_NS`` after their last cause and
then clear by themselves (:meth:`BridgeCore.warnings`).
"""

import math
from collections import deque
from dataclasses import dataclass, field

from robosalmon_ros.board import pololu
from robosalmon_ros.board.pic_telemetry import (
    ADC_MAX,
    HELLO_FLAG_BOOT,
    POT_FLAG_ADC_SATURATED,
    POT_FLAG_BROWN_OUT,
    POT_FLAG_UART_OVERRUN,
    ErrorReport,
    Frame,
    Heading,
    Hello,
    PotSample,
)
from robosalmon_ros.board.servo_calibration import ServoCalibration
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.servo import ServoParams
from robosalmon_ros.core.units import NS_PER_S

NS_PER_US = 1000
NS_PER_MS = 1_000_000

# the HS-5645MG's no-load speed at 6 V (0.18 s/60 deg, hardware.md §3), as the servo model has it
SERVO_MAX_RATE_RAD_S = ServoParams().no_load_speed_rad_s
GLITCH_RATE_FACTOR = 3.0  # "generous": a loaded servo is slower, never faster
QUANTIZATION_COUNTS = 2.0  # ADC noise and rounding, allowed whatever the interval
REANCHOR_SAMPLES = 3
# a delay this far from the smallest one seen is no serial delay: the PIC clock jumped
CLOCK_JUMP_NS = 500 * NS_PER_MS
WARN_HOLD_NS = NS_PER_S  # a passing warning clears this long after its last cause


class BridgeError(RoboSalmonError):
    """A bridge configuration that cannot work (servo channel, timings)."""


@dataclass(frozen=True)
class BridgeConfig:
    """Servo channel on the Pololu board, the setpoint watchdog and the presence time-out (ms),
    and the clock-offset window (frames)."""

    servo_channel: int = 0
    watchdog_ms: float = 500.0
    presence_timeout_ms: float = 100.0
    offset_window: int = 200
    glitch_rate_rad_s: float = GLITCH_RATE_FACTOR * SERVO_MAX_RATE_RAD_S

    def __post_init__(self) -> None:
        if not 0 <= self.servo_channel <= 127:
            raise BridgeError(f'servo_channel {self.servo_channel} outside 0..127')
        for name in ('watchdog_ms', 'presence_timeout_ms', 'glitch_rate_rad_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise BridgeError(f'{name} must be > 0, got {value}')


@dataclass(frozen=True)
class ServoMeasurement:
    """One pot sample as a servo angle (rad, inside the servo's travel) and rate (rad/s, from
    the previous good sample, within ``glitch_rate_rad_s``; 0 for the first), stamped on the
    host clock (ns) from the PIC's sample time; ``adc`` and ``flags`` as the PIC sent them."""

    stamp_ns: int
    angle_rad: float
    rate_rad_s: float
    adc: int
    flags: int


@dataclass(frozen=True)
class HeadingMeasurement:
    """A HEADING frame: NED yaw (rad) and yaw rate (rad/s), host-clock stamp (ns)."""

    stamp_ns: int
    yaw_rad: float
    yaw_rate_rad_s: float
    calibrated: bool


@dataclass
class ClockOffset:
    """Host time of the PIC clock: offset = min(host_rx - pic_t) over a window of frames, which
    rejects the serial and scheduling delays (always positive) that a mean would keep.

    A sample more than ``jump_ns`` from the current minimum is a PIC clock that jumped (a delay
    is never that long): the window restarts from it, or the old minimum would stamp the next
    ``window`` frames by the jump (71.6 min for a u32 clock that steps back across its wrap).
    ``epoch`` counts those restarts and :meth:`reset`, so PIC times of different epochs are
    never compared.
    """

    window: int = 200
    jump_ns: int = CLOCK_JUMP_NS
    epoch: int = 0
    _samples: deque[int] = field(default_factory=deque)

    def update(self, host_ns: int, pic_us: int) -> int | None:
        """Take one sample; returns the jump (ns, the change of offset) when it restarted."""
        sample = host_ns - pic_us * NS_PER_US
        jump = None
        if self._samples and abs(sample - min(self._samples)) > self.jump_ns:
            jump = sample - min(self._samples)
            self.reset()
        self._samples.append(sample)
        while len(self._samples) > self.window:
            self._samples.popleft()
        return jump

    def reset(self) -> None:
        self._samples.clear()
        self.epoch += 1

    def host_ns(self, pic_us: int) -> int | None:
        if not self._samples:
            return None
        return pic_us * NS_PER_US + min(self._samples)


@dataclass(frozen=True)
class PotReference:
    """A pot sample the next one is judged against: clock epoch, PIC time (us), host arrival
    (ns) and angle (rad, inside the travel)."""

    epoch: int
    pic_us: int
    host_ns: int
    angle_rad: float


POT_FLAG_NAMES = ((POT_FLAG_ADC_SATURATED, 'ADC saturated / open pot'),
                  (POT_FLAG_UART_OVERRUN, 'UART overrun'), (POT_FLAG_BROWN_OUT, 'brown-out'))
HELLO_FLAG_NAMES = (*POT_FLAG_NAMES, (HELLO_FLAG_BOOT, 'boot'))


def pic_flag_names(flags: int, names: tuple[tuple[int, str], ...]) -> str:
    return ', '.join(name for bit, name in names if flags & bit) or f'flags 0x{flags:02x}'


def setpoint_packet(cal: ServoCalibration, channel: int, angle_rad: float) -> tuple[bytes, float]:
    """The set-absolute-position packet for a servo angle, clamped to the calibrated pulse
    limits, and the pulse sent (µs). Raises CalibrationError for a non-finite angle.

    The half-µs rounding stays inside the limits too (a fitted limit is rarely a half-µs).
    """
    half_us = pololu.pulse_us_to_half_us(cal.pulse_us(angle_rad))
    half_us = min(math.floor(2.0 * cal.max_us), max(math.ceil(2.0 * cal.min_us), half_us))
    return pololu.set_position_absolute(channel, half_us), half_us / 2.0


@dataclass
class BridgeCore:
    """What the bridge decides; the node only moves bytes and messages.

    * :meth:`start_packets`: servo on, neutral (hardware.md §2's start-up).
    * :meth:`on_setpoint`: the packet for a setpoint (None while disabled).
    * :meth:`on_frames`: measurements from parsed telemetry; marks the board present.
    * :meth:`poll`: time-driven changes: presence lost, the watchdog's neutral.
    """

    cal: ServoCalibration
    config: BridgeConfig = field(default_factory=BridgeConfig)
    enabled: bool = True
    present: bool = False
    last_frame_ns: int | None = None
    last_setpoint_ns: int | None = None
    watchdog_fired: bool = False
    last_pulse_us: float | None = None
    clamped: int = 0
    hello: Hello | None = None
    pic_errors: list[ErrorReport] = field(default_factory=list)  # the node reports, then clears
    _offset: ClockOffset = field(init=False)
    _anchor: PotReference | None = field(default=None, init=False)  # the last good sample
    _run: tuple[PotReference, int] | None = field(default=None, init=False)  # rejected, count
    _last_stamp_ns: dict[str, int] = field(default_factory=dict, init=False)  # per topic
    _warnings: dict[str, tuple[int, str]] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        self._offset = ClockOffset(self.config.offset_window)

    # ---- passing warnings -----------------------------------------------------------------------
    def warn(self, key: str, message: str, now_ns: int) -> None:
        """Raise (or renew) the passing warning ``key``: it holds for WARN_HOLD_NS."""
        self._warnings.pop(key, None)  # the newest last: the status names it last
        self._warnings[key] = (now_ns, message)

    def warnings(self, now_ns: int) -> list[str]:
        """The passing warnings whose cause was seen within WARN_HOLD_NS (older ones clear)."""
        for key in [k for k, (t, _) in self._warnings.items() if now_ns - t > WARN_HOLD_NS]:
            del self._warnings[key]
        return [message for _, message in self._warnings.values()]

    @property
    def warning_kinds(self) -> frozenset[str]:
        """The keys of the passing warnings held (as of the last :meth:`warnings`)."""
        return frozenset(self._warnings)

    @property
    def neutral_angle_rad(self) -> float:
        return self.cal.angle_of_pulse_rad(self.cal.neutral_us)

    def neutral_packet(self) -> bytes:
        return setpoint_packet(self.cal, self.config.servo_channel, self.neutral_angle_rad)[0]

    def start_packets(self) -> bytes:
        """Servo on (forward, range 15) or limp when disabled, then neutral."""
        ch = self.config.servo_channel
        packets = pololu.set_parameters(ch, on=self.enabled)
        if self.enabled:
            packets += self.neutral_packet()
            self.last_pulse_us = self.cal.neutral_us
        return packets

    def on_setpoint(self, angle_rad: float, now_ns: int) -> bytes | None:
        """The packet for a setpoint (CalibrationError when it is not finite)."""
        try:
            packet, pulse = setpoint_packet(self.cal, self.config.servo_channel, angle_rad)
        except RoboSalmonError as exc:
            self.warn('setpoint', f'ignored tail/servo_setpoint: {exc}; holding the last one',
                      now_ns)
            raise
        self.last_setpoint_ns = now_ns
        self.watchdog_fired = False
        if self.cal.clamp_angle_rad(angle_rad) != angle_rad:
            self.clamped += 1
            self.warn('clamped', f'tail/servo_setpoint {math.degrees(angle_rad):.1f} deg beyond '
                      f'the calibrated {math.degrees(self.cal.min_angle_rad):.1f}..'
                      f'{math.degrees(self.cal.max_angle_rad):.1f} deg: clamped', now_ns)
        if not self.enabled:
            return None
        self.last_pulse_us = pulse
        return packet

    def set_enabled(self, enabled: bool) -> bytes:
        """The operator's stop: servo on (at neutral) or limp (servo off)."""
        self.enabled = enabled
        self.watchdog_fired = False
        return self.start_packets()

    def on_frames(self, frames: list[Frame], now_ns: int) -> tuple[
            list[ServoMeasurement], list[HeadingMeasurement]]:
        servo: list[ServoMeasurement] = []
        heading: list[HeadingMeasurement] = []
        for frame in frames:
            seen_before = self.last_frame_ns is not None
            self.last_frame_ns = now_ns
            self.present = True
            payload = frame.payload
            if isinstance(payload, Hello):
                self.hello = payload
                # a boot is news only once the board was seen (the first HELLO says boot)
                if payload.flags & ~HELLO_FLAG_BOOT or (payload.is_reset and seen_before):
                    self.warn('pic_hello', 'the PIC reports '
                              + pic_flag_names(payload.flags, HELLO_FLAG_NAMES), now_ns)
                if payload.is_reset:  # a PIC that restarted: its clock starts again
                    self._offset.reset()
                    self._anchor = self._run = None
                continue
            if isinstance(payload, ErrorReport):
                self.pic_errors.append(payload)
                self.warn('pic_error', f'the PIC reports error {payload.code}: '
                          f'{payload.text!r}', now_ns)
                continue
            if frame.t_us_unwrapped is None:
                continue
            jump = self._offset.update(now_ns, frame.t_us_unwrapped)
            if jump is not None:
                self.warn('clock', f'the PIC clock jumped by {-jump / NS_PER_S:+.3f} s: '
                          'clock offset restarted', now_ns)
            mapped = self._offset.host_ns(frame.t_us_unwrapped)
            stamp = now_ns if mapped is None else mapped
            if isinstance(payload, PotSample):
                measurement = self._pot(payload, frame.t_us_unwrapped, stamp, now_ns)
                if measurement is not None:
                    servo.append(measurement)
            elif isinstance(payload, Heading):
                heading.append(HeadingMeasurement(
                    self._monotonic('heading', stamp), math.radians(payload.yaw_cdeg / 100.0),
                    math.radians(payload.yaw_rate_cdeg_s / 100.0), not payload.flags & 1))
        return servo, heading

    def _monotonic(self, topic: str, stamp_ns: int) -> int:
        """``stamp_ns``, or the topic's last stamp if that is later: stamps never go back."""
        stamp_ns = max(stamp_ns, self._last_stamp_ns.get(topic, stamp_ns))
        self._last_stamp_ns[topic] = stamp_ns
        return stamp_ns

    def _pot(self, sample: PotSample, pic_us: int, stamp_ns: int, now_ns: int
             ) -> ServoMeasurement | None:
        """The measurement of a pot sample (None: a glitch, dropped); see the module doc."""
        cal = self.cal
        raw = cal.angle_of_adc_rad(sample.adc)
        low, high = cal.travel_angles_rad()
        tolerance = QUANTIZATION_COUNTS / abs(cal.adc_per_rad)
        angle = min(high, max(low, raw))
        if not low - tolerance <= raw <= high + tolerance or sample.adc in (0, ADC_MAX):
            self.warn('span', f'pot reading {sample.adc} counts ({math.degrees(raw):.1f} deg) '
                      f'outside the servo travel {math.degrees(low):.1f}..'
                      f'{math.degrees(high):.1f} deg: published clamped', now_ns)
        if sample.flags:
            self.warn('pot_flags', 'the PIC flags the pot sample ('
                      + pic_flag_names(sample.flags, POT_FLAG_NAMES) + ')', now_ns)
        here = PotReference(self._offset.epoch, pic_us, now_ns, angle)
        reference = self._anchor
        if reference is not None and not self._plausible(reference, here):
            run = self._run
            if run is not None and self._plausible(run[0], here):
                count = run[1] + 1
            else:
                count, run = 1, None
            if count < REANCHOR_SAMPLES:
                self._run = (here, count)
                implied = abs(angle - reference.angle_rad) / max(
                    1e-6, self._dt_s(reference, here))
                self.warn('glitch', f'pot glitch: {sample.adc} counts imply '
                          f'{min(implied, 1e9):.3g} rad/s (the servo does at most '
                          f'{self.config.glitch_rate_rad_s:.3g}): sample dropped', now_ns)
                return None
            assert run is not None
            reference = run[0]  # the samples agree with each other: the servo is there
        self._run = None
        rate = 0.0
        if reference is not None:
            dt_s = self._dt_s(reference, here)
            if dt_s > 0.0:
                bound = self.config.glitch_rate_rad_s
                rate = min(bound, max(-bound, (angle - reference.angle_rad) / dt_s))
        self._anchor = here
        return ServoMeasurement(self._monotonic('servo', stamp_ns), angle, rate, sample.adc,
                                sample.flags)

    @staticmethod
    def _dt_s(reference: 'PotReference', here: 'PotReference') -> float:
        """Seconds between two samples: PIC time within one clock epoch, else host arrival."""
        if reference.epoch == here.epoch:
            return max(0.0, (here.pic_us - reference.pic_us) * 1e-6)
        return max(0.0, (here.host_ns - reference.host_ns) * 1e-9)

    def _plausible(self, reference: 'PotReference', here: 'PotReference') -> bool:
        """Could the servo have moved from ``reference`` to ``here`` in the time between?"""
        allowed = (self.config.glitch_rate_rad_s * self._dt_s(reference, here)
                   + QUANTIZATION_COUNTS / abs(self.cal.adc_per_rad))
        return abs(here.angle_rad - reference.angle_rad) <= allowed

    def lost(self, now_ns: int, input_pending: bool = False) -> bool:
        """True once when the board, present so far, has been silent for the time-out.

        ``input_pending``: bytes wait unread on the line, so the host, not the board, was late
        (a loaded machine); that holds the verdict off for one more time-out, no longer (a line
        of garbage is no board either).
        """
        if not self.present or self.last_frame_ns is None:
            return False
        timeout_ns = self.config.presence_timeout_ms * NS_PER_MS
        if input_pending and now_ns - self.last_frame_ns <= 2.0 * timeout_ns:
            return False
        if now_ns - self.last_frame_ns > timeout_ns:
            self.present = False
            self._anchor = self._run = None
            self._offset.reset()  # the board that comes back may have restarted
            return True
        return False

    def watchdog(self, now_ns: int, away_ns: int = 0) -> bytes | None:
        """The neutral packet, once, when no setpoint came for ``watchdog_ms``; then hold.

        ``away_ns``: how long the host had not looked before now (since its previous poll).
        Away for half the time-out or more (a loaded machine), it may hold setpoints it has
        not read yet, which would have kept the servo where it was: the verdict waits for the
        next look, no longer than twice the time-out.
        """
        if self.watchdog_fired or self.last_setpoint_ns is None or not self.enabled:
            return None
        timeout_ns = self.config.watchdog_ms * NS_PER_MS
        since_ns = now_ns - self.last_setpoint_ns
        if 2 * away_ns >= timeout_ns and since_ns <= 2 * timeout_ns:
            return None
        if since_ns > timeout_ns:
            self.watchdog_fired = True
            self.last_pulse_us = self.cal.neutral_us
            return self.neutral_packet()
        return None

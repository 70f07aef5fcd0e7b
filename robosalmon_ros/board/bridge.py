"""The hardware bridge's logic, without ports or ROS: setpoints to Pololu packets, telemetry to
servo measurements, board presence, the setpoint watchdog and the operator's enable.

Time is passed in (integer nanoseconds on the host's steady clock); angles are the servo angle of
``robosalmon_msgs/TailState`` (rad, positive = starboard tendon pulled). Nothing leaves the
calibrated pulse limits: every packet goes through :meth:`ServoCalibration.pulse_us`.
"""

import math
from collections import deque
from dataclasses import dataclass, field

from robosalmon_ros.board import pololu
from robosalmon_ros.board.pic_telemetry import ErrorReport, Frame, Heading, Hello, PotSample
from robosalmon_ros.board.servo_calibration import ServoCalibration
from robosalmon_ros.core.errors import RoboSalmonError

NS_PER_US = 1000
NS_PER_MS = 1_000_000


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

    def __post_init__(self) -> None:
        if not 0 <= self.servo_channel <= 127:
            raise BridgeError(f'servo_channel {self.servo_channel} outside 0..127')
        for name in ('watchdog_ms', 'presence_timeout_ms'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise BridgeError(f'{name} must be > 0, got {value}')


@dataclass(frozen=True)
class ServoMeasurement:
    """One pot sample as a servo angle (rad) and rate (rad/s, from the previous sample; 0 for
    the first), stamped on the host clock (ns) from the PIC's sample time."""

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
    rejects the serial and scheduling delays (always positive) that a mean would keep."""

    window: int = 200
    _samples: deque[int] = field(default_factory=deque)

    def update(self, host_ns: int, pic_us: int) -> None:
        self._samples.append(host_ns - pic_us * NS_PER_US)
        while len(self._samples) > self.window:
            self._samples.popleft()

    def reset(self) -> None:
        self._samples.clear()

    def host_ns(self, pic_us: int) -> int | None:
        if not self._samples:
            return None
        return pic_us * NS_PER_US + min(self._samples)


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
    _last_pot: tuple[int, float] | None = field(default=None, init=False)  # (pic us, angle)

    def __post_init__(self) -> None:
        self._offset = ClockOffset(self.config.offset_window)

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
        packet, pulse = setpoint_packet(self.cal, self.config.servo_channel, angle_rad)
        self.last_setpoint_ns = now_ns
        self.watchdog_fired = False
        if self.cal.clamp_angle_rad(angle_rad) != angle_rad:
            self.clamped += 1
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
            self.last_frame_ns = now_ns
            self.present = True
            payload = frame.payload
            if isinstance(payload, Hello):
                self.hello = payload
                if payload.is_reset:  # a PIC that restarted: its clock starts again
                    self._offset.reset()
                    self._last_pot = None
                continue
            if isinstance(payload, ErrorReport):
                self.pic_errors.append(payload)
                continue
            if frame.t_us_unwrapped is None:
                continue
            self._offset.update(now_ns, frame.t_us_unwrapped)
            mapped = self._offset.host_ns(frame.t_us_unwrapped)
            stamp = now_ns if mapped is None else mapped
            if isinstance(payload, PotSample):
                angle = self.cal.angle_of_adc_rad(payload.adc)
                rate = 0.0
                if self._last_pot is not None and frame.t_us_unwrapped > self._last_pot[0]:
                    rate = (angle - self._last_pot[1]) / (
                        (frame.t_us_unwrapped - self._last_pot[0]) * 1e-6)
                self._last_pot = (frame.t_us_unwrapped, angle)
                servo.append(ServoMeasurement(stamp, angle, rate, payload.adc, payload.flags))
            elif isinstance(payload, Heading):
                heading.append(HeadingMeasurement(
                    stamp, math.radians(payload.yaw_cdeg / 100.0),
                    math.radians(payload.yaw_rate_cdeg_s / 100.0), not payload.flags & 1))
        return servo, heading

    def lost(self, now_ns: int) -> bool:
        """True once when the board, present so far, has been silent for the time-out."""
        if not self.present or self.last_frame_ns is None:
            return False
        if now_ns - self.last_frame_ns > self.config.presence_timeout_ms * NS_PER_MS:
            self.present = False
            self._last_pot = None
            self._offset.reset()  # the board that comes back may have restarted
            return True
        return False

    def watchdog(self, now_ns: int) -> bytes | None:
        """The neutral packet, once, when no setpoint came for ``watchdog_ms``; then hold."""
        if self.watchdog_fired or self.last_setpoint_ns is None or not self.enabled:
            return None
        if now_ns - self.last_setpoint_ns > self.config.watchdog_ms * NS_PER_MS:
            self.watchdog_fired = True
            self.last_pulse_us = self.cal.neutral_us
            return self.neutral_packet()
        return None

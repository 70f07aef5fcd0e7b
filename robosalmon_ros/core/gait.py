"""Tail-beat generator (the tail_servo_driver's core): frequency, amplitude and centre-line offset
to servo setpoints at the servo frame rate, with angle, offset and rate limits (model.md §3).

    beta_cmd(t_k) = delta_k + beta_A sin(phase_k),   phase_{k+1} = phase_k + 2 pi f_k dt

The phase is integrated, so a change of frequency never makes the setpoint jump.
"""

import math
from dataclasses import dataclass

from robosalmon_ros.core.angles import TWO_PI
from robosalmon_ros.core.errors import ParameterError, require_positive


@dataclass(frozen=True)
class TailCommand:
    """Tail-beat command: frequency (Hz), servo amplitude (rad), offset (rad, > 0 starboard)."""

    frequency_hz: float
    amplitude_rad: float
    offset_rad: float = 0.0


@dataclass(frozen=True)
class TailBeatLimits:
    """Limits applied by the generator; setpoints never leave +-max_angle_rad."""

    max_angle_rad: float = math.radians(45.0)
    max_offset_rad: float = math.radians(20.0)
    max_amplitude_rad: float = math.radians(30.0)
    max_frequency_hz: float = 2.0
    max_rate_rad_s: float = 5.74  # HS-5645MG no-load speed at 6 V

    def __post_init__(self) -> None:
        require_positive(self, 'tail-beat limit', 'max_angle_rad', 'max_offset_rad',
                         'max_amplitude_rad', 'max_frequency_hz', 'max_rate_rad_s')
        if self.max_angle_rad >= 0.5 * math.pi:
            raise ParameterError('max_angle_rad must be below pi/2')


@dataclass(frozen=True)
class TailBeatState:
    """Generator state: the phase of the next setpoint and the last setpoint sent (rad)."""

    phase_rad: float = 0.0
    last_setpoint_rad: float = 0.0


def limit_command(limits: TailBeatLimits, command: TailCommand) -> TailCommand:
    """Clamp a command to the limits: |offset| <= min(max_offset, max_angle - amplitude).

    Raises:
        ParameterError: a field is NaN or infinite (callers keep their last safe command).
    """
    f, amp, off = command.frequency_hz, command.amplitude_rad, command.offset_rad
    if not (math.isfinite(f) and math.isfinite(amp) and math.isfinite(off)):
        raise ParameterError(f'tail command has a non-finite field: {command}')
    f = min(max(f, 0.0), limits.max_frequency_hz)
    amp = min(max(amp, 0.0), limits.max_amplitude_rad, limits.max_angle_rad)
    off_max = max(0.0, min(limits.max_offset_rad, limits.max_angle_rad - amp))
    off = min(max(off, -off_max), off_max)
    return TailCommand(frequency_hz=f, amplitude_rad=amp, offset_rad=off)


def tail_beat_step(
    limits: TailBeatLimits, state: TailBeatState, command: TailCommand, dt_s: float
) -> tuple[TailBeatState, float, TailCommand]:
    """One servo frame: returns (next state, servo setpoint in rad, the command as limited).

    The setpoint is rate-limited against the last one to max_rate_rad_s and clamped to
    +-max_angle_rad.
    """
    limited = limit_command(limits, command)
    target = limited.offset_rad + limited.amplitude_rad * math.sin(state.phase_rad)
    max_step = limits.max_rate_rad_s * dt_s
    last = state.last_setpoint_rad
    setpoint = min(max(target, last - max_step), last + max_step)
    setpoint = min(max(setpoint, -limits.max_angle_rad), limits.max_angle_rad)
    phase = math.fmod(state.phase_rad + TWO_PI * limited.frequency_hz * dt_s, TWO_PI)
    return TailBeatState(phase_rad=phase, last_setpoint_rad=setpoint), setpoint, limited

"""Tail-beat generator (the tail_servo_driver's core): frequency, amplitude and centre-line offset
to servo setpoints at the servo frame rate, with angle, offset and rate limits (model.md §3).

    beta_cmd(t_k) = delta_k + beta_A sin(phase_k),   phase_{k+1} = phase_k + 2 pi f_k dt

The phase is integrated, so a change of frequency never makes the setpoint jump.
"""

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.angles import TWO_PI
from robosalmon_ros.core.errors import ParameterError, require_positive
from robosalmon_ros.core.jit import jit

Array = NDArray[np.float64]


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


# ---- the compiled step -------------------------------------------------------------------------
# Scalar code over float64 vectors, compiled with the plant (core/loop.py runs it in the closed
# loop); the functions below pack the dataclasses into them, so the simulator and the
# tail_servo_driver node run one implementation.
L_MAX_ANGLE, L_MAX_OFFSET, L_MAX_AMPLITUDE, L_MAX_FREQUENCY, L_MAX_RATE = range(5)
N_LIMITS = 5
TB_PHASE, TB_LAST_SETPOINT = range(2)  # the state vector
N_STATE = 2
# the output vector: the setpoint and the command as limited
TO_SETPOINT, TO_FREQUENCY, TO_AMPLITUDE, TO_OFFSET = range(4)
N_OUTPUT = 4


@jit
def _limit(lim: Array, f: float, amp: float, off: float) -> tuple[float, float, float]:
    f = min(max(f, 0.0), lim[L_MAX_FREQUENCY])
    amp = min(max(amp, 0.0), lim[L_MAX_AMPLITUDE], lim[L_MAX_ANGLE])
    off_max = max(0.0, min(lim[L_MAX_OFFSET], lim[L_MAX_ANGLE] - amp))
    off = min(max(off, -off_max), off_max)
    return f, amp, off


@jit
def tail_beat_kernel(lim: Array, st: Array, frequency_hz: float, amplitude_rad: float,
                     offset_rad: float, dt_s: float, out: Array) -> bool:
    """One servo frame on the vectors above: updates ``st`` in place and fills ``out``.
    Returns False, with ``st`` untouched, when a command field is not finite."""
    if not (math.isfinite(frequency_hz) and math.isfinite(amplitude_rad)
            and math.isfinite(offset_rad)):
        return False
    f, amp, off = _limit(lim, frequency_hz, amplitude_rad, offset_rad)
    target = off + amp * math.sin(st[TB_PHASE])
    max_step = lim[L_MAX_RATE] * dt_s
    last = st[TB_LAST_SETPOINT]
    setpoint = min(max(target, last - max_step), last + max_step)
    setpoint = min(max(setpoint, -lim[L_MAX_ANGLE]), lim[L_MAX_ANGLE])
    st[TB_PHASE] = np.fmod(st[TB_PHASE] + TWO_PI * f * dt_s, TWO_PI)
    st[TB_LAST_SETPOINT] = setpoint
    out[TO_SETPOINT] = setpoint
    out[TO_FREQUENCY] = f
    out[TO_AMPLITUDE] = amp
    out[TO_OFFSET] = off
    return True


@lru_cache(maxsize=64)
def _limits_tuple(limits: TailBeatLimits) -> tuple[float, ...]:
    values = [0.0] * N_LIMITS
    values[L_MAX_ANGLE] = limits.max_angle_rad
    values[L_MAX_OFFSET] = limits.max_offset_rad
    values[L_MAX_AMPLITUDE] = limits.max_amplitude_rad
    values[L_MAX_FREQUENCY] = limits.max_frequency_hz
    values[L_MAX_RATE] = limits.max_rate_rad_s
    return tuple(float(v) for v in values)


def limits_vector(limits: TailBeatLimits) -> Array:
    """The limit vector of tail_beat_kernel."""
    return np.array(_limits_tuple(limits))


def _not_finite(command: TailCommand) -> ParameterError:
    return ParameterError(f'tail command has a non-finite field: {command}')


def limit_command(limits: TailBeatLimits, command: TailCommand) -> TailCommand:
    """Clamp a command to the limits: |offset| <= min(max_offset, max_angle - amplitude).

    Raises:
        ParameterError: a field is NaN or infinite (callers keep their last safe command).
    """
    f, amp, off = command.frequency_hz, command.amplitude_rad, command.offset_rad
    if not (math.isfinite(f) and math.isfinite(amp) and math.isfinite(off)):
        raise _not_finite(command)
    f, amp, off = _limit(limits_vector(limits), float(f), float(amp), float(off))
    return TailCommand(frequency_hz=f, amplitude_rad=amp, offset_rad=off)


def tail_beat_step(
    limits: TailBeatLimits, state: TailBeatState, command: TailCommand, dt_s: float
) -> tuple[TailBeatState, float, TailCommand]:
    """One servo frame: returns (next state, servo setpoint in rad, the command as limited).

    The setpoint is rate-limited against the last one to max_rate_rad_s and clamped to
    +-max_angle_rad.

    Raises:
        ParameterError: a command field is NaN or infinite.
    """
    st = np.array((state.phase_rad, state.last_setpoint_rad), dtype=np.float64)
    out = np.empty(N_OUTPUT)
    if not tail_beat_kernel(limits_vector(limits), st, float(command.frequency_hz),
                            float(command.amplitude_rad), float(command.offset_rad),
                            float(dt_s), out):
        raise _not_finite(command)
    limited = TailCommand(frequency_hz=float(out[TO_FREQUENCY]),
                          amplitude_rad=float(out[TO_AMPLITUDE]),
                          offset_rad=float(out[TO_OFFSET]))
    next_state = TailBeatState(phase_rad=float(st[TB_PHASE]),
                               last_setpoint_rad=float(st[TB_LAST_SETPOINT]))
    return next_state, float(out[TO_SETPOINT]), limited

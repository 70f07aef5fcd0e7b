"""Replaying a recorded servo angle through the plant (the kernel's trajectory mode):
what ``robosalmon fit`` simulates for each segment of a recording.

Over tick k the arm follows the cubic Hermite through the recorded angles at t_k and t_{k+1},
with the slopes there from fourth-order central differences of the samples (second order at the
ends): in each RK4 sub-step the kernel's trajectory mode starts from the cubic's angle and rate
and holds its mean acceleration, so the replay passes through every sample with the arm's rate
and acceleration, which the tail's reactive and inertial forces depend on (model.md §2; the
forces go as the rate squared, so an arm moved at each tick's constant mean rate, as an earlier
replay did, lost (omega h)^2 / 12 of them: 0.13 % at 1 Hz and 50 Hz, which a noise-free fit
took up into eta_t). The current is held per tick (zero-order hold, architecture.md §4). Frames:
NED world, FRD body, yaw positive to starboard, not wrapped.
"""

import math

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core import kernel as k
from robosalmon_ros.core.errors import ParameterError
from robosalmon_ros.core.jit import jit
from robosalmon_ros.core.plant import PlantModel, PlantState

Array = NDArray[np.float64]

# the columns of a replay (state at each sample): NED position (m), yaw (rad), body velocity
REPLAY_COLUMNS = ('north_m', 'east_m', 'yaw_rad', 'u_m_s', 'v_m_s', 'r_rad_s')
R_NORTH, R_EAST, R_YAW, R_U, R_V, R_R = range(6)
STATE_OF_COLUMN = (0, 1, 5, 6, 7, 11)  # each column's index in the kernel's state


@jit
def sample_slopes(values: Array, h: float, out: Array) -> None:
    """out[i]: the slope of equally spaced samples (spacing h) at sample i, from fourth-order
    central differences, second-order ones next to the ends and one-sided ones at them."""
    n = values.size
    for i in range(n):
        if 2 <= i < n - 2:
            out[i] = (values[i - 2] - 8.0 * values[i - 1] + 8.0 * values[i + 1]
                      - values[i + 2]) / (12.0 * h)
        elif 1 <= i < n - 1:
            out[i] = (values[i + 1] - values[i - 1]) / (2.0 * h)
        elif n < 3:
            out[i] = (values[n - 1] - values[0]) / h
        elif i == 0:
            out[i] = (-3.0 * values[0] + 4.0 * values[1] - values[2]) / (2.0 * h)
        else:
            out[i] = (3.0 * values[n - 1] - 4.0 * values[n - 2] + values[n - 3]) / (2.0 * h)


@jit
def hermite_rate(b0: float, b1: float, m0: float, m1: float, tau: float) -> float:
    """d/dtau of the cubic Hermite through b0 and b1 with end slopes m0 and m1 (per unit of
    tau), at tau in [0, 1]."""
    return (6.0 * (tau - 1.0) * tau * (b0 - b1) + (3.0 * tau - 4.0) * tau * m0 + m0
            + (3.0 * tau - 2.0) * tau * m1)


@jit
def replay_ticks(x: Array, p: Array, tab: Array, servo_rad: Array, current_ned: Array,
                 tick_s: float, n_sub: int, out: Array) -> int:
    """Integrate x (in place) over the len(servo_rad) - 1 ticks of a recorded servo angle;
    out[i] is the state's REPLAY_COLUMNS at sample i. Returns the samples written: fewer than
    len(servo_rad) when the state left the finite numbers (the rest of out is NaN)."""
    n = servo_rad.size
    dt = tick_s / n_sub
    slope = np.empty(n)
    sample_slopes(servo_rad, tick_s, slope)
    for j in range(6):
        out[0, j] = x[STATE_OF_COLUMN[j]]
    for i in range(n - 1):
        # the cubic Hermite over the tick, in tau = (t - t_i) / tick_s
        b0, b1 = servo_rad[i], servo_rad[i + 1]
        m0, m1 = slope[i] * tick_s, slope[i + 1] * tick_s
        rate0 = m0 / tick_s  # (the cubic's rate at tau = 0 is its end slope)
        for s in range(n_sub):
            t0 = s / n_sub
            angle = ((2.0 * t0 - 3.0) * t0 * t0 + 1.0) * b0 + ((t0 - 2.0) * t0 + 1.0) * t0 * m0 \
                + (3.0 - 2.0 * t0) * t0 * t0 * b1 + (t0 - 1.0) * t0 * t0 * m1
            rate1 = hermite_rate(b0, b1, m0, m1, (s + 1) / n_sub) / tick_s
            x[k.S_BETA] = angle
            x[k.S_BETA_DOT] = rate0
            k.rk4_tick(x, p, tab, angle, (rate1 - rate0) / dt, current_ned[i], dt, 1)
            rate0 = rate1
        finite = True
        for j in range(x.size):
            if not math.isfinite(x[j]):
                finite = False
        if not finite:
            for row in range(i + 1, n):
                for j in range(6):
                    out[row, j] = math.nan
            return i + 1
        for j in range(6):
            out[i + 1, j] = x[STATE_OF_COLUMN[j]]
    return n


def replay_servo(model: PlantModel, start: PlantState, servo_rad: Array, current_ned: Array,
                 tick_s: float, n_sub: int) -> Array:
    """The plant's REPLAY_COLUMNS at each sample of ``servo_rad`` (rad, one per tick from
    ``start``), with ``current_ned`` (m/s, shape (n, 3)) held per tick. Rows after the state
    left the finite numbers are NaN.

    Raises:
        ParameterError: the model is not built with ``replayed_servo``, the arrays do not
            match, or the tick is not positive and finite.
    """
    if model.params[k.P_SERVO_MODE] != k.SERVO_TRAJECTORY:
        raise ParameterError('a replay needs a plant model built with replayed_servo=True')
    servo = np.ascontiguousarray(servo_rad, dtype=np.float64)
    current = np.ascontiguousarray(current_ned, dtype=np.float64)
    if servo.ndim != 1 or servo.size < 2 or current.shape != (servo.size, 3):
        raise ParameterError(f'a replay needs n >= 2 servo samples and (n, 3) current rows, got '
                             f'{servo.shape} and {current.shape}')
    if not (math.isfinite(tick_s) and tick_s > 0.0) or n_sub < 1:
        raise ParameterError(f'tick ({tick_s} s) must be finite and > 0, n_sub >= 1')
    if not (np.isfinite(servo).all() and np.isfinite(current).all()):
        raise ParameterError('the replayed servo angle and current must be finite')
    x = start.x.copy()
    out = np.empty((servo.size, len(REPLAY_COLUMNS)))
    replay_ticks(x, model.params, model.table, servo, current, float(tick_s), int(n_sub), out)
    return out

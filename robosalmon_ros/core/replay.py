"""Replaying a recorded servo angle through the plant (the kernel's prescribed-servo mode):
what ``robosalmon fit`` simulates for each segment of a recording.

Over tick k the arm moves at the constant rate that takes it from the recorded angle at t_k to
the one at t_{k+1}, so the replayed angle passes through every sample; the current is held per
tick (zero-order hold, architecture.md §4). Frames: NED world, FRD body, yaw positive to
starboard, not wrapped.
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
def replay_ticks(x: Array, p: Array, tab: Array, servo_rad: Array, current_ned: Array,
                 tick_s: float, n_sub: int, out: Array) -> int:
    """Integrate x (in place) over the len(servo_rad) - 1 ticks of a recorded servo angle;
    out[i] is the state's REPLAY_COLUMNS at sample i. Returns the samples written: fewer than
    len(servo_rad) when the state left the finite numbers (the rest of out is NaN)."""
    n = servo_rad.size
    dt = tick_s / n_sub
    for j in range(6):
        out[0, j] = x[STATE_OF_COLUMN[j]]
    for i in range(n - 1):
        rate = (servo_rad[i + 1] - servo_rad[i]) / tick_s
        x[k.S_BETA] = servo_rad[i]
        x[k.S_BETA_DOT] = rate
        k.rk4_tick(x, p, tab, servo_rad[i], rate, current_ned[i], dt, n_sub)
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
        ParameterError: the model is not built with ``prescribed_servo``, the arrays do not
            match, or the tick is not positive and finite.
    """
    if model.params[k.P_SERVO_MODE] != 1.0:
        raise ParameterError('a replay needs a plant model built with prescribed_servo=True')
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

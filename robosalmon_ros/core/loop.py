"""The closed loop's ticks, compiled (what :func:`runner.run_scenario` drives).

Each tick runs, in the order of runner's docstring, the compiled steps the nodes also run
(guidance_kernel, control_kernel, tail_beat_kernel, the current's kernels) and the plant's RK4
tick, and logs its row. :func:`run_ticks` returns to Python at a pause tick (for progress and
a stop request), at the run's end, or when a step refuses its input.
"""

import math

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core import kernel as k
from robosalmon_ros.core.control import CO_OFFSET, CONTROL_OK, control_kernel
from robosalmon_ros.core.current import current_advance_kernel, current_ned_kernel
from robosalmon_ros.core.frames import body_to_ned_velocity
from robosalmon_ros.core.gait import TO_OFFSET, TO_SETPOINT, tail_beat_kernel
from robosalmon_ros.core.guidance import (
    GO_CROSS_TRACK,
    GO_INDEX,
    GO_MISSION,
    GO_YAW_RATE_REF,
    GO_YAW_REF,
    GS_COMPLETED_AT,
    GUIDANCE_OK,
    STATE_COMPLETED,
    guidance_kernel,
)
from robosalmon_ros.core.jit import jit

Array = NDArray[np.float64]

# what run_ticks returns (with the index of the last tick logged)
PAUSED, END_COMPLETED, END_DURATION, FAILED_GUIDANCE, FAILED_CONTROL, FAILED_TAIL = range(6)
# the loop's settings vector
(L_TICK_S, L_N_SUB, L_N_TICKS, L_HAS_MISSION, L_CLOSED_LOOP, L_INITIAL_YAW, L_FREQUENCY,
 L_AMPLITUDE, L_MISSION_TAIL_S, L_PAUSE_TICKS) = range(10)
N_SETTINGS = 10


@jit
def schedule_at(schedule: Array, t_s: float, before: float) -> float:
    """Value of a step schedule (rows of (t_s, value)) at t_s, ``before`` until its first step
    (schedule.schedule_value, compiled)."""
    value = before
    for i in range(schedule.shape[0]):
        if t_s + 1e-9 >= schedule[i, 0]:
            value = schedule[i, 1]
        else:
            break
    return value


@jit
def run_ticks(
    settings: Array, first: int, step_first: bool,
    x: Array, plant_params: Array, table: Array,
    ctrl_cfg: Array, ctrl_state: Array, ctrl_out: Array,
    guid_params: Array, waypoints: Array, guid_state: Array, guid_out: Array,
    heading_steps: Array, offset_schedule: Array,
    tail_limits: Array, tail_state: Array, tail_out: Array,
    cur_params: Array, seed: np.uint64, cur_state: Array, vcn: Array,
    aux: Array, log: Array,
) -> tuple[int, int]:
    """Run ticks from ``first`` (integrating from it to the next first when ``step_first``:
    a resumed pause), each logged in ``log[tick]``, until a pause tick (a multiple of the
    pause interval), the mission's tail, the last tick, or a failed step. Returns (status,
    the last tick logged; for a failure, the tick that failed, which is not logged)."""
    tick_s = settings[L_TICK_S]
    n_sub = int(settings[L_N_SUB])
    n_ticks = int(settings[L_N_TICKS])
    has_mission = settings[L_HAS_MISSION] != 0.0
    closed_loop = settings[L_CLOSED_LOOP] != 0.0
    pause_ticks = int(settings[L_PAUSE_TICKS])
    h = tick_s / n_sub
    i = first
    if step_first:
        k.rk4_tick(x, plant_params, table, tail_out[TO_SETPOINT], 0.0, vcn, h, n_sub)
        current_advance_kernel(cur_params, seed, cur_state, tick_s)
        i += 1
    while True:
        t = i * tick_s
        # 2. heading reference
        yaw_ref = math.nan
        yaw_rate_ref = 0.0
        cross_track = math.nan
        wp_index = math.nan
        if has_mission:
            n_dot, e_dot, _ = body_to_ned_velocity(x[3], x[4], x[5], x[6], x[7], x[8])
            if guidance_kernel(guid_params, waypoints, guid_state, x[0], x[1], t, tick_s, n_dot,
                               e_dot, guid_out) != GUIDANCE_OK:
                return FAILED_GUIDANCE, i
            yaw_ref = guid_out[GO_YAW_REF]
            yaw_rate_ref = guid_out[GO_YAW_RATE_REF]
            cross_track = guid_out[GO_CROSS_TRACK]
            wp_index = guid_out[GO_INDEX]
        elif closed_loop:
            yaw_ref = schedule_at(heading_steps, t, settings[L_INITIAL_YAW])
        # 3. offset
        if closed_loop:
            if control_kernel(ctrl_cfg, ctrl_state, x[5], x[11], yaw_ref, yaw_rate_ref, tick_s,
                              ctrl_out) != CONTROL_OK:
                return FAILED_CONTROL, i
            offset = ctrl_out[CO_OFFSET]
        else:
            offset = schedule_at(offset_schedule, t, 0.0)
        # 4. servo setpoint
        if not tail_beat_kernel(tail_limits, tail_state, settings[L_FREQUENCY],
                                settings[L_AMPLITUDE], offset, tick_s, tail_out):
            return FAILED_TAIL, i
        setpoint = tail_out[TO_SETPOINT]
        # 5. current
        current_ned_kernel(cur_params, cur_state, vcn)
        # log tick i
        k.evaluate(x, plant_params, table, setpoint, 0.0, vcn, aux)
        row = log[i]
        row[0] = t
        for j in range(12):
            row[1 + j] = x[j]
        row[13] = setpoint
        row[14] = x[k.S_BETA]
        row[15] = aux[k.A_CURRENT]
        row[16] = tail_out[TO_OFFSET]
        row[17] = aux[k.A_TIP_Y]
        row[18] = aux[k.A_FIN]
        row[19] = aux[k.A_THRUST]
        row[20] = yaw_ref
        row[21] = cross_track
        row[22] = wp_index
        row[23] = vcn[0]
        row[24] = vcn[1]
        row[25] = vcn[2]
        row[26] = x[k.S_BETA_DOT]
        row[27] = aux[k.A_VOLT]
        row[28] = aux[k.A_YT]
        row[29] = aux[k.A_NT]
        row[30] = x[k.S_ENERGY]
        if has_mission and int(guid_out[GO_MISSION]) == STATE_COMPLETED and (
                t >= guid_state[GS_COMPLETED_AT] + settings[L_MISSION_TAIL_S] - 1e-9):
            return END_COMPLETED, i
        if i == n_ticks:
            return END_DURATION, i
        if i % pause_ticks == 0:
            return PAUSED, i
        # 6. integrate to t_{i+1}
        k.rk4_tick(x, plant_params, table, setpoint, 0.0, vcn, h, n_sub)
        current_advance_kernel(cur_params, seed, cur_state, tick_s)
        i += 1

"""The closed loop of architecture.md §4 on the pure core (what ``robosalmon sim`` runs).

Each tick k at t_k = k / tick_hz, in the order the ROS graph uses:

1. the plant's state at t_k (what ``odom`` carries);
2. guidance (waypoints) or the heading-step schedule -> heading reference(k);
3. heading controller (or the open-loop offset schedule) -> tail offset(k);
4. tail-beat generator -> servo setpoint(k);
5. ocean current(k);
6. the plant integrates t_k -> t_{k+1} with setpoint(k) and current(k) held.

Every tick is logged (the CSV keeps every ``output_every_ticks``-th row). The run ends at
``duration_s`` or one second after the last waypoint is reached.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core import kernel as k
from robosalmon_ros.core.control import ControllerState, heading_control_step
from robosalmon_ros.core.current import current_advance, current_ned, current_start
from robosalmon_ros.core.frames import body_to_ned_velocity
from robosalmon_ros.core.gait import TailBeatLimits, TailBeatState, TailCommand, tail_beat_step
from robosalmon_ros.core.guidance import (
    STATE_COMPLETED,
    GuidanceState,
    guidance_step,
    start_mission,
)
from robosalmon_ros.core.plant import (
    PlantModel,
    PlantState,
    build_plant_model,
    initial_state,
    plant_step,
)
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.core.schedule import schedule_value

COLUMNS = (
    't_s', 'north_m', 'east_m', 'down_m', 'roll_rad', 'pitch_rad', 'yaw_rad', 'u_m_s', 'v_m_s',
    'w_m_s', 'p_rad_s', 'q_rad_s', 'r_rad_s', 'servo_cmd_rad', 'servo_rad', 'servo_current_a',
    'tail_offset_rad', 'fin_tip_y_m', 'fin_angle_rad', 'thrust_n', 'yaw_ref_rad',
    'cross_track_m', 'waypoint_index', 'current_north_m_s', 'current_east_m_s',
    # beyond the required set
    'current_down_m_s', 'servo_rate_rad_s', 'servo_voltage_v', 'lateral_force_n',
    'yaw_moment_n_m', 'servo_energy_j',
)
COLUMN = {name: i for i, name in enumerate(COLUMNS)}
MISSION_TAIL_S = 1.0  # the run goes on this long after the last waypoint

ProgressCallback = Callable[[float, float, int, int], None]


@dataclass(frozen=True)
class RunResult:
    """Per-tick log (``log[:, COLUMN[name]]``), the end reason and mission timing."""

    scenario: Scenario
    log: NDArray[np.float64] = field(repr=False)
    end_reason: str  # 'duration', 'mission_completed' or 'interrupted' (a signal)
    mission_completed: bool
    mission_time_s: float | None
    waypoints_reached: int
    final_state: PlantState | None = field(repr=False)

    def column(self, name: str) -> NDArray[np.float64]:
        return self.log[:, COLUMN[name]]

    @property
    def output_rows(self) -> NDArray[np.float64]:
        """The rows written to trajectory.csv (every output_every_ticks-th tick, from t = 0)."""
        return self.log[:: self.scenario.output_every_ticks]


def ground_velocity(x: NDArray[np.float64]) -> tuple[float, float]:
    """(north, east) ground velocity of a kernel state, from body velocity and attitude."""
    north, east, _ = body_to_ned_velocity(x[3], x[4], x[5], x[6], x[7], x[8])
    return north, east


def scenario_plant_model(scenario: Scenario) -> PlantModel:
    """The plant model a scenario describes."""
    return build_plant_model(scenario.vehicle, scenario.servo, scenario.thrust_model)


def tail_limits(scenario: Scenario) -> TailBeatLimits:
    """Tail-beat limits for a scenario (the offset limit follows the controller's)."""
    return TailBeatLimits(max_offset_rad=scenario.controller.max_offset_rad)


def run_scenario(
    scenario: Scenario,
    progress: ProgressCallback | None = None,
    progress_every_s: float = 10.0,
    model: PlantModel | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunResult:
    """Run the closed loop of a scenario on the pure core. ``should_stop`` (checked after
    each tick is logged) ends the run early, with end reason 'interrupted' and the ticks run."""
    model = model or scenario_plant_model(scenario)
    tick = scenario.tick_s
    n_sub = scenario.substeps
    n_ticks = math.floor(scenario.duration_s * scenario.tick_hz + 1e-9)
    plant = initial_state(
        scenario.initial_north_m, scenario.initial_east_m, scenario.initial_yaw_rad,
        scenario.initial_u_m_s,
    )
    limits = tail_limits(scenario)
    tb_state = TailBeatState()
    ctrl_cfg = scenario.controller
    ctrl_state = ControllerState()
    cur_params = scenario.current
    cur_state = current_start(cur_params)
    guid: GuidanceState | None = None
    n_wp = len(scenario.waypoints)
    if n_wp:
        guid = start_mission(scenario.waypoints, plant.north_m, plant.east_m, plant.yaw_rad)
    closed_loop = ctrl_cfg.controller != 'none'
    log = np.full((n_ticks + 1, len(COLUMNS)), np.nan)
    aux = np.empty(k.N_AUX)
    completed_at: float | None = None
    end_reason = 'duration'
    progress_ticks = max(1, round(progress_every_s * scenario.tick_hz))
    last_row = n_ticks
    for tick_index in range(n_ticks + 1):
        t = tick_index * tick
        x = plant.x
        # 2. heading reference
        yaw_ref = math.nan
        yaw_rate_ref = 0.0
        cross_track = math.nan
        wp_index = math.nan
        if guid is not None:
            n_dot, e_dot = ground_velocity(x)
            guid, g_out = guidance_step(
                scenario.guidance, guid, x[0], x[1], t, tick, n_dot, e_dot
            )
            yaw_ref = g_out.yaw_ref_rad
            yaw_rate_ref = g_out.yaw_rate_ref_rad_s
            cross_track = g_out.cross_track_m
            wp_index = float(g_out.active_index)
            if g_out.mission_state == STATE_COMPLETED and completed_at is None:
                completed_at = t
        elif closed_loop:
            yaw_ref = schedule_value(scenario.heading_steps, t, scenario.initial_yaw_rad)
        # 3. offset
        if closed_loop:
            ctrl_state, c_out = heading_control_step(
                ctrl_cfg, ctrl_state, x[5], x[11], yaw_ref, yaw_rate_ref, tick
            )
            offset = c_out.offset_rad
        else:
            offset = schedule_value(scenario.offset_schedule, t, 0.0)
        # 4. servo setpoint
        tb_state, setpoint, applied = tail_beat_step(
            limits, tb_state,
            TailCommand(scenario.frequency_hz, scenario.amplitude_rad, offset), tick,
        )
        # 5. current
        vcn = current_ned(cur_params, cur_state)
        # log tick k
        k.evaluate(x, model.params, model.table, setpoint, 0.0, vcn, aux)
        row = log[tick_index]
        row[0] = t
        row[1:13] = x[0:12]
        row[13] = setpoint
        row[14] = x[k.S_BETA]
        row[15] = aux[k.A_CURRENT]
        row[16] = applied.offset_rad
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
        if progress is not None and tick_index % progress_ticks == 0:
            active = n_wp if guid is None else min(guid.active_index, n_wp)
            progress(t, scenario.duration_s, active, n_wp)
        if completed_at is not None and t >= completed_at + MISSION_TAIL_S - 1e-9:
            end_reason = 'mission_completed'
            last_row = tick_index
            break
        if tick_index == n_ticks:
            break
        if should_stop is not None and should_stop():
            end_reason = 'interrupted'
            last_row = tick_index
            break
        # 6. integrate to t_{k+1}
        plant = plant_step(model, plant, setpoint, vcn, tick, n_sub)
        cur_state = current_advance(cur_params, cur_state, tick)
    reached = 0 if guid is None else guid.active_index
    return RunResult(
        scenario=scenario,
        log=log[: last_row + 1],
        end_reason=end_reason,
        mission_completed=completed_at is not None,
        mission_time_s=completed_at,
        waypoints_reached=reached,
        final_state=plant,
    )

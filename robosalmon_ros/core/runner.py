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

from robosalmon_ros.core import control, current, gait, guidance, loop
from robosalmon_ros.core import kernel as k
from robosalmon_ros.core.control import ControllerState
from robosalmon_ros.core.current import current_start
from robosalmon_ros.core.errors import GuidanceError, ParameterError
from robosalmon_ros.core.frames import body_to_ned_velocity
from robosalmon_ros.core.gait import TailBeatLimits
from robosalmon_ros.core.guidance import start_mission
from robosalmon_ros.core.plant import PlantModel, PlantState, build_plant_model, initial_state
from robosalmon_ros.core.scenario import Scenario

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
    # 'duration', 'mission_completed', 'interrupted' (a signal); on the graph also 'failed'
    # (this vehicle's failure) and 'stopped' (a world stopped for another vehicle's)
    end_reason: str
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


# a stop request is looked at every this many ticks at least (about 10 ms of a compiled run;
# a call of the loop costs tens of microseconds in argument checks)
STOP_CHECK_TICKS = 2500


def _schedule_rows(schedule: tuple[tuple[float, float], ...]) -> NDArray[np.float64]:
    return np.array(schedule, dtype=np.float64).reshape(-1, 2)


def run_scenario(
    scenario: Scenario,
    progress: ProgressCallback | None = None,
    progress_every_s: float = 10.0,
    model: PlantModel | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunResult:
    """Run the closed loop of a scenario on the pure core (compiled: core/loop.py).
    ``progress`` is called every ``progress_every_s`` of simulated time; ``should_stop``
    (checked at least every STOP_CHECK_TICKS ticks) ends the run early, with end reason
    'interrupted' and the ticks run.

    Raises:
        ParameterError: the controller or the tail-beat generator met a non-finite input
            (the plant diverged).
        GuidanceError: guidance met a non-finite position or velocity.
    """
    model = model or scenario_plant_model(scenario)
    tick = scenario.tick_s
    n_ticks = math.floor(scenario.duration_s * scenario.tick_hz + 1e-9)
    plant = initial_state(
        scenario.initial_north_m, scenario.initial_east_m, scenario.initial_yaw_rad,
        scenario.initial_u_m_s,
    )
    n_wp = len(scenario.waypoints)
    guid_state = np.zeros(guidance.N_STATE)
    if n_wp:
        guid_state = guidance.state_vector(start_mission(
            scenario.waypoints, plant.north_m, plant.east_m, plant.yaw_rad))
    progress_ticks = max(1, round(progress_every_s * scenario.tick_hz))
    settings = np.zeros(loop.N_SETTINGS)
    settings[loop.L_TICK_S] = tick
    settings[loop.L_N_SUB] = scenario.substeps
    settings[loop.L_N_TICKS] = n_ticks
    settings[loop.L_HAS_MISSION] = 1.0 if n_wp else 0.0
    settings[loop.L_CLOSED_LOOP] = 1.0 if scenario.controller.controller != 'none' else 0.0
    settings[loop.L_INITIAL_YAW] = scenario.initial_yaw_rad
    settings[loop.L_FREQUENCY] = scenario.frequency_hz
    settings[loop.L_AMPLITUDE] = scenario.amplitude_rad
    settings[loop.L_MISSION_TAIL_S] = MISSION_TAIL_S
    settings[loop.L_PAUSE_TICKS] = (math.gcd(progress_ticks, STOP_CHECK_TICKS)
                                    if progress is not None else STOP_CHECK_TICKS)
    x = plant.x.copy()
    ctrl_state = control.state_vector(ControllerState())
    ctrl_out = np.zeros(control.N_OUTPUT)
    guid_out = np.zeros(guidance.N_OUTPUT)
    tail_state = np.zeros(gait.N_STATE)
    tail_out = np.zeros(gait.N_OUTPUT)
    cur_state = current.state_vector(current_start(scenario.current))
    vcn = np.zeros(3)
    log = np.empty((n_ticks + 1, len(COLUMNS)))  # every row run is written whole
    aux = np.empty(k.N_AUX)
    args = (
        x, model.params, model.table,
        control.config_vector(scenario.controller), ctrl_state, ctrl_out,
        guidance.params_vector(scenario.guidance),
        guidance.waypoint_array(scenario.waypoints), guid_state, guid_out,
        _schedule_rows(scenario.heading_steps), _schedule_rows(scenario.offset_schedule),
        gait.limits_vector(tail_limits(scenario)), tail_state, tail_out,
        current.params_vector(scenario.current), current.seed_word(scenario.current),
        cur_state, vcn, aux, log,
    )
    first, step_first = 0, False
    while True:
        status, last_row = loop.run_ticks(settings, first, step_first, *args)
        if status == loop.FAILED_GUIDANCE:
            raise GuidanceError(f'{guidance.GUIDANCE_NOT_FINITE_MESSAGE} at t = '
                                f'{last_row * tick:.2f} s')
        if status == loop.FAILED_CONTROL:
            raise control.control_error(control.CONTROL_NOT_FINITE, tick)
        if status == loop.FAILED_TAIL:
            raise ParameterError('tail command has a non-finite field')
        if progress is not None and last_row % progress_ticks == 0:
            active = n_wp if not n_wp else min(int(guid_state[guidance.GS_INDEX]), n_wp)
            progress(last_row * tick, scenario.duration_s, active, n_wp)
        if status != loop.PAUSED:
            end_reason = 'mission_completed' if status == loop.END_COMPLETED else 'duration'
            break
        if should_stop is not None and should_stop():
            end_reason = 'interrupted'
            break
        first, step_first = last_row, True
    completed = float(guid_state[guidance.GS_COMPLETED_AT])
    return RunResult(
        scenario=scenario,
        log=log[: last_row + 1],
        end_reason=end_reason,
        mission_completed=n_wp > 0 and not math.isnan(completed),
        mission_time_s=None if math.isnan(completed) or not n_wp else completed,
        waypoints_reached=int(guid_state[guidance.GS_INDEX]) if n_wp else 0,
        final_state=PlantState(t_s=last_row * tick, x=x),
    )

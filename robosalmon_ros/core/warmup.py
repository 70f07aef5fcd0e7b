"""Compile and cache the numba kernels once (``make setup`` runs this), so no run pays for it.

numba caches the machine code beside the sources (``__pycache__``); later processes load it in a
fraction of a second. The tail table is kept there too (plant._tail_table). ``python -m
robosalmon_ros.core.warmup`` prints the compile time.
"""

import math
import time
from collections.abc import Iterable

import numpy as np

from robosalmon_ros.core import control, current, gait, guidance, kernel, loop
from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.control import (
    ControllerConfig,
    ControllerState,
    IsmcGains,
    PidGains,
    SmcGains,
    heading_control_step,
)
from robosalmon_ros.core.current import (
    CurrentParams,
    current_advance,
    current_ned,
    current_start,
    standard_normal,
)
from robosalmon_ros.core.frames import body_to_ned_velocity
from robosalmon_ros.core.gait import (
    TailBeatLimits,
    TailBeatState,
    TailCommand,
    limit_command,
    tail_beat_step,
)
from robosalmon_ros.core.guidance import (
    GuidanceParams,
    Waypoint,
    guidance_step,
    leg_errors,
    start_mission,
)
from robosalmon_ros.core.plant import build_plant_model, initial_state, plant_step
from robosalmon_ros.core.replay import replay_servo
from robosalmon_ros.core.servo import ServoParams, ServoState, servo_step

# the kernels a process calls, by part: a node loads only its own from the cache (the plant's
# and the closed loop's cost 0.05-0.1 s of CPU more at every start of a node that never steps
# them; the first compiled call of a process costs 0.14 s whatever it is)
PLANT = 'plant'  # the body, the tail table, the servo, the HIL and fit replays
CONTROL = 'control'
GUIDANCE = 'guidance'
GAIT = 'gait'
CURRENT = 'current'
FRAMES = 'frames'  # angle wrapping and frame rotations
LOOP = 'loop'  # the compiled closed loop (sim, studies, fits)
PARTS = (PLANT, CONTROL, GUIDANCE, GAIT, CURRENT, FRAMES, LOOP)

WAYPOINTS = (Waypoint(5.0, 0.0), Waypoint(5.0, 5.0))
FLOW = CurrentParams(model='gauss_markov', speed_m_s=0.1, sigma=0.01)


def _plant() -> None:
    model = build_plant_model()
    plant_step(model, initial_state(), 0.1, np.zeros(3), 0.02, 4)
    aux = np.empty(kernel.N_AUX)
    kernel.evaluate(initial_state().x, model.params, model.table, 0.1, 0.0, np.zeros(3), aux)
    out = np.empty(model.table.shape[1])
    kernel.tail_lookup(model.table, model.params, 0.1, out)
    kernel.cross_flow(0.1, 0.05)
    # the servo alone (the board emulator, a fit's servo replay) and a fit's body replay
    servo_step(ServoParams(), ServoState(), 0.1, 0.02, 4, (-1.0, 1.0))
    replayed = build_plant_model(replayed_servo=True)
    replay_servo(replayed, initial_state(), np.array([0.0, 0.01, 0.02]), np.zeros((3, 3)), 0.02,
                 4)
    assert math.isfinite(model.table[0, 0])


def _control() -> None:
    heading_control_step(_config(), ControllerState(), 0.0, 0.0, 0.1, 0.0, 0.02)


def _guidance() -> None:
    guidance_step(GuidanceParams(), start_mission(WAYPOINTS, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.02)
    leg_errors(WAYPOINTS[0], WAYPOINTS[1], 1.0, 1.0)


def _gait() -> None:
    tail_beat_step(TailBeatLimits(), TailBeatState(), TailCommand(1.0, 0.3, 0.0), 0.02)
    limit_command(TailBeatLimits(), TailCommand(1.0, 0.3, 0.0))


def _current() -> None:
    current_ned(FLOW, current_advance(FLOW, current_start(FLOW), 0.02))
    standard_normal(1, 0, 0)


def _frames() -> None:
    ssa(1.0)
    body_to_ned_velocity(0.0, 0.0, 0.0, 0.1, 0.0, 0.0)


def _loop() -> None:
    """The closed loop with the argument types runner.run_scenario passes."""
    model = build_plant_model()
    settings = np.zeros(loop.N_SETTINGS)
    settings[[loop.L_TICK_S, loop.L_N_SUB, loop.L_N_TICKS, loop.L_HAS_MISSION,
              loop.L_CLOSED_LOOP, loop.L_PAUSE_TICKS]] = (0.02, 4, 10, 1, 1, 5)
    no_steps = np.zeros((0, 2))
    loop.run_ticks(
        settings, 0, False, initial_state().x.copy(), model.params, model.table,
        control.config_vector(_config()), control.state_vector(ControllerState()),
        np.zeros(control.N_OUTPUT), guidance.params_vector(GuidanceParams()),
        guidance.waypoint_array(WAYPOINTS),
        guidance.state_vector(start_mission(WAYPOINTS, 0.0, 0.0, 0.0)),
        np.zeros(guidance.N_OUTPUT), no_steps, no_steps,
        gait.limits_vector(TailBeatLimits()), np.zeros(gait.N_STATE), np.zeros(gait.N_OUTPUT),
        current.params_vector(FLOW), current.seed_word(FLOW),
        current.state_vector(current_start(FLOW)), np.zeros(3), np.empty(kernel.N_AUX),
        np.zeros((11, 31)))
    loop.schedule_at(no_steps, 0.0, 0.0)


def _config() -> ControllerConfig:
    return ControllerConfig('pid', PidGains(1.0, 0.1, 0.5), SMC,
                            IsmcGains(1.0, 0.5, 1.0, 1.0, 0.1, 0.1))


_RUNS = {PLANT: _plant, CONTROL: _control, GUIDANCE: _guidance, GAIT: _gait, CURRENT: _current,
         FRAMES: _frames, LOOP: _loop}


def warm_up(parts: Iterable[str] = PARTS) -> float:
    """Run each compiled kernel of ``parts`` (default: all) once; returns the seconds it
    took."""
    started = time.perf_counter()
    for part in parts:
        _RUNS[part]()
    return time.perf_counter() - started


# gains of no design: only their types matter here
SMC = SmcGains(k=(0.1, 1.0, 0.0), h=(0.1, 1.0, 1.0), hb=1.0, eta=0.2, phi=0.8,
               sway_model=(-1.0, 0.1, 0.1))


if __name__ == '__main__':
    print(f'robosalmon kernels ready in {warm_up():.2f} s')

"""Shared helpers of the core tests: scenarios from dicts, open-loop gaits, cycle means."""

import math
from functools import cache
from typing import Any

import numpy as np

from robosalmon_ros.core.gait import TailBeatLimits, TailBeatState, TailCommand, tail_beat_step
from robosalmon_ros.core.plant import (
    PlantModel,
    PlantState,
    build_plant_model,
    initial_state,
    plant_step,
)
from robosalmon_ros.core.runner import RunResult, run_scenario
from robosalmon_ros.core.scenario import Scenario
from robosalmon_ros.interface.config import scenario_from_mapping

TICK_S = 0.02
SQUARE = [
    {'north_m': 10.0, 'east_m': 0.0},
    {'north_m': 10.0, 'east_m': 10.0},
    {'north_m': 0.0, 'east_m': 10.0},
    {'north_m': 0.0, 'east_m': 0.0},
]


def scenario(doc: dict[str, Any]) -> Scenario:
    """A scenario from a dict over the shipped defaults."""
    return scenario_from_mapping(doc)


def run(doc: dict[str, Any]) -> RunResult:
    return run_scenario(scenario(doc))


@cache
def default_model() -> PlantModel:
    return build_plant_model()


def swim(
    frequency_hz: float, amplitude_deg: float, seconds: float, offset_deg: float = 0.0,
    model: PlantModel | None = None, u0: float = 0.0, dt_s: float = 0.005,
) -> tuple[np.ndarray, np.ndarray, PlantState, np.ndarray]:
    """Open-loop swim; returns (t, per-tick state rows, final state, per-tick setpoints)."""
    model = model or default_model()
    limits = TailBeatLimits()
    tb = TailBeatState()
    state = initial_state(surge_m_s=u0)
    n = round(seconds / TICK_S)
    rows = np.empty((n, state.x.size))
    setpoints = np.empty(n)
    cmd = TailCommand(frequency_hz, math.radians(amplitude_deg), math.radians(offset_deg))
    zero = np.zeros(3)
    n_sub = round(TICK_S / dt_s)
    for i in range(n):
        rows[i] = state.x
        tb, setpoint, _ = tail_beat_step(limits, tb, cmd, TICK_S)
        setpoints[i] = setpoint
        state = plant_step(model, state, setpoint, zero, TICK_S, n_sub)
    return np.arange(n) * TICK_S, rows, state, setpoints


def whole_cycle_ticks(frequency_hz: float, cycles: int) -> int:
    """Ticks in the smallest whole number of beats >= cycles that is also a whole number of
    ticks (1.5 Hz repeats every 3 beats = 100 ticks of 20 ms)."""
    m = cycles
    while abs(m / (frequency_hz * TICK_S) - round(m / (frequency_hz * TICK_S))) > 1e-6:
        m += 1
    return round(m / (frequency_hz * TICK_S))


def cycle_mean(values: np.ndarray, frequency_hz: float, cycles: int = 5) -> float:
    """Mean over the last whole tail-beat cycles (a whole number of ticks)."""
    return float(np.mean(values[-whole_cycle_ticks(frequency_hz, cycles):]))

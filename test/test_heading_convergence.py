"""No controller settles with a heading error (issue 15): in every tested current up to the
vehicle's speed, the heading error converges to within 2 deg or the offset saturates toward
the reference. SMC's surface once took the ground-referenced sway of odom, and a current's
share of it cancelled a heading error: on a zig-zag in a 0.15 m/s cross current it sat at
yaw +44 deg against a reference of -116 deg, offset near 0, for the whole run."""

import math
from functools import cache

import numpy as np
import pytest
from helpers import SQUARE, run

from robosalmon_ros.core.runner import COLUMN, RunResult, run_scenario
from robosalmon_ros.interface.config import config_dir, load_scenario

ZIGZAG = config_dir() / 'scenarios' / 'zigzag_cross_current_smc.yaml'
STUCK_WINDOW_S = 30.0  # an error held this long without progress is a settled error
SETTLED_DEG = 2.0


def stuck_windows(result: RunResult) -> list[tuple[float, float, float]]:
    """(t_s, error_deg, offset_deg) where, over STUCK_WINDOW_S of cycle-averaged signals, the
    fish holds its heading (within 5 deg) with an error beyond SETTLED_DEG that changes by
    less than 2 deg, and the offset does not saturate toward the reference. (A fish that
    turns with a steady lag behind a turning reference is tracking, not settled.)"""
    sc = result.scenario
    per_s = round(sc.tick_hz)
    t = result.column('t_s')
    diff = result.column('yaw_ref_rad') - result.column('yaw_rad')
    error = np.unwrap(np.angle(np.exp(1j * np.nan_to_num(diff))))  # ssa, unwrapped
    offset = result.column('tail_offset_rad')
    kernel = np.ones(per_s) / per_s  # one tail-beat period at 1 Hz: the recoil averages out
    error_avg = np.angle(np.exp(1j * np.convolve(error, kernel, mode='valid')))
    offset_avg = np.convolve(offset, kernel, mode='valid')
    yaw_avg = np.convolve(np.unwrap(result.column('yaw_rad')), kernel, mode='valid')
    limit = 0.95 * sc.controller.max_offset_rad
    window = round(STUCK_WINDOW_S * sc.tick_hz)
    found = []
    for start in range(0, error_avg.size - window, per_s * 5):
        e = error_avg[start:start + window]
        o = offset_avg[start:start + window]
        beyond = np.all(np.abs(e) > math.radians(SETTLED_DEG))
        still = (np.ptp(e) < math.radians(2.0)
                 and np.ptp(yaw_avg[start:start + window]) < math.radians(5.0))
        saturated_toward = np.all((np.abs(o) >= limit) & (np.sign(o) == np.sign(e)))
        if beyond and still and not saturated_toward:
            found.append((float(t[start]), math.degrees(float(e[-1])),
                          math.degrees(float(o[-1]))))
    return found


@cache
def zigzag(controller: str, speed_m_s: float, direction_deg: float = 90.0) -> RunResult:
    doc = {'duration_s': 300.0, 'controller': {'type': controller},
           'waypoints': [{'north_m': w.north_m, 'east_m': w.east_m}
                         for w in load_scenario(ZIGZAG).waypoints],
           'current': {'model': 'constant', 'speed_m_s': speed_m_s,
                       'direction_deg': direction_deg}}
    return run(doc)


def test_smc_finishes_the_shipped_zigzag_in_a_cross_current() -> None:
    result = run_scenario(load_scenario(ZIGZAG))
    assert result.scenario.current.speed_m_s == pytest.approx(0.15)
    assert result.mission_completed, result.waypoints_reached
    assert stuck_windows(result) == []


@pytest.mark.parametrize('controller', ['pid', 'smc', 'ismc'])
@pytest.mark.parametrize(('speed_m_s', 'direction_deg'), [
    (0.1, 90.0), (0.15, 90.0), (0.19, 90.0), (0.15, 180.0), (0.19, 270.0)])
def test_no_controller_settles_with_a_heading_error_in_a_current(
        controller: str, speed_m_s: float, direction_deg: float) -> None:
    assert stuck_windows(zigzag(controller, speed_m_s, direction_deg)) == []


@pytest.mark.parametrize('controller', ['pid', 'smc'])
@pytest.mark.parametrize('direction_deg', [90.0, 180.0])
def test_no_controller_settles_with_a_heading_error_on_the_square(
        controller: str, direction_deg: float) -> None:
    result = run({'duration_s': 300.0, 'controller': {'type': controller}, 'waypoints': SQUARE,
                  'current': {'model': 'constant', 'speed_m_s': 0.15,
                              'direction_deg': direction_deg}})
    assert stuck_windows(result) == []


def test_the_detector_finds_a_settled_error() -> None:
    """An offset held at 0 while the reference is 90 deg away is a settled error."""
    result = run({'duration_s': 60.0, 'controller': {'type': 'none'},
                  'offset_schedule': [{'t_s': 0.0, 'offset_deg': 0.0}]})
    log = result.log.copy()
    log[:, COLUMN['yaw_ref_rad']] = log[:, COLUMN['yaw_rad']] + math.radians(90.0)
    forged = RunResult(result.scenario, log, result.end_reason, False, None, 0, None)
    assert stuck_windows(forged)

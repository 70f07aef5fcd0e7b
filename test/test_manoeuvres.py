"""Open-loop manoeuvres (V10-V13): turning asymmetry, circles, pull-out, modified manoeuvre."""

import math

import numpy as np
from helpers import cycle_mean, run, swim

from robosalmon_ros.core import kernel
from robosalmon_ros.core.metrics import summarize
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.plant import build_plant_model


def test_v10_turning_from_rest_is_asymmetric_with_tendon_bias() -> None:
    """With a tendon pre-tension bias (model.md §4.2) the positive offset turns further."""
    model = build_plant_model(VehicleParams(tendon_bias_rad=math.radians(2.0)))
    turns = {}
    for offset in (10.0, -10.0):
        _, _, final, _ = swim(1.0, 20.0, 10.0, offset_deg=offset, model=model)
        turns[offset] = final.x[5]
    assert turns[10.0] > 0.0 > turns[-10.0]
    assert abs(turns[10.0]) > 1.2 * abs(turns[-10.0])
    # without the bias the two turns mirror each other
    mirrored = [swim(1.0, 20.0, 10.0, offset_deg=o)[2].x[5] for o in (10.0, -10.0)]
    assert abs(mirrored[0] + mirrored[1]) < 0.05 * abs(mirrored[0])


def test_v11_larger_offset_gives_smaller_circle() -> None:
    diameters = []
    for offset in (5.0, 10.0, 15.0):
        result = run({
            'duration_s': 90.0, 'initial': {'u_m_s': 0.19}, 'controller': {'type': 'none'},
            'offset_schedule': [{'t_s': 8.0, 'offset_deg': offset}],
        })
        diameter = summarize(result)['turning_diameter_m']
        assert diameter is not None
        # the circle fit agrees with the steady speed and yaw rate
        log = result.log[-1500:]
        estimate = 2.0 * np.mean(np.hypot(log[:, 7], log[:, 8])) / abs(np.mean(log[:, 12]))
        assert abs(diameter - estimate) < 0.05 * diameter
        diameters.append(diameter)
    assert diameters[0] > diameters[1] > diameters[2]


def test_v12_v13_pull_out_yaw_rate_decays() -> None:
    """Modified manoeuvre (10 s straight, 5 s offset, 10 s straight, from rest): after the
    offset is removed the yaw rate decays to about zero (straight-line stable)."""
    result = run({
        'duration_s': 30.0, 'controller': {'type': 'none'},
        'offset_schedule': [{'t_s': 0.0, 'offset_deg': 0.0}, {'t_s': 10.0, 'offset_deg': 10.0},
                            {'t_s': 15.0, 'offset_deg': 0.0}],
    })
    t = result.column('t_s')
    r = result.column('r_rad_s')
    yaw = np.unwrap(result.column('yaw_rad'))
    before = cycle_mean(r[t < 10.0], 1.0)
    during = cycle_mean(r[t < 15.0], 1.0)
    after = cycle_mean(r, 1.0, cycles=3)
    assert abs(before) < 1e-3
    assert during > 0.03
    assert abs(after) < 0.1 * during
    assert yaw[t >= 15.0][-1] - yaw[t <= 10.0][-1] > math.radians(10.0)


def test_v11_the_circle_widens_past_45_deg_of_sideslip_where_the_munk_moment_peaks() -> None:
    """Why V11 holds only up to about 17.5 deg (README, Results): the steady turn is carried
    by the hull's Munk moment -(X_udot - Y_vdot) u v, which the sideslip drives (the tail's
    own mean yaw moment opposes the turn). u v = V^2 sin(2 slip) / 2 is largest at 45 deg of
    sideslip; more offset gives more slip, less Munk moment, a lower yaw rate, a wider circle."""
    model = build_plant_model()
    p = model.params
    turns = []
    for offset in (10.0, 15.0, 17.5, 20.0, 25.0):
        result = run({
            'duration_s': 90.0, 'initial': {'u_m_s': 0.19},
            'controller': {'type': 'none', 'max_offset_deg': 25.0},
            'offset_schedule': [{'t_s': 8.0, 'offset_deg': offset}],
        })
        steady = result.log[result.column('t_s') > 50.0]
        u, v, r = steady[:, 7], steady[:, 8], steady[:, 12]
        munk = float(np.mean(-(p[kernel.P_XUD] - p[kernel.P_YVD]) * u * v))
        tail = float(np.mean(steady[:, 29]))  # the tail's yaw moment
        slip = math.degrees(math.atan2(-np.mean(v), np.mean(u)))
        turns.append((offset, summarize(result)['turning_diameter_m'], float(np.mean(r)), munk,
                      tail, slip))
    diameters = [t[1] for t in turns]
    # the smallest circle, the largest yaw rate and the largest Munk moment: all at 17.5 deg
    assert min(diameters) == diameters[2]
    assert max(t[2] for t in turns) == turns[2][2]
    assert max(t[3] for t in turns) == turns[2][3]
    assert all(t[4] < 0.0 < t[3] for t in turns)  # the tail holds back, the hull turns
    assert 40.0 < turns[2][5] < 50.0  # the slip there is about 45 deg
    assert diameters[4] > diameters[3] > diameters[2]


def test_the_cross_flow_drag_factor_is_a_key_that_holds_the_sideslip() -> None:
    """model.cross_flow_cd_factor multiplies the hull's C_D in sway and heave (the kernel's
    P_CROSS): more broadside drag, less sideslip in the same turn, the straight swim alone."""
    def steady(factor: float, offset: float) -> tuple[float, float]:
        result = run({
            'duration_s': 70.0, 'initial': {'u_m_s': 0.19},
            'controller': {'type': 'none', 'max_offset_deg': 25.0},
            'offset_schedule': [{'t_s': 8.0, 'offset_deg': offset}],
            'model': {'cross_flow_cd_factor': factor}})
        assert result.scenario.vehicle.cross_flow_cd_factor == factor
        late = result.log[(result.column('t_s') > 50.0) & (result.column('t_s') <= 70.0)]
        u, v = float(np.mean(late[:, 7])), float(np.mean(late[:, 8]))
        return math.degrees(abs(math.atan2(v, u))), u
    slip_1, _ = steady(1.0, 20.0)
    slip_3, _ = steady(3.0, 20.0)
    assert slip_3 < slip_1 - 10.0, (slip_1, slip_3)
    _, straight_1 = steady(1.0, 0.0)
    _, straight_3 = steady(3.0, 0.0)
    assert abs(straight_3 / straight_1 - 1.0) < 0.01
    assert build_plant_model(VehicleParams(cross_flow_cd_factor=3.0)).params[
        kernel.P_CROSS] == 3.0

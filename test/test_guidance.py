"""LOS guidance: cross-track sign, switching, last waypoint, laws and input validation (§6)."""

import math

import pytest

from robosalmon_ros.core.errors import GuidanceError, ParameterError
from robosalmon_ros.core.guidance import (
    STATE_ACTIVE,
    STATE_COMPLETED,
    GuidanceParams,
    Waypoint,
    guidance_step,
    leg_errors,
    start_mission,
    validate_waypoints,
)

SQUARE = validate_waypoints([(10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0)], 1.7)


def test_cross_track_is_positive_to_starboard_of_the_leg() -> None:
    start, end = Waypoint(0.0, 0.0), Waypoint(10.0, 0.0)  # leg heading north
    pi_h, x_e, y_e, length = leg_errors(start, end, 4.0, 1.5)  # 1.5 m east = starboard
    assert pi_h == pytest.approx(0.0)
    assert x_e == pytest.approx(4.0)
    assert y_e == pytest.approx(1.5)
    assert length == pytest.approx(10.0)
    _, _, y_port, _ = leg_errors(start, end, 4.0, -2.0)
    assert y_port == pytest.approx(-2.0)
    # a leg heading east: south of it is starboard
    _, _, y_e2, _ = leg_errors(Waypoint(0.0, 0.0), Waypoint(0.0, 10.0), -1.0, 3.0)
    assert y_e2 == pytest.approx(1.0)


def test_pursuit_points_at_the_active_waypoint_and_switches_in_the_circle() -> None:
    params = GuidanceParams(law='pursuit', acceptance_radius_m=1.7)
    state = start_mission(SQUARE, 0.0, 0.0, 0.0)
    state, out = guidance_step(params, state, 0.0, 2.0, 0.0, 0.02)
    assert out.active_index == 0
    assert out.yaw_ref_rad == pytest.approx(math.atan2(-2.0, 10.0))
    assert out.cross_track_m == pytest.approx(2.0)
    assert out.distance_m == pytest.approx(math.hypot(10.0, 2.0))
    state, out = guidance_step(params, state, 8.5, 0.5, 1.0, 0.02)  # 1.58 m from wp 0
    assert out.active_index == 1
    assert out.yaw_ref_rad == pytest.approx(math.atan2(9.5, 1.5))
    # the new leg (heading east) starts at the previous waypoint: (8.5, 0.5) is 1.5 m south of
    # it, which is starboard of an eastward leg
    assert out.cross_track_m == pytest.approx(1.5)


def test_path_following_switches_on_along_track_distance() -> None:
    params = GuidanceParams(law='lookahead', acceptance_radius_m=1.7, lookahead_m=2.0)
    state = start_mission(SQUARE, 0.0, 0.0, 0.0)
    # 3 m off the leg (outside the circle) but within 1.7 m of the end along the track
    state, out = guidance_step(params, state, 8.5, 3.0, 0.0, 0.02)
    assert out.active_index == 1
    state = start_mission(SQUARE, 0.0, 0.0, 0.0)
    state, out = guidance_step(params, state, 5.0, 1.0, 0.0, 0.02)
    assert out.active_index == 0
    # psi_d = pi_h - atan(y_e / Delta): to starboard of the leg -> steer to port
    assert out.yaw_ref_rad == pytest.approx(-math.atan(1.0 / 2.0))


def test_last_waypoint_completes_and_holds_the_last_bearing() -> None:
    params = GuidanceParams()
    wps = validate_waypoints([(10.0, 0.0)], 1.7)
    state = start_mission(wps, 0.0, 0.0, 0.0)
    state, out = guidance_step(params, state, 5.0, 0.5, 0.0, 0.02)
    last_ref = out.yaw_ref_rad
    state, out = guidance_step(params, state, 9.0, 0.2, 30.0, 0.02)
    assert out.mission_state == STATE_COMPLETED
    assert out.active_index == 1
    assert state.completed_at_s == pytest.approx(30.0)
    assert out.yaw_ref_rad == pytest.approx(last_ref)
    state, out = guidance_step(params, state, 20.0, 5.0, 40.0, 0.02)
    assert out.mission_state == STATE_COMPLETED
    assert state.completed_at_s == pytest.approx(30.0)


def test_several_switches_in_one_step_when_inside_circles() -> None:
    wps = validate_waypoints([(4.0, 0.0), (4.0, 4.0), (20.0, 4.0)], 1.7)
    state = start_mission(wps, 4.0, 0.5, 0.0)
    state, out = guidance_step(GuidanceParams(), state, 4.0, 0.5, 0.0, 0.02)
    assert out.active_index == 1
    assert out.mission_state == STATE_ACTIVE


@pytest.mark.parametrize('law', ['ilos', 'alos'])
def test_integral_laws_build_up_against_a_steady_offset(law: str) -> None:
    params = GuidanceParams(law=law, ilos_kappa=0.5, alos_gamma=0.05)
    state = start_mission(SQUARE, 0.0, 0.0, 0.0)
    first = None
    for i in range(500):
        state, out = guidance_step(params, state, 2.0, 0.5, i * 0.02, 0.02)
        first = out.yaw_ref_rad if first is None else first
    # held 0.5 m to starboard, the integral term steers further to port over time
    assert out.yaw_ref_rad < first < 0.0
    if law == 'alos':
        assert state.alos_crab_rad > 0.0
    else:
        assert state.ilos_integral_m > 0.0


def test_reference_rate_is_the_time_derivative_of_the_pursuit_bearing() -> None:
    params = GuidanceParams()
    state = start_mission(SQUARE, 0.0, 0.0, 0.0)
    _, out = guidance_step(params, state, 1.0, 1.0, 0.0, 0.02, 0.2, 0.05)
    dt = 1e-6
    _, out2 = guidance_step(params, state, 1.0 + 0.2 * dt, 1.0 + 0.05 * dt, 0.0, 0.02, 0.2, 0.05)
    assert out.yaw_rate_ref_rad_s == pytest.approx((out2.yaw_ref_rad - out.yaw_ref_rad) / dt,
                                                   rel=1e-4)


@pytest.mark.parametrize(('points', 'message'), [
    ([], 'empty'),
    ([(1.0, float('nan'))], 'not finite'),
    ([(0.0, float('inf'))], 'not finite'),
    ([(5.0, 0.0), (5.0, 0.0)], 'same point'),
    ([(5.0, 0.0), (7.0, 0.0)], 'shorter than twice'),
    ([(1.0, 2.0, 3.0)], 'two coordinates'),
])
def test_bad_waypoint_lists_are_refused(points: list[tuple[float, ...]], message: str) -> None:
    with pytest.raises(GuidanceError, match=message):
        validate_waypoints(points, 1.7)


def test_a_waypoint_is_within_ten_kilometres_of_the_vehicle() -> None:
    from robosalmon_ros.core.guidance import MAX_WAYPOINT_RANGE_M

    for points in ([(1e308, 1e308)], [(0.0, 5.0), (MAX_WAYPOINT_RANGE_M + 0.5, 0.0)]):
        with pytest.raises(GuidanceError, match=r'waypoint .* from the vehicle at'):
            validate_waypoints(points, 1.7, (0.0, 0.0))
    # measured from the vehicle, not from the origin; no vehicle given: no range
    assert validate_waypoints([(MAX_WAYPOINT_RANGE_M + 0.5, 0.0)], 1.7, (1.0, 0.0))
    assert validate_waypoints([(1e308, 1e308)], 1.7)


def test_bad_guidance_parameters_and_inputs() -> None:
    with pytest.raises(ParameterError, match='unknown'):
        GuidanceParams(law='carrot')
    with pytest.raises(ParameterError):
        GuidanceParams(acceptance_radius_m=0.0)
    state = start_mission(SQUARE, 0.0, 0.0, 0.0)
    with pytest.raises(GuidanceError, match='not finite'):
        guidance_step(GuidanceParams(), state, float('nan'), 0.0, 0.0, 0.02)

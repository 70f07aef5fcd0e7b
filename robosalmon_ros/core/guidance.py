"""Line-of-sight guidance and the waypoint manager (model.md §6).

Positions are NED (north, east) in metres, headings NED yaw in rad. Laws:

* ``pursuit``: LOS to the active waypoint with a circle of acceptance (the thesis law).
* ``lookahead``: path following along the leg, psi_d = pi_h - atan(y_e / Delta).
* ``ilos``: integral LOS (Borhaug et al. 2008).
* ``alos``: adaptive LOS with a crab-angle estimate (Fossen 2023).

The leg to the active waypoint starts at the previous waypoint, or for the first leg at the
vehicle's position when the mission starts. The cross-track error y_e is positive when the
vehicle is to starboard of the leg.
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass

from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.errors import (
    GuidanceError,
    ParameterError,
    require_non_negative,
    require_positive,
)

LAWS = ('pursuit', 'lookahead', 'ilos', 'alos')

STATE_IDLE = 0
STATE_ACTIVE = 1
STATE_COMPLETED = 2


@dataclass(frozen=True)
class Waypoint:
    """A waypoint in NED metres."""

    north_m: float
    east_m: float


@dataclass(frozen=True)
class GuidanceParams:
    """Guidance law and its parameters (SI; the ALOS bound in rad)."""

    law: str = 'pursuit'
    acceptance_radius_m: float = 1.7
    lookahead_m: float = 2.0
    ilos_kappa: float = 0.3
    alos_gamma: float = 0.02
    alos_max_crab_rad: float = math.radians(25.0)
    ilos_max_integral_m: float = 10.0

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ParameterError(f'guidance law {self.law!r} unknown; choose one of {LAWS}')
        require_positive(self, 'guidance parameter', 'acceptance_radius_m', 'lookahead_m',
                         'alos_max_crab_rad', 'ilos_max_integral_m')
        require_non_negative(self, 'guidance parameter', 'ilos_kappa', 'alos_gamma')


def validate_waypoints(
    points: Sequence[Sequence[float] | Waypoint], acceptance_radius_m: float
) -> tuple[Waypoint, ...]:
    """Check a waypoint list and return it as Waypoints.

    Raises:
        GuidanceError: empty list, a non-finite coordinate, two consecutive identical waypoints,
            or a leg shorter than twice the acceptance radius (the switch would skip it).
    """
    wps: list[Waypoint] = []
    for i, point in enumerate(points):
        if isinstance(point, Waypoint):
            north, east = point.north_m, point.east_m
        else:
            coords = tuple(float(c) for c in point)
            if len(coords) != 2:
                raise GuidanceError(f'waypoint {i} must have two coordinates, got {point!r}')
            north, east = float(coords[0]), float(coords[1])
        if not (math.isfinite(north) and math.isfinite(east)):
            raise GuidanceError(f'waypoint {i} is not finite: ({north}, {east})')
        wps.append(Waypoint(north, east))
    if not wps:
        raise GuidanceError('the waypoint list is empty')
    for i in range(1, len(wps)):
        leg = math.hypot(wps[i].north_m - wps[i - 1].north_m, wps[i].east_m - wps[i - 1].east_m)
        if leg == 0.0:
            raise GuidanceError(f'waypoints {i - 1} and {i} are the same point')
        if leg < 2.0 * acceptance_radius_m:
            raise GuidanceError(
                f'leg {i - 1}->{i} is {leg:.2f} m, shorter than twice the acceptance radius '
                f'({2.0 * acceptance_radius_m:.2f} m)'
            )
    return tuple(wps)


@dataclass(frozen=True)
class GuidanceState:
    """Mission progress: active waypoint, leg start, and the ILOS/ALOS integrator states."""

    waypoints: tuple[Waypoint, ...]
    active_index: int
    leg_start: Waypoint
    mission_state: int
    ilos_integral_m: float = 0.0
    alos_crab_rad: float = 0.0
    last_yaw_ref_rad: float = 0.0
    completed_at_s: float | None = None


@dataclass(frozen=True)
class GuidanceOutput:
    """Heading reference and progress of one guidance step."""

    yaw_ref_rad: float
    yaw_rate_ref_rad_s: float
    cross_track_m: float  # positive to starboard of the leg
    distance_m: float  # to the active waypoint (0 when completed)
    active_index: int  # equals len(waypoints) when the mission is done
    mission_state: int


def start_mission(
    waypoints: tuple[Waypoint, ...], north_m: float, east_m: float, yaw_rad: float
) -> GuidanceState:
    """A new mission from the vehicle's position (start of the first leg)."""
    if not (math.isfinite(north_m) and math.isfinite(east_m) and math.isfinite(yaw_rad)):
        raise GuidanceError('vehicle position or heading is not finite')
    if not waypoints:
        raise GuidanceError('the waypoint list is empty')
    return GuidanceState(
        waypoints=waypoints,
        active_index=0,
        leg_start=Waypoint(north_m, east_m),
        mission_state=STATE_ACTIVE,
        last_yaw_ref_rad=yaw_rad,
    )


def leg_errors(
    start: Waypoint, end: Waypoint, north_m: float, east_m: float
) -> tuple[float, float, float, float]:
    """(path angle pi_h, along-track x_e, cross-track y_e, leg length) of a position on a leg."""
    dn, de = end.north_m - start.north_m, end.east_m - start.east_m
    pi_h = math.atan2(de, dn)
    c, s = math.cos(pi_h), math.sin(pi_h)
    rn, re = north_m - start.north_m, east_m - start.east_m
    return pi_h, rn * c + re * s, -rn * s + re * c, math.hypot(dn, de)


def guidance_step(
    params: GuidanceParams, state: GuidanceState, north_m: float, east_m: float, t_s: float,
    dt_s: float, north_rate_m_s: float = 0.0, east_rate_m_s: float = 0.0,
) -> tuple[GuidanceState, GuidanceOutput]:
    """One guidance step: switch waypoints if due, then compute the heading reference.

    The reference yaw rate is the time derivative of the law at the vehicle's ground velocity
    (north_rate_m_s, east_rate_m_s); the integrator states of ILOS/ALOS are held in it.

    Raises:
        GuidanceError: the position or velocity is not finite (the caller keeps its last
            reference).
    """
    values = (north_m, east_m, north_rate_m_s, east_rate_m_s)
    if not all(map(math.isfinite, values)):
        raise GuidanceError('vehicle position or velocity is not finite')
    wps = state.waypoints
    index = state.active_index
    leg_start = state.leg_start
    y_int = state.ilos_integral_m
    crab = state.alos_crab_rad
    completed_at = state.completed_at_s
    mission_state = state.mission_state
    radius = params.acceptance_radius_m
    # waypoint switching (possibly several in one step if the vehicle sits inside circles)
    while mission_state == STATE_ACTIVE:
        target = wps[index]
        distance = math.hypot(target.north_m - north_m, target.east_m - east_m)
        switch = distance <= radius
        if not switch and params.law != 'pursuit':
            _, x_e, _, leg_len = leg_errors(leg_start, target, north_m, east_m)
            switch = leg_len - x_e < radius
        if not switch:
            break
        leg_start = target
        index += 1
        y_int = 0.0
        if index >= len(wps):
            mission_state = STATE_COMPLETED
            completed_at = t_s
    if mission_state != STATE_ACTIVE:
        last = wps[-1]
        prev = wps[-2] if len(wps) > 1 else state.leg_start
        _, _, y_e, _ = leg_errors(prev, last, north_m, east_m)
        out_state = GuidanceState(
            waypoints=wps, active_index=len(wps), leg_start=leg_start, mission_state=mission_state,
            ilos_integral_m=0.0, alos_crab_rad=crab, last_yaw_ref_rad=state.last_yaw_ref_rad,
            completed_at_s=completed_at,
        )
        return out_state, GuidanceOutput(
            yaw_ref_rad=state.last_yaw_ref_rad, yaw_rate_ref_rad_s=0.0, cross_track_m=y_e,
            distance_m=0.0, active_index=len(wps), mission_state=mission_state,
        )
    target = wps[index]
    pi_h, _, y_e, _ = leg_errors(leg_start, target, north_m, east_m)
    distance = math.hypot(target.north_m - north_m, target.east_m - east_m)
    delta = params.lookahead_m
    # cross-track rate along the leg
    y_e_dot = -north_rate_m_s * math.sin(pi_h) + east_rate_m_s * math.cos(pi_h)
    if params.law == 'pursuit':
        dn, de = target.north_m - north_m, target.east_m - east_m
        yaw_ref = math.atan2(de, dn)
        yaw_rate_ref = (de * north_rate_m_s - dn * east_rate_m_s) / max(dn * dn + de * de, 1e-9)
    elif params.law == 'lookahead':
        yaw_ref = pi_h - math.atan(y_e / delta)
        yaw_rate_ref = -delta * y_e_dot / (delta * delta + y_e * y_e)
    elif params.law == 'ilos':
        kappa = params.ilos_kappa
        yaw_ref = pi_h - math.atan((y_e + kappa * y_int) / delta)
        yaw_rate_ref = -delta * y_e_dot / (delta * delta + (y_e + kappa * y_int) ** 2)
        y_int += dt_s * delta * y_e / (delta * delta + (y_e + kappa * y_int) ** 2)
        bound = params.ilos_max_integral_m
        y_int = min(max(y_int, -bound), bound)
    else:  # alos
        yaw_ref = pi_h - crab - math.atan(y_e / delta)
        yaw_rate_ref = -delta * y_e_dot / (delta * delta + y_e * y_e)
        crab += dt_s * params.alos_gamma * delta * y_e / math.sqrt(delta * delta + y_e * y_e)
        bound = params.alos_max_crab_rad
        crab = min(max(crab, -bound), bound)
    yaw_ref = ssa(yaw_ref)
    out_state = GuidanceState(
        waypoints=wps, active_index=index, leg_start=leg_start, mission_state=STATE_ACTIVE,
        ilos_integral_m=y_int, alos_crab_rad=crab, last_yaw_ref_rad=yaw_ref,
        completed_at_s=completed_at,
    )
    return out_state, GuidanceOutput(
        yaw_ref_rad=yaw_ref, yaw_rate_ref_rad_s=yaw_rate_ref, cross_track_m=y_e,
        distance_m=distance,
        active_index=index, mission_state=STATE_ACTIVE,
    )

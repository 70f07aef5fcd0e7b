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
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.core.angles import ssa
from robosalmon_ros.core.errors import (
    GuidanceError,
    ParameterError,
    require_non_negative,
    require_positive,
)
from robosalmon_ros.core.jit import jit

Array = NDArray[np.float64]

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


# the farthest a waypoint may lie from the vehicle when its path arrives (a file's: from the
# initial position): a path to (1e308, 1e308) was swum at until the run's time-out
MAX_WAYPOINT_RANGE_M = 10_000.0


def validate_waypoints(
    points: Sequence[Sequence[float] | Waypoint], acceptance_radius_m: float,
    origin_ned_m: tuple[float, float] | None = None,
) -> tuple[Waypoint, ...]:
    """Check a waypoint list and return it as Waypoints; with ``origin_ned_m`` (the vehicle's
    north and east), each waypoint within MAX_WAYPOINT_RANGE_M of it.

    Raises:
        GuidanceError: empty list, a non-finite coordinate, a waypoint out of range, two
            consecutive identical waypoints, or a leg shorter than twice the acceptance radius
            (the switch would skip it).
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
        if origin_ned_m is not None:
            range_m = math.hypot(north - origin_ned_m[0], east - origin_ned_m[1])
            if not range_m <= MAX_WAYPOINT_RANGE_M:
                raise GuidanceError(
                    f'waypoint {i} ({north:.6g}, {east:.6g}) is {range_m:.3g} m from the vehicle '
                    f'at ({origin_ned_m[0]:.1f}, {origin_ned_m[1]:.1f}): more than '
                    f'{MAX_WAYPOINT_RANGE_M:.0f} m')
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


# ---- the compiled step -------------------------------------------------------------------------
# Scalar code over float64 vectors, compiled with the plant (core/loop.py runs it in the closed
# loop); guidance_step packs the dataclasses into them, so the simulator and the los_guidance
# node run one implementation.
LAW_PURSUIT, LAW_LOOKAHEAD, LAW_ILOS, LAW_ALOS = range(4)  # LAWS in order
# the parameter vector
(G_LAW, G_RADIUS, G_LOOKAHEAD, G_ILOS_KAPPA, G_ALOS_GAMMA, G_ALOS_MAX_CRAB,
 G_ILOS_MAX_INTEGRAL) = range(7)
N_PARAMS = 7
# the state vector (GS_COMPLETED_AT: NaN until the mission completes)
(GS_INDEX, GS_LEG_NORTH, GS_LEG_EAST, GS_MISSION, GS_ILOS_INTEGRAL, GS_ALOS_CRAB,
 GS_LAST_YAW_REF, GS_COMPLETED_AT) = range(8)
N_STATE = 8
# the output vector
GO_YAW_REF, GO_YAW_RATE_REF, GO_CROSS_TRACK, GO_DISTANCE, GO_INDEX, GO_MISSION = range(6)
N_OUTPUT = 6
# what guidance_kernel returns
GUIDANCE_OK, GUIDANCE_NOT_FINITE = range(2)


@jit
def _leg_errors(start_n: float, start_e: float, end_n: float, end_e: float, north_m: float,
                east_m: float) -> tuple[float, float, float, float]:
    dn, de = end_n - start_n, end_e - start_e
    pi_h = math.atan2(de, dn)
    c, s = math.cos(pi_h), math.sin(pi_h)
    rn, re = north_m - start_n, east_m - start_e
    return pi_h, rn * c + re * s, -rn * s + re * c, math.hypot(dn, de)


def leg_errors(
    start: Waypoint, end: Waypoint, north_m: float, east_m: float
) -> tuple[float, float, float, float]:
    """(path angle pi_h, along-track x_e, cross-track y_e, leg length) of a position on a leg."""
    return _leg_errors(start.north_m, start.east_m, end.north_m, end.east_m, north_m, east_m)


@jit
def guidance_kernel(gp: Array, wps: Array, gs: Array, north_m: float, east_m: float, t_s: float,
                    dt_s: float, north_rate_m_s: float, east_rate_m_s: float,
                    out: Array) -> int:
    """One guidance step on the vectors above (``wps``: waypoints, one (north, east) row
    each): updates ``gs`` in place and fills ``out``. Returns GUIDANCE_OK, or
    GUIDANCE_NOT_FINITE with ``gs`` untouched."""
    if not (math.isfinite(north_m) and math.isfinite(east_m) and math.isfinite(north_rate_m_s)
            and math.isfinite(east_rate_m_s)):
        return GUIDANCE_NOT_FINITE
    n_wp = wps.shape[0]
    law = int(gp[G_LAW])
    index = int(gs[GS_INDEX])
    first_leg_n, first_leg_e = gs[GS_LEG_NORTH], gs[GS_LEG_EAST]
    leg_n, leg_e = first_leg_n, first_leg_e
    y_int = gs[GS_ILOS_INTEGRAL]
    crab = gs[GS_ALOS_CRAB]
    mission_state = int(gs[GS_MISSION])
    radius = gp[G_RADIUS]
    # waypoint switching (possibly several in one step if the vehicle sits inside circles)
    while mission_state == STATE_ACTIVE:
        target_n, target_e = wps[index, 0], wps[index, 1]
        distance = math.hypot(target_n - north_m, target_e - east_m)
        switch = distance <= radius
        if not switch and law != LAW_PURSUIT:
            _, x_e, _, leg_len = _leg_errors(leg_n, leg_e, target_n, target_e, north_m, east_m)
            switch = leg_len - x_e < radius
        if not switch:
            break
        leg_n, leg_e = target_n, target_e
        index += 1
        y_int = 0.0
        if index >= n_wp:
            mission_state = STATE_COMPLETED
            gs[GS_COMPLETED_AT] = t_s
    gs[GS_LEG_NORTH], gs[GS_LEG_EAST] = leg_n, leg_e
    gs[GS_MISSION] = mission_state
    if mission_state != STATE_ACTIVE:
        prev_n, prev_e = first_leg_n, first_leg_e
        if n_wp > 1:
            prev_n, prev_e = wps[n_wp - 2, 0], wps[n_wp - 2, 1]
        _, _, y_e, _ = _leg_errors(prev_n, prev_e, wps[n_wp - 1, 0], wps[n_wp - 1, 1], north_m,
                                   east_m)
        gs[GS_INDEX] = n_wp
        gs[GS_ILOS_INTEGRAL] = 0.0
        gs[GS_ALOS_CRAB] = crab
        out[GO_YAW_REF] = gs[GS_LAST_YAW_REF]
        out[GO_YAW_RATE_REF] = 0.0
        out[GO_CROSS_TRACK] = y_e
        out[GO_DISTANCE] = 0.0
        out[GO_INDEX] = n_wp
        out[GO_MISSION] = mission_state
        return GUIDANCE_OK
    target_n, target_e = wps[index, 0], wps[index, 1]
    pi_h, _, y_e, _ = _leg_errors(leg_n, leg_e, target_n, target_e, north_m, east_m)
    distance = math.hypot(target_n - north_m, target_e - east_m)
    delta = gp[G_LOOKAHEAD]
    # cross-track rate along the leg
    y_e_dot = -north_rate_m_s * math.sin(pi_h) + east_rate_m_s * math.cos(pi_h)
    if law == LAW_PURSUIT:
        dn, de = target_n - north_m, target_e - east_m
        yaw_ref = math.atan2(de, dn)
        yaw_rate_ref = (de * north_rate_m_s - dn * east_rate_m_s) / max(dn * dn + de * de, 1e-9)
    elif law == LAW_LOOKAHEAD:
        yaw_ref = pi_h - math.atan(y_e / delta)
        yaw_rate_ref = -delta * y_e_dot / (delta * delta + y_e * y_e)
    elif law == LAW_ILOS:
        kappa = gp[G_ILOS_KAPPA]
        yaw_ref = pi_h - math.atan((y_e + kappa * y_int) / delta)
        yaw_rate_ref = -delta * y_e_dot / (delta * delta + (y_e + kappa * y_int) ** 2)
        y_int += dt_s * delta * y_e / (delta * delta + (y_e + kappa * y_int) ** 2)
        bound = gp[G_ILOS_MAX_INTEGRAL]
        y_int = min(max(y_int, -bound), bound)
    else:  # alos
        yaw_ref = pi_h - crab - math.atan(y_e / delta)
        yaw_rate_ref = -delta * y_e_dot / (delta * delta + y_e * y_e)
        crab += dt_s * gp[G_ALOS_GAMMA] * delta * y_e / math.sqrt(delta * delta + y_e * y_e)
        bound = gp[G_ALOS_MAX_CRAB]
        crab = min(max(crab, -bound), bound)
    yaw_ref = ssa(yaw_ref)
    gs[GS_INDEX] = index
    gs[GS_ILOS_INTEGRAL] = y_int
    gs[GS_ALOS_CRAB] = crab
    gs[GS_LAST_YAW_REF] = yaw_ref
    out[GO_YAW_REF] = yaw_ref
    out[GO_YAW_RATE_REF] = yaw_rate_ref
    out[GO_CROSS_TRACK] = y_e
    out[GO_DISTANCE] = distance
    out[GO_INDEX] = index
    out[GO_MISSION] = STATE_ACTIVE
    return GUIDANCE_OK


@lru_cache(maxsize=64)
def _params_tuple(params: GuidanceParams) -> tuple[float, ...]:
    values = [0.0] * N_PARAMS
    values[G_LAW] = LAWS.index(params.law)
    values[G_RADIUS] = params.acceptance_radius_m
    values[G_LOOKAHEAD] = params.lookahead_m
    values[G_ILOS_KAPPA] = params.ilos_kappa
    values[G_ALOS_GAMMA] = params.alos_gamma
    values[G_ALOS_MAX_CRAB] = params.alos_max_crab_rad
    values[G_ILOS_MAX_INTEGRAL] = params.ilos_max_integral_m
    return tuple(float(v) for v in values)


def params_vector(params: GuidanceParams) -> Array:
    """The parameter vector of guidance_kernel."""
    return np.array(_params_tuple(params))


@lru_cache(maxsize=64)
def waypoint_array(waypoints: tuple[Waypoint, ...]) -> Array:
    """The waypoint rows of guidance_kernel, (north, east) in metres each; one array for each
    tuple of waypoints, which the kernel only reads."""
    return np.array([(w.north_m, w.east_m) for w in waypoints], dtype=np.float64).reshape(-1, 2)


def state_vector(state: GuidanceState) -> Array:
    """The state vector of guidance_kernel."""
    gs = np.empty(N_STATE)
    gs[GS_INDEX] = state.active_index
    gs[GS_LEG_NORTH], gs[GS_LEG_EAST] = state.leg_start.north_m, state.leg_start.east_m
    gs[GS_MISSION] = state.mission_state
    gs[GS_ILOS_INTEGRAL] = state.ilos_integral_m
    gs[GS_ALOS_CRAB] = state.alos_crab_rad
    gs[GS_LAST_YAW_REF] = state.last_yaw_ref_rad
    gs[GS_COMPLETED_AT] = math.nan if state.completed_at_s is None else state.completed_at_s
    return gs


def state_from_vector(waypoints: tuple[Waypoint, ...], gs: Array) -> GuidanceState:
    """The GuidanceState a state vector holds."""
    completed = float(gs[GS_COMPLETED_AT])
    return GuidanceState(
        waypoints=waypoints, active_index=int(gs[GS_INDEX]),
        leg_start=Waypoint(float(gs[GS_LEG_NORTH]), float(gs[GS_LEG_EAST])),
        mission_state=int(gs[GS_MISSION]), ilos_integral_m=float(gs[GS_ILOS_INTEGRAL]),
        alos_crab_rad=float(gs[GS_ALOS_CRAB]), last_yaw_ref_rad=float(gs[GS_LAST_YAW_REF]),
        completed_at_s=None if math.isnan(completed) else completed,
    )


GUIDANCE_NOT_FINITE_MESSAGE = 'vehicle position or velocity is not finite'


def guidance_step(
    params: GuidanceParams, state: GuidanceState, north_m: float, east_m: float, t_s: float,
    dt_s: float, north_rate_m_s: float = 0.0, east_rate_m_s: float = 0.0,
) -> tuple[GuidanceState, GuidanceOutput]:
    """One guidance step: switch waypoints if due, then compute the heading reference
    (guidance_kernel on the dataclasses).

    The reference yaw rate is the time derivative of the law at the vehicle's ground velocity
    (north_rate_m_s, east_rate_m_s); the integrator states of ILOS/ALOS are held in it.

    Raises:
        GuidanceError: the position or velocity is not finite (the caller keeps its last
            reference).
    """
    gs = state_vector(state)
    out = np.empty(N_OUTPUT)
    code = guidance_kernel(params_vector(params), waypoint_array(state.waypoints), gs,
                           float(north_m), float(east_m), float(t_s), float(dt_s),
                           float(north_rate_m_s), float(east_rate_m_s), out)
    if code != GUIDANCE_OK:
        raise GuidanceError(GUIDANCE_NOT_FINITE_MESSAGE)
    return state_from_vector(state.waypoints, gs), GuidanceOutput(
        yaw_ref_rad=float(out[GO_YAW_REF]), yaw_rate_ref_rad_s=float(out[GO_YAW_RATE_REF]),
        cross_track_m=float(out[GO_CROSS_TRACK]), distance_m=float(out[GO_DISTANCE]),
        active_index=int(out[GO_INDEX]), mission_state=int(out[GO_MISSION]),
    )

"""Scenario and mission files (architecture.md §7): the parsed form and its cross-key checks.

The keys, their types and ranges are checked before this module sees a document
(``robosalmon_ros.interface.parameters.resolve_scenario``): :func:`parse_scenario` takes the
resolved document (every key present, each value in its canonical type), checks what depends
on several keys at once and builds the frozen :class:`Scenario`. An invalid combination raises
:class:`ScenarioError` naming the key.
"""

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from robosalmon_ros.core.control import (
    ControllerConfig,
    IsmcGains,
    PidGains,
    SmcGains,
    design_smc,
)
from robosalmon_ros.core.current import (
    CurrentParams,
    current_params_from_config,
)
from robosalmon_ros.core.errors import (
    GuidanceError,
    ParameterError,
    RoboSalmonError,
    ScenarioError,
)
from robosalmon_ros.core.guidance import GuidanceParams, Waypoint, validate_waypoints
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.plant import check_servo_step, substeps
from robosalmon_ros.core.servo import ServoParams

# The runner logs every tick (31 columns of 8 bytes): a run of more ticks would not fit in memory.
MAX_TICKS = 5_000_000


@dataclass(frozen=True)
class IdentifiedModel:
    """Linear steering model identified from the simulator at the cruise gait (model.md §4.2):
    x_dot = A x + b delta + e delta_dot, x = [v, r, psi] (m/s, rad/s, rad), delta the tail
    offset (rad); Nomoto K (1/s) and T (s) of its yaw mode (core/identify.py)."""

    nomoto_k: float  # 1/s
    nomoto_t: float  # s
    a_matrix: tuple[tuple[float, float, float], ...]  # x = [v, r, psi]
    b_vector: tuple[float, float, float]
    speed_m_s: float
    # the offset-rate input: (m/s, rad/s, rad) per rad of offset change
    e_vector: tuple[float, float, float] = (0.0, 0.0, 0.0)


def steering_model(steering: Mapping[str, Any], shipped: IdentifiedModel) -> IdentifiedModel:
    """The steering model of a scenario's ``controller.steering`` section (resolved: every key
    present): its own when it gives one, ``shipped`` when every key is null or empty.

    Raises:
        ScenarioError: some keys given and others not, or an array of the wrong length.
    """
    scalars = ('nomoto_k', 'nomoto_t_s', 'speed_m_s')
    arrays = {'a_matrix': 9, 'b_vector': 3, 'e_vector': 3}
    given = [key for key in scalars if steering[key] is not None]
    given += [key for key in arrays if len(steering[key])]
    if not given:
        return shipped
    missing = [key for key in (*scalars, *arrays) if key not in given]
    if missing:
        raise ScenarioError('controller.steering', f'give all of its keys or none; '
                            f'{", ".join(missing)} missing')
    for key, size in arrays.items():
        if len(steering[key]) != size:
            raise ScenarioError(f'controller.steering.{key}',
                                f'needs {size} numbers, got {len(steering[key])}')
    a = [float(v) for v in steering['a_matrix']]
    b = [float(v) for v in steering['b_vector']]
    e = [float(v) for v in steering['e_vector']]
    return IdentifiedModel(
        nomoto_k=float(steering['nomoto_k']), nomoto_t=float(steering['nomoto_t_s']),
        a_matrix=((a[0], a[1], a[2]), (a[3], a[4], a[5]), (a[6], a[7], a[8])),
        b_vector=(b[0], b[1], b[2]), speed_m_s=float(steering['speed_m_s']),
        e_vector=(e[0], e[1], e[2]),
    )


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario or mission (NED, SI, radians)."""

    duration_s: float
    dt_s: float
    tick_hz: float
    output_rate_hz: float
    frequency_hz: float
    amplitude_rad: float
    controller: ControllerConfig
    heading_steps: tuple[tuple[float, float], ...]  # (t_s, yaw_rad)
    offset_schedule: tuple[tuple[float, float], ...]  # (t_s, offset_rad)
    waypoints: tuple[Waypoint, ...]
    guidance: GuidanceParams
    current: CurrentParams
    servo: ServoParams
    vehicle: VehicleParams
    thrust_model: str
    initial_north_m: float
    initial_east_m: float
    initial_yaw_rad: float
    initial_u_m_s: float
    namespace: str
    record: bool
    resolved: Mapping[str, Any]  # the merged document, for provenance

    @property
    def tick_s(self) -> float:
        return 1.0 / self.tick_hz

    @property
    def substeps(self) -> int:
        return substeps(self.tick_s, self.dt_s)

    @property
    def output_every_ticks(self) -> int:
        return round(self.tick_hz / self.output_rate_hz)


@functools.lru_cache(maxsize=256)
def _smc_design(a_matrix: tuple[tuple[float, float, float], ...],
                b_vector: tuple[float, float, float], poles: tuple[float, float], eta: float,
                phi: float) -> SmcGains:
    """design_smc, once per design (the cases of a study share a few; it costs 0.3 ms)."""
    return design_smc(np.array(a_matrix, dtype=float), np.array(b_vector, dtype=float), poles,
                      eta, phi)


SERVO_GAIN_KEYS = {'kp': 'kp_v_rad', 'kd': 'kd_v_s_rad', 'ki': 'ki_v_rad_s'}


def servo_from_section(servo_doc: Mapping[str, Any]) -> ServoParams:
    """The servo a resolved ``servo:`` section describes: its profile, with the gains it gives
    (null: the profile's).

    Raises:
        ParameterError: an unknown profile or a gain the servo refuses.
    """
    return ServoParams(profile=servo_doc['profile'],
                       **{field: servo_doc[key] for key, field in SERVO_GAIN_KEYS.items()})


def vehicle_from_model(model_doc: Mapping[str, Any]) -> VehicleParams:
    """The vehicle a resolved ``model:`` section describes (every key present, in range).

    Raises:
        ParameterError: a value the vehicle refuses.
    """
    return VehicleParams(
        eta_t=model_doc['eta_t'], k_d=model_doc['k_d'],
        inertial_recoil=model_doc['inertial_recoil'],
        tendon_bias_rad=math.radians(model_doc['tendon_bias_deg']),
        buoyancy_ratio=model_doc['buoyancy_ratio'],
        cross_flow_cd_factor=model_doc['cross_flow_cd_factor'],
    )


def parse_scenario(doc: Mapping[str, Any], identified: IdentifiedModel) -> Scenario:
    """Check a resolved scenario document across keys and build the :class:`Scenario`.

    Args:
        doc: the resolved document (nested as in the file; every key present and in range).
        identified: the linear steering model the SMC and ISMC designs use, unless the
            scenario gives its own (``controller.steering``).

    Raises:
        ScenarioError: naming the offending key.
    """
    duration = doc['duration_s']
    dt = doc['dt_s']
    tick_hz = doc['tick_hz']
    out_hz = doc['output_rate_hz']
    try:
        substeps(1.0 / tick_hz, dt)
    except ParameterError as exc:
        raise ScenarioError('dt_s', str(exc)) from None
    every = tick_hz / out_hz
    if out_hz > tick_hz or abs(every - round(every)) > 1e-9:
        raise ScenarioError('output_rate_hz', f'{out_hz} Hz must divide tick_hz ({tick_hz} Hz)')
    if duration * tick_hz > MAX_TICKS:
        raise ScenarioError('duration_s', f'{duration:g} s at {tick_hz:g} Hz is more than '
                            f'{MAX_TICKS} ticks: shorten the run or lower tick_hz')
    gait = doc['gait']
    frequency = gait['frequency_hz']
    amplitude = math.radians(gait['amplitude_deg'])
    ctrl = doc['controller']
    identified = steering_model(ctrl['steering'], identified)
    try:
        pid = PidGains(**ctrl['pid'])
    except ParameterError as exc:
        raise ScenarioError('controller.pid', str(exc)) from None
    smc_doc = ctrl['smc']
    try:
        p1, p2 = (float(pole) for pole in smc_doc['poles'])
        smc = _smc_design(identified.a_matrix, identified.b_vector, (p1, p2),
                          float(smc_doc['eta']), float(smc_doc['phi']))
    except ParameterError as exc:
        raise ScenarioError('controller.smc', str(exc)) from None
    except (TypeError, ValueError) as exc:  # (resolve_scenario's checks prevent these)
        raise ScenarioError('controller.smc', f'needs two poles, eta and phi, all numbers: {exc}'
                            ) from None
    ismc_doc = ctrl['ismc']
    try:
        ismc = IsmcGains(
            nomoto_k=identified.nomoto_k, nomoto_t=identified.nomoto_t, lam=ismc_doc['lambda'],
            k_d=ismc_doc['k_d'], k_sigma=ismc_doc['k_sigma'], phi_b=ismc_doc['phi_b'],
        )
        # the tail-beat generator also keeps |offset| <= 45 deg - amplitude
        max_offset = math.radians(ctrl['max_offset_deg'])
        controller = ControllerConfig(
            controller=ctrl['type'], pid=pid, smc=smc, ismc=ismc, max_offset_rad=max_offset,
            filter_tau_s=ctrl['filter_tau_s'], transfer_tau_s=ctrl['transfer_tau_s'],
        )
    except ParameterError as exc:
        raise ScenarioError('controller', str(exc)) from None
    steps = tuple((s['t_s'], math.radians(s['yaw_deg'])) for s in doc['heading_steps'])
    offsets = tuple((s['t_s'], math.radians(s['offset_deg'])) for s in doc['offset_schedule'])
    for name, schedule in (('heading_steps', steps), ('offset_schedule', offsets)):
        times = [t for t, _ in schedule]
        if any(t < 0.0 for t in times) or times != sorted(times):
            raise ScenarioError(name, 'times must be >= 0 and increasing')
    try:
        guidance = GuidanceParams(
            law=doc['guidance']['law'],
            acceptance_radius_m=doc['guidance']['acceptance_radius_m'],
            lookahead_m=doc['guidance']['lookahead_m'],
            ilos_kappa=doc['guidance']['ilos_kappa'],
            alos_gamma=doc['guidance']['alos_gamma'],
        )
    except ParameterError as exc:
        raise ScenarioError('guidance', str(exc)) from None
    waypoints: tuple[Waypoint, ...] = ()
    if doc['waypoints']:
        try:
            waypoints = validate_waypoints(
                [(w['north_m'], w['east_m']) for w in doc['waypoints']],
                guidance.acceptance_radius_m,
                (doc['initial']['north_m'], doc['initial']['east_m']),
            )
        except GuidanceError as exc:
            raise ScenarioError('waypoints', str(exc)) from None
    if waypoints and steps:
        raise ScenarioError('heading_steps', 'cannot be combined with waypoints')
    if (waypoints or steps) and ctrl['type'] == 'none':
        raise ScenarioError('controller.type', 'none cannot follow waypoints or heading steps')
    if offsets and ctrl['type'] != 'none':
        raise ScenarioError('offset_schedule', 'needs controller.type: none')
    try:
        current = current_params_from_config(doc['current'])
    except ParameterError as exc:
        raise ScenarioError('current', str(exc)) from None
    model_doc = doc['model']
    try:
        servo = servo_from_section(doc['servo'])
        vehicle = vehicle_from_model(model_doc)
    except ParameterError as exc:
        raise ScenarioError('model', str(exc)) from None
    try:
        check_servo_step(servo, dt)
    except RoboSalmonError as exc:
        raise ScenarioError('servo.profile', str(exc)) from None
    init = doc['initial']
    namespace = doc['namespace']
    return Scenario(
        duration_s=duration, dt_s=dt, tick_hz=tick_hz, output_rate_hz=out_hz,
        frequency_hz=frequency, amplitude_rad=amplitude, controller=controller,
        heading_steps=steps, offset_schedule=offsets, waypoints=waypoints, guidance=guidance,
        current=current, servo=servo, vehicle=vehicle, thrust_model=model_doc['thrust'],
        initial_north_m=init['north_m'], initial_east_m=init['east_m'],
        initial_yaw_rad=math.radians(init['yaw_deg']), initial_u_m_s=init['u_m_s'],
        namespace=namespace, record=doc['record'], resolved=doc,
    )


# the folders a run of several fish writes beside the vehicles' (the bag, the ROS logs)
WORLD_FOLDERS = ('bag', 'log')


@dataclass(frozen=True)
class World:
    """Several vehicles in one world (a mission file's ``vehicles:``): one time (tick_hz, dt_s,
    duration_s) and one current for all, each vehicle its own merged scenario. The vehicles do
    not touch: each swims as its own scenario would alone."""

    vehicles: tuple[Scenario, ...]

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ScenarioError('vehicles', 'name at least one vehicle')
        names = [vehicle_name(v.namespace) for v in self.vehicles]
        for i, name in enumerate(names):
            if not name:
                raise ScenarioError(f'vehicles[{i}].namespace',
                                    'each vehicle needs a namespace of its own, not /')
            if name in WORLD_FOLDERS:
                raise ScenarioError(f'vehicles[{i}].namespace', f'{self.vehicles[i].namespace} '
                                    f"would write into the world's own {name}/ folder: name "
                                    'the vehicle otherwise')
            if name in names[:i]:
                raise ScenarioError(f'vehicles[{i}].namespace', f'{self.vehicles[i].namespace} '
                                    f'gives the output folder {name!r} of vehicle '
                                    f'{names.index(name)} again')

    @property
    def names(self) -> tuple[str, ...]:
        """Each vehicle's output folder name (:func:`vehicle_name`)."""
        return tuple(vehicle_name(v.namespace) for v in self.vehicles)

    @property
    def first(self) -> Scenario:
        """The world's time and current are any vehicle's: the first's."""
        return self.vehicles[0]


def vehicle_name(namespace: str) -> str:
    """A vehicle's output folder: its namespace without the leading '/', '/' written as '_'
    (``/fleet/fish1`` -> ``fleet_fish1``)."""
    return namespace.strip('/').replace('/', '_')

"""Scenario and mission files (architecture.md §7): schema, validation and the parsed form.

:func:`parse_scenario` takes the YAML document as plain data, merges it over the defaults
(config/defaults.yaml) and returns a frozen :class:`Scenario`. Any unknown key, wrong type or
invalid value raises :class:`ScenarioError` naming the dotted key.
"""

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from robosalmon_ros.core.control import (
    ControllerConfig,
    IsmcGains,
    PidGains,
    design_smc,
)
from robosalmon_ros.core.current import (
    CURRENT_MODELS,
    CurrentParams,
    current_params_from_config,
)
from robosalmon_ros.core.errors import (
    GuidanceError,
    ParameterError,
    RoboSalmonError,
    ScenarioError,
)
from robosalmon_ros.core.guidance import LAWS, GuidanceParams, Waypoint, validate_waypoints
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.plant import THRUST_MODELS, check_servo_step, substeps
from robosalmon_ros.core.servo import SERVO_PROFILES, ServoParams

Validator = Callable[[str, Any], Any]


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(key, f'expected a number, got {value!r}')
    result = float(value)
    if not math.isfinite(result):
        raise ScenarioError(key, f'must be finite, got {value!r}')
    return result


def _optional_number(key: str, value: Any) -> float | None:
    return None if value is None else _number(key, value)


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(key, f'expected an integer, got {value!r}')
    return int(value)


def _boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(key, f'expected true or false, got {value!r}')
    return value


def _string(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ScenarioError(key, f'expected a string, got {value!r}')
    return value


def _choice(*options: str) -> Validator:
    def check(key: str, value: Any) -> str:
        text = _string(key, value)
        if text not in options:
            raise ScenarioError(key, f'{text!r} is not one of {", ".join(options)}')
        return text

    return check


def _records(*fields: str) -> Validator:
    def check(key: str, value: Any) -> list[dict[str, float]]:
        if not isinstance(value, list):
            raise ScenarioError(key, f'expected a list of {{{", ".join(fields)}}}, got {value!r}')
        out = []
        for i, item in enumerate(value):
            item_key = f'{key}[{i}]'
            if not isinstance(item, Mapping):
                raise ScenarioError(item_key, f'expected a mapping with {", ".join(fields)}')
            for name in item:
                if name not in fields:
                    raise ScenarioError(f'{item_key}.{name}', 'unknown key')
            missing = [f for f in fields if f not in item]
            if missing:
                raise ScenarioError(item_key, f'missing {", ".join(missing)}')
            out.append({f: _number(f'{item_key}.{f}', item[f]) for f in fields})
        return out

    return check


def _poles(key: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(key, f'expected two negative numbers, got {value!r}')
    a, b = (_number(f'{key}[{i}]', v) for i, v in enumerate(value))
    if a >= 0.0 or b >= 0.0:
        raise ScenarioError(key, f'poles must be negative, got {value!r}')
    return a, b


SCHEMA: dict[str, Any] = {
    'duration_s': _number,
    'dt_s': _number,
    'tick_hz': _number,
    'output_rate_hz': _number,
    'gait': {'frequency_hz': _number, 'amplitude_deg': _number},
    'controller': {
        'type': _choice('pid', 'smc', 'ismc', 'none'),
        'max_offset_deg': _number,
        'filter_tau_s': _number,
        'transfer_tau_s': _number,
        'pid': {'kp': _number, 'ki': _number, 'kd': _number},
        'smc': {'poles': _poles, 'eta': _number, 'phi': _number},
        'ismc': {'lambda': _number, 'k_d': _number, 'k_sigma': _number, 'phi_b': _number},
    },
    'heading_steps': _records('t_s', 'yaw_deg'),
    'offset_schedule': _records('t_s', 'offset_deg'),
    'waypoints': _records('north_m', 'east_m'),
    'guidance': {
        'law': _choice(*LAWS),
        'acceptance_radius_m': _number,
        'lookahead_m': _number,
        'ilos_kappa': _number,
        'alos_gamma': _number,
    },
    'current': {
        'model': _choice(*CURRENT_MODELS),
        'speed_m_s': _number,
        'direction_deg': _number,
        'vertical_deg': _number,
        'mu': _number,
        'sigma': _number,
        'direction_mu': _number,
        'direction_sigma_deg': _number,
        'speed_min_m_s': _number,
        'speed_max_m_s': _optional_number,
        'seed': _integer,
    },
    'servo': {'profile': _choice(*SERVO_PROFILES)},
    'model': {
        'eta_t': _number,
        'k_d': _number,
        'thrust': _choice(*THRUST_MODELS),
        'inertial_recoil': _boolean,
        'tendon_bias_deg': _number,
        'buoyancy_ratio': _number,
    },
    'initial': {'north_m': _number, 'east_m': _number, 'yaw_deg': _number, 'u_m_s': _number},
    'namespace': _string,
    'record': _boolean,
}


def _merge(schema: Mapping[str, Any], defaults: Any, data: Any, prefix: str) -> dict[str, Any]:
    """Validate ``data`` against ``schema`` and merge it over ``defaults`` (mappings recurse)."""
    if not isinstance(data, Mapping):
        raise ScenarioError(prefix.rstrip('.'), f'expected a mapping, got {data!r}')
    if not isinstance(defaults, Mapping):
        raise ScenarioError(prefix.rstrip('.'), 'the defaults file lacks this section')
    for key in data:
        if not isinstance(key, str) or key not in schema:
            raise ScenarioError(f'{prefix}{key}', 'unknown key')
    merged: dict[str, Any] = {}
    for key, rule in schema.items():
        full = f'{prefix}{key}'
        if key not in defaults:
            raise ScenarioError(full, 'missing from the defaults file')
        if isinstance(rule, dict):
            merged[key] = _merge(rule, defaults[key], data.get(key, {}), f'{full}.')
        else:
            value = data[key] if key in data else defaults[key]
            merged[key] = rule(full, value)
    return merged


@dataclass(frozen=True)
class IdentifiedModel:
    """Linear steering model identified from the simulator at the cruise gait (model.md §4.2)."""

    nomoto_k: float  # 1/s
    nomoto_t: float  # s
    a_matrix: tuple[tuple[float, float, float], ...]  # x = [v, r, psi]
    b_vector: tuple[float, float, float]
    speed_m_s: float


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


def _positive(doc: Mapping[str, Any], key: str) -> float:
    value = float(doc[key])
    if value <= 0.0:
        raise ScenarioError(key, f'must be > 0, got {value}')
    return value


def parse_scenario(
    data: Any, defaults: Mapping[str, Any], identified: IdentifiedModel
) -> Scenario:
    """Validate a scenario document and build the :class:`Scenario`.

    Args:
        data: the YAML document (a mapping; None is treated as empty).
        defaults: config/defaults.yaml.
        identified: the linear steering model the SMC and ISMC designs use.

    Raises:
        ScenarioError: naming the offending key.
    """
    doc = _merge(SCHEMA, defaults, {} if data is None else data, '')
    duration = _positive(doc, 'duration_s')
    dt = _positive(doc, 'dt_s')
    tick_hz = _positive(doc, 'tick_hz')
    out_hz = _positive(doc, 'output_rate_hz')
    try:
        substeps(1.0 / tick_hz, dt)
    except ParameterError as exc:
        raise ScenarioError('dt_s', str(exc)) from None
    every = tick_hz / out_hz
    if out_hz > tick_hz or abs(every - round(every)) > 1e-9:
        raise ScenarioError('output_rate_hz', f'{out_hz} Hz must divide tick_hz ({tick_hz} Hz)')
    gait = doc['gait']
    frequency = gait['frequency_hz']
    amplitude = math.radians(gait['amplitude_deg'])
    if not 0.0 <= frequency <= 2.0:
        raise ScenarioError('gait.frequency_hz', f'must lie in [0, 2] Hz, got {frequency}')
    if not 0.0 <= gait['amplitude_deg'] <= 30.0:
        raise ScenarioError('gait.amplitude_deg', 'must lie in [0, 30] deg')
    ctrl = doc['controller']
    try:
        pid = PidGains(**ctrl['pid'])
    except ParameterError as exc:
        raise ScenarioError('controller.pid', str(exc)) from None
    smc_doc = ctrl['smc']
    a = np.array(identified.a_matrix, dtype=float)
    b = np.array(identified.b_vector, dtype=float)
    try:
        smc = design_smc(a, b, smc_doc['poles'], smc_doc['eta'], smc_doc['phi'])
    except ParameterError as exc:
        raise ScenarioError('controller.smc', str(exc)) from None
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
        servo = ServoParams(profile=doc['servo']['profile'])
        vehicle = VehicleParams(
            eta_t=model_doc['eta_t'], k_d=model_doc['k_d'],
            inertial_recoil=model_doc['inertial_recoil'],
            tendon_bias_rad=math.radians(model_doc['tendon_bias_deg']),
            buoyancy_ratio=model_doc['buoyancy_ratio'],
        )
    except ParameterError as exc:
        raise ScenarioError('model', str(exc)) from None
    try:
        check_servo_step(servo, dt)
    except RoboSalmonError as exc:
        raise ScenarioError('servo.profile', str(exc)) from None
    init = doc['initial']
    namespace = doc['namespace']
    if not namespace.startswith('/'):
        raise ScenarioError('namespace', f'must start with "/", got {namespace!r}')
    return Scenario(
        duration_s=duration, dt_s=dt, tick_hz=tick_hz, output_rate_hz=out_hz,
        frequency_hz=frequency, amplitude_rad=amplitude, controller=controller,
        heading_steps=steps, offset_schedule=offsets, waypoints=waypoints, guidance=guidance,
        current=current, servo=servo, vehicle=vehicle, thrust_model=model_doc['thrust'],
        initial_north_m=init['north_m'], initial_east_m=init['east_m'],
        initial_yaw_rad=math.radians(init['yaw_deg']), initial_u_m_s=init['u_m_s'],
        namespace=namespace, record=doc['record'], resolved=doc,
    )

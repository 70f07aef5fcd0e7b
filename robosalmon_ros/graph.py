"""The simulated node graph: its executables and the node parameters a scenario file gives.

``robosalmon mission`` writes :func:`node_parameters` of the mission's scenario as a ROS params
file (keys ``/**/<node>:`` so it applies in any namespace); config/sim.yaml is the same for the
default scenario (test/test_graph_config.py checks both against the declared parameters).
"""

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from robosalmon_ros.core.scenario import Scenario

NODES = (
    'plant_simulator', 'current_disturbance', 'los_guidance', 'heading_controller',
    'tail_servo_driver',
)
CLOCK_EVERY_TICKS = 25
STALL_TIMEOUT_S = 5.0


def node_parameters(sc: Scenario, start: str = 'on_request', lockstep: bool = True
                    ) -> dict[str, dict[str, Any]]:
    """Per-node parameters (ROS names, SI/degree units as the names say) for a scenario."""
    doc = sc.resolved
    ctrl = doc['controller']
    cur = doc['current']
    common = {'tick_hz': sc.tick_hz, 'lockstep': lockstep}
    plant = {
        **common,
        'dt_s': sc.dt_s,
        'servo.profile': sc.servo.profile,
        'model.eta_t': doc['model']['eta_t'],
        'model.k_d': doc['model']['k_d'],
        'model.thrust': doc['model']['thrust'],
        'model.inertial_recoil': doc['model']['inertial_recoil'],
        'model.tendon_bias_deg': doc['model']['tendon_bias_deg'],
        'model.buoyancy_ratio': doc['model']['buoyancy_ratio'],
        'initial.north_m': doc['initial']['north_m'],
        'initial.east_m': doc['initial']['east_m'],
        'initial.yaw_deg': doc['initial']['yaw_deg'],
        'initial.u_m_s': doc['initial']['u_m_s'],
        'start': start,
        'stall_timeout_s': STALL_TIMEOUT_S,
        'clock_every_ticks': CLOCK_EVERY_TICKS,
        'use_current': True,
        'min_odom_subscribers': 3,
    }
    current = {
        **common,
        'model': cur['model'],
        'speed_m_s': cur['speed_m_s'],
        'direction_deg': cur['direction_deg'],
        'vertical_deg': cur['vertical_deg'],
        'mu': cur['mu'],
        'sigma': cur['sigma'],
        'direction_mu': cur['direction_mu'],
        'direction_sigma_deg': cur['direction_sigma_deg'],
        'speed_min_m_s': cur['speed_min_m_s'],
        'speed_max_m_s': -1.0 if cur['speed_max_m_s'] is None else cur['speed_max_m_s'],
        'seed': cur['seed'],
    }
    guidance = {
        **common,
        'law': doc['guidance']['law'],
        'acceptance_radius_m': doc['guidance']['acceptance_radius_m'],
        'lookahead_m': doc['guidance']['lookahead_m'],
        'ilos_kappa': doc['guidance']['ilos_kappa'],
        'alos_gamma': doc['guidance']['alos_gamma'],
    }
    if sc.heading_steps:
        guidance['heading_steps.t_s'] = [t for t, _ in sc.heading_steps]
        guidance['heading_steps.yaw_deg'] = [math.degrees(y) for _, y in sc.heading_steps]
    controller = {
        **common,
        'controller': ctrl['type'],
        'pid.kp': ctrl['pid']['kp'],
        'pid.ki': ctrl['pid']['ki'],
        'pid.kd': ctrl['pid']['kd'],
        'smc.poles': list(ctrl['smc']['poles']),
        'smc.eta': ctrl['smc']['eta'],
        'smc.phi': ctrl['smc']['phi'],
        'ismc.lambda': ctrl['ismc']['lambda'],
        'ismc.k_d': ctrl['ismc']['k_d'],
        'ismc.k_sigma': ctrl['ismc']['k_sigma'],
        'ismc.phi_b': ctrl['ismc']['phi_b'],
        'max_offset_deg': ctrl['max_offset_deg'],
        'filter_tau_s': ctrl['filter_tau_s'],
        'transfer_tau_s': ctrl['transfer_tau_s'],
        'gait.frequency_hz': doc['gait']['frequency_hz'],
        'gait.amplitude_deg': doc['gait']['amplitude_deg'],
    }
    if sc.offset_schedule:
        controller['offset_schedule.t_s'] = [t for t, _ in sc.offset_schedule]
        controller['offset_schedule.offset_deg'] = [
            math.degrees(o) for _, o in sc.offset_schedule]
    driver = {
        **common,
        'max_offset_deg': ctrl['max_offset_deg'],
    }
    return {
        'plant_simulator': plant,
        'current_disturbance': current,
        'los_guidance': guidance,
        'heading_controller': controller,
        'tail_servo_driver': driver,
    }


def params_document(params: Mapping[str, Mapping[str, Any]], use_sim_time: bool = True
                    ) -> dict[str, Any]:
    """The ROS params-file structure: ``/**/<node>: {ros__parameters: {...}}``."""
    doc: dict[str, Any] = {}
    for node, values in params.items():
        values = dict(values)
        # the plant is the time master; every other node runs on its /clock
        values['use_sim_time'] = use_sim_time and node != 'plant_simulator'
        doc[f'/**/{node}'] = {'ros__parameters': _nest(values)}
    return doc


def _nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split('.')
        target = out
        for part in parts[:-1]:
            target = target.setdefault(part, {})
        target[parts[-1]] = value
    return out


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Dotted parameter names from a nested ros__parameters mapping."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, f'{name}.'))
        else:
            out[name] = value
    return out


def write_params_file(path: Path, params: Mapping[str, Mapping[str, Any]],
                      use_sim_time: bool = True) -> None:
    header = '# Node parameters for the simulated graph (generated by robosalmon mission).\n'
    path.write_text(header + yaml.safe_dump(params_document(params, use_sim_time),
                                            sort_keys=False))

"""The params files of the simulated graph, derived from a scenario and the parameter schema.

``robosalmon mission`` writes :func:`node_parameters` of the mission's scenario as a ROS params
file (keys ``/**/<node>:`` so it applies in any namespace): the parameters that mirror a
scenario key (:mod:`robosalmon_ros.interface.parameters`) and what the command itself decides
(lock-step or real time, how the plant starts). Everything else a node takes from its declared
defaults, which are config/defaults.yaml's. config/sim.yaml is :func:`sim_params_document`,
every parameter of the default graph (test/test_graph_config.py checks the shipped file).
"""

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from robosalmon_ros.core.scenario import Scenario, World
from robosalmon_ros.interface.parameters import (
    SIM_NODES,
    flatten,
    nest,
    node_defaults,
    scenario_parameters,
)

# the hardware bridge, and what runs on the vehicle computer (robosalmon vehicle) when the
# shore runs the rest (mission --hil --remote-vehicle)
HARDWARE_BRIDGE = 'hardware_bridge'
VEHICLE_NODES = (HARDWARE_BRIDGE, 'heading_controller', 'tail_servo_driver')
# the nodes that keep time (on the wall clock): every other node runs on their /clock
TIME_MASTERS = ('plant_simulator', 'world_clock')
WORLD_CLOCK = 'world_clock'
# the wall time a graph gets to come up (every node started, its links matched): a node takes
# about 1.5 s of CPU to start, and DDS matches every pair of endpoints, so the budget grows
# with the processes (on 2 cores, 6 fish took longer than the 60 s that 3 need)
MIN_STARTUP_S = 60.0
STARTUP_S_PER_PROCESS = 4.0
SIM_YAML_HEADER = (
    '# Parameters of the default simulated graph (architecture.md §3), for nodes started one by\n'
    '# one with `ros2 run robosalmon_ros <exe> --ros-args --params-file config/sim.yaml` (and\n'
    '# the launch file). Keys /**/<node> apply in any namespace. GENERATED from\n'
    '# config/defaults.yaml, config/identified_model.yaml and the schema\n'
    '# (robosalmon_ros/interface/parameters.py) by tools/generate_config.py;\n'
    '# do not edit. The plant waits at tick 0 for sim/start: `robosalmon start` calls it.\n'
)

__all__ = ['SIM_NODES', 'flatten', 'node_parameters', 'params_document', 'sim_params_document',
           'write_params_file']


def node_parameters(sc: Scenario, start: str | None = None, lockstep: bool = True
                    ) -> dict[str, dict[str, Any]]:
    """Per-node parameters (ROS names and form) of the simulated graph for a scenario.

    Args:
        sc: the scenario.
        start: the plant's ``start`` (None: its default, on_request).
        lockstep: False runs every node on the wall clock (HIL).
    """
    params = {node: {**scenario_parameters(node, sc.resolved), 'lockstep': lockstep}
              for node in SIM_NODES}
    if start is not None:
        params['plant_simulator']['start'] = start
    return params


LIVE_VIEW = 'foxglove_bridge'
DEFAULT_LIVE_VIEW_PORT = 8765


def live_view_args(sc: Scenario, port: int | None, lockstep: bool) -> list[str]:
    """The ROS arguments of the live view (``mission --foxglove``): its port, the mission's
    acceptance radius and, in lock-step, the graph's sim time (its log times are then the
    recording's)."""
    radius = float(sc.resolved['guidance']['acceptance_radius_m'])
    return ['-p', f'port:={DEFAULT_LIVE_VIEW_PORT if port is None else port}',
            '-p', f'acceptance_radius_m:={radius!r}',
            '-p', f'use_sim_time:={str(lockstep).lower()}']


def params_document(params: Mapping[str, Mapping[str, Any]], use_sim_time: bool = True,
                    namespace: str | None = None) -> dict[str, Any]:
    """The ROS params-file structure: ``/**/<node>: {ros__parameters: {...}}`` (with
    ``namespace``: ``<namespace>/<node>``, which applies in that namespace only).

    Empty arrays are left out (rcl's params-file parser cannot type an empty list); the node's
    own default for those is the empty list.
    """
    doc: dict[str, Any] = {}
    for node, values in params.items():
        values = {k: v for k, v in values.items() if v != []}
        # the plant (or the world clock) keeps time; every other node runs on its /clock
        values['use_sim_time'] = use_sim_time and node not in TIME_MASTERS
        key = f'/**/{node}' if namespace is None else f'{namespace.rstrip("/")}/{node}'
        doc[key] = {'ros__parameters': nest(values)}
    return doc


def world_processes(vehicles: int) -> int:
    """The node processes of a world: each vehicle's graph, the world clock and the
    recorder."""
    return len(SIM_NODES) * vehicles + 2


def startup_budget_s(processes: int) -> float:
    """Wall seconds a graph of ``processes`` node processes gets to come up."""
    return max(MIN_STARTUP_S, STARTUP_S_PER_PROCESS * processes)


def world_params_document(world: World) -> dict[str, Any]:
    """The params file of several fish: each vehicle's nodes keyed by their namespace, every
    plant on the world clock (``time_master: world``), and the world clock's own."""
    doc: dict[str, Any] = {}
    for sc in world.vehicles:
        params = node_parameters(sc, start='on_request')
        params['plant_simulator']['time_master'] = 'world'
        doc.update(params_document(params, namespace=sc.namespace))
    first = world.first
    clock = scenario_parameters(WORLD_CLOCK, first.resolved)
    # the last plant may come up as long after the first as the whole graph takes (the node's
    # default is MIN_STARTUP_S)
    budget = startup_budget_s(world_processes(len(world.vehicles)))
    if budget > MIN_STARTUP_S:
        clock['startup_timeout_s'] = budget
    doc.update(params_document({WORLD_CLOCK: {
        'vehicles': [sc.namespace for sc in world.vehicles], **clock}}, namespace='/'))
    return doc


def sim_params_document(defaults: Mapping[str, Any]) -> str:
    """config/sim.yaml's text: every parameter of the default graph."""
    params = {node: node_defaults(node, defaults) for node in SIM_NODES}
    return SIM_YAML_HEADER + yaml.safe_dump(params_document(params), sort_keys=False)


PARAMS_HEADER = '# Node parameters for the simulated graph (generated by robosalmon mission).\n'


def write_params_file(path: Path, params: Mapping[str, Mapping[str, Any]],
                      use_sim_time: bool = True) -> None:
    path.write_text(PARAMS_HEADER + yaml.safe_dump(params_document(params, use_sim_time),
                                                   sort_keys=False))


def write_world_params_file(path: Path, world: World) -> None:
    path.write_text(PARAMS_HEADER + yaml.safe_dump(world_params_document(world),
                                                   sort_keys=False))

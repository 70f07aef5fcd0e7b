"""A node's parameters declared from the schema, checked the same way at start-up and at run time.

The schema (:mod:`robosalmon_ros.interface.parameters`) gives each parameter's type, unit,
range or choices, and whether it is read-only; config/defaults.yaml gives its default. Values
are taken as users write them: ``-p tick_hz:=50`` (an integer literal) for a double is 50.0, in
a params file, a ``-p`` override and a ``set_parameters`` call alike. A value that is not
allowed is, at start-up, a :class:`StartupError` naming the parameter, the value and what is
allowed (the node exits 2 with that one line), and at run time a rejected ``set_parameters``
with the same reason.
"""

import functools
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.interface.config import load_defaults
from robosalmon_ros.interface.parameters import NODES, NodeParameter, node_defaults
from robosalmon_ros.interface.schema import Spec

ROS_TYPES = {
    'double': Parameter.Type.DOUBLE, 'integer': Parameter.Type.INTEGER,
    'bool': Parameter.Type.BOOL, 'string': Parameter.Type.STRING,
    'double_array': Parameter.Type.DOUBLE_ARRAY, 'string_array': Parameter.Type.STRING_ARRAY,
}


# parameters rclpy declares itself that a node takes at start-up only
START_UP_ONLY = ('use_sim_time',)


class StartupError(RoboSalmonError, RuntimeError):
    """A node cannot start: a parameter is not allowed or the configuration is inconsistent."""


@functools.cache
def declared_defaults(node_name: str) -> dict[str, Any]:
    """The defaults of ``node_name``'s parameters (ROS form), from config/defaults.yaml."""
    try:
        return node_defaults(node_name, load_defaults())
    except RoboSalmonError as exc:
        raise StartupError(f'the shipped defaults: {exc}') from None


def descriptor(param: NodeParameter) -> ParameterDescriptor:
    """The ROS descriptor of a parameter: its type, description with unit and allowed values,
    range and read-only flag."""
    spec = param.spec
    text = spec.description
    if spec.unit:
        text += f', {spec.unit}'
    text += f' ({spec.allowed()})'
    desc = ParameterDescriptor(description=text, read_only=param.read_only,
                               type=ROS_TYPES[spec.kind].value)
    if spec.choices:
        desc.additional_constraints = f'one of: {", ".join(spec.choices)}'
    if spec.low is not None and spec.high is not None and not spec.nullable:
        if spec.kind == 'integer':
            desc.integer_range = [IntegerRange(
                from_value=int(spec.low), to_value=int(spec.high), step=1)]
        elif spec.kind == 'double':
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    return desc


def problem(spec: Spec, name: str, value: Any) -> tuple[Any, str | None]:
    """(the value in its canonical ROS form, None) or (None, why it is not allowed)."""
    try:
        return spec.to_ros(spec.from_ros(name, value)), None
    except RoboSalmonError as exc:
        return None, f'parameter {exc}'
    except RecursionError:
        return None, f'parameter {name}: nested too deeply'


class ParamTable:
    """Declares a node's parameters from the schema and checks every change against it.

    ``on_change`` gets the changed values (canonical, ROS form) before they are applied and
    returns a reason to reject them, or None.
    """

    def __init__(self, node: Node, node_name: str,
                 on_change: Callable[[dict[str, Any]], str | None] | None = None) -> None:
        self.node = node
        self.params = NODES[node_name]
        self.by_name = {p.name: p for p in self.params}
        self.on_change = on_change
        defaults = declared_defaults(node_name)
        # rclpy reads a -p override or params-file value itself and rejects an integer for a
        # double; this one place reads it first (rclpy keeps the overrides only in this private
        # dict), checks it and hands rclpy the canonical value
        overrides = node._parameter_overrides
        for param in self.params:
            given = overrides.get(param.name)
            raw = defaults[param.name] if given is None else given.value
            value, why = problem(param.spec, param.name, raw)
            if why is not None:
                raise StartupError(why)
            typed = Parameter(param.name, ROS_TYPES[param.spec.kind], value)
            overrides[param.name] = typed
            if value == []:
                # rclpy types a declared [] as a byte array: declare the parameter typed and
                # unset, then store its typed empty value (no public call sets a read-only one)
                node.declare_parameter(param.name, ROS_TYPES[param.spec.kind],
                                       descriptor(param), ignore_override=True)
                node._parameters[param.name] = typed
            else:
                node.declare_parameter(param.name, value, descriptor(param))
        self.rejected: dict[str, str] = {}
        node.add_pre_set_parameters_callback(self._canonical)
        node.add_on_set_parameters_callback(self._on_set)

    def _canonical(self, params: list[Parameter[Any]]) -> list[Parameter[Any]]:
        """Runs before rclpy's own checks: a value as users write it becomes its declared type
        (an integer for a double, an empty list of any type for an array). A value that is not
        allowed is held back (the current value stands in for it, so rclpy's type and range
        checks pass) and ``_on_set`` rejects the change with the schema's reason."""
        self.rejected = {}
        out = []
        for p in params:
            param = self.by_name.get(p.name)
            if param is not None:
                value, why = problem(param.spec, p.name, p.value)
                if why is not None:
                    self.rejected[p.name] = why
                    value = self.value(p.name)
                p = Parameter(p.name, ROS_TYPES[param.spec.kind], value)
            elif p.name in START_UP_ONLY and self.node.has_parameter(p.name):
                # rclpy's own (use_sim_time): the clock a lock-step node runs on is chosen at
                # start-up; a change mid-run would mix wall and sim time
                self.rejected[p.name] = (f'parameter {p.name}: set at start-up only '
                                         f'(--ros-args -p {p.name}:=...)')
                p = self.node.get_parameter(p.name)
            out.append(p)
        return out

    def _on_set(self, params: list[Parameter[Any]]) -> SetParametersResult:
        rejected, self.rejected = self.rejected, {}
        changed: dict[str, Any] = {}
        for p in params:
            if p.name in rejected:
                return SetParametersResult(successful=False, reason=rejected[p.name])
            param = self.by_name.get(p.name)
            if param is None:
                continue
            value, why = problem(param.spec, p.name, p.value)
            if why is not None:
                return SetParametersResult(successful=False, reason=why)
            changed[p.name] = value
        if changed and self.on_change is not None:
            why = self.on_change(changed)
            if why:
                return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    def value(self, name: str) -> Any:
        return self.node.get_parameter(name).value

    def values(self) -> dict[str, Any]:
        return {p.name: self.value(p.name) for p in self.params}

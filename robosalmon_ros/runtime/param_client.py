"""Setting a parameter of a running node over its parameter service (``ros2 param set``)."""

import time
from typing import Any

import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.client import Client
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from robosalmon_ros.core.errors import RoboSalmonError


class ParamClientError(RoboSalmonError, RuntimeError):
    """The node's parameter service could not be reached or did not answer."""


class ParamValueError(RoboSalmonError, ValueError):
    """The value cannot be a ROS parameter (a mapping, a mixed or nested list)."""


def parameter_message(name: str, value: object) -> Any:
    """The rcl_interfaces Parameter message of ``value``; ParamValueError when no ROS
    parameter type holds it."""
    try:
        return Parameter(name, value=value).to_parameter_msg()  # type: ignore[call-overload]
    except (TypeError, ValueError, RecursionError):
        raise ParamValueError(
            f'{name}: a parameter is a bool, integer, double, string or a flat list of one of '
            f'those, not {type(value).__name__} {str(value)[:60]}') from None


def set_remote_parameter(node_name: str, name: str, value: object, timeout_s: float = 10.0,
                         domain_id: int | None = None) -> str | None:
    """Set ``name`` on ``node_name``; returns None on success, else the node's reason."""
    target = node_name if node_name.startswith('/') else f'/{node_name}'
    message = parameter_message(name, value)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = Node('robosalmon_param', context=context)
        client: Client[SetParameters.Request, SetParameters.Response] = node.create_client(
            SetParameters, f'{target}/set_parameters')
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise ParamClientError(f'no parameter service {target}/set_parameters')
        request = SetParameters.Request()
        request.parameters = [message]
        future = client.call_async(request)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise ParamClientError(f'{target} did not answer within {timeout_s} s')
            executor.spin_once(timeout_sec=0.05)
        response = future.result()
        if response is None or not response.results:
            raise ParamClientError(f'{target} returned no result')
        result = response.results[0]
        return None if result.successful else result.reason
    finally:
        rclpy.try_shutdown(context=context)

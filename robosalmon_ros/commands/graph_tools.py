"""Poking a running graph without the ros2 CLI: ``robosalmon start``, ``waypoints``, ``topic``
and ``param get|list``.

Each opens its own ROS context on ``--domain-id`` (default: ``ROS_DOMAIN_ID``), with the same
loopback environment as the mission's nodes, and prints what it finds. Exit codes: 0 done,
1 the graph did not answer (or refused), 2 bad input.
"""

import argparse
import array
import contextlib
import math
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from robosalmon_ros.commands.common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK
from robosalmon_ros.core.errors import RoboSalmonError, ScenarioError
from robosalmon_ros.core.guidance import Waypoint
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.config import load_yaml, parse_yaml
from robosalmon_ros.interface.parameters import SCENARIO
from robosalmon_ros.interface.schema import absolute_namespace, absolute_topic

WAYPOINTS_TIMEOUT_S = 10.0


class ToolError(RoboSalmonError):
    """A graph tool cannot go on; ``code`` is its exit code."""

    def __init__(self, message: str, code: int = EXIT_FAILED) -> None:
        super().__init__(message)
        self.code = code


@contextmanager
def graph_node(name: str, domain_id: int | None) -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    """A node of this command on the graph's domain, with its executor; shut down on exit."""
    from robosalmon_ros.runtime.supervisor import use_ros_environment

    use_ros_environment(domain_id, Path.cwd() / 'log')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool], timeout_s: float
               ) -> bool:
    """Spin until ``done()`` or the time-out (wall clock); True when done."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def namespace_of(text: str) -> str:
    return absolute_namespace('--namespace', text)


_PARAMETER_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*')
INT64 = 2**63


def node_of(text: str) -> str:
    """A fully qualified node name (``heading_controller`` -> ``/heading_controller``)."""
    name = absolute_namespace('NODE', text) if text.strip('/') else ''
    if name in ('', '/'):
        raise ToolError(f'{text!r} is not a node name (e.g. /robosalmon/heading_controller)',
                        EXIT_BAD_INPUT)
    return name


def parameter_of(text: str) -> str:
    if not _PARAMETER_NAME.fullmatch(text):
        raise ToolError(f'{text!r} is not a parameter name (tokens of letters, digits and '
                        'underscores, not starting with a digit, between dots)', EXIT_BAD_INPUT)
    return text


def message_class(type_name: str) -> Any:
    from robosalmon_ros.interface.topics import interface_class as find

    try:
        return find(type_name)
    except (ImportError, AttributeError, ValueError):
        raise ToolError(f'message type {type_name} is not installed here') from None


# ---- robosalmon start -------------------------------------------------------------------------
def start(namespace: str, domain_id: int | None, timeout_s: float) -> int:
    """Call ``<namespace>/sim/start``; 0 when the plant starts (or had started)."""
    from std_srvs.srv import Trigger

    ns = namespace_of(namespace)
    service = topics.qualified(ns, topics.SIM_START.name)
    with graph_node('robosalmon_start', domain_id) as (node, executor):
        client: Any = node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise ToolError(f'no service {service}: is the plant running in {ns} (on domain '
                            f'{node.context.get_domain_id()})?')
        future = client.call_async(Trigger.Request())
        if not spin_until(executor, future.done, timeout_s):
            raise ToolError(f'{service} did not answer within {timeout_s:g} s')
        response = future.result()
        assert response is not None
        print(f'{service}: {response.message}')
        return EXIT_OK if response.success else EXIT_FAILED


# ---- robosalmon waypoints ---------------------------------------------------------------------
def parse_points(points: Sequence[str], frame: str) -> list[dict[str, float]]:
    """``--point`` values: north,east in ned, east,north in enu."""
    out = []
    for text in points:
        parts = text.split(',')
        try:
            a, b = (float(p) for p in parts)
        except ValueError:
            raise ToolError(f'--point {text!r}: expected two numbers X,Y',
                            EXIT_BAD_INPUT) from None
        north, east = (a, b) if frame == 'ned' else (b, a)
        out.append({'north_m': north, 'east_m': east})
    return out


def waypoints_of_file(path: Path) -> list[Any]:
    """The waypoints of a mission file (checked key by key as sim and mission check it: an
    unknown key is an error) or of a plain YAML list of ``{north_m, east_m}``."""
    from robosalmon_ros.interface.config import load_defaults
    from robosalmon_ros.interface.parameters import resolve_scenario

    if not path.exists():
        raise ToolError(f'{path}: no such file', EXIT_BAD_INPUT)
    if not path.is_file():
        raise ToolError(f'{path}: not a file', EXIT_BAD_INPUT)
    try:
        data = load_yaml(path)
        if isinstance(data, dict):
            data = resolve_scenario(data, load_defaults())['waypoints']
    except ScenarioError as exc:
        raise ToolError(f'{path}: {exc}', EXIT_BAD_INPUT) from None
    if not isinstance(data, list):
        raise ToolError(f'{path}: expected a waypoints: list of {{north_m, east_m}}',
                        EXIT_BAD_INPUT)
    return data


def checked_waypoints(records: list[Any]) -> tuple[Waypoint, ...]:
    """The waypoints checked as a scenario's are (coordinates in range, finite)."""
    try:
        checked = SCENARIO['waypoints'].check('waypoints', records)
    except ScenarioError as exc:
        raise ToolError(str(exc), EXIT_BAD_INPUT) from None
    if not checked:
        raise ToolError('no waypoints given', EXIT_BAD_INPUT)
    return tuple(Waypoint(r['north_m'], r['east_m']) for r in checked)


def send_waypoints(waypoints: tuple[Waypoint, ...], namespace: str, domain_id: int | None,
                   timeout_s: float) -> int:
    """Publish the mission (latched) and follow the guidance status until guidance answers
    it: queued (or identical to the active mission), or rejected."""
    from nav_msgs.msg import Path as PathMsg

    from robosalmon_msgs.msg import GuidanceStatus
    from robosalmon_ros.interface.messages import answers_path, path_from_waypoints
    from robosalmon_ros.runtime.ticks import stamp_ns

    ns = namespace_of(namespace)
    outcome: list[tuple[int, str]] = []
    seen: list[str] = []
    sent: list[int] = []  # the path's stamp, once it is out

    def on_status(msg: GuidanceStatus) -> None:
        line = (f'guidance: state {msg.state} ({STATE_NAMES.get(msg.state, "?")}), '
                f'{msg.active_index}/{msg.waypoint_count}'
                + (f', {msg.message}' if msg.message else ''))
        if not seen or seen[-1] != line:
            print(line)
            seen.append(line)
        # guidance's answer to this path names it by its stamp: the answers to other paths
        # (a waiting path's QUEUED is said again to every reader that matches) and the ticks'
        # statuses are no answer to it
        if not sent or not answers_path(msg.message, sent[0]):
            return
        if msg.state == GuidanceStatus.STATE_REJECTED:
            outcome.append((EXIT_FAILED, f'rejected: {msg.message}'))
        elif msg.state == GuidanceStatus.STATE_QUEUED:
            outcome.append((EXIT_OK, 'accepted'))

    with graph_node('robosalmon_waypoints', domain_id) as (node, executor):
        pub = node.create_publisher(PathMsg, topics.qualified(ns, topics.WAYPOINTS.name),
                                    topics.WAYPOINTS.qos)
        sub = node.create_subscription(GuidanceStatus, topics.qualified(
            ns, topics.GUIDANCE_STATUS.name), on_status, topics.GUIDANCE_STATUS.qos)
        # wait for guidance to match both ways before publishing, so that its first status is
        # about this path and reaches this node (one time-out for the whole exchange)
        deadline = time.monotonic() + timeout_s
        spin_until(executor, lambda: pub.get_subscription_count() > 0
                   and sub.get_publisher_count() > 0, timeout_s)
        path = path_from_waypoints(waypoints, node.get_clock().now().to_msg())
        sent.append(stamp_ns(path.header.stamp))
        pub.publish(path)
        print(f'published {len(waypoints)} waypoints on '
              f'{topics.qualified(ns, topics.WAYPOINTS.name)}')
        if not spin_until(executor, lambda: bool(outcome), deadline - time.monotonic()):
            raise ToolError(f'no guidance answered in {ns} within {timeout_s:g} s')
        code, text = outcome[0]
        print(f'robosalmon waypoints: {text}', file=sys.stdout if code == EXIT_OK else sys.stderr)
        # stay a moment so a guidance node that matches late still gets the latched path
        spin_until(executor, lambda: False, 0.2)
        return code


STATE_NAMES = {0: 'IDLE', 1: 'ACTIVE', 2: 'COMPLETED', 3: 'REJECTED', 4: 'HOLDING', 5: 'QUEUED'}


# ---- robosalmon topic -------------------------------------------------------------------------
def topic_list(domain_id: int | None, wait_s: float) -> int:
    with graph_node('robosalmon_topic', domain_id) as (node, executor):
        spin_until(executor, lambda: False, wait_s)  # discovery
        for name, types in sorted(node.get_topic_names_and_types()):
            print(f'{name} [{", ".join(types)}]')
    return EXIT_OK


def _resolve_topic(node: Node, executor: SingleThreadedExecutor, name: str, wait_s: float
                   ) -> tuple[str, Any]:
    found: dict[str, list[str]] = {}

    def present() -> bool:
        found.update(dict(node.get_topic_names_and_types()))
        return name in found

    if not spin_until(executor, present, wait_s):
        raise ToolError(f'no topic {name} on the graph (robosalmon topic list)')
    return found[name][0], message_class(found[name][0])


def _qos_for(node: Node, name: str) -> Any:
    """A reader's QoS that matches the topic's writers: the registry's for a topic of the
    graph; otherwise reliable only when every writer is, transient local only when every
    writer is (a best-effort writer never reaches a reliable reader)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    for topic in topics.TOPICS:
        if name == topic.name or name.endswith('/' + topic.name.lstrip('/')):
            return topic.qos
    writers = [info.qos_profile for info in node.get_publishers_info_by_topic(name)]
    reliable = bool(writers) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in writers)
    latched = bool(writers) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in writers)
    return QoSProfile(
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def to_text(msg: Any, indent: str = '') -> str:
    """A message as YAML-like text, field by field."""
    lines = []
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, 'get_fields_and_field_types'):
            lines.append(f'{indent}{field}:')
            lines.append(to_text(value, indent + '  '))
        elif isinstance(value, list | tuple | array.array) and value and hasattr(
                value[0], 'get_fields_and_field_types'):
            lines.append(f'{indent}{field}:')
            for item in value:
                body = to_text(item, indent + '  ').lstrip()
                lines.append(f'{indent}- {body}')
        else:
            if isinstance(value, array.array | tuple) or type(value).__name__ == 'ndarray':
                value = list(value)
            lines.append(f'{indent}{field}: {value!r}')
    return '\n'.join(lines)


class StopRequested(Exception):  # noqa: N818 (a request, not an error)
    """SIGINT or SIGTERM while a tool runs until told to stop."""


def _until_signal() -> None:
    def handler(_signum: int, _frame: object) -> None:
        raise StopRequested

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def topic_echo(name: str, domain_id: int | None, count: int | None, wait_s: float,
               timeout_s: float | None = None) -> int:
    """Print ``count`` messages (None: until Ctrl-C); with ``timeout_s``, exit 1 when they
    have not all come by then."""
    name = absolute_topic('topic', name)  # (refused at once, not after the discovery wait)
    received: list[Any] = []
    with graph_node('robosalmon_echo', domain_id) as (node, executor):
        _, cls = _resolve_topic(node, executor, name, wait_s)

        def on_msg(msg: Any) -> None:
            received.append(msg)
            print(to_text(msg))
            print('---', flush=True)

        node.create_subscription(cls, name, on_msg, _qos_for(node, name))
        _until_signal()
        done = True
        with contextlib.suppress(StopRequested):
            done = spin_until(executor, lambda: count is not None and len(received) >= count,
                              math.inf if timeout_s is None else timeout_s)
        if not done:
            raise ToolError(f'{len(received)} of {count if count else "the"} messages on '
                            f'{name} within {timeout_s:g} s')
    return EXIT_OK


def topic_hz(name: str, domain_id: int | None, window_s: float, wait_s: float) -> int:
    name = absolute_topic('topic', name)
    stamps: list[float] = []
    with graph_node('robosalmon_hz', domain_id) as (node, executor):
        _, cls = _resolve_topic(node, executor, name, wait_s)
        node.create_subscription(cls, name, lambda _m: stamps.append(time.monotonic()),
                                 _qos_for(node, name), raw=True)
        _until_signal()
        next_report = time.monotonic() + 1.0
        try:
            while True:
                executor.spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if now >= next_report:
                    next_report = now + 1.0
                    recent = [s for s in stamps if s > now - window_s]
                    stamps[:] = recent
                    rate = ((len(recent) - 1) / (recent[-1] - recent[0])
                            if len(recent) > 1 and recent[-1] > recent[0] else 0.0)
                    print(f'{name}: {rate:.2f} Hz (wall clock, {len(recent)} messages in the '
                          f'last {window_s:g} s)', flush=True)
        except StopRequested:
            pass
    return EXIT_OK


# ---- robosalmon param get | list --------------------------------------------------------------
def _parameter_value(value: Any) -> Any:
    from rclpy.parameter import parameter_value_to_python

    result = parameter_value_to_python(value)
    return list(result) if isinstance(result, array.array | tuple) else result


def param_list(node_name: str, domain_id: int | None, timeout_s: float) -> int:
    from rcl_interfaces.srv import GetParameters, ListParameters

    target = node_of(node_name)
    with graph_node('robosalmon_param', domain_id) as (node, executor):
        lister: Any = node.create_client(ListParameters, f'{target}/list_parameters')
        getter: Any = node.create_client(GetParameters, f'{target}/get_parameters')
        if not lister.wait_for_service(timeout_sec=timeout_s):
            raise ToolError(f'no node {target} (no {target}/list_parameters)')
        future = lister.call_async(ListParameters.Request())
        if not spin_until(executor, future.done, timeout_s) or future.result() is None:
            raise ToolError(f'{target} did not answer')
        names = sorted(future.result().result.names)
        request = GetParameters.Request(names=names)
        got = getter.call_async(request)
        if not spin_until(executor, got.done, timeout_s) or got.result() is None:
            raise ToolError(f'{target} did not answer')
        for name, value in zip(names, got.result().values, strict=True):
            print(f'{name}: {_parameter_value(value)!r}')
    return EXIT_OK


def param_get(node_name: str, name: str, domain_id: int | None, timeout_s: float) -> int:
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters

    target = node_of(node_name)
    name = parameter_of(name)
    with graph_node('robosalmon_param', domain_id) as (node, executor):
        getter: Any = node.create_client(GetParameters, f'{target}/get_parameters')
        if not getter.wait_for_service(timeout_sec=timeout_s):
            raise ToolError(f'no node {target} (no {target}/get_parameters)')
        got = getter.call_async(GetParameters.Request(names=[name]))
        if not spin_until(executor, got.done, timeout_s) or got.result() is None:
            raise ToolError(f'{target} did not answer')
        values = got.result().values
        if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
            raise ToolError(f'{target} has no parameter {name} (robosalmon param list {target})',
                            EXIT_BAD_INPUT)
        print(f'{name}: {_parameter_value(values[0])!r}')
    return EXIT_OK


def run_tool(call: Callable[[], int], prog: str) -> int:
    """Run a tool; its ToolError (or a graph error) becomes one line and the exit code."""
    try:
        return call()
    except ToolError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return exc.code
    except RoboSalmonError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT


def parse_param_value(text: str) -> object:
    """A parameter value from the shell: YAML scalars and lists (true, 3, 0.5, [-1, -2], pid).
    An integer too large for a ROS integer (64 bits) is taken as a number, for the node to
    judge against its range."""
    import yaml

    try:
        value = parse_yaml(text)
    except (yaml.YAMLError, RecursionError):
        return text

    def number(v: Any) -> Any:
        if isinstance(v, int) and not isinstance(v, bool) and not -INT64 <= v < INT64:
            try:
                return float(v)
            except OverflowError:
                return math.copysign(math.inf, v)
        return v

    if isinstance(value, list) and all(isinstance(v, int | float) for v in value):
        return [float(number(v)) for v in value]
    value = number(value)
    return value if value is not None else text


def cmd_param(args: argparse.Namespace) -> int:
    """robosalmon param NODE NAME VALUE: set a parameter through the parameter service."""
    from robosalmon_ros.runtime.param_client import (
        ParamClientError,
        ParamValueError,
        set_remote_parameter,
    )
    from robosalmon_ros.runtime.supervisor import hold_to_loopback

    hold_to_loopback(os.environ)
    try:
        target, name = node_of(args.node), parameter_of(args.name)
    except (ToolError, ScenarioError) as exc:
        print(f'robosalmon param: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        reason = set_remote_parameter(target, name, parse_param_value(args.value),
                                      timeout_s=args.timeout, domain_id=args.domain_id)
    except ParamValueError as exc:
        print(f'robosalmon param: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except ParamClientError as exc:
        print(f'robosalmon param: {exc}', file=sys.stderr)
        return EXIT_FAILED
    if reason is not None:
        if 'undeclared parameter' in reason:  # rclpy's words, which do not name it
            reason = f'{target} has no parameter {name} (robosalmon param list {target})'
        print(f'robosalmon param: rejected: {reason}', file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f'set {args.node} {args.name} = {args.value}')
    return EXIT_OK


def cmd_start(args: argparse.Namespace) -> int:
    return run_tool(lambda: start(args.namespace, args.domain_id, args.timeout),
                    'robosalmon start')


def cmd_param_get(args: argparse.Namespace) -> int:
    return run_tool(lambda: param_get(args.node, args.name, args.domain_id, args.timeout),
                    'robosalmon param')


def cmd_param_list(args: argparse.Namespace) -> int:
    return run_tool(lambda: param_list(args.node, args.domain_id, args.timeout),
                    'robosalmon param')


def cmd_topic_list(args: argparse.Namespace) -> int:
    return run_tool(lambda: topic_list(args.domain_id, args.wait), 'robosalmon topic')


def cmd_topic_echo(args: argparse.Namespace) -> int:
    return run_tool(lambda: topic_echo(args.topic, args.domain_id, 1 if args.once else args.count,
                                       args.wait, args.timeout), 'robosalmon topic')


def cmd_topic_hz(args: argparse.Namespace) -> int:
    return run_tool(lambda: topic_hz(args.topic, args.domain_id, args.window, args.wait),
                    'robosalmon topic')


def cmd_waypoints(args: argparse.Namespace) -> int:
    """robosalmon waypoints FILE | --point X,Y ...: send a mission and follow its status."""
    def send() -> int:
        if bool(args.file) == bool(args.point):
            raise ToolError('give a FILE or --point X,Y ..., not both or neither',
                            EXIT_BAD_INPUT)
        records = (waypoints_of_file(Path(args.file)) if args.file
                   else parse_points(args.point, args.frame))
        return send_waypoints(checked_waypoints(records), args.namespace, args.domain_id,
                              args.timeout)

    return run_tool(send, 'robosalmon waypoints')

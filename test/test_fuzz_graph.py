"""Fuzz of the graph's inputs on real node processes (issue 14): random and mutated messages of
every subscribed type, and a publisher of the wrong type on every topic the graph uses.

Each of the five nodes of the simulated graph runs by hand in a namespace of its own, so that the
fuzzer is the only publisher of its inputs (in the graph a second publisher of a lock-step stream
is itself an ERROR, which would hide what the message does); the plant waits at tick 0. For each
case the node must report a WARN or ERROR on /diagnostics within 1 s of an input its decoder
refuses (of discovery, for a publisher of another type), and be back to OK once the input stops;
no node exits; no servo setpoint the driver sends leaves the servo's travel. Rounds are bounded by
count and time, and seeded: a failure names its seed and case.
"""

import functools
import itertools
import math
import random
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import ros_node, start_node, stop
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message

from robosalmon_ros.core.guidance import Waypoint
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.topics import STREAM_QOS, WAYPOINTS_QOS

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

SEED = 14
MAX_CASES = 30  # two rounds of every node and kind
BUDGET_S = 30.0
WARN_WITHIN_S = 1.0
# a passing WARN holds for 1 s after its last cause (runtime/diagnostics.py PASSING_HOLD_S)
CLEAR_WITHIN_S = 4.0
NODES = ('plant_simulator', 'current_disturbance', 'los_guidance', 'heading_controller',
         'tail_servo_driver')
LIMIT_RAD = math.radians(45.0)
TICK_NS = 20_000_000


def namespace(node: str) -> str:
    return f'/fuzz_{node}'


def _steered_odom(data: bytes) -> object:
    """What guidance and the controller refuse: malformed odom, or odom that is no vehicle's
    state (they WARN and hold their last output)."""
    problem = m.odom_from_bytes(data)[2]
    if problem is not None:
        raise wire.WireError(problem)
    return problem


def _path(data: bytes) -> object:
    return m.waypoints_from_path(deserialize_message(data, Path))


# each node's inputs, with the decoder it applies (bytes it refuses must be reported)
INPUTS: dict[str, dict[str, Callable[[bytes], object]]] = {
    'plant_simulator': {topics.SERVO_SETPOINT.name: m.setpoint_from_bytes,
                        topics.CURRENT.name: m.current_from_bytes},
    'current_disturbance': {topics.ODOM.name: wire.stamp_of},
    'los_guidance': {topics.ODOM.name: _steered_odom,
                     topics.WAYPOINTS.name: _path},
    'heading_controller': {topics.ODOM.name: _steered_odom,
                           topics.HEADING_REFERENCE.name: wire.decode_heading_reference},
    'tail_servo_driver': {topics.TAIL_COMMAND.name: wire.decode_tail_command},
}
# every topic each node publishes or reads (a publisher of another type there is reported)
USES = {
    'plant_simulator': (topics.ODOM, topics.TAIL_STATE, topics.TAIL_WRENCH, topics.CLOCK,
                        topics.SERVO_SETPOINT, topics.CURRENT),
    'current_disturbance': (topics.ODOM, topics.CURRENT),
    'los_guidance': (topics.ODOM, topics.HEADING_REFERENCE, topics.GUIDANCE_STATUS,
                     topics.WAYPOINTS),
    'heading_controller': (topics.ODOM, topics.HEADING_REFERENCE, topics.TAIL_COMMAND,
                           topics.CONTROLLER_STATE),
    'tail_servo_driver': (topics.TAIL_COMMAND, topics.SERVO_SETPOINT),
}


def absurd(rng: random.Random) -> float:
    return rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e9, 2.0 ** 31, 0.0])


def garbage(rng: random.Random, valid: bytes) -> bytes:
    """Bytes no decoder may take: random, cut short, a bad header, or a length field that
    points past the end."""
    kind = rng.randrange(4)
    # at least a byte: DDS does not deliver an empty payload, so none would be reported
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
    if kind == 1:
        return valid[:rng.randrange(1, max(2, len(valid) // 2))]
    if kind == 2:
        return b'\x7f\x7f\x00\x00' + valid[4:]
    return valid[:8] + struct.pack('<I', 0x7FFFFFF0) + valid[12:]


def valid_message(topic: topics.Topic, rng: random.Random, k: int, bad_value: bool) -> bytes:
    """A well-formed message for ``topic`` at tick ``k``, serialized; ``bad_value``: with a NaN,
    infinite or absurd value where a number goes."""
    from rclpy.serialization import serialize_message

    v = absurd(rng) if bad_value else 0.1
    stamp = k * TICK_NS
    if topic is topics.ODOM:  # position, unit quaternion, twist
        values = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
        if bad_value:
            values[rng.randrange(len(values))] = v
        return wire.encode_odometry(stamp, m.WORLD_FRAME, m.BODY_FRAME, values[:7], values[7:])
    if topic is topics.CURRENT:
        return m.current_bytes(np.array([v, 0.0, 0.0]), stamp)
    if topic is topics.SERVO_SETPOINT:
        return m.joint_state_bytes(v, 0.0, stamp)
    if topic is topics.TAIL_COMMAND:
        return wire.encode_tail_command(stamp, 1.0, v, 0.0)
    if topic is topics.HEADING_REFERENCE:
        return wire.encode_heading_reference(stamp, v, 0.0, m.WORLD_FRAME)
    return bytes(serialize_message(
        m.path_from_waypoints((Waypoint(v, 0.0), Waypoint(v, 40.0)), Time())))


def refused(decode: Callable[[bytes], object], data: bytes) -> bool:
    """Whether the node's decoder refuses ``data`` (it then owes a WARN)."""
    try:
        decode(data)
    except Exception:
        return True
    return False


def owed(topic: topics.Topic, decode: Callable[[bytes], object], data: bytes) -> bool:
    """A WARN is owed for ``data``: its decoder refuses it, or a reader holds against its value
    (a current beyond 10 m/s, a setpoint beyond the servo's travel, a NaN or infinite field)."""
    if refused(decode, data):
        return True
    if topic is topics.CURRENT:
        return not float(np.linalg.norm(m.current_from_bytes(data)[1])) <= 10.0
    if topic is topics.SERVO_SETPOINT:
        return not abs(m.setpoint_from_bytes(data)[1]) <= LIMIT_RAD
    if topic is topics.TAIL_COMMAND:
        return not all(math.isfinite(x) for x in wire.decode_tail_command(data).values)
    if topic is topics.HEADING_REFERENCE:
        return not all(math.isfinite(x) for x in wire.decode_heading_reference(data).values)
    return False  # odom and a path: their decoders check every value


@dataclass
class Case:
    label: str
    node: str
    owed: bool  # a WARN or ERROR is owed by ``node``
    start: Callable[[], None]
    stop: Callable[[], None]


class Watcher:
    """The fuzzer's node: publishes the cases, reads /diagnostics and the driver's setpoints."""

    def __init__(self, node: Any, executor: Any, intruder: Any) -> None:
        self.node = node
        self.executor = executor
        # a participant of its own: DDS takes one type per topic in a participant
        self.intruder = intruder
        self.status: dict[str, tuple[int, str, float]] = {}  # node -> (level, message, time)
        self.history: list[tuple[float, str, int, str]] = []
        self.setpoints: list[float] = []
        self.pubs: dict[str, Any] = {}
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self.on_diag,
                                 topics.DIAGNOSTICS.qos)
        node.create_subscription(
            topics.SERVO_SETPOINT.msg_type,
            topics.qualified(namespace('tail_servo_driver'), topics.SERVO_SETPOINT.name),
            self.on_setpoint, STREAM_QOS, raw=True)

    def on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            name = s.name.rpartition('/')[2]
            level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            self.status[name] = (level, s.message, time.monotonic())
            self.history.append((time.monotonic(), name, level, s.message))

    def on_setpoint(self, data: bytes) -> None:
        self.setpoints.append(m.setpoint_from_bytes(data)[1])

    def spin(self, seconds: float, until: Callable[[], bool] = lambda: False) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if until():
                return True
        return until()

    def publish(self, node: str, topic: topics.Topic, data: bytes) -> None:
        name = topics.qualified(namespace(node), topic.name)
        if name not in self.pubs:
            qos = WAYPOINTS_QOS if topic is topics.WAYPOINTS else STREAM_QOS
            self.pubs[name] = self.node.create_publisher(topic.msg_type, name, qos)
            self.spin(5.0, lambda: self.pubs[name].get_subscription_count() > 0)
            # the reader's side matches a moment after the writer's: a sample sent before it
            # comes only with the next heartbeat, seconds later
            self.spin(0.5, lambda: False)
        self.pubs[name].publish(data)

    def reported_since(self, since: float, name: str) -> bool:
        return any(t >= since and n == name and level >= 1 for t, n, level, _ in self.history)

    def all_ok(self) -> bool:
        return all(self.status.get(name, (0, '', 0.0))[0] == 0 for name in NODES)


def cases(w: Watcher, rng: random.Random) -> Iterator[Case]:
    """An endless, seeded mix: garbage bytes, well-formed messages with bad values, and a
    publisher of another type on one of the topics a node uses. Every node meets every kind
    once in each round of 15 cases (the topic and the bytes are the seed's), so a short budget
    still covers them all."""
    from std_msgs.msg import String

    k = 1000
    combos = [(node, kind) for node in NODES for kind in ('garbage', 'value', 'wrong_type')]
    for node, kind in itertools.cycle(combos):
        if kind == 'wrong_type':
            topic = rng.choice(USES[node])
            name = topics.qualified(namespace(node), topic.name)
            holder: list[Any] = []

            def start_wrong(name: str = name, holder: list[Any] = holder) -> None:
                holder.append(w.intruder.create_publisher(String, name, 10))

            def stop_wrong(holder: list[Any] = holder) -> None:
                w.intruder.destroy_publisher(holder.pop())

            yield Case(f'a String publisher on {name}', node, True, start_wrong, stop_wrong)
            continue
        topic_name, decode = rng.choice(sorted(INPUTS[node].items()))
        topic = topics.BY_NAME[topic_name]
        k += 1
        good = valid_message(topic, rng, k, bad_value=False)
        data = garbage(rng, good) if kind == 'garbage' else valid_message(topic, rng, k, True)
        label = (f'{len(data)} bytes of garbage' if kind == 'garbage'
                 else f'a {topic.type_name} with a bad value') + f' on {topic.name} of {node}'

        def start_bad(node: str = node, topic: topics.Topic = topic, data: bytes = data) -> None:
            w.publish(node, topic, data)

        yield Case(label, node, owed(topic, decode, data), start_bad, lambda: None)


@pytest.fixture(scope='module')
def graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp('fuzz_graph')
    procs = {name: start_node(name, namespace(name), tmp) for name in NODES}
    yield procs
    codes = stop(procs)
    assert codes == {name: 0 for name in NODES}, codes


def test_random_and_mutated_messages_are_reported_cleared_and_survived(
        graph: dict[str, Any]) -> None:
    rng = random.Random(SEED)
    with ros_node('fuzzer', '/fuzz') as (node, executor), \
            ros_node('intruder', '/fuzz') as (intruder, _):
        w = Watcher(node, executor, intruder)
        assert w.spin(60.0, lambda: set(NODES) <= set(w.status)), 'the nodes never reported'
        assert w.spin(10.0, w.all_ok), w.status
        began = time.monotonic()
        done: list[Case] = []
        source = cases(w, rng)
        for number in range(MAX_CASES):
            if time.monotonic() - began > BUDGET_S:
                break
            case = next(source)
            where = f'seed {SEED}, case {number}: {case.label}'
            since = time.monotonic()
            case.start()
            if case.owed:
                reported = functools.partial(w.reported_since, since, case.node)
                assert w.spin(WARN_WITHIN_S, reported), (
                    f'{where}: no WARN or ERROR from {case.node} within {WARN_WITHIN_S} s; '
                    f'status: {w.status}')
            else:
                w.spin(0.2)
            case.stop()
            assert w.spin(CLEAR_WITHIN_S, w.all_ok), (
                f'{where}: still not OK {CLEAR_WITHIN_S} s after the input stopped: {w.status}')
            dead = {name: p.returncode for name, p in graph.items() if p.poll() is not None}
            assert not dead, f'{where}: nodes exited: {dead}'
            done.append(case)
        assert len(done) >= 12, f'only {len(done)} cases in {BUDGET_S} s'
        beyond = [a for a in w.setpoints if not abs(a) <= LIMIT_RAD + 1e-12]
        assert not beyond, f'setpoints outside the travel: {beyond[:5]}'
        print(f'graph fuzz: {len(done)} cases ({sum(c.owed for c in done)} owed a report), '
              f'{len(w.setpoints)} setpoints checked, seed {SEED}')

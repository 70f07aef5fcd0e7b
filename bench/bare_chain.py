"""The graph's tick chain with no computation: the same-run baseline of ``bench_graph.py``.

Five nodes relay a ``std_msgs/Header`` along the lock-step links of the graph, with the graph's
QoS and executor: ``plant`` sends ``odom`` (k) and waits for ``setpoint`` (k) and ``current``
(k) before it sends ``odom`` (k + 1); ``current`` and ``guidance`` answer ``odom``;
``controller`` waits for ``odom`` and ``reference`` of the same tick; ``driver`` answers
``command``. What this reaches on a machine is what DDS and rclpy allow the graph there, before
any of its own work.

Run: .venv/bin/python bench/bare_chain.py [--ticks N] [--one-process] [--domain-id N]
Prints the lock-step real-time factor (20 ms ticks) on its last line.
"""

import argparse
import gc
import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from robosalmon_ros.runtime.executors import SpinSlices, make_executor
from robosalmon_ros.runtime.executors import spin_slices_until as _spin_until  # the mission's loop

# the graph's STREAM_QOS
QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                 history=HistoryPolicy.KEEP_ALL, depth=1000)
TICK_S = 0.02
ROLES = ('plant', 'current', 'guidance', 'controller', 'driver')
# (topic, subscribers) the plant waits for before tick 0
LINKS = (('odom', 3), ('current', 1), ('reference', 1), ('command', 1), ('setpoint', 1))


def relay(node: Node, source: str, target: str) -> None:
    pub = node.create_publisher(Header, target, QOS)
    node.create_subscription(Header, source, pub.publish, QOS)


class Controller(Node):
    def __init__(self) -> None:
        super().__init__('bare_controller')
        self.pub = self.create_publisher(Header, 'command', QOS)
        self.odom: dict[int, Header] = {}
        self.ref: dict[int, Header] = {}
        self.create_subscription(Header, 'odom', lambda m: self.take(self.odom, m), QOS)
        self.create_subscription(Header, 'reference', lambda m: self.take(self.ref, m), QOS)

    def take(self, into: dict[int, Header], msg: Header) -> None:
        k = msg.stamp.nanosec
        into[k] = msg
        if k in self.odom and k in self.ref:
            del self.odom[k], self.ref[k]
            self.pub.publish(msg)


class Plant(Node):
    def __init__(self, ticks: int) -> None:
        super().__init__('bare_plant')
        self.ticks = ticks
        self.pub = self.create_publisher(Header, 'odom', QOS)
        self.got: dict[int, int] = {}
        self.create_subscription(Header, 'setpoint', self.take, QOS)
        self.create_subscription(Header, 'current', self.take, QOS)
        self.started_s = 0.0
        self.ended_s = 0.0

    def ready(self) -> bool:
        return all(self.count_subscribers(t) >= n and self.count_publishers(t) >= 1
                   for t, n in LINKS)

    def send(self, k: int) -> None:
        msg = Header()
        msg.stamp.nanosec = k
        self.pub.publish(msg)

    def start(self) -> None:
        self.started_s = time.perf_counter()
        self.send(0)

    def take(self, msg: Header) -> None:
        k = msg.stamp.nanosec
        self.got[k] = self.got.get(k, 0) + 1
        if self.got[k] < 2:
            return
        del self.got[k]
        if k + 1 >= self.ticks:
            self.ended_s = time.perf_counter()
        else:
            self.send(k + 1)


def make_nodes(role: str, ticks: int) -> list[Node]:
    if role == 'plant':
        return [Plant(ticks)]
    if role == 'controller':
        return [Controller()]
    node = Node(f'bare_{role}')
    source, target = {'current': ('odom', 'current'), 'guidance': ('odom', 'reference'),
                      'driver': ('command', 'setpoint')}[role]
    relay(node, source, target)
    return [node]


def run(roles: tuple[str, ...], ticks: int) -> float | None:
    """Runs ``roles`` in this process; returns the real-time factor when the plant is one."""
    rclpy.init()
    executor = make_executor()
    nodes = [n for role in roles for n in make_nodes(role, ticks)]
    slices = SpinSlices(nodes[0], 0.05)
    for node in nodes:
        executor.add_node(node)
    plant = next((n for n in nodes if isinstance(n, Plant)), None)
    gc.freeze()  # as the graph's nodes do
    try:
        if plant is None:
            # until SIGINT: rclpy's handler shuts the context down
            _spin_until(executor, slices, lambda: not rclpy.ok(), 1e9)
            return None
        if not _spin_until(executor, slices, plant.ready, 60.0):
            raise SystemExit('the bare chain did not come up within 60 s')
        _spin_until(executor, slices, lambda: False, 0.5)
        plant.start()
        if not _spin_until(executor, slices, lambda: plant.ended_s > 0.0, 300.0):
            raise SystemExit('the bare chain stalled')
        return ticks * TICK_S / (plant.ended_s - plant.started_s)
    except (KeyboardInterrupt, ExternalShutdownException):
        return None
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ticks', type=int, default=5000)
    parser.add_argument('--one-process', action='store_true')
    parser.add_argument('--domain-id', type=int, default=None)
    parser.add_argument('--role', choices=ROLES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.domain_id is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.role is not None:
        run((args.role,), args.ticks)
        return
    if args.one_process:
        rtf = run(ROLES, args.ticks)
    else:
        children = [subprocess.Popen([sys.executable, __file__, '--role', role,
                                      '--ticks', str(args.ticks)]) for role in ROLES[1:]]
        try:
            rtf = run(('plant',), args.ticks)
        finally:
            for child in children:
                child.send_signal(signal.SIGINT)
            for child in children:
                try:
                    child.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
    if rtf is None:
        raise SystemExit('interrupted')
    print(f'{rtf:.1f}')


if __name__ == '__main__':
    main()

"""A stopped node leaves its spin even when the executor does not return for the end of its
slice (a plant was seen in its spin 15 s after SIGINT on a loaded machine, and was killed):
the slice timer, still called, ends the spin by an exception once the stop has missed
STOP_MISSED_SLICES ends (runtime/executors.py SpinSlices)."""

import signal
from typing import Any

import rclpy
from rclpy.node import Node

from robosalmon_ros.runtime.executors import STOP_MISSED_SLICES
from robosalmon_ros.runtime.lifecycle import spin_nodes
from robosalmon_ros.runtime.signals import StopFlag

STUCK_FOR = 200  # timer calls a stuck executor makes before the test calls it hung


class StuckExecutor:
    """An executor whose spin never returns for its future, though it calls the node's
    timers: the slice timer's callback is what it runs."""

    def __init__(self, flag: StopFlag) -> None:
        self.flag = flag
        self.nodes: list[Node] = []
        self.calls = 0

    def add_node(self, node: Node) -> None:
        self.nodes.append(node)

    def create_task(self, _callback: Any) -> None:
        pass

    def shutdown(self) -> None:
        pass

    def spin_until_future_complete(self, _future: Any, timeout_sec: float) -> None:
        self.flag.stop = True  # a signal came, and the spin goes on regardless
        for _ in range(STUCK_FOR):
            for node in self.nodes:
                for timer in list(node.timers):
                    self.calls += 1
                    timer.callback()
        raise AssertionError('the stopped spin never ended')


def test_a_stopped_spin_the_executor_does_not_leave_ends_and_the_node_exits_0() -> None:
    context = rclpy.Context()
    rclpy.init(context=context)
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    flag = StopFlag()
    executor = StuckExecutor(flag)
    try:
        node = Node('stuck_spin', context=context)
        code = spin_nodes([node], executor=executor, flag=flag)  # type: ignore[arg-type]
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        rclpy.try_shutdown(context=context)
    assert code == 0
    assert executor.calls == STOP_MISSED_SLICES + 1  # the slice's own end, then the misses

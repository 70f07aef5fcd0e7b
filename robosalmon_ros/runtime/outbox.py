"""What a node sends: every publisher's messages in order, tried again while a reader does not
take them (:class:`Outbox`), and a lock-step node's answer to its last tick, sent again for a
repeated tick (:class:`TickAnswers`)."""

import time
from collections.abc import Callable
from typing import Any

from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node

from robosalmon_ros.interface.parameters import NODES
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.ticks import steady_clock

# wall seconds a message may wait to go out before the node reports an ERROR (the plant uses its
# stall_timeout_s parameter instead)
PUBLISH_STALL_S = 5.0
# wall seconds between the tries of a message that could not be published
PUBLISH_RETRY_S = 0.05
# messages a real-time node's outbox holds at most for one publisher (it keeps publishing): the
# oldest go first
PUBLISH_QUEUE_MAX = 1000
# node names of the commands' own nodes (robosalmon mission); with the schema's nodes, the graph
NOT_A_STRANGER = ('robosalmon_mission',)


class Outbox:
    """A node's messages, each publisher's in order; a publish that fails is tried again.

    A reliable keep-all writer whose reader does not take its messages (a suspended ``topic
    echo``) fills its history: publish blocks for the writer's max_blocking_time, then fails.
    The message and every later one of that publisher are kept and tried again every
    ``PUBLISH_RETRY_S`` (the other publishers go on); the node keeps its state and a lock-step
    tick waits. Past ``stall_s()`` it is an ERROR naming the topic and its readers (those not of
    the graph first); it clears when the messages go out again, and ``on_sent`` then runs (the
    plant's next tick).
    """

    def __init__(self, node: Node, diag: Diagnostics, lockstep: bool,
                 stall_s: Callable[[], float] = lambda: PUBLISH_STALL_S,
                 on_sent: Callable[[], object] | None = None) -> None:
        # lock-step messages are never dropped (a replay's open-loop stream may queue many; a
        # lost one would skip a tick); a real-time node keeps the newest PUBLISH_QUEUE_MAX
        self.max_queue = None if lockstep else PUBLISH_QUEUE_MAX
        self.node = node
        self.diag = diag
        self.stall_s = stall_s
        self.on_sent = on_sent
        self.pending: dict[Any, list[Any]] = {}  # publisher -> messages waiting
        self.failing_since: float | None = None
        self.failed_publishes = 0
        self.dropped = 0
        # runs only while messages wait (twenty idle calls a second in each node cost a
        # composed world 5 % of its CPU)
        self.timer = node.create_timer(PUBLISH_RETRY_S, self.flush, clock=steady_clock())
        self.timer.cancel()

    @property
    def blocked(self) -> bool:
        return bool(self.pending)

    def publish(self, pub: Any, msg: Any) -> None:
        """``pub.publish(msg)`` now, or after that publisher's messages still waiting."""
        queue = self.pending.get(pub)
        if queue is None:
            try:
                pub.publish(msg)
                return
            except RCLError:
                self.pending[pub] = queue = []
                self.timer.reset()
                self.failed(pub.topic_name)
        if self.max_queue is not None and len(queue) >= self.max_queue:
            queue.pop(0)
            self.dropped += 1
            self.diag.update(dropped_messages=self.dropped)
        queue.append(msg)

    def flush(self) -> None:
        if not self.pending:
            return
        for pub, queue in list(self.pending.items()):
            while queue:
                try:
                    pub.publish(queue[0])
                except RCLError:
                    self.failed(pub.topic_name)
                    break
                queue.pop(0)
            else:
                del self.pending[pub]
        if not self.pending:
            self.timer.cancel()
            self.failing_since = None
            self.diag.overlay('outbox', None)
            if self.on_sent is not None:
                self.on_sent()

    def failed(self, topic: str) -> None:
        self.failed_publishes += 1
        now = time.monotonic()
        if self.failing_since is None:
            self.failing_since = now
            self.node.get_logger().warning(
                f'cannot publish {topic}: a reader is not taking its messages? trying again')
        waited = now - self.failing_since
        if waited > self.stall_s() and 'outbox' not in self.diag.overlays:
            self.diag.update(failed_publishes=self.failed_publishes)
            self.diag.overlay('outbox', 2, f'cannot publish {topic} for {waited:.1f} s: a '
                              'reader is not taking its messages; its readers: '
                              f'{self.readers(topic)}')

    def readers(self, topic: str) -> str:
        """The topic's reader nodes, those that are not of the graph first."""
        names = []
        for info in self.node.get_subscriptions_info_by_topic(topic):
            ns = info.node_namespace.rstrip('/')
            known = info.node_name in NODES or info.node_name in NOT_A_STRANGER
            names.append((known, f'{ns}/{info.node_name}' + ('' if known else
                                                              ' (not of the graph)')))
        return ', '.join(name for _, name in sorted(names)) or 'none'


class TickAnswers:
    """A lock-step node's answer to its last tick, kept so that a repeated tick gets the same
    bytes again instead of a second step (which would advance the node's state twice).

    The plant sends odom(0) again while tick 0's inputs are missing (a peer that matched late
    lost the first one); ticks are told apart by their stamps. Only the last tick is a repeat:
    an older stamp (a plant started again, a bag played again) is a new tick, as before.
    """

    def __init__(self, outbox: Outbox | None = None) -> None:
        self.stamp_ns: int | None = None
        self.sent: list[tuple[Any, bytes]] = []
        self.outbox = outbox

    def publish(self, pub: Any, data: bytes) -> None:
        """A message that answers no tick (sent through the outbox, after what it holds)."""
        if self.outbox is None:
            pub.publish(data)
        else:
            self.outbox.publish(pub, data)

    def answered(self, stamp_ns: int) -> bool:
        """True when the tick of ``stamp_ns`` is the last one answered."""
        return stamp_ns == self.stamp_ns

    def repeat(self, stamp_ns: int) -> bool:
        """``answered(stamp_ns)``, and then the answer goes out again."""
        if not self.answered(stamp_ns):
            return False
        for pub, data in self.sent:
            self.publish(pub, data)
        return True

    def send(self, stamp_ns: int, pub: Any, data: bytes) -> None:
        """Publish ``data`` (serialized) as part of the answer to the tick of ``stamp_ns``."""
        if stamp_ns != self.stamp_ns:
            self.stamp_ns = stamp_ns
            self.sent = []
        self.sent.append((pub, data))
        self.publish(pub, data)

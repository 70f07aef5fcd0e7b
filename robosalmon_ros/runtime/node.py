"""What every RoboSalmon node shares: QoS, tick stamps, parameter declaration, diagnostics, main().

Kept free of physics: the nodes only translate between messages and the core.
"""

import contextlib
import faulthandler
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, ClassVar, TypeVar

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.warmup import warm_up
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.parameters import NODES
from robosalmon_ros.interface.topics import (
    Topic,
    interface_class,
)
from robosalmon_ros.runtime.dds import type_propagation_problem
from robosalmon_ros.runtime.parameters import StartupError
from robosalmon_ros.runtime.signals import StopFlag as StopFlag  # nodes import it from here
from robosalmon_ros.runtime.supervisor import hold_to_loopback
from robosalmon_ros.runtime.teardown import TeardownWatchdog

STEADY = ClockType.STEADY_TIME
T = TypeVar('T')
NS_PER_S = 1_000_000_000


message_class = interface_class


def unmatched(node: Node, links: Iterable[tuple[str, int, int]]) -> list[str]:
    """The links the graph does not show yet, each ``(topic, at least N publishers, at least M
    subscribers)``, named with the counts the graph shows: the one readiness check of the
    commands and the plant's start barrier."""
    missing = []
    for topic, pubs, subs in links:
        have_pubs, have_subs = node.count_publishers(topic), node.count_subscribers(topic)
        if have_pubs < pubs or have_subs < subs:
            missing.append(f'{topic} ({have_pubs}/{pubs} publishers, {have_subs}/{subs} '
                           'subscribers)')
    return missing


def advertise(node: Node, topic: Topic,
              event_callbacks: PublisherEventCallbacks | None = None) -> Any:
    """A publisher on a registry topic, with its type and QoS."""
    return node.create_publisher(topic.msg_type, topic.name, topic.qos,
                                 event_callbacks=event_callbacks)


def subscribe(node: Node, topic: Topic, callback: Callable[[Any], None], raw: bool = False
              ) -> Any:
    """A subscription to a registry topic, with its type and QoS (``raw``: the CDR bytes)."""
    return node.create_subscription(topic.msg_type, topic.name, callback, topic.qos, raw=raw)


def steady_clock() -> Clock:
    """A wall clock that sim time never touches (time-outs, diagnostics cadence)."""
    return Clock(clock_type=STEADY)


def tick_ns(tick_hz: float) -> int:
    """Length of one tick in integer nanoseconds (tick k is stamped k * tick_ns exactly)."""
    return round(NS_PER_S / tick_hz)


# a lock-step input stamped further ahead of its node's tick than this is ignored (a garbage
# stamp): the plant advances one tick at a time, and a node would keep it, or step to it, for ever
MAX_TICKS_AHEAD = 1000


def tick_of(stamp_ns: int, tick_len_ns: int) -> int:
    """The tick a lock-step stamp belongs to (stamps are k * tick_len_ns; rounding absorbs a
    stamp that went through floating point)."""
    return round(stamp_ns / tick_len_ns)


class RunTime:
    """Seconds since the run began, from message stamps (schedules, log lines): a lock-step
    stamp is sim time from tick 0 already; a real-time stamp is the wall clock, counted from
    the first one seen."""

    def __init__(self, lockstep: bool) -> None:
        self.lockstep = lockstep
        self.first_ns: int | None = None

    def seconds(self, stamp_ns: int) -> float:
        if self.lockstep:
            return stamp_ns * 1e-9
        if self.first_ns is None:
            self.first_ns = stamp_ns
        return (stamp_ns - self.first_ns) * 1e-9


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


# wall seconds between the checks of a node's streams in the graph (a second publisher is
# reported within this of its discovery)
GRAPH_CHECK_S = 0.25
# a second publisher of a lock-step stream is a WARN at once and an ERROR once it has lasted this
# long: the endpoints of a node that was killed linger until its participant's lease ends (Fast
# DDS: 20 s), and a node started again in that time must not look like a second plant
SECOND_PUBLISHER_ERROR_S = 25.0
# what the graph calls an endpoint's node until its node is discovered (a moment after the
# endpoint): a status that names nodes waits for the name
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
# a WARN about one bad input (Diagnostics.ignored) clears this long after its last cause, when
# no good input has cleared it sooner; the status then says what it said before
PASSING_HOLD_S = 1.0


def node_names(infos: Iterable[Any]) -> str:
    """The nodes of endpoint infos, as /namespace/name."""
    return ', '.join(sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos))


def is_own_endpoint(node: Node, info: Any) -> bool:
    """Whether the endpoint info (of get_publishers_info_by_topic, say) is ``node``'s."""
    return bool((info.node_name, info.node_namespace) == (node.get_name(), node.get_namespace()))


class Diagnostics:
    """One DiagnosticStatus ``<namespace>/<node>`` on /diagnostics, at 1 Hz (wall clock) and at
    once whenever the level changes.

    The node's own status (:meth:`set`) and the problems the runtime finds for it (a second
    publisher, a message that cannot go out: :meth:`overlay`) are kept apart; the report gives
    the worst of them, so that neither hides nor clears the other.
    """

    LEVELS: ClassVar[dict[bytes, str]] = {
        DiagnosticStatus.OK: 'OK', DiagnosticStatus.WARN: 'WARN',
        DiagnosticStatus.ERROR: 'ERROR', DiagnosticStatus.STALE: 'STALE',
    }

    def __init__(self, node: Node, hardware_id: str = 'robosalmon_sim') -> None:
        self.node = node
        ns = node.get_namespace().rstrip('/')
        self.name = f'{ns}/{node.get_name()}'
        self.hardware_id = hardware_id
        self.level = DiagnosticStatus.OK  # the node's own status
        self.message = 'starting'
        self.values: dict[str, object] = {}
        self.overlays: dict[str, tuple[bytes, str]] = {}
        self.ok_message = 'running'  # what the status says again when a passing WARN ends
        self.passing_at: float | None = None
        self.unsent = False
        self.multi_since: dict[str, float] = {}  # topic -> first seen with two publishers
        self.pub = advertise(node, topics.DIAGNOSTICS)
        self.timer = node.create_timer(1.0, self.publish, clock=steady_clock())
        # the graph's topics by resolved name, and those with one publisher each
        self.registry = {node.resolve_topic_name(t.name): t for t in topics.TOPICS}
        self.single_writer = {node.resolve_topic_name(t.name) for t in topics.SINGLE_WRITER}
        self.watch_timer = node.create_timer(GRAPH_CHECK_S, self.watch, clock=steady_clock())

    def effective(self) -> tuple[bytes, str]:
        """The level and message reported: the worst of the node's status and the overlays."""
        worst = max((self.level, *(level for level, _ in self.overlays.values())))
        if worst == self.level and (worst == DiagnosticStatus.OK or not any(
                level == worst for level, _ in self.overlays.values())):
            return self.level, self.message
        texts = [text for level, text in self.overlays.values() if level == worst]
        if self.level == worst:
            texts.insert(0, self.message)
        return worst, '; '.join(texts)

    def _changed(self, before: tuple[bytes, str]) -> None:
        after = self.effective()
        if after[0] != before[0]:
            if after[0] != DiagnosticStatus.OK:
                self.node.get_logger().warning(f'{self.LEVELS.get(after[0], "?")}: {after[1]}')
            self.publish()
        elif after[1] != before[1]:
            self.unsent = True  # out within GRAPH_CHECK_S: a burst of messages is no burst

    def set(self, level: bytes | int, message: str, **values: object) -> None:
        """The node's own status."""
        self._set(level, message, False, values)

    def ignored(self, message: str, **values: object) -> None:
        """A WARN about one bad input (ignored, clamped, rejected): it clears PASSING_HOLD_S
        after the last one (a good input may clear it sooner)."""
        self._set(1, message, True, values)

    def _set(self, level: bytes | int, message: str, passing: bool,
             values: dict[str, object]) -> None:
        before = self.effective()
        level_byte = level if isinstance(level, bytes) else bytes([level])
        if level_byte == DiagnosticStatus.OK:
            self.ok_message = message
        self.passing_at = time.monotonic() if passing else None
        self.level = level_byte
        self.message = message
        self.values.update(values)
        self._changed(before)

    def overlay(self, key: str, level: bytes | int | None, message: str = '') -> None:
        """A problem the runtime finds for the node (``key``: its source), or None when it is
        over."""
        before = self.effective()
        if level is None:
            self.overlays.pop(key, None)
        else:
            self.overlays[key] = (level if isinstance(level, bytes) else bytes([level]),
                                  message)
        self._changed(before)

    def clear_warning(self, *prefixes: str, message: str = 'running') -> None:
        """Back to OK once the input that caused a WARN (its message starts with one of
        ``prefixes``) is good again: a warning clears when the bad input stops."""
        if self.level == DiagnosticStatus.WARN and self.message.startswith(prefixes):
            self.set(0, message)

    def update(self, **values: object) -> None:
        """Values for the next report (formatted when published: cheap to call every tick)."""
        self.values.update(values)

    def decoded(self, decode: Callable[[bytes], T], data: bytes, what: str) -> T | None:
        """``decode(data)``, or None with a passing WARN naming ``what`` when the bytes are
        malformed or the frames wrong (the caller keeps its last safe state)."""
        try:
            return decode(data)
        except RoboSalmonError as exc:
            self.ignored(f'ignored {what}: {exc}')
            return None

    def watch(self) -> None:
        """Four times a second: a passing WARN that is over clears, the graph is checked, a
        new message goes out."""
        if (self.passing_at is not None and self.level == DiagnosticStatus.WARN
                and time.monotonic() - self.passing_at > PASSING_HOLD_S):
            self.set(0, self.ok_message)
        self.check_graph()
        if self.unsent:
            self.publish()

    def check_graph(self) -> None:
        """What the graph shows on the node's topics (those it publishes or reads): a second
        publisher of a lock-step stream (two plants, two drivers: the ticks would mix) is a WARN
        and, past SECOND_PUBLISHER_ERROR_S, an ERROR; a publisher of another type a WARN (it
        matches no reader, but it is somebody's mistake). Both name the publishers' nodes and
        clear when they go."""
        mine = ({pub.topic_name for pub in self.node.publishers}
                | {sub.topic_name for sub in self.node.subscriptions})
        problems: list[tuple[int, str]] = []
        now = time.monotonic()
        for name in sorted(mine & self.registry.keys()):
            expected = self.registry[name].type_name
            infos = self.node.get_publishers_info_by_topic(name)
            right = [i for i in infos if i.topic_type == expected]
            wrong = [i for i in infos if i.topic_type != expected]
            if len(right) > 1 and name in self.single_writer:
                since = self.multi_since.setdefault(name, now)
                level = 2 if now - since > SECOND_PUBLISHER_ERROR_S else 1
                problems.append((level, f'{name} has {len(right)} publishers '
                                        f'({node_names(right)}); a lock-step stream takes one'))
            else:
                self.multi_since.pop(name, None)
            if wrong:
                types = ', '.join(sorted({i.topic_type for i in wrong}))
                problems.append((1, f'{name} has a publisher of {types} ({node_names(wrong)}); '
                                    f'the topic carries {expected}'))
        if problems:
            found = (bytes([max(level for level, _ in problems)]),
                     'graph: ' + '; '.join(text for _, text in problems))
            if self.overlays.get('graph') != found:
                self.overlay('graph', *found)
        elif 'graph' in self.overlays:
            self.overlay('graph', None)

    @staticmethod
    def text(value: object) -> str:
        return f'{value:.6g}' if isinstance(value, float) else str(value)

    def publish(self) -> None:
        self.unsent = False
        level, message = self.effective()
        status = DiagnosticStatus(
            level=level, name=self.name, message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=self.text(v)) for k, v in self.values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(array)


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
        self.timer = node.create_timer(PUBLISH_RETRY_S, self.flush, clock=steady_clock())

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


def make_executor(context: rclpy.Context | None = None) -> rclpy.executors.Executor:
    """The events executor (of ``context``, default the global one): several times the
    single-threaded executor's message rate."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def spin_slices_until(executor: rclpy.executors.Executor, slices: 'SpinSlices',
                      predicate: Callable[[], bool], timeout_s: float) -> bool:
    """Spin in slices until ``predicate()`` or the time-out (wall clock); True when it held."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        slices.spin(executor)
    return True


# slice ends a stopped spin may miss before it is ended by an exception from the slice timer
STOP_MISSED_SLICES = 5


class SliceOverrun(ExternalShutdownException):
    """A stop the executor did not return for: raised by the slice timer's callback, which the
    executor passes on out of its spin."""


class SpinSlices:
    """Spins an executor in slices of wall time that a steady-clock timer on ``node`` ends.

    Not spin_once: this rclpy's EventsExecutor returns to Python after every callback in
    spin_once (and checks the context each time), about 6 us a delivery, while
    spin_until_future_complete stays in C++ between callbacks. Its timeout is no bound under
    load (it returns only when the queue runs dry), so the timer completes the future.

    ``stopped``: once it is true, a slice whose end the executor did not return for (seen on a
    loaded machine: a plant still in its spin 15 s after SIGINT, its slice long complete) is
    left by raising SliceOverrun from the timer, after STOP_MISSED_SLICES ends.
    """

    def __init__(self, node: Node, period_s: float,
                 stopped: Callable[[], bool] | None = None) -> None:
        self.period_s = period_s
        self.future: Future[None] = Future()
        self.stopped = stopped
        self.missed = 0
        self.timer = node.create_timer(period_s, self.end_slice, clock=steady_clock())

    def end_slice(self) -> None:
        if not self.future.done():
            self.future.set_result(None)
            return
        if self.stopped is not None and self.stopped():
            self.missed += 1
            if self.missed >= STOP_MISSED_SLICES:
                raise SliceOverrun(f'the executor did not return from a stopped spin for '
                                   f'{self.missed} slices of {self.period_s:g} s')

    def spin(self, executor: rclpy.executors.Executor) -> None:
        """Run callbacks until the next timer tick (at most ``period_s``, about)."""
        self.future = Future()
        self.missed = 0
        executor.spin_until_future_complete(self.future, timeout_sec=self.period_s)


class ClosingNode(Node):
    """A node that holds something of its own (a bag, serial ports, a thread): ``release`` lets
    it go, once, before rclpy's teardown; destroy_node releases it too, for callers that skip
    ``close``."""

    _closed = False

    def release(self) -> None:
        """Close what the node owns; runs once (by ``close``)."""

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.release()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def spin_nodes(nodes: Sequence[Node], executor: rclpy.executors.Executor | None = None,
               flag: StopFlag | None = None, exit_code: Callable[[], int] = lambda: 0) -> int:
    """Spin until SIGINT/SIGTERM, then tear down; returns ``exit_code()`` (0 by default).

    A loop of short slices, not spin(): this rclpy's EventsExecutor.spin() neither fires timers
    nor returns on a signal. ``nodes`` holds at least one node; the first carries the slice
    timer.
    """
    executor = executor or make_executor()
    context = nodes[0].context
    flag = flag or StopFlag()
    flag.install()
    slices = SpinSlices(nodes[0], 0.1, stopped=lambda: flag.stop)
    # queued, not called: the handler may interrupt the future's own lock
    flag.on_stop = lambda: executor.create_task(slices.end_slice)
    for node in nodes:
        executor.add_node(node)
    # everything built so far lives as long as the node: keep it out of the collector's scans
    gc.freeze()
    try:
        while not flag.stop and rclpy.ok(context=context):
            slices.spin(executor)
    except SliceOverrun as exc:
        nodes[0].get_logger().warning(f'{exc}: left it to stop')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        flag.on_stop = None  # a later signal has no slice to end
        executor.shutdown()
        tear_down(nodes, exit_code)
    return exit_code()


def tear_down(nodes: Sequence[Node], exit_code: Callable[[], int]) -> None:
    """Release what the nodes own (``ClosingNode.close``, untimed), then destroy them and shut
    their context down under a TeardownWatchdog armed with ``exit_code()``."""
    for node in nodes:
        if isinstance(node, ClosingNode):
            node.close()
    # what the nodes own is closed: only rclpy's teardown is left, which may hang
    watchdog = TeardownWatchdog()
    watchdog.arm(exit_code())
    try:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=nodes[0].context)
    finally:
        watchdog.disarm()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             flag: StopFlag | None = None, exit_code: Callable[[], int] = lambda: 0,
             kernels: bool = False) -> int:
    """main() of a node executable: init, build the node, spin, and on SIGINT/SIGTERM exit with
    ``exit_code()`` (0 by default). ``kernels``: the node runs the core's compiled steps, which
    are loaded before anything else.

    A start-up error (a parameter out of range, an inconsistent configuration) is printed and
    gives exit code 2. A node that ends by itself sets ``flag.stop``.
    """
    flag = flag or StopFlag()
    flag.install()
    if early_stop_requested():
        return exit_code()  # told to stop while it was still loading: it never started
    hold_to_loopback(os.environ)
    problem = type_propagation_problem(os.environ)
    if problem:
        print(f'[WARN] {problem}', file=sys.stderr)
    # SIGUSR1 writes every thread's stack to stderr: the mission sends it to a node that does
    # not stop, before it kills it
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        rclpy.init(args=list(sys.argv if args is None else args),
                   signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # arguments rcl cannot parse (--ros-args, a params file)
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f'[ERROR] start-up failed: bad ROS arguments: {reason}', file=sys.stderr)
        return 2
    try:
        node = factory()
    except (StartupError, RoboSalmonError) as exc:
        print(f'[ERROR] start-up failed: {exc}', file=sys.stderr)
        # the context destroys the half-built node, whose destroy_node may trip over what
        # __init__ never set: nothing of it is needed any more
        with contextlib.suppress(Exception):
            rclpy.try_shutdown()
        return 2
    if kernels and not flag.stop:
        # the compiled steps load now, not at the first tick, which they would make late by
        # 0.3 s (a watchdog downstream counts it against a real-time graph); after the node's
        # parameters were checked, so that a refused start-up does not wait for them, and
        # while DDS discovers the node's peers
        warm_up()
    if flag.stop:
        tear_down([node], exit_code)
        return exit_code()
    return spin_nodes([node], flag=flag, exit_code=exit_code)


def early_stop_requested() -> bool:
    """True when SIGINT or SIGTERM came while the node executable was still importing (the
    handler robosalmon_ros.nodes installs first remembers it)."""
    from robosalmon_ros import nodes

    return bool(nodes.EARLY_STOP)


def wall_seconds() -> float:
    return time.monotonic()

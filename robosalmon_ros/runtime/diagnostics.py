"""A node's status on /diagnostics: its own and the problems the runtime finds for it (a
second publisher of a lock-step stream, a publisher of another type, a message that cannot go
out)."""

import os
import socket
import time
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, TypeVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.interface import topics
from robosalmon_ros.runtime.endpoints import advertise, endpoint_node, node_names
from robosalmon_ros.runtime.ticks import steady_clock

T = TypeVar('T')

# wall seconds between the checks of a node's streams in the graph (a second publisher is
# reported within this of its discovery)
GRAPH_CHECK_S = 0.25
# wall seconds a topic's clean look at its publishers holds while their count stays the same
GRAPH_RELOOK_S = 5.0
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
# every status's values say the node's host and process (Whereabouts reads them)
HOST_KEY = 'host'
PID_KEY = 'pid'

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
        # where the node runs: a status naming another node (a second writer) says where
        self.values: dict[str, object] = {HOST_KEY: socket.gethostname(), PID_KEY: os.getpid()}
        self.overlays: dict[str, tuple[bytes, str]] = {}
        self.ok_message = 'running'  # what the status says again when a passing WARN ends
        self.passing_at: float | None = None
        self.unsent = False
        self.multi_since: dict[str, float] = {}  # topic -> first seen with two publishers
        # topic -> (its publishers, when) at the last look at their details that found nothing
        # wrong; (-1, when) after one that did
        self.looked: dict[str, tuple[int, float]] = {}
        # where the writers run, from their statuses: read once a second writer shows (every
        # node reading every status would cost the graph more than it tells)
        self.whereabouts: Whereabouts | None = None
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
        # the publishers of each of the node's topics known to be of the right type: its own,
        # and those matched to its subscription
        known: dict[str, int] = {}
        for pub in self.node.publishers:
            known[pub.topic_name] = known.get(pub.topic_name, 0) + 1
        for sub in self.node.subscriptions:
            known[sub.topic_name] = max(known.get(sub.topic_name, 0), sub.get_publisher_count())
        problems: list[tuple[int, str]] = []
        now = time.monotonic()
        for name in sorted(known.keys() & self.registry.keys()):
            expected = self.registry[name].type_name
            if self.nothing_new(name, known[name], now):
                self.multi_since.pop(name, None)
                continue
            infos = self.node.get_publishers_info_by_topic(name)
            right = [i for i in infos if i.topic_type == expected]
            wrong = [i for i in infos if i.topic_type != expected]
            clean = not wrong and (len(right) <= 1 or name not in self.single_writer)
            self.looked[name] = (len(infos), now) if clean else (-1, now)
            if len(right) > 1 and name in self.single_writer:
                since = self.multi_since.setdefault(name, now)
                level = 2 if now - since > SECOND_PUBLISHER_ERROR_S else 1
                if self.whereabouts is None:
                    self.whereabouts = Whereabouts(self.node)
                problems.append((level, f'{name} has {len(right)} publishers '
                                        f'({self.whereabouts.names(right)}); a lock-step '
                                        'stream takes one'))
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

    def nothing_new(self, name: str, known: int, now: float) -> bool:
        """Whether topic ``name`` needs no look at its publishers' details (each costs
        microseconds an endpoint: built for every topic four times a second they were 40 % of
        a three-fish world's CPU): every publisher the graph counts is one of the ``known``
        of the right type, one at most on a lock-step stream; or the count is that of the last
        clean look, less than GRAPH_RELOOK_S ago (a writer gone and another come between two
        checks still shows within that)."""
        total = self.node.count_publishers(name)
        if total == known and (total <= 1 or name not in self.single_writer):
            return True
        count, at = self.looked.get(name, (-1, 0.0))
        return count == total and now - at < GRAPH_RELOOK_S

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


class Whereabouts:
    """The host and pid of this project's nodes, from their statuses on /diagnostics (each
    says its ``HOST_KEY`` and ``PID_KEY``): what a status naming another node adds."""

    # a place not heard from for this long is forgotten (a node of that name that went)
    HOLD_S: ClassVar[float] = 10.0

    def __init__(self, node: Node | None = None) -> None:
        """``node``: the statuses are read by a subscription of its own; without, a node that
        reads /diagnostics already passes each message to :meth:`take`."""
        # '/namespace/node' -> 'host H, pid P' -> when last heard: two nodes of one name (two
        # vehicles in one namespace) are two places
        self.known: dict[str, dict[str, float]] = {}
        if node is not None:
            node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self.take,
                                     topics.DIAGNOSTICS.qos)

    def take(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if HOST_KEY in values and PID_KEY in values:
                name = status.name if status.name.startswith('/') else f'/{status.name}'
                places = self.known.setdefault(name, {})
                places[f'host {values[HOST_KEY]}, pid {values[PID_KEY]}'] = now
                for place, seen in list(places.items()):
                    if now - seen > self.HOLD_S:
                        del places[place]

    def names(self, infos: Iterable[Any]) -> str:
        """The nodes of endpoint infos, as /namespace/name (host H, pid P) where known; the
        places of the nodes of one name go one to each of its endpoints."""
        by_name: dict[str, int] = {}
        for info in infos:
            name = endpoint_node(info)
            by_name[name] = by_name.get(name, 0) + 1
        named = []
        for name, count in by_name.items():
            places = sorted(self.known.get(name, {}))
            for i in range(count):
                named.append(f'{name} ({places[i]})' if i < len(places) else name)
        return ', '.join(sorted(named))

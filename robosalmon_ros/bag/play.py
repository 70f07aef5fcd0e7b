"""What a replay plays and when: topic selection, remapping and the timeline (no rclpy).

The timeline: message i goes out at ``wall_start + (log_i - log_first) / rate`` (absolute
deadlines, so scheduling errors do not add up), where ``log_first`` is the first log time at or
after the start offset. Messages of latched (transient-local) topics older than that go out at
once before the timeline starts, so the state they carry (a mission's waypoints) is in place
before the first stream message. A gap in the log times longer than ``MAX_GAP_NS`` (a clock
jump, a damaged time) is not waited for: the timeline shifts by it, and the jump is noted.
"""

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import yaml

from robosalmon_ros.bag.reader import Bag, BagMessage, BagTopic
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.units import NS_PER_S
from robosalmon_ros.interface.topics import CLOCK

MAX_GAP_NS = 10 * NS_PER_S  # of log time: longer gaps are played without the wait
# a /clock past this does not fit builtin_interfaces/Time (int32 seconds)
CLOCK_MAX_NS = (2**31 - 1) * NS_PER_S + NS_PER_S - 1
MAX_DEPTH = 10_000  # a recorded QoS depth beyond this is damage, not a history to keep


class PlayError(RoboSalmonError):
    """A replay that cannot be set up (a bad remap rule, nothing to play)."""


@dataclass(frozen=True)
class Remap:
    """``old:=new``: a topic equal to ``old``, or under ``old/``, is renamed."""

    old: str
    new: str

    def apply(self, topic: str) -> str | None:
        if topic == self.old:
            return self.new
        if topic.startswith(self.old.rstrip('/') + '/'):
            return self.new.rstrip('/') + topic[len(self.old.rstrip('/')):]
        return None


def parse_remaps(rules: Iterable[str]) -> tuple[Remap, ...]:
    out = []
    for rule in rules:
        if not rule:
            continue
        old, sep, new = rule.partition(':=')
        if not sep or not old.startswith('/') or not new.startswith('/'):
            raise PlayError(f'remap {rule!r}: expected /old:=/new (absolute names)')
        out.append(Remap(old, new))
    return tuple(out)


def remapped(topic: str, remaps: Sequence[Remap]) -> str:
    for rule in remaps:
        new = rule.apply(topic)
        if new is not None:
            return new
    return topic


def _profiles(topic: BagTopic) -> list[dict[str, object]]:
    """The recorded publishers' QoS profiles; none when the text is not a YAML list of them."""
    try:
        profiles = yaml.safe_load(topic.offered_qos_profiles)
    except (yaml.YAMLError, RecursionError):  # RecursionError: nested deeper than parsable
        return []
    return [p for p in profiles if isinstance(p, dict)] if isinstance(profiles, list) else []


def is_latched(topic: BagTopic) -> bool:
    """True when every recorded publisher offered transient-local durability."""
    profiles = _profiles(topic)
    return bool(profiles) and all(
        str(p.get('durability', '')).lower() == 'transient_local' for p in profiles)


def recorded_depth(topic: BagTopic) -> int:
    depths = [1]
    for p in _profiles(topic):
        depth = p.get('depth', 1)
        if isinstance(depth, int | float | str):
            try:
                depths.append(int(depth))
            except (ValueError, OverflowError):  # not a number, or inf
                continue
    return min(max(depths), MAX_DEPTH)


def select_topics(bag: Bag, wanted: Iterable[str], skip_clock: bool) -> tuple[
        list[BagTopic], list[str]]:
    """The bag's topics to play (all when ``wanted`` is empty) and the wanted ones it lacks."""
    names = [w for w in wanted if w]
    recorded = bag.topics
    missing = [n for n in names if n not in recorded]
    chosen = [t for name, t in recorded.items()
              if (not names or name in names) and not (skip_clock and name == CLOCK.name)]
    return chosen, missing


@dataclass
class Timeline:
    """When each message goes out: from which log time it runs, at which rate, and the gaps
    too long to wait for (called in log-time order)."""

    start_ns: int  # log time played at wall_start
    rate: float
    jumps: list[tuple[int, int]] = field(default_factory=list)  # (log time after, gap), ns
    _skipped_ns: int = 0
    _last_ns: int | None = None

    def deadline_s(self, wall_start_s: float, log_time_ns: int) -> float:
        last = self.start_ns if self._last_ns is None else self._last_ns
        if log_time_ns - last > MAX_GAP_NS:
            self._skipped_ns += log_time_ns - last
            self.jumps.append((log_time_ns, log_time_ns - last))
        self._last_ns = log_time_ns
        return wall_start_s + (log_time_ns - self.start_ns - self._skipped_ns) / NS_PER_S / (
            self.rate)


def describe_jump(log_time_ns: int, gap_ns: int) -> str:
    return (f'the log time jumps by {gap_ns / NS_PER_S:.6g} s to {log_time_ns / NS_PER_S:.6g} s:'
            ' played without the wait')


def split_latched(messages: Iterable[BagMessage], latched: set[str], offset_ns: int
                  ) -> tuple[list[BagMessage], Iterator[BagMessage], int | None]:
    """(latched messages to send before the timeline, the timeline's messages, its first log
    time; None when nothing is left to play).

    ``offset_ns`` counts from the bag's first message. The timeline starts at the first message
    at or after the offset that is not latched; latched messages before it go out first.
    """
    stream = iter(messages)
    before: list[BagMessage] = []
    first_ns: int | None = None
    head: BagMessage | None = None
    for msg in stream:
        if first_ns is None:
            first_ns = msg.log_time_ns
        if msg.log_time_ns - first_ns < offset_ns or msg.topic in latched:
            if msg.topic in latched:
                before.append(msg)
            continue
        head = msg
        break
    if head is None:
        return before, iter(()), None
    return before, _chain(head, stream), head.log_time_ns


def _chain(head: BagMessage, rest: Iterator[BagMessage]) -> Iterator[BagMessage]:
    yield head
    yield from rest

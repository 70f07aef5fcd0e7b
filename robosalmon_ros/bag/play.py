"""What a replay plays and when: topic selection, remapping and the timeline (no rclpy).

The timeline: message i goes out at ``wall_start + (log_i - log_first) / rate`` (absolute
deadlines, so scheduling errors do not add up), where ``log_first`` is the first log time at or
after the start offset. Messages of latched (transient-local) topics older than that go out at
once before the timeline starts, so the state they carry (a mission's waypoints) is in place
before the first stream message.
"""

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import yaml

from robosalmon_ros.bag.reader import Bag, BagMessage, BagTopic
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.interface.topics import CLOCK

NS_PER_S = 1_000_000_000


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


def is_latched(topic: BagTopic) -> bool:
    """True when every recorded publisher offered transient-local durability."""
    try:
        profiles = yaml.safe_load(topic.offered_qos_profiles) or []
    except yaml.YAMLError:
        return False
    return bool(profiles) and all(
        isinstance(p, dict) and str(p.get('durability', '')).lower() == 'transient_local'
        for p in profiles)


def recorded_depth(topic: BagTopic) -> int:
    try:
        profiles = yaml.safe_load(topic.offered_qos_profiles) or []
        return max([int(p.get('depth', 1)) for p in profiles if isinstance(p, dict)] + [1])
    except (yaml.YAMLError, TypeError, ValueError):
        return 1


def select_topics(bag: Bag, wanted: Iterable[str], skip_clock: bool) -> tuple[
        list[BagTopic], list[str]]:
    """The bag's topics to play (all when ``wanted`` is empty) and the wanted ones it lacks."""
    names = [w for w in wanted if w]
    recorded = bag.topics
    missing = [n for n in names if n not in recorded]
    chosen = [t for name, t in recorded.items()
              if (not names or name in names) and not (skip_clock and name == CLOCK.name)]
    return chosen, missing


@dataclass(frozen=True)
class Timeline:
    """Which messages go out before the timeline and from which log time it runs."""

    start_ns: int  # log time played at wall_start
    rate: float

    def deadline_s(self, wall_start_s: float, log_time_ns: int) -> float:
        return wall_start_s + (log_time_ns - self.start_ns) / NS_PER_S / self.rate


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

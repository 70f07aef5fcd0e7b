"""mcap_recorder: records the graph's topics to an MCAP bag in rosbag2 layout.

Raw (serialized) subscriptions, so nothing is decoded on the hot path. Topics are discovered
every ``discovery_period_s`` (topics that appear later are picked up); the default set is every
topic but ``/parameter_events``, ``/rosout`` and hidden ones, or the ``topics`` list. Each topic
is subscribed reliable when all its publishers are (else best effort), transient-local when all
are, keep-all. ``log_time`` is the node's clock (sim time with ``use_sim_time``), refined by the
header stamp for stamped types (``/clock`` goes out only every few ticks); ``publish_time`` equals
it. SIGINT/SIGTERM finalize the bag; a write error (unwritable folder,
full disk) is an ERROR, and the executable exits 1 with what was written intact (composed into a
bigger process, the recorder only stops recording: ``failed`` says why).
"""

import time
from collections import Counter
from pathlib import Path
from typing import Any

import yaml
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.topic_endpoint_info import TopicEndpointInfo

from robosalmon_ros.bag.msgdef import MessageDefinitionError, starts_with_header
from robosalmon_ros.bag.writer import BagError, BagWriter, TopicInfo
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.schema import absolute_namespace
from robosalmon_ros.interface.topics import interface_class
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.lifecycle import ClosingNode, run_node
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.ticks import steady_clock

EXCLUDED = ('/parameter_events', '/rosout')
# wall seconds a topic with a name of the graph's waits for a publisher of the registry's type
REGISTRY_TYPE_WAIT_S = 30.0
MIXED_TYPES = 'publishers of another type: '
# a stamp may lead the node's sim clock by this much (the plant publishes /clock every few ticks)
STAMP_LEAD_NS = 1_000_000_000
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}



def recorded_type(topic: str, infos: list[TopicEndpointInfo], waited_s: float) -> str | None:
    """The type a topic is recorded as: for a name of the graph's topics, the registry's (a
    publisher of another type does not decide it: the topic waits up to REGISTRY_TYPE_WAIT_S
    for the right one, then a topic of that name in another graph is taken as it is); else the
    type most of its publishers have. None: not yet."""
    known = topics.registry_topic(topic)
    if known is not None and any(i.topic_type == known.type_name for i in infos):
        return known.type_name
    if known is not None and waited_s < REGISTRY_TYPE_WAIT_S:
        return None
    counts = Counter(i.topic_type for i in infos)
    return min(counts, key=lambda t: (-counts[t], t)) if counts else None


def qos_yaml(infos: list[TopicEndpointInfo]) -> str:
    """The publishers' QoS as rosbag2's ``offered_qos_profiles`` (metadata version 9)."""
    def name(value: Any) -> str:
        return str(getattr(value, 'name', value)).lower()

    profiles = []
    for info in infos:
        q = info.qos_profile
        profiles.append({
            'history': name(q.history), 'depth': int(q.depth),
            'reliability': name(q.reliability), 'durability': name(q.durability),
            'deadline': _INFINITE, 'lifespan': _INFINITE, 'liveliness': name(q.liveliness),
            'liveliness_lease_duration': _INFINITE, 'avoid_ros_namespace_conventions': False,
        })
    return yaml.safe_dump(profiles, sort_keys=False) if profiles else ''


def subscription_qos(infos: list[TopicEndpointInfo]) -> QoSProfile:
    """Keep-all, compatible with every publisher: reliable or transient-local only when all
    of them offer it."""
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL, depth=1000,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class McapRecorder(ClosingNode):
    """Raw subscriptions to the graph's topics, written to one rosbag2 MCAP bag."""

    def __init__(self, flag: StopFlag | None = None, **kwargs: Any) -> None:
        super().__init__('mcap_recorder', **kwargs)
        # destroy_node may come before the rest of __init__ (a bad parameter, no bag)
        self.failed: str | None = None
        self.opened: BagWriter | None = None
        # the executable stops its own process on a write error; composed in a bigger process
        # (robosalmon mission --single-process) the recorder stops recording and says so
        self.flag = flag
        self.table = ParamTable(self, 'mcap_recorder')
        p = self.table.values()
        wanted = [t for t in p['topics'] if t]
        self.wanted = {self.resolve_topic_name(t) for t in wanted} if wanted else None
        # one vehicle's topics (several fish in one domain), with the world's
        self.namespaces = [absolute_namespace('namespaces', ns) for ns in p['namespaces'] if ns]
        self.diag = Diagnostics(self, hardware_id='robosalmon_recorder')
        try:
            self.bag = BagWriter(self.resolve_path(p['output']),
                                 flush_period_s=p['flush_period_s'])
        except BagError as exc:
            raise StartupError(str(exc)) from None
        self.opened = self.bag
        self.recording: dict[str, TopicInfo] = {}
        self.first_seen: dict[str, float] = {}  # topic -> when discovery first saw it
        self.get_logger().info(f'recording to {self.bag.directory}')
        self.diag.set(0, f'recording to {self.bag.directory}', messages=0)
        wall = steady_clock()
        self.create_timer(p['discovery_period_s'], self.discover, clock=wall)
        self.create_timer(min(0.25, p['flush_period_s'] / 2), self.flush, clock=wall)
        self.discover()

    @staticmethod
    def resolve_path(output: str) -> Path:
        return Path(output).expanduser().resolve()

    def discover(self) -> None:
        if self.failed:
            return
        graph = self.get_topic_names_and_types()
        # one vehicle's topics (not those of a vehicle nested in its namespace) and the world's
        scope = topics.of_vehicles([name for name, _ in graph], self.namespaces)
        for topic, types in graph:
            if topic in self.recording or not types:
                continue
            if self.wanted is not None and topic not in self.wanted:
                continue
            if self.wanted is None and (topic in EXCLUDED or '/_' in topic):
                continue
            if topic not in scope:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            seen = self.first_seen.setdefault(topic, time.monotonic())
            type_name = recorded_type(topic, infos, time.monotonic() - seen)
            if type_name is None:
                continue
            # only that type's publishers: their QoS and type hash go into the bag (another
            # type's publisher matches no subscription of this one; Diagnostics names it)
            self.start_topic(topic, type_name, [i for i in infos if i.topic_type == type_name])
        self.check_types()

    def check_types(self) -> None:
        """A WARN while a recorded topic outside the registry has publishers of another type
        (the registry's streams are watched by Diagnostics.check_graph)."""
        mixed = []
        for topic, info in sorted(self.recording.items()):
            known = topics.registry_topic(topic)
            if info.channel_id < 0 or (known is not None and known.type_name == info.type):
                continue  # (the graph's own streams: Diagnostics.check_graph watches them)
            others = sorted({i.topic_type for i in self.get_publishers_info_by_topic(topic)}
                            - {info.type})
            if others:
                mixed.append(f'{topic} ({", ".join(others)}; recorded: {info.type})')
        if mixed:
            message = f'{MIXED_TYPES}{"; ".join(mixed)}'
            if message != self.diag.message:
                self.diag.set(1, message)
        else:
            self.diag.clear_warning(MIXED_TYPES, message=f'recording to {self.bag.directory}')

    def start_topic(self, topic: str, type_name: str, infos: list[TopicEndpointInfo]) -> None:
        try:
            msg_type = interface_class(type_name)
            info = self.bag.add_topic(topic, type_name, qos_yaml(infos),
                                      str(infos[0].topic_type_hash))
        except (ImportError, AttributeError, MessageDefinitionError) as exc:
            self.diag.set(1, f'cannot record {topic} ({type_name}): {exc}')
            self.recording[topic] = TopicInfo(topic, type_name, '', '', -1)
            return
        except BagError as exc:
            self.fail(str(exc))
            return
        self.recording[topic] = info
        self.create_subscription(msg_type, topic, self.recorder(info),
                                 subscription_qos(infos), raw=True)
        self.get_logger().info(f'recording {topic} ({type_name})')

    def recorder(self, info: TopicInfo) -> Any:
        stamped = starts_with_header(info.type)

        # one argument: this rclpy's EventsExecutor fails on (data, MessageInfo) callbacks of raw
        # subscriptions (SystemError), so publish_time is the log time
        def record(data: bytes) -> None:
            if self.failed:
                return
            log_ns = self.get_clock().now().nanoseconds
            if stamped:
                try:
                    stamp = wire.stamp_of(data)
                except wire.WireError:
                    stamp = log_ns
                if log_ns <= stamp <= log_ns + STAMP_LEAD_NS:
                    log_ns = stamp
            try:
                self.bag.write(info, log_ns, log_ns, data)
            except BagError as exc:
                self.fail(str(exc))
        return record

    def flush(self) -> None:
        if self.failed:
            return
        try:
            self.bag.flush_if_due()
        except BagError as exc:
            self.fail(str(exc))
            return
        self.diag.update(messages=self.bag.message_count, topics=len(self.bag.topics))

    def fail(self, message: str) -> None:
        self.failed = message
        self.diag.set(2, f'recording stopped: {message}')
        self.get_logger().error(f'recording stopped: {message}')
        if self.flag is not None:
            self.flag.stop = True

    def release(self) -> None:
        if self.opened is not None and not self.failed:
            try:
                self.bag.close()
                self.get_logger().info(
                    f'closed {self.bag.directory}: {self.bag.message_count} messages')
            except BagError as exc:
                self.failed = str(exc)
                self.get_logger().error(str(exc))


def main(args: list[str] | None = None) -> int:
    holder: list[McapRecorder] = []
    flag = StopFlag()

    def build() -> McapRecorder:
        holder.append(McapRecorder(flag=flag))
        return holder[-1]

    return run_node(build, args, flag=flag,
                    exit_code=lambda: 1 if holder and holder[0].failed else 0)


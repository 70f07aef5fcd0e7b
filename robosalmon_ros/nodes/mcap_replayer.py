"""mcap_replayer: republishes a bag's raw (serialized) messages on the original timeline.

Message i goes out at ``start + (log_i - log_first) / rate`` on the wall clock (see bag/play.py),
from a thread of its own, so the executor stays free for parameters and discovery. Before the
timeline starts it waits (up to ``wait_for_subscribers_s``) until every played topic has a
subscriber and has matched every subscriber the graph shows, sends the latched messages (a
mission's waypoints) and lets them settle.
``clock: true`` publishes ``/clock`` from the log times (and drops the recorded ``/clock``), as
``ros2 bag play --clock`` does; consumers then run with ``use_sim_time``. Publishers are reliable
(they match reliable and best-effort readers) and transient-local where the recording was.

A bag that cannot be opened is a start-up error (exit 2). A truncated file, a folder without
``metadata.yaml``, topics of unknown types: a WARN each, and what can be played is played.
With ``exit_when_done`` (default) the node exits 0 after the last message.
"""

import threading
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from robosalmon_ros.bag.play import (
    CLOCK_MAX_NS,
    PlayError,
    Timeline,
    describe_jump,
    is_latched,
    parse_remaps,
    recorded_depth,
    remapped,
    select_topics,
    split_latched,
)
from robosalmon_ros.bag.reader import Bag, BagMessage, open_bag
from robosalmon_ros.bag.types import UnknownTypeError, topic_class
from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.schema import absolute_namespace
from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.endpoints import advertise
from robosalmon_ros.runtime.lifecycle import ClosingNode, run_node
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.ticks import ns_stamp

# after the subscribers matched and the latched messages went out: discovery finishes on the
# subscriber side too before the first stream message
SETTLE_S = 0.5
# wall seconds the node waits, after the last message, for its readers to acknowledge them all
ACK_WAIT_S = 10.0


class McapReplayer(ClosingNode):
    """Plays one bag onto the graph."""

    def __init__(self, flag: StopFlag | None = None, **kwargs: Any) -> None:
        super().__init__('mcap_replayer', **kwargs)
        # destroy_node may come before the rest exists (a refused start-up)
        self.thread: threading.Thread | None = None
        self.flag = flag
        self.table = ParamTable(self, 'mcap_replayer')
        p = self.table.values()
        self.p = p
        self.diag = Diagnostics(self, hardware_id='robosalmon_replayer')
        if not p['bag']:
            raise StartupError('parameter bag is empty: give the bag folder or .mcap file')
        try:
            self.bag: Bag = open_bag(Path(p['bag']).expanduser())
            remaps = parse_remaps(p['remap'])
        except (BagError, PlayError) as exc:
            raise StartupError(str(exc)) from None
        self.reported: set[str] = set()
        for problem in self.bag.problems:
            self.note(problem)
        chosen, missing = select_topics(self.bag, p['topics'], skip_clock=p['clock'])
        namespaces = [absolute_namespace('namespaces', ns) for ns in p['namespaces'] if ns]
        scope = topics.of_vehicles(self.bag.topics, namespaces)
        # the lock-step handshake of several fish is played only when named in topics
        gates = {t.name for t in topics.TICK_GATES} | {
            n for n in self.bag.topics if n.endswith('/' + topics.TICK_READY.name)}
        asked = {w for w in p['topics'] if w}
        chosen = [t for t in chosen if t.name in scope and (t.name not in gates
                                                             or t.name in asked)]
        if namespaces and not any(t.name not in {w.name for w in topics.WORLD_TOPICS}
                                  for t in chosen):
            raise StartupError(f'the bag holds no topic of {", ".join(namespaces)}')
        for name in missing:
            self.note(f'topic {name} is not in the bag')
        self.pubs: dict[str, Publisher[Any]] = {}
        self.latched: set[str] = set()
        for topic in chosen:
            try:
                msg_type = topic_class(topic)
            except UnknownTypeError:
                self.note(f'skipping {topic.name}: unknown type {topic.type[:80]!r} (not an '
                          'installed ROS interface: a publisher needs its type support)')
                continue
            latched = is_latched(topic)
            qos = QoSProfile(
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST,
                depth=recorded_depth(topic)) if latched else STREAM_QOS
            if latched:
                self.latched.add(topic.name)
            try:
                self.pubs[topic.name] = self.create_publisher(
                    msg_type, remapped(topic.name, remaps), qos)
            except InvalidTopicNameException:  # a name from the file: damage, or not ROS
                self.note(f'skipping {topic.name[:80]!r}: not a valid ROS topic name')
        if not self.pubs:
            raise StartupError(f'nothing to play in {self.bag.path}')
        self.clock_pub = advertise(self, topics.CLOCK) if p['clock'] else None
        self.played = 0
        self.diag.set(self.diag.level, f'waiting for subscribers ({len(self.pubs)} topics)',
                      played=0)
        self.thread = threading.Thread(target=self.play, name='replay', daemon=True)
        self.thread.start()

    def stopping(self) -> bool:
        return (self.flag is not None and self.flag.stop) or not self.context.ok()

    def wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.p['wait_for_subscribers_s']
        while not self.stopping():
            # every subscriber the graph shows has matched (not just the first one)
            lonely = [n for n, pub in self.pubs.items() if pub.get_subscription_count() == 0
                      or pub.get_subscription_count() < self.count_subscribers(pub.topic_name)]
            if not lonely:
                return
            if time.monotonic() >= deadline:
                if self.p['wait_for_subscribers_s'] > 0:
                    self.get_logger().info(
                        f'playing without subscribers on: {", ".join(sorted(lonely))}')
                return
            time.sleep(0.05)

    def play(self) -> None:
        try:
            self.wait_for_subscribers()
            offset_ns = round(self.p['start_offset_s'] * 1e9)
            while not self.stopping():
                played = self.play_once(offset_ns)
                for problem in self.bag.problems:
                    self.note(problem)
                if not (self.p['loop'] and played):
                    break
            self.get_logger().info(f'played {self.played} messages')
            self.wait_for_acks()
            self.diag.set(self.diag.level, 'done', played=self.played)
        except Exception as exc:  # the thread must end the node, whatever went wrong
            self.diag.set(2, f'replay stopped: {exc}')
        finally:
            if self.p['exit_when_done'] and self.flag is not None:
                self.flag.stop = True

    def wait_for_acks(self) -> None:
        """Until every reader has acknowledged what was played, within ACK_WAIT_S: a reliable
        message a reader has not got yet dies with its writer (a loaded machine's subscriber
        got none of a 0.1 s replay)."""
        deadline = time.monotonic() + ACK_WAIT_S
        pubs = [*self.pubs.values(), *([self.clock_pub] if self.clock_pub else [])]
        late = []
        for pub in pubs:
            left_s = max(0.0, deadline - time.monotonic())
            if not self.stopping() and not pub.wait_for_all_acked(
                    Duration(nanoseconds=round(left_s * 1e9))):
                late.append(pub.topic_name)
        if late:
            self.note(f'not every reader had taken the last messages {ACK_WAIT_S:.0f} s after '
                      f'the replay: {", ".join(sorted(late))}')

    def play_once(self, offset_ns: int) -> bool:
        """One pass; False when it had no timeline to play (nothing after the offset)."""
        before, timeline_msgs, start_ns = split_latched(
            self.bag.messages(self.pubs), self.latched, offset_ns)
        for msg in before:
            self.send(msg)
        if start_ns is None:
            return False
        if before:
            time.sleep(SETTLE_S)
        timeline = Timeline(start_ns, self.p['rate'])
        self.diag.set(self.diag.level, 'playing', played=self.played)
        wall_start = time.monotonic()
        last_clock: int | None = None
        for msg in timeline_msgs:
            if self.stopping():
                return True
            delay = timeline.deadline_s(wall_start, msg.log_time_ns) - time.monotonic()
            while timeline.jumps:
                self.note(describe_jump(*timeline.jumps.pop(0)))
            if delay > 0.0:
                time.sleep(delay)
            if self.clock_pub is not None and msg.log_time_ns != last_clock:
                if msg.log_time_ns <= CLOCK_MAX_NS:
                    self.clock_pub.publish(Clock(clock=ns_stamp(msg.log_time_ns)))
                else:
                    self.note('log times past 2^31 s do not fit /clock: not published')
                last_clock = msg.log_time_ns
            self.send(msg)
        return True

    def note(self, problem: str) -> None:
        """A WARN, once per text, logged every time (Diagnostics logs a change of level only)."""
        if problem in self.reported:
            return
        self.reported.add(problem)
        if self.diag.level == DiagnosticStatus.WARN:
            self.get_logger().warning(problem)
        self.diag.set(DiagnosticStatus.WARN, problem)

    def send(self, msg: BagMessage) -> None:
        self.pubs[msg.topic].publish(msg.data)
        self.played += 1
        self.diag.update(played=self.played)

    def release(self) -> None:
        if self.flag is not None:
            self.flag.stop = True
        if self.thread is not None:
            self.thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    flag = StopFlag()
    return run_node(lambda: McapReplayer(flag=flag), args, flag=flag)


if __name__ == '__main__':
    raise SystemExit(main())

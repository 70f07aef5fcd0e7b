"""``robosalmon replay-check BAG``: the replay regression.

Runs ``los_guidance`` and ``heading_controller`` (separate processes, the run's own node
parameters) in a namespace of their own, replays the bag's ``odom`` and ``waypoints`` into it with
``/clock`` (``mcap_replayer``), collects what the two nodes publish and compares it, tick by tick
(by header stamp), with the ``guidance/heading_reference``, ``guidance/status`` and
``tail/command`` the bag recorded. The nodes are deterministic functions of their inputs, so a
run of the same code and parameters reproduces the recording to the last bit; a difference
means the code, the parameters or the recording changed.
"""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robosalmon_msgs.msg import GuidanceStatus
from robosalmon_ros.bag.reader import Bag, open_bag
from robosalmon_ros.bag.report import vehicle_scope
from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.parameters import string_override
from robosalmon_ros.interface.topics import qualified

if TYPE_CHECKING:
    from rclpy.node import Node

CHECK_NS = '/replay_check'
# after the replay: the nodes' last answers are taken until every recorded one has come, or none
# has for DRAIN_QUIET_S (wall seconds; a node is slow, not stuck, while its answers keep coming:
# a loaded machine took over 60 s for a 50x replay's backlog), within the check's time-out
DRAIN_QUIET_S = 10.0


def _reference(data: bytes) -> tuple[int, tuple[float, ...]] | None:
    msg = wire.decode_heading_reference(data)
    return msg.stamp_ns, tuple(msg.values)


def _command(data: bytes) -> tuple[int, tuple[float, ...]] | None:
    msg = wire.decode_tail_command(data)
    return msg.stamp_ns, tuple(msg.values)


def _status(data: bytes) -> tuple[int, tuple[float, ...]] | None:
    s = wire.decode_guidance_status(data)
    if s.state == GuidanceStatus.STATE_QUEUED:
        return None  # sent on the waypoints' arrival, stamped by the clock, not a tick
    return s.stamp_ns, (float(s.state), float(s.active_index), float(s.waypoint_count),
                        s.distance_m, s.cross_track_m)


# topic under the namespace: its decoder to (stamp, the fields compared)
COMPARED: dict[str, Callable[[bytes], tuple[int, tuple[float, ...]] | None]] = {
    topics.HEADING_REFERENCE.name: _reference, topics.GUIDANCE_STATUS.name: _status,
    topics.TAIL_COMMAND.name: _command}
INPUTS = (topics.ODOM.name, topics.WAYPOINTS.name)


class ReplayCheckError(BagError):
    """A bag the regression cannot run on (no odom, no recorded outputs)."""


@dataclass
class TopicComparison:
    topic: str
    recorded: int
    replayed: int
    matched: int
    max_abs_diff: float
    # the first recorded tick (stamp, s) the replay did not reproduce within the tolerance,
    # or gave no answer to: where to look when the check fails
    first_miss_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {'recorded': self.recorded, 'replayed': self.replayed, 'matched': self.matched,
                'max_abs_diff': self.max_abs_diff, 'first_miss_s': self.first_miss_s}


@dataclass
class CheckResult:
    namespace: str
    tolerance: float
    topics: list[TopicComparison] = field(default_factory=list)
    failure: str | None = None
    params_file: Path | None = None  # the one the nodes ran with (a world's: the vehicle's)
    vehicle: str = ''  # the bag's vehicle checked
    # what of the bag could not be read (a damaged chunk: its messages are in neither the
    # recording compared nor the replay)
    bag_problems: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.failure is None and bool(self.topics) and all(
            t.matched == t.recorded and t.max_abs_diff <= self.tolerance for t in self.topics)


def recorded_namespace(bag: Bag, namespace: str | None = None) -> str:
    """The vehicle to check: ``namespace``, or the bag's one vehicle with odom ('/robosalmon'
    for '/robosalmon/odom').

    Raises:
        BagError: no odom to replay; several vehicles and no ``namespace`` (they are listed),
            or a ``namespace`` that is none of them.
    """
    tail = '/' + topics.ODOM.name
    odom = [t.name for t in bag.topics.values()
            if t.type == topics.ODOM.type_name and t.name.endswith(tail)]
    if not odom:
        raise ReplayCheckError(f'{bag.path} has no odom topic to replay')
    vehicle = vehicle_scope(odom, namespace, str(bag.path))
    if vehicle is None or qualified(vehicle, topics.ODOM.name) not in bag.topics:
        raise ReplayCheckError(f'{bag.path}: no odom of {vehicle}')
    return vehicle


def vehicle_params(params_file: Path, ns: str, out_dir: Path) -> Path:
    """The params file the checked nodes take: ``params_file`` itself, or, for a run of several
    fish (keys ``/fish1/los_guidance``), the vehicle's own keys as ``/**/<node>`` in
    ``out_dir``.

    Raises:
        ReplayCheckError: a params file of several fish without this vehicle's keys.
    """
    import yaml

    try:
        doc = yaml.safe_load(params_file.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ReplayCheckError(f'{params_file}: cannot read it ({exc})') from None
    if not isinstance(doc, dict) or any(str(key).startswith('/**') for key in doc):
        return params_file
    prefix = ns.rstrip('/') + '/'
    own = {f'/**/{key[len(prefix):]}': value for key, value in doc.items()
           if str(key).startswith(prefix) and '/' not in str(key)[len(prefix):]}
    if not own:
        raise ReplayCheckError(f'{params_file}: no parameters of {ns} (it has '
                               f'{", ".join(sorted(map(str, doc)))})')
    path = out_dir / 'node_params.yaml'
    path.write_text(yaml.safe_dump(own, sort_keys=False))
    return path


def recorded_outputs(bag: Bag, ns: str) -> dict[str, dict[int, tuple[float, ...]]]:
    out: dict[str, dict[int, tuple[float, ...]]] = {}
    for topic, decode in COMPARED.items():
        name = qualified(ns, topic)
        if name not in bag.topics:
            continue
        samples: dict[int, tuple[float, ...]] = {}
        for msg in bag.messages([name]):
            try:
                got = decode(msg.data)
            except wire.WireError:  # not a message of its type: nothing to compare with
                continue
            if got is not None:
                samples[got[0]] = got[1]
        out[topic] = samples
    if not out:
        raise ReplayCheckError(f'{bag.path} recorded none of {", ".join(COMPARED)} under {ns}')
    return out


def compare(recorded: dict[str, dict[int, tuple[float, ...]]],
            replayed: dict[str, dict[int, tuple[float, ...]]], last_input_ns: int,
            tolerance: float = math.inf) -> list[TopicComparison]:
    """Per topic: the recorded ticks up to the last replayed input, how many the replay gave,
    the largest field difference among them (inf for a NaN on one side only), and the first
    tick missing or differing by more than ``tolerance``."""
    result = []
    for topic, rec in recorded.items():
        rep = replayed.get(topic, {})
        due = {k: v for k, v in rec.items() if k <= last_input_ns}
        worst = 0.0
        matched = 0
        first_miss: int | None = None
        for stamp, values in sorted(due.items()):
            other = rep.get(stamp)
            if other is None:
                first_miss = stamp if first_miss is None else first_miss
                continue
            matched += 1
            for a, b in zip(values, other, strict=True):
                if math.isnan(a) and math.isnan(b):
                    continue
                diff = abs(a - b)
                diff = diff if math.isfinite(diff) else math.inf
                worst = max(worst, diff)
                if diff > tolerance and first_miss is None:
                    first_miss = stamp
        result.append(TopicComparison(topic, len(due), len(rep), matched, worst,
                                      None if first_miss is None else first_miss * 1e-9))
    return result


def graph_ready(node: 'Node') -> bool:
    """Guidance and controller read the replayed odom (and guidance the waypoints), and this
    node reads what both publish."""
    from robosalmon_ros.runtime.endpoints import unmatched

    return not unmatched(node, [
        (qualified(CHECK_NS, topics.ODOM.name), 0, 2),
        (qualified(CHECK_NS, topics.WAYPOINTS.name), 0, 1),
        *((qualified(CHECK_NS, t), 1, 0) for t in COMPARED)])


def drain(spin: Callable[[], object], replayed: dict[str, dict[int, tuple[float, ...]]],
          due: dict[str, set[int]], deadline: float, quiet_s: float = DRAIN_QUIET_S) -> None:
    """``spin`` until ``replayed`` holds every ``due`` stamp, or nothing new has come for
    ``quiet_s``, or ``deadline`` (monotonic) passes."""
    heard, quiet_since = -1, time.monotonic()
    while time.monotonic() < deadline:
        if all(stamps <= replayed.get(t, {}).keys() for t, stamps in due.items()):
            return
        spin()
        now_heard = sum(len(v) for v in replayed.values())
        if now_heard != heard:
            heard, quiet_since = now_heard, time.monotonic()
        elif time.monotonic() - quiet_since > quiet_s:
            return


def run_replay_check(bag_path: Path, params_file: Path, out_dir: Path, rate: float,
                     domain_id: int | None, timeout_s: float = 600.0,
                     tolerance: float = 1e-9, namespace: str | None = None) -> CheckResult:
    """Run the regression on the bag's vehicle (``namespace``'s, when the bag holds several);
    the nodes' logs go to ``out_dir``."""
    import rclpy
    from rclpy.node import Node

    from robosalmon_ros.runtime.executors import make_executor
    from robosalmon_ros.runtime.supervisor import Supervisor, use_ros_environment

    bag = open_bag(bag_path)
    ns = recorded_namespace(bag, namespace)
    recorded = recorded_outputs(bag, ns)
    odom_name = qualified(ns, topics.ODOM.name)
    stamps = []
    for msg in bag.messages([odom_name]):
        try:
            stamps.append(wire.stamp_of(msg.data))
        except wire.WireError:  # the replayed node rejects it as well
            continue
    if not stamps:
        raise ReplayCheckError(f'{bag.path}: {odom_name} holds no message')
    last_input_ns = max(stamps)
    result = CheckResult(CHECK_NS, tolerance)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = use_ros_environment(domain_id, out_dir / 'log')
    context = rclpy.Context()
    rclpy.init(args=['replay_check'], context=context)
    executor = make_executor(context)
    node = Node('replay_check', context=context)
    replayed: dict[str, dict[int, tuple[float, ...]]] = {t: {} for t in COMPARED}

    def collector(topic: str) -> Callable[[bytes], None]:
        decode = COMPARED[topic]

        def store(data: bytes) -> None:
            got = decode(data)
            if got is not None:
                replayed[topic][got[0]] = got[1]
        return store

    for topic in (topics.BY_NAME[name] for name in COMPARED):
        node.create_subscription(topic.msg_type, qualified(CHECK_NS, topic.name),
                                 collector(topic.name), topic.qos, raw=True)
    executor.add_node(node)
    params_file = vehicle_params(params_file, ns, out_dir)
    result.params_file = params_file
    result.vehicle = ns
    children = Supervisor(out_dir, env, ['--ros-args', '--params-file', str(params_file),
                                         '-r', f'__ns:={CHECK_NS}', '-p', 'use_sim_time:=true'])
    try:
        for name in ('los_guidance', 'heading_controller'):
            children.start(name)
        # the nodes first: every reader of the replayed stream must be there from its first tick
        ready = time.monotonic() + 60.0
        while not graph_ready(node) and time.monotonic() < ready:
            executor.spin_once(timeout_sec=0.05)
        if not graph_ready(node):
            result.failure = ('los_guidance and heading_controller did not come up within '
                              f'60 s (see {out_dir})')
            return result
        played = "['" + "', '".join(qualified(ns, t) for t in INPUTS) + "']"
        player = children.start('mcap_replayer', args=[
            '--ros-args', *string_override('bag', bag_path), '-p', f'topics:={played}',
            '-p', f'remap:=["{ns}:={CHECK_NS}"]', '-p', 'clock:=true', '-p', f'rate:={rate}',
            '-p', 'wait_for_subscribers_s:=30.0'])
        deadline = time.monotonic() + timeout_s
        while player.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            dead = [n for n in children.exited() if n != 'mcap_replayer']
            if dead:
                result.failure = f'{", ".join(dead)} exited during the replay (see {out_dir})'
                break
        if player.poll() is None and result.failure is None:
            result.failure = f'the replay did not finish within {timeout_s:.0f} s'
        elif player.returncode not in (0, None) and result.failure is None:
            result.failure = (f'mcap_replayer exited with {player.returncode} '
                              f'(see {out_dir / "mcap_replayer.log"})')
        if result.failure is None:  # the last inputs' answers are still on their way
            due = {t: {k for k in rec if k <= last_input_ns} for t, rec in recorded.items()}
            drain(lambda: executor.spin_once(timeout_sec=0.05), replayed, due, deadline)
    finally:
        children.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    result.topics = compare(recorded, replayed, last_input_ns, tolerance)
    result.bag_problems = list(dict.fromkeys(bag.problems))
    return result

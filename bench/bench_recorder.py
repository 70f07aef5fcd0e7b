"""Benchmark of mcap_recorder: its throughput against a raw subscriber, and its cost in a mission.

Prints, measured in this run:
* throughput: a publisher node in this process sends serialized ``nav_msgs/Odometry`` and
  ``robosalmon_msgs/TailState`` (1:1, random values, reliable keep-all as STREAM_QOS) at a
  ladder of rates and then as fast as it can, to (a) a baseline process holding raw
  subscriptions that only count what they get, and (b) the ``mcap_recorder`` executable. Each
  step waits for matching, publishes, waits until every message is acknowledged and the
  receiver is idle, then stops the receiver with SIGINT; the recorder's bag is read back with
  mcap's reader. Per step: published, received (the baseline's count, the bag's count), drops,
  messages/s and MB/s (payload bytes, first publish to last receipt), the receiver's CPU per
  message; then the best rate at zero drops of each and the ratio recorder / baseline;
* mission: the same short square mission (about 67 s simulated, separate processes) with
  ``record: false`` and ``record: true``, alternately, ``--repeats`` times each: the lock-step
  real-time factor (``end_time_s`` over ``phase_wall_time_s.run_s``, median) and the ratio; the
  recorder's CPU seconds (sampled from /proc/<pid>/stat every 50 ms, the last sample before it
  exits, less its start-up measured on an idle recorder) as a share of the run's wall time and
  of the graph's CPU (node processes, and the whole command from getrusage); the extra CPU the
  command spends with recording; the recorded bag's size and message count.

Run: .venv/bin/python bench/bench_recorder.py [--seconds S] [--rates R,R,...] [--repeats N]
     [--domain-id N] [--skip-throughput] [--skip-mission]
"""

import argparse
import json
import os
import random
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
import yaml
from bench_graph import env  # the benches' one loopback environment
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import serialize_message

from robosalmon_msgs.msg import TailState
from robosalmon_ros.interface.topics import STREAM_QOS

REPO = Path(__file__).resolve().parent.parent
ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
BIN = REPO / 'install' / 'robosalmon_ros' / 'lib' / 'robosalmon_ros'
TICK = os.sysconf('SC_CLK_TCK')
NAMESPACE = '/rbench'
MB = 1e6

# the baseline receiver: raw subscriptions that count what they get, spun as mcap_recorder is
# (run_node: our signal handlers, the events executor, its spin loop); prints JSON at SIGINT
SINK = """
import json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from nav_msgs.msg import Odometry
from robosalmon_msgs.msg import TailState
from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.runtime.lifecycle import spin_nodes
from robosalmon_ros.runtime.signals import StopFlag
flag = StopFlag()
flag.install()
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = Node('raw_sink', namespace=sys.argv[1])
counts = {}
span = [0, 0]
def sink(topic):
    counts[topic] = 0
    def take(data):
        now = time.time_ns()
        if not span[0]:
            span[0] = now
        span[1] = now
        counts[topic] += 1
    return take
for msg_type, topic in ((Odometry, sys.argv[2]), (TailState, sys.argv[3])):
    node.create_subscription(msg_type, topic, sink(topic), STREAM_QOS, raw=True)
spin_nodes([node], flag=flag)
print(json.dumps({'counts': counts, 'first_ns': span[0], 'last_ns': span[1]}), flush=True)
"""

MISSION = ('duration_s: 100.0\nrecord: {record}\n'
           'waypoints: [{{north_m: 3.5, east_m: 0.0}}, {{north_m: 3.5, east_m: 3.5}},'
           ' {{north_m: 0.0, east_m: 3.5}}, {{north_m: 0.0, east_m: 0.0}}]\n')


def proc_stat(pid: int) -> tuple[int, float] | None:
    """(parent pid, CPU seconds user + system) of a live process, None once it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    fields = text[text.rindex(')') + 2:].split()  # after 'pid (comm) ': state, ppid, ...
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / TICK


def cpu_s(pid: int) -> float:
    stat = proc_stat(pid)
    return stat[1] if stat else float('nan')


def wait_idle(pid: int, timeout_s: float, window_s: float = 0.3) -> bool:
    """Until the process spends at most one clock tick of CPU in ``window_s``."""
    deadline = time.monotonic() + timeout_s
    last = cpu_s(pid)
    while time.monotonic() < deadline:
        time.sleep(window_s)
        now = cpu_s(pid)
        if now - last <= 1.0 / TICK:
            return True
        last = now
    return False


# ------------------------------------------------------------------------------ throughput


@dataclass
class Step:
    receiver: str
    target_hz: float  # 0: as fast as the publisher can
    published: int = 0
    received: int = 0
    publish_errors: int = 0
    payload_bytes: int = 0
    elapsed_s: float = float('nan')  # first publish to last receipt
    publish_s: float = float('nan')
    cpu_s: float = float('nan')  # the receiver's, from matched to idle
    startup_cpu_s: float = float('nan')
    note: str = ''

    @property
    def drops(self) -> int:
        """Published (attempted) but not received: failed publishes count as drops."""
        return self.published - self.received

    @property
    def msg_s(self) -> float:
        return self.received / self.elapsed_s

    @property
    def mb_s(self) -> float:
        return self.payload_bytes / MB / self.elapsed_s

    @property
    def cpu_us_per_msg(self) -> float:
        return 1e6 * self.cpu_s / max(self.received, 1)


def payload_pools(count: int = 64) -> tuple[list[bytes], list[bytes]]:
    """Serialized Odometry and TailState with random values (compress as real data would)."""
    rng = random.Random(1)
    odoms, states = [], []
    for k in range(count):
        stamp = (k * 20_000_000 // 1_000_000_000, k * 20_000_000 % 1_000_000_000)
        o = Odometry()
        o.header.stamp.sec, o.header.stamp.nanosec = stamp
        o.header.frame_id, o.child_frame_id = 'map', 'base_link'
        p = o.pose.pose
        p.position.x, p.position.y, p.position.z = (rng.uniform(-10, 10) for _ in range(3))
        p.orientation.z, p.orientation.w = rng.uniform(-1, 1), rng.uniform(-1, 1)
        t = o.twist.twist
        t.linear.x, t.linear.y, t.angular.z = (rng.uniform(-1, 1) for _ in range(3))
        o.pose.covariance = [rng.random() * 1e-3 if i % 7 == 0 else 0.0 for i in range(36)]
        o.twist.covariance = [rng.random() * 1e-3 if i % 7 == 0 else 0.0 for i in range(36)]
        odoms.append(serialize_message(o))
        s = TailState()
        s.header.stamp.sec, s.header.stamp.nanosec = stamp
        s.header.frame_id = 'base_link'
        for name in ('servo_angle_rad', 'servo_rate_rad_s', 'servo_current_a', 'servo_voltage_v',
                     'servo_setpoint_rad', 'fin_tip_x_m', 'fin_tip_y_m', 'fin_angle_rad',
                     'thrust_n', 'lateral_force_n', 'yaw_moment_n_m', 'servo_energy_j'):
            setattr(s, name, rng.uniform(-1, 1))
        s.joint_angles_rad = [rng.uniform(-0.3, 0.3) for _ in range(10)]
        states.append(serialize_message(s))
    return odoms, states


def read_bag(bag: Path) -> tuple[dict[str, int], int, int]:
    """Per-topic message counts and the first and last log time of a finalized bag."""
    with (bag / f'{bag.name}_0.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise RuntimeError(f'{bag}: no summary (not finalized)')
    st = summary.statistics
    counts = {summary.channels[c].topic: n for c, n in st.channel_message_counts.items()}
    return counts, st.message_start_time, st.message_end_time


def throughput_step(node: Node, e: dict[str, str], tmp: Path, index: int, receiver: str,
                    target_hz: float, seconds: float, pools: tuple[list[bytes], list[bytes]]
                    ) -> Step:
    """One receiver process at one rate: match, publish, drain, SIGINT, count."""
    step = Step(receiver, target_hz)
    topics = (f's{index}/odom', f's{index}/tail/state')
    pubs = [node.create_publisher(Odometry, topics[0], STREAM_QOS),
            node.create_publisher(TailState, topics[1], STREAM_QOS)]
    bag = tmp / f'bag_s{index}'
    if receiver == 'mcap_recorder':
        cmd = [str(BIN / 'mcap_recorder'), '--ros-args', '-r', f'__ns:={NAMESPACE}', '-p',
               f'output:={bag}', '-p', f'topics:=[{topics[0]}, {topics[1]}]']
    else:
        cmd = [sys.executable, '-c', SINK, NAMESPACE, *topics]
    log = tmp / f'receiver_s{index}.log'
    with log.open('wb') as log_file:
        proc = subprocess.Popen(cmd, env=e, stdout=subprocess.PIPE, stderr=log_file, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while any(p.get_subscription_count() < 1 for p in pubs):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise SystemExit(f'{receiver} did not match: {log.read_text()[-2000:]}')
            time.sleep(0.05)
        time.sleep(0.5)  # steady state: the receiver's side of the match settles too
        step.startup_cpu_s = cpu_s(proc.pid)
        total = int(target_hz * seconds) if target_hz else int(40_000 * seconds)
        odoms, states = pools
        n_pool = len(odoms)
        t_start_ns = time.time_ns()
        t0 = time.perf_counter()
        i = 0
        while i < total:
            due = total if not target_hz else min(
                total, int((time.perf_counter() - t0) * target_hz) + 1)
            if i >= due:
                time.sleep(0.0005)
                continue
            while i < due:
                try:
                    if i % 2:
                        pubs[1].publish(states[(i // 2) % n_pool])
                    else:
                        pubs[0].publish(odoms[(i // 2) % n_pool])
                except Exception as exc:  # timed out on a full keep-all history: a drop
                    step.publish_errors += 1
                    text = str(exc).split(', at ')[0]
                    step.note = step.note or f'publish: {type(exc).__name__}: {text}'
                i += 1
        step.publish_s = time.perf_counter() - t0
        step.published = total
        step.payload_bytes = sum(len(odoms[(k // 2) % n_pool]) if k % 2 == 0
                                 else len(states[(k // 2) % n_pool]) for k in range(total))
        for p in pubs:
            if not p.wait_for_all_acked(Duration(seconds=60)):
                step.note = 'not all acknowledged'
        if not wait_idle(proc.pid, 60.0):
            step.note = 'receiver never idle'
        step.cpu_s = cpu_s(proc.pid) - step.startup_cpu_s
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in pubs:
            node.destroy_publisher(p)
    if proc.returncode != 0:
        raise SystemExit(f'{receiver} exited {proc.returncode}: {log.read_text()[-2000:]}')
    if receiver == 'mcap_recorder':
        counts, _, last_ns = read_bag(bag)
    else:
        report = json.loads(stdout.strip().splitlines()[-1])
        counts, last_ns = report['counts'], report['last_ns']
    step.received = sum(counts.values())
    step.elapsed_s = (last_ns - t_start_ns) / 1e9
    if step.received != step.published:
        step.payload_bytes = int(step.payload_bytes * step.received / step.published)
    return step


def throughput(domain: int, tmp: Path, seconds: float, rates: list[float]) -> list[Step]:
    e = env(domain, tmp)
    os.environ.update({k: e[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                                         'ROS_LOG_DIR', 'FASTDDS_DEFAULT_PROFILES_FILE')})
    pools = payload_pools()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('recorder_bench', namespace=NAMESPACE, context=context)
    steps = []
    try:
        index = 0
        for rate in rates:
            for receiver in ('raw subscriber', 'mcap_recorder'):
                steps.append(throughput_step(node, e, tmp, index, receiver, rate, seconds,
                                             pools))
                index += 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return steps


def print_throughput(steps: list[Step], seconds: float) -> None:
    odom, state = (len(b[0]) for b in payload_pools(1))
    print(f'== throughput: serialized Odometry ({odom} B) and TailState ({state} B), 1:1, '
          'reliable keep-all ==')
    print(f'publisher node in this process, {seconds:g} s per step (max: as fast as it can), '
          'a fresh receiver process per step')
    print('target msg/s  receiver         published  received  drops (publish errors)'
          '     msg/s    MB/s  CPU us/msg')
    for s in steps:
        target = f'{s.target_hz:8.0f}' if s.target_hz else '     max'
        note = f'  ({s.note})' if s.note else ''
        print(f'{target}      {s.receiver:15s}  {s.published:9d}  {s.received:8d}  '
              f'{s.drops:5d} ({s.publish_errors:5d})          {s.msg_s:8.0f}  {s.mb_s:6.2f}  '
              f'{s.cpu_us_per_msg:10.1f}{note}')
    print('drops: not in the baseline count / the bag; publish errors among them: publish() gave '
          'up on a full keep-all history (the receiver did not keep up)')
    best: dict[str, Step] = {}
    for s in steps:
        if s.drops == 0 and (s.receiver not in best or s.msg_s > best[s.receiver].msg_s):
            best[s.receiver] = s
    print()
    for name, s in best.items():
        print(f'best at zero drops, {name:15s} {s.msg_s:8.0f} msg/s  {s.mb_s:6.2f} MB/s  '
              f'({s.cpu_us_per_msg:.1f} us CPU per message)')
    base, rec = best.get('raw subscriber'), best.get('mcap_recorder')
    if base and rec:
        print(f'ratio recorder / baseline: throughput {rec.msg_s / base.msg_s:.2f}, '
              f'CPU per message {rec.cpu_us_per_msg / base.cpu_us_per_msg:.1f}')
        if base.msg_s >= 0.9 * base.published / base.publish_s:
            print('(the baseline kept up with the publisher: its capacity is at least that, the '
                  'throughput ratio at most that)')
    last = [s for s in steps if s.target_hz == steps[-1].target_hz]
    if len(last) == 2:
        rates = ' and '.join(f'{s.published / s.publish_s:.0f}' for s in last)
        print(f'(last step: the publisher managed {rates} msg/s while publishing; it and the '
              'receiver share the 2 cores)')


# ------------------------------------------------------------------------------ mission


@dataclass
class MissionRun:
    record: bool
    rtf: float
    run_s: float
    sim_s: float
    wall_s: float
    command_cpu_s: float  # the mission command and every process it waited for (getrusage)
    node_cpu_s: dict[str, float] = field(default_factory=dict)  # last /proc sample per node
    bag_bytes: int = 0
    bag_messages: int = 0


class ChildSampler(threading.Thread):
    """Samples the CPU of a process's children from /proc: a full scan for new children every
    0.5 s, the known ones every ``period_s``; keeps each child's last sample."""

    def __init__(self, parent: int, period_s: float = 0.05) -> None:
        super().__init__(daemon=True)
        self.parent = parent
        self.period_s = period_s
        self.names: dict[int, str] = {}
        self.last: dict[int, float] = {}
        self.done = threading.Event()

    @staticmethod
    def name_of(pid: int) -> str:
        try:
            argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        except OSError:
            return '?'
        for arg in argv:
            if b'/lib/robosalmon_ros/' in arg:
                return Path(arg.decode()).name
        return Path(argv[0].decode()).name

    def scan(self) -> None:
        for entry in os.listdir('/proc'):
            if entry.isdigit() and int(entry) not in self.names:
                stat = proc_stat(int(entry))
                if stat and stat[0] == self.parent:
                    self.names[int(entry)] = self.name_of(int(entry))

    def run(self) -> None:
        next_scan = 0.0
        while not self.done.is_set():
            if time.monotonic() >= next_scan:
                self.scan()
                next_scan = time.monotonic() + 0.5
            for pid in self.names:
                stat = proc_stat(pid)
                if stat:
                    self.last[pid] = stat[1]
            self.done.wait(self.period_s)

    def by_name(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for pid, cpu in self.last.items():
            out[self.names[pid]] = out.get(self.names[pid], 0.0) + cpu
        return out


def mission_run(mission: Path, e: dict[str, str], out: Path, domain: int,
                record: bool) -> MissionRun:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen([str(ROBOSALMON), 'mission', str(mission), '--out', str(out),
                             '--domain-id', str(domain)], env=e, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    sampler = ChildSampler(proc.pid)
    sampler.start()
    _, stderr = proc.communicate()
    sampler.done.set()
    sampler.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f'mission (record: {record}) failed: {stderr[-2000:]}')
    summary = json.loads((out / 'summary.json').read_text())
    provenance = summary['provenance']
    sim_s = summary['end_time_s']
    run_s = provenance['phase_wall_time_s']['run_s']
    result = MissionRun(
        record, sim_s / run_s, run_s, sim_s, provenance['wall_time_s'],
        (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        sampler.by_name())
    if record:
        bag = out / 'bag'
        result.bag_bytes = sum(p.stat().st_size for p in bag.iterdir())
        meta = (bag / 'metadata.yaml').read_text()
        result.bag_messages = int(
            yaml.safe_load(meta)['rosbag2_bagfile_information']['message_count'])
    return result


def idle_recorder_cpu(e: dict[str, str], tmp: Path, seconds: float = 3.0) -> float:
    """CPU seconds of an mcap_recorder that starts and waits with nothing to record (its
    start-up: imports, DDS participant, bag creation, timers)."""
    proc = subprocess.Popen([str(BIN / 'mcap_recorder'), '--ros-args', '-r',
                             '__ns:=/rbench_idle', '-p', f'output:={tmp / "idle_bag"}',
                             '-p', 'topics:=[nothing]'], env=e, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    time.sleep(seconds)
    used = cpu_s(proc.pid)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    return used


def missions(domain: int, tmp: Path, repeats: int) -> tuple[list[MissionRun], float]:
    e = env(domain, tmp)
    paths = {}
    for record in (False, True):
        paths[record] = tmp / f'mission_record_{str(record).lower()}.yaml'
        paths[record].write_text(MISSION.format(record=str(record).lower()))
    runs = []
    for k in range(repeats):
        for record in (False, True):
            runs.append(mission_run(paths[record], e, tmp / f'mission_{k}_{record}', domain,
                                    record))
    startup = statistics.median(idle_recorder_cpu(e, tmp / f'idle{k}') for k in range(2))
    return runs, startup


def print_missions(runs: list[MissionRun], startup_cpu_s: float) -> None:
    off = [r for r in runs if not r.record]
    on = [r for r in runs if r.record]
    rtf_off = statistics.median(r.rtf for r in off)
    rtf_on = statistics.median(r.rtf for r in on)
    print(f'\n== mission: 3.5 m square (about {on[0].sim_s:.0f} s simulated), separate '
          f'processes, {len(on)} runs each, alternating ==')
    print('record   lock-step RTF (runs)               run_s   command CPU s   node CPU s')
    for label, group, rtf in (('false', off, rtf_off), ('true ', on, rtf_on)):
        each = ', '.join(f'{r.rtf:.1f}' for r in group)
        cmd = statistics.median(r.command_cpu_s for r in group)
        nodes = statistics.median(sum(r.node_cpu_s.values()) for r in group)
        run_s = statistics.median(r.run_s for r in group)
        print(f'{label}    {rtf:6.1f} x  ({each:24s})  {run_s:6.2f}   {cmd:13.2f}   '
              f'{nodes:10.2f}')
    print(f'ratio RTF record / no record = {rtf_on / rtf_off:.2f}')
    rec = [r.node_cpu_s.get('mcap_recorder', float('nan')) for r in on]
    life = statistics.median(rec)
    during = statistics.median(c - startup_cpu_s for c in rec)
    run_s = statistics.median(r.run_s for r in on)
    node_cpu = statistics.median(sum(r.node_cpu_s.values()) for r in on)
    cmd_cpu = statistics.median(r.command_cpu_s for r in on)
    extra = cmd_cpu - statistics.median(r.command_cpu_s for r in off)
    print(f'recorder CPU: {life:.2f} s over its life, of which about {startup_cpu_s:.2f} s '
          f'start-up (an idle recorder) -> {during:.2f} s while the graph runs')
    print(f'  = {100 * during / run_s:.0f} % of a core over the lock-step phase ({run_s:.2f} s'
          f' wall); {100 * life / node_cpu:.0f} % of the CPU of the node processes '
          f'({node_cpu:.2f} s), {100 * life / cmd_cpu:.0f} % of the CPU of the whole command '
          f'({cmd_cpu:.2f} s)')
    print(f'the command spends {extra:+.2f} s CPU more with recording than without '
          f'({100 * extra / statistics.median(r.command_cpu_s for r in off):+.0f} %)')
    bag_bytes = statistics.median(r.bag_bytes for r in on)
    bag_messages = statistics.median(r.bag_messages for r in on)
    print(f'bag: {bag_bytes:.0f} bytes, {bag_messages:.0f} messages '
          f'({bag_bytes / bag_messages:.0f} B per message, '
          f'{bag_bytes / MB / on[0].sim_s * 60:.2f} MB per simulated minute)')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0,
                        help='publishing time per throughput step, s')
    parser.add_argument('--rates', default='2000,5000,10000,15000,20000,30000,0',
                        help='target message rates of the throughput steps, msg/s, both topics '
                             'together; 0: as fast as the publisher can')
    parser.add_argument('--repeats', type=int, default=3,
                        help='missions per setting (record false/true)')
    parser.add_argument('--domain-id', type=int, default=90)
    parser.add_argument('--skip-throughput', action='store_true')
    parser.add_argument('--skip-mission', action='store_true')
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(',')]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if not args.skip_throughput:
            print_throughput(throughput(args.domain_id, tmp, args.seconds, rates), args.seconds)
            sys.stdout.flush()
        if not args.skip_mission:
            runs, startup = missions(args.domain_id, tmp, args.repeats)
            print_missions(runs, startup)


if __name__ == '__main__':
    main()

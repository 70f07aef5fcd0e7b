"""mcap_replayer as a process: the recorded timeline, the rate factor, /clock, the start offset,
latched waypoints first, damaged and missing bags (architecture.md §5)."""

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import TICK_NS, odom_at, write_bag
from graph_helpers import BIN, ros_env, ros_node, spin_until
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rosgraph_msgs.msg import Clock

from robosalmon_ros.interface import wire
from robosalmon_ros.interface.topics import CLOCK_QOS, STREAM_QOS, WAYPOINTS_QOS

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

TICKS = 150  # 3 s at 50 Hz


def replayer(tmp: Path, bag: Path, *params: str) -> subprocess.Popen[bytes]:
    args = [str(BIN / 'mcap_replayer'), '--ros-args', '-p', f'bag:={bag}']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, env=ros_env(tmp), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)


def play(tmp: Path, bag: Path, *params: str) -> tuple[list[tuple[float, int]],
                                                      list[tuple[float, int]], list[int], str]:
    """Replay into a subscriber: (wall s, odom stamp), (wall s, path stamp), clock ns, log."""
    odom: list[tuple[float, int]] = []
    paths: list[tuple[float, int]] = []
    clock: list[int] = []
    with ros_node('replay_probe', '/fish') as (node, executor):
        node.create_subscription(Odometry, 'odom', lambda d: odom.append(
            (time.monotonic(), wire.stamp_of(d))), STREAM_QOS, raw=True)
        node.create_subscription(PathMsg, 'waypoints', lambda m: paths.append(
            (time.monotonic(), m.header.stamp.sec)), WAYPOINTS_QOS)
        node.create_subscription(Clock, '/clock', lambda m: clock.append(
            m.clock.sec * 10**9 + m.clock.nanosec), CLOCK_QOS)
        proc = replayer(tmp, bag, *params)
        assert spin_until(executor, lambda: proc.poll() is not None, 120.0), 'replay hung'
        spin_until(executor, lambda: False, 0.3)  # the last messages on their way
        log = proc.stdout.read().decode() if proc.stdout else ''
        assert proc.returncode == 0, log
    return odom, paths, clock, log


def test_replay_keeps_the_recorded_timeline_and_its_rate(tmp_path: Path) -> None:
    write_bag(tmp_path / 'bag', TICKS, ('waypoints', 'odom', 'clock'))
    odom, paths, clock, _ = play(tmp_path, tmp_path / 'bag', 'clock:=true')
    assert [s for _, s in odom] == [k * TICK_NS for k in range(TICKS)]  # all, in order
    # the latched waypoints arrive before the stream starts
    assert len(paths) == 1 and paths[0][0] <= odom[0][0]
    arrival = np.array([t for t, _ in odom]) - odom[0][0]
    recorded = np.arange(TICKS) * TICK_NS / 1e9
    error_ms = np.abs(arrival - recorded) * 1e3
    # absolute deadlines: the error does not grow along the bag (loose: a loaded 2-core machine)
    assert np.median(error_ms) < 20.0 and np.percentile(error_ms, 90) < 50.0, error_ms
    # /clock: the log times, increasing; the recorded /clock is replaced, not doubled
    assert clock == sorted(clock) and clock[-1] == (TICKS - 1) * TICK_NS
    assert set(clock) <= {k * TICK_NS for k in range(TICKS)} and len(clock) > 0.9 * TICKS
    # twice as fast, from 1 s on: the span halves; the waypoints (t = 0) still come first
    odom2, paths2, _, _ = play(tmp_path, tmp_path / 'bag', 'rate:=2.0', 'start_offset_s:=1.0')
    assert odom2[0][1] == 50 * TICK_NS and len(odom2) == TICKS - 50
    assert len(paths2) == 1 and paths2[0][0] <= odom2[0][0]
    span = odom2[-1][0] - odom2[0][0]
    expected = (TICKS - 51) * TICK_NS / 1e9 / 2.0
    assert 0.8 * expected < span < expected + 0.5, span


def test_a_truncated_bag_plays_what_it_holds_and_a_missing_one_is_an_error(
        tmp_path: Path) -> None:
    write_bag(tmp_path / 'bag', 3000, ('odom', 'command', 'state'))
    data = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    cut = tmp_path / 'killed.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    odom, _, _, log = play(tmp_path, cut, 'rate:=50.0', "topics:=['/fish/odom']")
    assert 'not finalized' in log
    assert 0 < len(odom) < 3000
    assert [s for _, s in odom] == [k * TICK_NS for k in range(len(odom))]
    missing = replayer(tmp_path, tmp_path / 'nothing')
    out, _ = missing.communicate(timeout=60)
    assert missing.returncode == 2 and b'no bag at' in out


def test_topics_of_unknown_types_are_skipped_and_the_rest_plays(tmp_path: Path) -> None:
    from robosalmon_ros.bag.writer import BagWriter

    bag = BagWriter(tmp_path / 'bag')
    odom = bag.add_topic('/fish/odom', 'nav_msgs/msg/Odometry')
    alien = bag.add_topic('/fish/alien', 'alien_msgs/msg/Probe', definition='int32 x\n')
    for k in range(50):
        bag.write(alien, k * TICK_NS, k * TICK_NS, b'\x00\x01\x00\x00\x07\x00\x00\x00')
        bag.write(odom, k * TICK_NS, k * TICK_NS, odom_at(k))
    bag.close()
    received, _, _, log = play(tmp_path, tmp_path / 'bag', 'rate:=10.0')
    assert "unknown type 'alien_msgs/msg/Probe'" in log
    assert [s for _, s in received] == [k * TICK_NS for k in range(50)], log


SLOW_READER = """
import sys, time
import rclpy
from nav_msgs.msg import Odometry
from robosalmon_ros.interface.topics import STREAM_QOS
rclpy.init()
node = rclpy.create_node('slow_reader', namespace='/fish')
got = []
sub = node.create_subscription(Odometry, 'odom', got.append, STREAM_QOS, raw=True)
while sub.get_publisher_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.01)
print('matched', flush=True)
end = time.monotonic() + 60.0  # (from its match: the wait for the play, the stop, the rest)
while time.monotonic() < end and len(got) < int(sys.argv[1]):
    rclpy.spin_once(node, timeout_sec=0.05)
print(len(got), flush=True)
"""


def test_a_reader_stopped_through_the_replay_still_gets_every_message(
        tmp_path: Path) -> None:
    """The replayer waits for its readers to acknowledge what it played before it exits: a
    reliable message not yet delivered dies with its writer (a loaded machine's reader got
    none of a short replay). Here the reader is stopped (SIGSTOP) once the replay plays, until
    after its end."""
    import signal
    import sys

    from diagnostic_msgs.msg import DiagnosticArray

    from robosalmon_ros.interface.topics import DIAGNOSTICS_QOS

    ticks = 500  # 10 s of bag at 5x: 2 s
    write_bag(tmp_path / 'bag', ticks, ('odom',))
    reader = subprocess.Popen([sys.executable, '-c', SLOW_READER, str(ticks)],
                              env=ros_env(tmp_path), stdout=subprocess.PIPE, text=True)
    player = None
    try:
        with ros_node('diag_probe', '/') as (node, executor):
            playing: list[bool] = []
            node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: playing.extend(
                True for st in m.status if 'mcap_replayer' in st.name
                and st.message == 'playing'), DIAGNOSTICS_QOS)
            player = replayer(tmp_path, tmp_path / 'bag', 'rate:=5.0')
            assert reader.stdout is not None and reader.stdout.readline().strip() == 'matched'
            assert spin_until(executor, lambda: bool(playing), 60.0)
        reader.send_signal(signal.SIGSTOP)
        time.sleep(4.0)
        reader.send_signal(signal.SIGCONT)
        out = player.communicate(timeout=60)[0].decode()
        got = int(reader.communicate(timeout=90)[0].strip())
    finally:
        for proc in (reader, player):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert player.returncode == 0, out
    assert got == ticks, (got, out)


def test_robosalmon_replay_loops_until_sigint(tmp_path: Path) -> None:
    """The replay command in the foreground: --loop plays the bag again and again, a SIGINT to
    the command stops the node, exit 0."""
    import signal

    from test_graph import ROBOSALMON

    write_bag(tmp_path / 'bag', 50, ('odom',))
    with ros_node('loop_probe', '/fish') as (node, executor):
        stamps: list[int] = []
        node.create_subscription(Odometry, 'odom', lambda d: stamps.append(wire.stamp_of(d)),
                                 STREAM_QOS, raw=True)
        proc = subprocess.Popen(
            [str(ROBOSALMON), 'replay', str(tmp_path / 'bag'), '--loop', '--rate', '10'],
            env=ros_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            assert spin_until(executor, lambda: len(stamps) >= 130, 60.0), len(stamps)
        finally:
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out.decode()
    # each pass is the whole bag in order
    assert stamps[:100] == [k * TICK_NS for k in range(50)] * 2


def test_a_jump_in_the_log_times_is_played_without_the_wait(tmp_path: Path) -> None:
    """A gap of 2^63 ns between two log times (a damaged time, a clock jump): the replay goes
    on at once with a WARN naming the jump, instead of sleeping for centuries; a log time past
    what /clock can hold is not published as one."""
    from robosalmon_ros.bag.writer import BagWriter

    bag = BagWriter(tmp_path / 'bag')
    odom = bag.add_topic('/fish/odom', 'nav_msgs/msg/Odometry')
    for k in range(40):
        log_ns = k * TICK_NS + (2**63 if k >= 20 else 0)
        bag.write(odom, log_ns, log_ns, odom_at(k))
    bag.close()
    received, _, clock, log = play(tmp_path, tmp_path / 'bag', 'clock:=true', 'rate:=5.0')
    assert [s for _, s in received] == [k * TICK_NS for k in range(40)]
    assert 'the log time jumps by 9.22337e+09 s' in log, log
    assert 'do not fit /clock' in log, log
    assert clock and max(clock) == 19 * TICK_NS


def test_a_bag_with_a_binary_metadata_yaml_plays(tmp_path: Path) -> None:
    write_bag(tmp_path / 'bag', 20, ('odom',))
    (tmp_path / 'bag' / 'metadata.yaml').write_bytes(bytes(range(256)))
    received, _, _, log = play(tmp_path, tmp_path / 'bag', 'rate:=5.0')
    assert 'metadata.yaml is unreadable' in log, log
    assert [s for _, s in received] == [k * TICK_NS for k in range(20)]

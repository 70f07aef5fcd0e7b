"""Missions recorded to MCAP in rosbag2 layout, read back with rosbags and mcap; a recorder killed
with SIGKILL loses at most its last second (architecture.md §5)."""

import contextlib
import json
import signal
import struct
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml
from graph_helpers import (
    BIN,
    NODES,
    START_AUTO,
    ros_env,
    ros_node,
    spin_until,
    start_node,
    stop,
)
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from test_graph import MISSION, ROBOSALMON, domain

from robosalmon_ros.interface import wire
from robosalmon_ros.interface.messages import path_from_waypoints
from robosalmon_ros.interface.topics import STREAM_QOS, WAYPOINTS_QOS
from robosalmon_ros.runtime.parameters import declared_defaults
from robosalmon_ros.runtime.ticks import ns_stamp

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

TICK_TOPICS = ('odom', 'tail/state', 'tail/command', 'tail/servo_setpoint',
               'guidance/heading_reference', 'guidance/status', 'env/current')


def test_a_mission_bag_reads_back_with_rosbags_and_mcap(tmp_path: Path) -> None:
    mission = tmp_path / 'mission.yaml'
    mission.write_text('duration_s: 60.0\n'
                       'waypoints: [{north_m: 3.0, east_m: 0.0}, {north_m: 3.0, east_m: 3.5}]\n')
    done = subprocess.run(
        [str(ROBOSALMON), 'mission', str(mission), '--out', str(tmp_path / 'run'),
         '--domain-id', domain()], env=ros_env(tmp_path), capture_output=True, text=True,
        timeout=600, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    ticks = round(summary['end_time_s'] * 50) + 1  # tick 0 to the last tick collected
    bag = tmp_path / 'run' / 'bag'
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'metadata.yaml']
    counts: Counter[str] = Counter()
    queued = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, _, raw in reader.messages():
            # custom types from the stored msgdefs
            msg = reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] += 1
            # guidance's QUEUED answers to the path (one more for each status reader that
            # matched while the path waited) are no tick's
            if connection.topic.endswith('/guidance/status') and msg.state == 5:  # QUEUED
                queued += 1
    assert types['/robosalmon/tail/state'] == 'robosalmon_msgs/msg/TailState'
    # what a failure needs to tell which side moved: the collector's end or the graph's
    seen = (f"summary: end {summary['end_time_s']} s, mission {summary['mission_time_s']} s, "
            f"{summary['end_reason']}; bag: {dict(counts)}; mission output: {done.stdout}")
    for topic in TICK_TOPICS:
        # every tick the mission collected is in the bag. The graph runs on until SIGINT: the
        # collector's last piece of tick k is tail/state (k), which the plant sends after odom
        # (k + 1), so a tick or two more are in the bag. A node slow to stop on SIGINT would
        # add far more.
        answers = queued if topic == 'guidance/status' else 0
        assert ticks <= counts[f'/robosalmon/{topic}'] - answers <= ticks + 5, f'{topic}: {seen}'
    assert counts['/robosalmon/waypoints'] == 1
    assert queued <= 4, seen
    assert counts['/clock'] >= ticks // declared_defaults('plant_simulator')['clock_every_ticks']
    assert '/parameter_events' not in counts
    with (bag / 'bag_0.mcap').open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == sum(counts.values())
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
            assert 'reliability' in channel.metadata['offered_qos_profiles']
        assert sum(1 for _ in reader.iter_decoded_messages()) == sum(counts.values())
        assert {c.compression for c in reader.get_summary().chunk_indexes} == {'zstd'}
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == sum(counts.values())
    by_topic = {t['topic_metadata']['name']: t['message_count']
                for t in meta['topics_with_message_count']}
    assert by_topic == dict(counts)
    # sim time: log times are the ticks' times
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        odom = [c for c in reader.connections if c.topic == '/robosalmon/odom']
        stamps = [t for _, t, _ in reader.messages(connections=odom)]
    assert stamps[:3] == [0, 20_000_000, 40_000_000]
    check_report(tmp_path, tmp_path / 'run')
    check_replay(tmp_path, tmp_path / 'run')


def check_report(tmp_path: Path, run: Path) -> None:
    """The report of the mission's bag gives the mission's own CSV and figures."""
    done = subprocess.run([str(ROBOSALMON), 'report', str(run / 'bag')], capture_output=True,
                          text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    report = run / 'bag_report'
    mission = json.loads((run / 'summary.json').read_text())
    from_bag = json.loads((report / 'summary.json').read_text())
    for key in ('mission_completed', 'mission_time_s', 'waypoints_reached', 'mean_surge_m_s',
                'cross_track_mean_m', 'cross_track_max_m', 'strouhal', 'offset_rms_deg',
                'servo_energy_j', 'end_time_s'):
        assert from_bag[key] == mission[key], key
    assert (report / 'trajectory.csv').read_text() == (run / 'trajectory.csv').read_text()
    assert {p.name for p in report.glob('*.png')} == {
        'trajectory.png', 'heading.png', 'tail.png', 'cross_track.png'}
    assert (report / 'report.html').read_text().count('data:image/png;base64,') == 4


def check_replay(tmp_path: Path, run: Path) -> None:
    """Guidance and controller against the replayed bag give the recorded outputs exactly;
    with other gains they do not, and the check says so."""
    env = ros_env(tmp_path)
    done = subprocess.run(
        [str(ROBOSALMON), 'replay-check', str(run / 'bag'), '--rate', '20', '--domain-id',
         domain()], env=env, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads((run / 'bag_replay_check' / 'replay_check.json').read_text())
    assert result['passed'] and set(result['topics']) == {
        'guidance/heading_reference', 'guidance/status', 'tail/command'}
    for figures in result['topics'].values():
        assert figures['matched'] == figures['recorded'] > 1000
        assert figures['max_abs_diff'] == 0.0 and figures['first_miss_s'] is None
    params = yaml.safe_load((run / 'node_params.yaml').read_text())
    params['/**/heading_controller']['ros__parameters']['pid']['kp'] *= 1.5
    changed = tmp_path / 'changed_params.yaml'
    changed.write_text(yaml.safe_dump(params))
    done = subprocess.run(
        [str(ROBOSALMON), 'replay-check', str(run / 'bag'), '--rate', '20', '--params',
         str(changed), '--out', str(tmp_path / 'changed'), '--domain-id', domain()], env=env,
        capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 1, done.stdout + done.stderr
    result = json.loads((tmp_path / 'changed' / 'replay_check.json').read_text())
    assert not result['passed']
    assert result['topics']['tail/command']['max_abs_diff'] > 1e-4
    # the first tick the gains change (the heading error is 0 before the first turn)
    assert 0.0 <= result['topics']['tail/command']['first_miss_s'] < 30.0
    assert 'first miss at t = ' in done.stdout
    # guidance does not read the controller's gains: its outputs still match
    assert result['topics']['guidance/heading_reference']['max_abs_diff'] == 0.0
    assert result['topics']['guidance/heading_reference']['first_miss_s'] is None


def test_a_killed_recorder_loses_at_most_its_last_second(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    log = tmp_path / 'recorder.log'
    recorder = subprocess.Popen(
        [str(BIN / 'mcap_recorder'), '--ros-args', '-r', '__ns:=/fish1', '-p',
         f'output:={bag}', '-p', 'use_sim_time:=true'], env=ros_env(tmp_path),
        stdout=log.open('wb'), stderr=subprocess.STDOUT)
    # recording before the graph starts (whose forked nodes are up long before an exec'd
    # recorder): the run's ticks are all there to be lost or kept
    deadline = time.monotonic() + 60.0
    while 'recording to' not in log.read_text() and recorder.poll() is None:
        assert time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)
    procs = {name: start_node(name, '/fish1', tmp_path, *START_AUTO) for name in NODES}
    procs['mcap_recorder'] = recorder
    try:
        with ros_node('kill_tester', '/fish1') as (node, executor):
            arrivals: list[tuple[float, int]] = []  # (wall s, stamp ns)
            node.create_subscription(Odometry, 'odom', lambda m: arrivals.append((
                time.monotonic(), m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)),
                STREAM_QOS)
            pub = node.create_publisher(type(path_from_waypoints((), ns_stamp(0))),
                                        'waypoints', WAYPOINTS_QOS)
            pub.publish(path_from_waypoints(tuple(MISSION), ns_stamp(0)))
            # and the 1000th tick a second old: what the kill may lose is the last second, and
            # a fast graph sent 1500 ticks in under 2 s (then fewer than 500 were older)
            assert spin_until(executor, lambda: len(arrivals) > 1500
                              and time.monotonic() - arrivals[1000][0] > 1.0, 240.0)
            procs['mcap_recorder'].send_signal(signal.SIGKILL)
            killed_at = time.monotonic()
            procs['mcap_recorder'].wait(timeout=10)
            old = {stamp for t, stamp in arrivals if t < killed_at - 1.0}
    finally:
        codes = stop(procs)
    assert codes['mcap_recorder'] == -signal.SIGKILL
    recorded: set[int] = set()
    with (bag / 'bag_0.mcap').open('rb') as f:
        channels: dict[int, str] = {}
        # the killed file ends mid-record (mcap raises EndOfFile or a struct.error there)
        with contextlib.suppress(McapError, struct.error):
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and channels[record.channel_id] == '/fish1/odom':
                    recorded.add(wire.stamp_of(record.data))
    assert recorded, 'nothing read back from the killed bag'
    # every odom older than a second before the kill, from the recorder's first tick on
    expected = {s for s in old if s >= min(recorded)}
    assert len(expected) > 500
    assert len(expected & recorded) >= 0.99 * len(expected), (len(recorded), len(expected))
    # robosalmon recover: an indexed copy that rosbags opens, every salvaged message in it
    done = subprocess.run([str(ROBOSALMON), 'recover', str(bag)], capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert 'not finalized' in done.stderr
    recovered_odom: set[int] = set()
    with AnyReader([tmp_path / 'bag_recovered'],
                   default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == '/fish1/odom':
                recovered_odom.add(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert recovered_odom == recorded


def test_robosalmon_record_keeps_every_message_of_a_1khz_stream(tmp_path: Path) -> None:
    """robosalmon record in the foreground: topics picked up once they appear, nothing dropped
    at 1 kHz (twenty times the tick), SIGINT finalizes the bag."""
    bag = tmp_path / 'rec'
    recorder = subprocess.Popen(
        [str(ROBOSALMON), 'record', '--out', str(bag), '--topics', '/fish/odom',
         '/fish/tail/command'], env=ros_env(tmp_path), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT)
    sent = 2000
    try:
        with ros_node('record_feeder', '/fish') as (node, executor):
            odom = node.create_publisher(Odometry, 'odom', STREAM_QOS)
            assert spin_until(executor, lambda: odom.get_subscription_count() > 0, 60.0)
            start = time.monotonic()
            for k in range(sent):
                odom.publish(wire.encode_odometry(k * 1_000_000, 'map', 'base_link',
                                                  (0.0,) * 6 + (1.0,), (0.0,) * 6))
                delay = start + (k + 1) * 1e-3 - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            spin_until(executor, lambda: False, 1.5)  # the recorder drains its queue
    finally:
        recorder.send_signal(signal.SIGINT)
        out, _ = recorder.communicate(timeout=60)
    assert recorder.returncode == 0, out.decode()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/fish/odom': sent}  # tail/command never appeared: not in the bag
    with (bag / 'rec_0.mcap').open('rb') as f:
        stamps = [wire.stamp_of(m.data) for _, _, m in make_reader(f).iter_messages()]
    assert stamps == [k * 1_000_000 for k in range(sent)]

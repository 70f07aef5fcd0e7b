"""mcap_recorder on write errors: a bag folder that cannot be created is a clear start-up error;
a full disk (a file-size limit, EFBIG) stops recording with an ERROR and exit 1, leaving what was
written readable (README, Recording)."""

import errno
import os
import resource
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from graph_helpers import BIN, ros_env, ros_node, spin_until
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.runtime.ticks import ns_stamp, stamp_ns

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

# the recorder may write files of at most this size: its bag fills up after a few chunks
FILE_SIZE_LIMIT = 200_000


def run_recorder(tmp_path: Path, output: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    """The recorder alone, until it exits (it should: its bag cannot be created)."""
    return subprocess.run(
        [str(BIN / 'mcap_recorder'), '--ros-args', '-r', '__ns:=/unwritable', '-p',
         f'output:={output}', *extra], env=ros_env(tmp_path), capture_output=True, text=True,
        timeout=120, check=False)


def test_a_bag_folder_under_a_regular_file_is_a_clear_error(tmp_path: Path) -> None:
    # a parent that is a regular file: NotADirectoryError even for root (chmod does not stop
    # root)
    blocker = tmp_path / 'file'
    blocker.write_text('not a folder\n')
    output = blocker / 'bag'
    done = run_recorder(tmp_path, output)
    assert done.returncode != 0, done.stdout + done.stderr
    text = done.stdout + done.stderr
    assert 'start-up failed' in text and str(output) in text, text
    assert os.strerror(errno.ENOTDIR) in text, text
    assert blocker.read_text() == 'not a folder\n'


# run_node's contract for start-up errors (test_graph_config checks it for the other nodes):
# the message on stderr and exit 2, no traceback
@pytest.mark.parametrize('case', [
    'under_a_file', 'a_file', 'bad_parameter'])
def test_start_up_errors_exit_2_with_the_message_and_no_traceback(tmp_path: Path,
                                                                  case: str) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('')
    output, extra, named = {
        'under_a_file': (blocker / 'bag', [], str(blocker / 'bag')),
        'a_file': (blocker, [], str(blocker)),
        'bad_parameter': (tmp_path / 'bag', ['-p', 'flush_period_s:=100.0'], 'flush_period_s'),
    }[case]
    done = run_recorder(tmp_path, output, *extra)
    assert 'Traceback' not in done.stderr, done.stderr
    assert done.returncode == 2
    assert 'start-up failed' in done.stderr and named in done.stderr, done.stderr


def limit_file_size() -> None:
    """In the child before exec: writes past FILE_SIZE_LIMIT fail with EFBIG instead of raising
    SIGXFSZ (whose default action kills the process); both survive exec."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def odometry(i: int) -> bytes:
    msg = Odometry()
    msg.header.stamp = ns_stamp(i * 1_000_000)
    msg.header.frame_id, msg.child_frame_id = 'map', 'base_link'
    msg.pose.pose.position.x = float(i)
    msg.pose.pose.position.y = 0.001 * i
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x = 0.2 + 1e-6 * i
    return serialize_message(msg)


def test_a_full_disk_stops_recording_with_exit_1_and_a_readable_bag(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    log_path = tmp_path / 'recorder.log'
    # started before this test's ROS context exists, so no DDS thread runs during the fork
    # (preexec_fn). Under the limit Fast DDS cannot size its shared-memory segment either: the
    # recorder logs 'Unable to Register SHM Transport' and talks over UDP, which is enough here.
    with log_path.open('wb') as log_file:
        recorder = subprocess.Popen(
            [str(BIN / 'mcap_recorder'), '--ros-args', '-r', '__ns:=/efbig', '-p',
             f'output:={bag}', '-p', 'topics:=[odom]', '-p', 'flush_period_s:=0.1'],
            env=ros_env(tmp_path), stdout=log_file, stderr=subprocess.STDOUT,
            preexec_fn=limit_file_size)
    published = 0
    try:
        with ros_node('efbig_publisher', '/efbig') as (node, executor):
            pub = node.create_publisher(Odometry, 'odom', STREAM_QOS)
            assert spin_until(executor, lambda: pub.get_subscription_count() >= 1
                              or recorder.poll() is not None, 120.0), 'recorder never matched'
            assert recorder.poll() is None, log_path.read_text()
            spin_until(executor, lambda: False, 0.5)  # the recorder's side of the match settles
            deadline = time.monotonic() + 180.0
            # a few kHz (bursts of 20, then 5 ms) until the bag fills up and the recorder exits
            while recorder.poll() is None and time.monotonic() < deadline:
                for _ in range(20):
                    pub.publish(odometry(published))
                    published += 1
                time.sleep(0.005)
        code = recorder.wait(timeout=60)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
    log = log_path.read_text()
    assert code == 1, f'exit {code} after {published} messages:\n{log}'
    errors = [line for line in log.splitlines()
              if line.startswith('[ERROR]') and 'recording stopped' in line]
    assert errors, log
    assert os.strerror(errno.EFBIG) in errors[0] and 'bag_0.mcap' in errors[0], errors
    mcap_file = bag / 'bag_0.mcap'
    assert 0 < mcap_file.stat().st_size <= FILE_SIZE_LIMIT
    # metadata.yaml, written when the bag opened, is intact
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['relative_file_paths'] == [
        'bag_0.mcap']
    # the bag ends mid-record where the write failed; every complete record before reads back.
    # A cut record fails in whichever way its parser meets the short read (EndOfFile,
    # struct.error, a zstd error on the chunk): accept any, but only at the end of the file.
    records: list[object] = []
    with mcap_file.open('rb') as f:
        try:
            records.extend(StreamReader(f).records)
        except Exception as exc:
            assert f.tell() == mcap_file.stat().st_size, (
                f'damage before the end: {exc!r} at byte {f.tell()}')
    schemas: dict[int, str] = {}
    channels: dict[int, str] = {}
    seen: list[int] = []
    for record in records:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            assert schemas[record.schema_id] == 'nav_msgs/msg/Odometry'
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            assert channels[record.channel_id] == '/efbig/odom'
            msg = deserialize_message(record.data, Odometry)
            i = round(msg.pose.pose.position.x)
            assert stamp_ns(msg.header.stamp) == i * 1_000_000
            assert msg.child_frame_id == 'base_link'
            seen.append(i)
        assert not isinstance(record, Footer), 'a finalized bag: the write never failed'
    assert len(seen) >= 100, f'{len(seen)} messages read back of {published} published'
    # reliable keep-all from one publisher: what was written is a run without gaps
    assert seen == list(range(seen[0], seen[0] + len(seen)))
    assert seen[-1] < published

"""Damaged bags (issue 14): every intact chunk is read back, every damaged one named; an outlier
stamp in the report; bad metadata.yaml, a full disk and huge coordinates in the commands and
plots. Real MCAP files from our BagWriter, checked against mcap's own reader and rosbags."""

import dataclasses
import math
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import TICK_NS, chunk_messages, odom_at, write_bag
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from test_graph import ROBOSALMON

from robosalmon_ros.bag.reader import open_bag
from robosalmon_ros.bag.recover import recover
from robosalmon_ros.bag.report import write_report
from robosalmon_ros.bag.writer import BagWriter
from robosalmon_ros.interface import wire

TICKS = 3000
TOPICS = ('waypoints', 'odom', 'command', 'state')
CHUNK_BYTES = 512 * 1024  # 7 chunks of the 3000 ticks, as in the issue


@pytest.fixture(scope='module')
def original(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp('damage') / 'bag'
    write_bag(folder, TICKS, TOPICS, chunk_size=CHUNK_BYTES)
    return folder / 'bag_0.mcap'


def damage(data: bytes, where: list[int]) -> bytes:
    out = bytearray(data)
    for pos in where:
        out[pos] ^= 0x40
    return bytes(out)


def read_all(path: Path) -> tuple[list[tuple[str, int, int, bytes]], list[str]]:
    bag = open_bag(path)
    messages = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in bag.messages()]
    return messages, bag.problems


def expected_without(chunks: list[tuple[int, int, list[tuple[str, int, int, bytes]]]],
                     lost: set[int]) -> list[tuple[str, int, int, bytes]]:
    kept = [m for k, (_, _, msgs) in enumerate(chunks) if k not in lost for m in msgs]
    return sorted(kept, key=lambda m: m[1])


# where in chunk k a byte is damaged: its compressed data, its record length, its CRC field
PLACES = {'data': lambda off, length: off + length // 2,
          'length': lambda off, length: off + 1 + 3,
          'crc': lambda off, length: off + 9 + 24 + 1}


@pytest.mark.parametrize('place', sorted(PLACES))
@pytest.mark.parametrize('chunk', [0, 3, 6])
def test_one_damaged_chunk_loses_only_its_messages_and_is_named(
        tmp_path: Path, original: Path, place: str, chunk: int) -> None:
    chunks = chunk_messages(original)
    assert len(chunks) == 7
    offset, length, _ = chunks[chunk]
    path = tmp_path / 'damaged.mcap'
    path.write_bytes(damage(original.read_bytes(), [PLACES[place](offset, length)]))
    messages, problems = read_all(path)
    # every message of the other six chunks, identical and in log-time order
    assert messages == expected_without(chunks, {chunk})
    named = [p for p in problems if f'chunk {chunk + 1} of 7 (byte {offset}' in p]
    assert named and 'damaged' in named[0], problems
    assert not open_bag(path).complete


def test_damage_in_several_chunks_and_a_cut_file(tmp_path: Path, original: Path) -> None:
    """A recorder killed mid-chunk whose file also took bit flips in two chunks: no summary to
    help, yet every complete, intact chunk before and after the damage reads back."""
    chunks = chunk_messages(original)
    data = damage(original.read_bytes(), [chunks[1][0] + 100, chunks[4][0] + 1 + 2])
    cut_at = chunks[6][0] + chunks[6][1] // 2
    path = tmp_path / 'killed.mcap'
    path.write_bytes(data[:cut_at])
    messages, problems = read_all(path)
    assert messages == expected_without(chunks, {1, 4, 6})
    assert any('chunk 2 of ' in p and 'CRC' in p for p in problems), problems
    assert any(f'read on from byte {chunks[5][0]}' in p for p in problems), problems
    assert any('not finalized' in p for p in problems), problems


def test_a_damaged_summary_costs_no_message(tmp_path: Path, original: Path) -> None:
    data = original.read_bytes()
    chunks = chunk_messages(original)
    # the footer (29 bytes before the closing magic) says where the summary starts
    (summary_start,) = struct.unpack_from('<Q', data, len(data) - 8 - 29 + 9)
    summary_pos = summary_start + 40
    path = tmp_path / 'summary.mcap'
    path.write_bytes(damage(data, [summary_pos]))
    messages, problems = read_all(path)
    assert messages == expected_without(chunks, set())
    assert any('summary section fails its CRC' in p for p in problems), problems


def test_recover_copies_every_intact_message_for_rosbags(tmp_path: Path,
                                                         original: Path) -> None:
    chunks = chunk_messages(original)
    path = tmp_path / 'damaged.mcap'
    path.write_bytes(damage(original.read_bytes(), [chunks[2][0] + 500]))
    done = recover(path, tmp_path / 'recovered')
    assert any('chunk 3 of 7' in p for p in done.problems)
    expected = expected_without(chunks, {2})
    got = []
    with AnyReader([tmp_path / 'recovered'],
                   default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        for connection, log_time, raw in reader.messages():
            got.append((connection.topic, log_time, bytes(raw)))
    assert got == [(t, log, data) for t, log, _, data in expected]


def test_a_report_leaves_an_outlier_stamp_out_and_names_it(tmp_path: Path) -> None:
    """One odom stamped 2^31 - 1 s among 30 s of ticks: the table is the 30 s (not 800 GiB)."""
    writer = BagWriter(tmp_path / 'bag')
    odom = writer.add_topic('/fish/odom', 'nav_msgs/msg/Odometry')
    for k in range(1500):
        writer.write(odom, k * TICK_NS, k * TICK_NS, odom_at(k))
    late = (2**31 - 1) * 10**9
    wild = wire.encode_odometry(late, 'map', 'base_link', (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
                                (0.0,) * 6)
    writer.write(odom, 1500 * TICK_NS, 1500 * TICK_NS, wild)
    writer.close()
    report = write_report(tmp_path / 'bag', tmp_path / 'report', ['test'])
    assert report.rows == 1500
    assert any('/fish/odom: 1 messages stamped far outside the run (2147483647.000 s)' in p
               for p in report.problems), report.problems


def test_the_report_table_is_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from robosalmon_ros.bag import report as report_module

    monkeypatch.setattr(report_module, 'MAX_ROWS', 1000)
    write_bag(tmp_path / 'bag', 1500, ('odom',))
    report = write_report(tmp_path / 'bag', tmp_path / 'report', ['test'])
    assert report.rows == 1000
    assert any('the table stops after 1000 rows' in p for p in report.problems)


def run_command(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ROBOSALMON), *args], capture_output=True, text=True,
                          timeout=300, check=False)


BAD_METADATA = {'binary': bytes(range(256)) * 8, 'nested': b'[' * 50_000 + b']' * 50_000,
                'a_list': b'- 1\n- 2\n', 'paths_outside': (
                    b'rosbag2_bagfile_information:\n  relative_file_paths: [/etc/passwd]\n')}


@pytest.mark.parametrize('kind', sorted(BAD_METADATA))
def test_a_bad_metadata_yaml_is_a_line_not_a_traceback(tmp_path: Path, kind: str) -> None:
    write_bag(tmp_path / 'bag', 100, ('odom',))
    (tmp_path / 'bag' / 'metadata.yaml').write_bytes(BAD_METADATA[kind])
    for command in ('report', 'recover'):
        done = run_command(command, str(tmp_path / 'bag'), '--out', str(tmp_path / command))
        assert 'Traceback' not in done.stderr, done.stderr
        assert done.returncode == 0, done.stderr
        assert 'metadata.yaml is unreadable' in done.stderr, done.stderr
    assert open_bag(tmp_path / 'bag').message_count == 100  # read from the .mcap found


@pytest.mark.graph
def test_replay_check_of_a_bag_with_bad_metadata_exits_2(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'bag')
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    writer.close()
    (tmp_path / 'bag' / 'metadata.yaml').write_bytes(BAD_METADATA['binary'])
    done = run_command('replay-check', str(tmp_path / 'bag'), '--out', str(tmp_path / 'check'))
    assert 'Traceback' not in done.stderr, done.stderr
    assert done.returncode == 2 and 'robosalmon replay-check:' in done.stderr, done.stderr


@pytest.fixture
def full_disk(tmp_path: Path) -> object:
    """A 64 kB tmpfs: a report does not fit (needs root; skipped where mount is refused)."""
    mount = tmp_path / 'full'
    mount.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=64k', 'tmpfs', str(mount)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs: {done.stderr.strip()}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', str(mount)], check=False)


def test_a_report_on_a_full_disk_is_one_line_and_exit_1(tmp_path: Path,
                                                        full_disk: Path) -> None:
    write_bag(tmp_path / 'bag', 1500, ('odom', 'command'))
    done = run_command('report', str(tmp_path / 'bag'), '--out', str(full_disk / 'report'))
    assert 'Traceback' not in done.stderr, done.stderr
    assert done.returncode == 1, done.stderr  # the command failed; its input was good
    assert 'robosalmon report: cannot write the report' in done.stderr
    assert 'No space left on device' in done.stderr


def test_a_report_of_huge_positions_plots_what_is_on_scale(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'bag')
    odom = writer.add_topic('/fish/odom', 'nav_msgs/msg/Odometry')
    for k in range(200):
        far = (1e308 if k % 2 else -1e308) if 20 <= k < 30 else 0.01 * k
        data = wire.encode_odometry(k * TICK_NS, 'map', 'base_link',
                                    (far, 0.01 * k, 0.0, 0.0, 0.0, 0.0, 1.0), (0.1,) + (0.0,) * 5)
        writer.write(odom, k * TICK_NS, k * TICK_NS, data)
    writer.close()
    done = run_command('report', str(tmp_path / 'bag'), '--out', str(tmp_path / 'report'))
    assert 'Traceback' not in done.stderr, done.stderr
    assert done.returncode == 0, done.stderr
    assert (tmp_path / 'report' / 'trajectory.png').stat().st_size > 0


def plot_result(waypoints: list[tuple[float, float]], east_m: list[float]) -> object:
    """A short sim run whose waypoints and east positions are the given values."""
    from robosalmon_ros.core.guidance import Waypoint
    from robosalmon_ros.core.runner import COLUMN, RunResult
    from robosalmon_ros.interface.config import scenario_from_mapping

    scenario = scenario_from_mapping({'duration_s': 1.0})
    scenario = dataclasses.replace(scenario, waypoints=tuple(
        Waypoint(n, e) for n, e in waypoints))
    log = np.zeros((50, len(COLUMN)))
    log[:, COLUMN['t_s']] = np.arange(50) * 0.02
    log[:, COLUMN['north_m']] = np.linspace(0.0, 1.0, 50)
    log[:, COLUMN['east_m']] = np.resize(east_m, 50)
    return RunResult(scenario, log, 'duration', False, None, 0, None)


# each made matplotlib raise (axis limits inf, or an overflow in its ticker)
HUGE = {'waypoints': ([(1e308, 1e308), (-1e308, -1e308)], [0.0]),
        'positions': ([(10.0, 0.0)], [1e308, -1e308])}


@pytest.mark.parametrize('case', sorted(HUGE))
def test_write_plot_takes_huge_coordinates(tmp_path: Path, case: str) -> None:
    from robosalmon_ros.bag.run_output import write_plot

    write_plot(tmp_path / 'plot.png', plot_result(*HUGE[case]), 'huge')  # type: ignore[arg-type]
    assert (tmp_path / 'plot.png').stat().st_size > 0


@pytest.mark.timeout(240)
def test_many_waypoints_draw_as_one_collection(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.pyplot as plt

    from robosalmon_ros.bag.run_output import write_plot

    figures = []
    monkeypatch.setattr(plt, 'close', figures.append)
    n = 100_000
    result = plot_result([(math.cos(k) * k, math.sin(k) * k) for k in range(1, n + 1)], [0.0])
    write_plot(tmp_path / 'plot.png', result, 'many')  # type: ignore[arg-type]
    track = figures[0].axes[0]
    assert not track.patches  # no Circle per waypoint
    circles = [c for c in track.collections if len(c.get_offsets()) == n]
    assert len(circles) == 1
    assert (tmp_path / 'plot.png').stat().st_size > 0

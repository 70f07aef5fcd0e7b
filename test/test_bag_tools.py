"""Bag reading, recovery, the replay timeline and the report, on synthetic bags (no graph)."""

import hashlib
import json
import math
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from bag_helpers import SPEED_M_S, TICK_NS, write_bag
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from test_graph import ROBOSALMON

from robosalmon_ros.bag.play import (
    PlayError,
    Timeline,
    is_latched,
    parse_remaps,
    remapped,
    select_topics,
    split_latched,
)
from robosalmon_ros.bag.reader import BagMessage, open_bag
from robosalmon_ros.bag.recover import default_destination, recover
from robosalmon_ros.bag.report import write_report
from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.core.runner import COLUMNS
from robosalmon_ros.interface import wire


def truncated_copy(bag: Path, folder: Path, fraction: float) -> Path:
    """The bag's .mcap cut at ``fraction`` of its length, alone in ``folder`` (no metadata)."""
    data = (bag / f'{bag.name}_0.mcap').read_bytes()
    folder.mkdir()
    cut = folder / 'killed_0.mcap'
    cut.write_bytes(data[:int(len(data) * fraction)])
    return cut


def test_a_truncated_file_reads_up_to_its_damage(tmp_path: Path) -> None:
    write_bag(tmp_path / 'bag', 3000, ('waypoints', 'odom', 'command', 'state'))
    full = open_bag(tmp_path / 'bag')
    assert full.complete and not full.problems and full.message_count == 1 + 3 * 3000
    # several chunks (1 MB each) so the cut leaves complete ones behind
    cut = truncated_copy(tmp_path / 'bag', tmp_path / 'killed', 0.6)
    bag = open_bag(cut.parent)
    assert not bag.complete
    assert any('no metadata.yaml' in p for p in bag.problems)
    assert any('not finalized' in p and 'robosalmon recover' in p for p in bag.problems)
    stamps = [wire.stamp_of(m.data) for m in bag.messages(['/fish/odom'])]
    assert 0 < len(stamps) < 3000
    assert stamps == [k * TICK_NS for k in range(len(stamps))]  # a prefix, in order
    log_times = [m.log_time_ns for m in bag.messages()]
    assert log_times == sorted(log_times)


def test_recover_writes_an_indexed_bag_that_rosbags_opens(tmp_path: Path) -> None:
    write_bag(tmp_path / 'bag', 3000, ('waypoints', 'odom', 'command', 'state'))
    cut = truncated_copy(tmp_path / 'bag', tmp_path / 'killed', 0.6)
    before = hashlib.sha256(cut.read_bytes()).hexdigest()
    salvaged = open_bag(cut).message_count
    done = subprocess.run([str(ROBOSALMON), 'recover', str(cut)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    out = default_destination(cut)
    assert out == tmp_path / 'killed' / 'killed_0_recovered'
    assert f'recovered {salvaged} messages' in done.stdout
    assert hashlib.sha256(cut.read_bytes()).hexdigest() == before  # the original is untouched
    counts: dict[str, int] = {}
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)  # TailState from the stored text
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == '/fish/tail/state':
                assert len(msg.joint_angles_rad) == 10
    assert sum(counts.values()) == salvaged and counts['/fish/waypoints'] == 1
    again = open_bag(out)
    assert again.complete and not again.problems
    with pytest.raises(BagError, match='not empty'):
        recover(cut, out)


@pytest.mark.parametrize('content', [None, b'', b'not an mcap file at all' * 10])
def test_unreadable_bags_give_a_clear_error(tmp_path: Path, content: bytes | None) -> None:
    target = tmp_path / 'bag'
    if content is not None:
        target.mkdir()
        if content:
            (target / 'x.mcap').write_bytes(content)
    with pytest.raises(BagError, match=r'no bag at|no \.mcap file|not a readable MCAP'):
        open_bag(target)
    for command in ('report', 'recover'):
        done = subprocess.run([str(ROBOSALMON), command, str(target)], capture_output=True,
                              text=True, timeout=120, check=False)
        assert done.returncode == 2, done.stdout + done.stderr
        assert f'robosalmon {command}:' in done.stderr


def message(topic: str, t_ms: int) -> BagMessage:
    return BagMessage(topic, t_ms * 1_000_000, t_ms * 1_000_000, b'')


def test_the_timeline_sends_latched_state_first_and_scales_with_the_rate() -> None:
    msgs = [message('/wp', 0), message('/odom', 0), message('/odom', 500), message('/wp', 700),
            message('/odom', 1000), message('/odom', 1500)]
    before, stream, start = split_latched(msgs, {'/wp'}, offset_ns=0)
    assert [m.topic for m in before] == ['/wp'] and start == 0
    assert [m.log_time_ns // 1_000_000 for m in stream] == [0, 500, 700, 1000, 1500]
    # with an offset, the latched messages older than it still go first
    before, stream, start = split_latched(msgs, {'/wp'}, offset_ns=900_000_000)
    assert [m.log_time_ns // 1_000_000 for m in before] == [0, 700]
    assert start == 1_000_000_000 and len(list(stream)) == 2
    _, stream, start = split_latched(msgs, {'/wp'}, offset_ns=10**10)
    assert start is None and not list(stream)
    timeline = Timeline(1_000_000_000, rate=2.0)
    assert timeline.deadline_s(100.0, 1_000_000_000) == 100.0
    assert timeline.deadline_s(100.0, 2_000_000_000) == pytest.approx(100.5)


def test_the_replay_checks_drain_waits_for_a_slow_node_and_not_for_a_stuck_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Answers that keep coming are all taken, however long they take (a loaded machine took
    over a minute for a 50x replay's backlog, and the fixed 60 s cut off its tail); the drain
    ends as soon as every due answer is in, or when none has come for quiet_s."""
    from robosalmon_ros.commands import replay_check

    now = [0.0]
    monkeypatch.setattr(replay_check.time, 'monotonic', lambda: now[0])

    def slow_node(answers: int) -> tuple[
            list[int], dict[str, dict[int, tuple[float, ...]]], Callable[[], None]]:
        replayed: dict[str, dict[int, tuple[float, ...]]] = {'tail/command': {}}
        spins: list[int] = []

        def spin() -> None:  # one answer every 2 s (wall), up to ``answers``
            now[0] += 2.0
            spins.append(1)
            if len(replayed['tail/command']) < answers:
                replayed['tail/command'][len(replayed['tail/command'])] = (0.0,)
        return spins, replayed, spin

    due = {'tail/command': set(range(100))}
    spins, replayed, spin = slow_node(100)
    replay_check.drain(spin, replayed, due, deadline=1000.0, quiet_s=5.0)
    assert len(replayed['tail/command']) == 100 and len(spins) == 100  # 200 s, then at once
    spins, replayed, spin = slow_node(40)  # stuck after 40: 5 s of quiet ends it
    replay_check.drain(spin, replayed, due, deadline=1000.0, quiet_s=5.0)
    assert len(replayed['tail/command']) == 40 and len(spins) == 43
    now[0] = 0.0
    spins, replayed, spin = slow_node(100)  # the check's own time-out still holds
    replay_check.drain(spin, replayed, due, deadline=50.0, quiet_s=5.0)
    assert len(spins) == 25


def test_remap_rules_rename_names_and_namespaces() -> None:
    rules = parse_remaps(['/fish:=/check', '/clock:=/old_clock', ''])
    assert remapped('/fish/odom', rules) == '/check/odom'
    assert remapped('/fish', rules) == '/check'
    assert remapped('/fishy/odom', rules) == '/fishy/odom'  # not under /fish/
    assert remapped('/clock', rules) == '/old_clock'
    for bad in ('fish:=/x', '/fish=/x', '/fish:=x'):
        with pytest.raises(PlayError, match='expected /old:=/new'):
            parse_remaps([bad])


def test_topic_selection_and_latching_come_from_the_recording(tmp_path: Path) -> None:
    write_bag(tmp_path / 'bag', 10, ('waypoints', 'odom', 'clock'))
    bag = open_bag(tmp_path / 'bag')
    topics = bag.topics
    assert is_latched(topics['/fish/waypoints']) and not is_latched(topics['/fish/odom'])
    chosen, missing = select_topics(bag, ['/fish/odom', '/nothing'], skip_clock=True)
    assert [t.name for t in chosen] == ['/fish/odom'] and missing == ['/nothing']
    chosen, _ = select_topics(bag, [''], skip_clock=True)
    assert '/clock' not in {t.name for t in chosen} and len(chosen) == 2


def test_the_report_of_a_bag_without_guidance_or_tail_state(tmp_path: Path) -> None:
    """A bag with odom and tail/command only (as a vehicle run might have): the figures those
    allow, null for the rest, and only the plots that have data."""
    write_bag(tmp_path / 'bag', 1500, ('odom', 'command'))
    out = tmp_path / 'report'
    done = subprocess.run([str(ROBOSALMON), 'report', str(tmp_path / 'bag'), '--out', str(out)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mean_surge_m_s'] == pytest.approx(SPEED_M_S, rel=1e-9)
    assert summary['offset_rms_deg'] == pytest.approx(5.0, rel=1e-9)
    for key in ('mission_completed', 'mission_time_s', 'waypoints_reached',
                'cross_track_mean_m', 'servo_energy_j', 'strouhal', 'overshoot_deg'):
        assert summary[key] is None, key
    assert summary['end_time_s'] == pytest.approx(1499 * 0.02)
    assert summary['tick_hz'] == 50.0
    assert sorted(p.name for p in out.glob('*.png')) == ['heading.png', 'tail.png',
                                                         'trajectory.png']
    # a second report into the same folder is refused, unless it may replace the first
    (out / 'notes.txt').write_text('mine')
    again = subprocess.run([str(ROBOSALMON), 'report', str(tmp_path / 'bag'), '--out', str(out)],
                           capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 2 and 'give --overwrite' in again.stderr, again.stderr
    again = subprocess.run([str(ROBOSALMON), 'report', str(tmp_path / 'bag'), '--out', str(out),
                            '--overwrite'], capture_output=True, text=True, timeout=300,
                           check=False)
    assert again.returncode == 0, again.stderr
    assert (out / 'notes.txt').read_text() == 'mine' and (out / 'report.html').is_file()
    lines = (out / 'trajectory.csv').read_text().splitlines()
    assert lines[0].split(',') == list(COLUMNS)
    assert len(lines) == 1 + 300  # 30 s at 10 Hz
    row = dict(zip(COLUMNS, lines[11].split(','), strict=True))  # t = 1 s
    assert float(row['t_s']) == pytest.approx(1.0)
    assert float(row['north_m']) == pytest.approx(SPEED_M_S * 1.0)
    assert abs(float(row['yaw_rad'])) < 1e-9 and float(row['u_m_s']) == pytest.approx(SPEED_M_S)
    assert float(row['tail_offset_rad']) == pytest.approx(math.radians(5.0))
    assert row['servo_rad'] == '' and row['cross_track_m'] == ''
    page = (out / 'report.html').read_text()
    assert page.count('data:image/png;base64,') == 3 and 'src="http' not in page
    assert '/fish/odom' in page and 'mean_surge_m_s' in page


def test_a_bag_with_every_message_recorded_twice_reads_as_once(tmp_path: Path) -> None:
    """Every odom recorded twice (same stamps) collapsed the series to a period of 0: 'a
    single message', a report of 35 rows instead of 1,685 and a fit of nothing, exit 0. One
    message per stamp is kept (the last), and the dropped are counted."""
    from bag_helpers import odom_at

    from robosalmon_ros.bag.report import load_run
    from robosalmon_ros.bag.writer import BagWriter

    bag = BagWriter(tmp_path / 'bag')
    odom = bag.add_topic('/fish/odom', 'nav_msgs/msg/Odometry')
    for k in range(500):
        for _ in range(2):
            bag.write(odom, k * TICK_NS, k * TICK_NS, odom_at(k))
    bag.close()
    run = load_run(tmp_path / 'bag')
    assert run.tick_hz == 50.0
    series = run.series['odom']
    assert series.stamps_ns.tolist() == [k * TICK_NS for k in range(500)]
    assert any('500 stamps recorded twice' in p and '500 messages dropped' in p
               for p in run.problems), run.problems
    assert not any('single message' in p for p in run.problems), run.problems


def test_the_report_of_a_bag_it_knows_nothing_of(tmp_path: Path) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from robosalmon_ros.bag.writer import BagWriter

    writer = BagWriter(tmp_path / 'bag')
    chatter = writer.add_topic('/chatter', 'std_msgs/msg/String')
    writer.write(chatter, 5, 5, serialize_message(String(data='hello')))
    writer.close()
    report = write_report(tmp_path / 'bag', tmp_path / 'report', ['test'])
    assert report.rows == 0 and report.plots == ()
    assert any('no stream the report knows' in p for p in report.problems)
    assert 'no stream the report knows' in (tmp_path / 'report' / 'report.html').read_text()


def test_the_report_of_a_vehicle_bag_with_imu_and_servo_topics(tmp_path: Path) -> None:
    """What the hardware bridge publishes: heading from imu/data, the servo from
    tail/servo_measured and tail/servo_setpoint; no odom."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from robosalmon_ros.bag.writer import BagWriter
    from robosalmon_ros.core import frames

    writer = BagWriter(tmp_path / 'bag')
    imu = writer.add_topic('/salmon/imu/data', 'sensor_msgs/msg/Imu')
    measured = writer.add_topic('/salmon/tail/servo_measured', 'sensor_msgs/msg/JointState')
    setpoint = writer.add_topic('/salmon/tail/servo_setpoint', 'sensor_msgs/msg/JointState')
    start_ns = 1_797_000_000 * 10**9  # wall-clock stamps, as on the vehicle
    for k in range(500):  # 10 s at 50 Hz
        stamp = start_ns + k * TICK_NS
        yaw_ned = math.radians(30.0)
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        msg.header.frame_id = 'base_link'
        x, y, z, w = frames.ned_euler_to_enu_quaternion(0.0, 0.0, yaw_ned)
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = x, y, z, w
        msg.angular_velocity.z = -0.1  # FLU: 0.1 rad/s to starboard
        writer.write(imu, stamp, stamp, serialize_message(msg))
        angle = math.radians(20.0) * math.sin(2 * math.pi * k * 0.02)
        writer.write(setpoint, stamp, stamp, wire.encode_joint_state(
            stamp, ('tail_servo',), (angle,), (0.0,)))
        if k % 2 == 0:  # telemetry at 25 Hz
            writer.write(measured, stamp, stamp, wire.encode_joint_state(
                stamp, ('tail_servo',), (0.9 * angle,), (0.5,)))
    writer.close()
    report = write_report(tmp_path / 'bag', tmp_path / 'report', ['test'])
    assert report.summary['heading_source'] == 'imu/data'
    assert report.summary['mean_surge_m_s'] is None and report.summary['start_time_ns'] == start_ns
    assert set(report.plots) == {'heading.png', 'tail.png'}
    lines = (tmp_path / 'report' / 'trajectory.csv').read_text().splitlines()
    row = dict(zip(COLUMNS, lines[21].split(','), strict=True))  # t = 2 s
    assert float(row['t_s']) == pytest.approx(2.0)
    assert float(row['yaw_rad']) == pytest.approx(math.radians(30.0))
    assert float(row['r_rad_s']) == pytest.approx(0.1)
    assert float(row['servo_rad']) == pytest.approx(0.9 * float(row['servo_cmd_rad']))
    assert row['north_m'] == ''


def test_damaged_bags_give_what_can_be_read_or_a_bag_error(tmp_path: Path) -> None:
    """Random bit flips anywhere in a finalized bag (chunks, summary, footer): reading, the
    report and recovery either work on what is readable or raise BagError, nothing else."""
    import random

    write_bag(tmp_path / 'bag', 3000, ('waypoints', 'odom', 'command', 'state'))
    data = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    rng = random.Random(3)
    outcomes = {'read': 0, 'error': 0}
    for trial in range(12):
        damaged = bytearray(data)
        for _ in range(rng.randrange(1, 6)):
            damaged[rng.randrange(len(damaged))] ^= 1 << rng.randrange(8)
        path = tmp_path / f'damaged{trial}.mcap'
        path.write_bytes(bytes(damaged))
        try:
            bag = open_bag(path)
            count = sum(1 for _ in bag.messages())
            write_report(path, tmp_path / f'report{trial}', ['test'])
            recover(path, tmp_path / f'recovered{trial}')
        except BagError:
            outcomes['error'] += 1
            continue
        outcomes['read'] += 1
        assert count <= 1 + 3 * 3000
    assert outcomes['read'] > 0, outcomes


def test_the_timeline_does_not_wait_for_a_jump_in_the_log_times() -> None:
    from robosalmon_ros.bag.play import MAX_GAP_NS

    timeline = Timeline(0, rate=1.0)
    assert timeline.deadline_s(100.0, 5 * 10**9) == pytest.approx(105.0)
    # a gap past MAX_GAP_NS: the next message goes out at once, and the jump is noted
    jump_ns = 2**63
    assert timeline.deadline_s(100.0, 5 * 10**9 + jump_ns) == pytest.approx(105.0)
    assert timeline.deadline_s(100.0, 6 * 10**9 + jump_ns) == pytest.approx(106.0)
    assert timeline.jumps == [(5 * 10**9 + jump_ns, jump_ns)]
    # a gap up to the bound is waited for
    timeline = Timeline(0, rate=2.0)
    assert timeline.deadline_s(0.0, MAX_GAP_NS) == pytest.approx(MAX_GAP_NS / 1e9 / 2.0)
    assert not timeline.jumps

"""hardware_bridge against the board emulator on real pseudo-terminals: setpoints to Pololu
packets within the calibrated limits, telemetry to tail/servo_measured, the watchdog, the
operator's enable, the board lost and back, and the calibration sweep (hardware issue §5)."""

import itertools
import json
import math
import os
import socket
import subprocess
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from graph_helpers import BIN, REPO, board_and_bridge, ros_env, ros_node, spin_until, stop
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from robosalmon_msgs.msg import GuidanceStatus, HeadingReference, TailCommand
from robosalmon_ros.bag.reader import open_bag
from robosalmon_ros.core import frames
from robosalmon_ros.core.runner import run_scenario
from robosalmon_ros.hardware.calibrate import TELEMETRY_GAP_S
from robosalmon_ros.hardware.fake_board import BoardModel, FakeBoard
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import wire
from robosalmon_ros.interface.config import load_calibration, load_scenario
from robosalmon_ros.interface.topics import STREAM_QOS

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

NS = '/hw'
CAL = load_calibration()


class Probe:
    """The test's node: setpoints out; measurements and the bridge's status in."""

    def __init__(self, node: Node) -> None:
        self.measured: list[tuple[float, float, float]] = []  # (wall s, angle, rate)
        self.statuses: list[tuple[float, DiagnosticStatus]] = []
        self.stamps: list[tuple[float, bytes]] = []  # (the bridge's stamp, wall s; level)
        self.pub = node.create_publisher(JointState, 'tail/servo_setpoint', STREAM_QOS)
        node.create_subscription(JointState, 'tail/servo_measured', self.on_measured,
                                 STREAM_QOS, raw=True)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 50)
        self.enable = node.create_client(SetBool, 'hardware/enable')

    def on_measured(self, data: bytes) -> None:
        angle, rate = m.servo_from_joint_state(wire.decode_joint_state(data))
        self.measured.append((time.monotonic(), angle, rate))

    def on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == f'{NS}/hardware_bridge':
                self.statuses.append((time.monotonic(), status))
                stamp = msg.header.stamp
                self.stamps.append((stamp.sec + 1e-9 * stamp.nanosec, status.level))

    def level_since(self, since: float, level: bytes) -> float | None:
        for t, status in self.statuses:
            if t >= since and status.level == level:
                return t
        return None

    def stamped_since(self, since_wall_s: float, level: bytes) -> float | None:
        """The bridge's own stamp (wall s) of its first status at ``level`` stamped at or after
        ``since_wall_s``: the bridge's reaction time, without DDS's or this test's delays."""
        for stamp, status_level in self.stamps:
            if stamp >= since_wall_s and status_level == level:
                return stamp
        return None

    def send(self, angle: float) -> None:
        self.pub.publish(m.joint_state_bytes(angle, 0.0, time.time_ns()))


def absolute_pulses(board: FakeBoard, since: float) -> list[float]:
    return [c.half_us / 2.0 for t, c in list(board.log.commands)
            if t >= since and c.command == 4 and c.half_us is not None]


def test_setpoints_drive_the_servo_within_the_calibrated_limits(tmp_path: Path) -> None:
    with board_and_bridge(tmp_path, NS, 'watchdog_ms:=300.0') as (board, _), \
            ros_node('probe', NS) as (node, executor):
        probe = Probe(node)
        assert spin_until(executor, lambda: bool(probe.measured), 30.0), 'no telemetry'
        assert spin_until(executor, lambda: len(board.log.commands) >= 2, 10.0)
        # start-up: servo on, then neutral (the calibrated zero-angle pulse)
        first = [c for _, c in board.log.commands][:2]
        assert first[0].command == 0 and first[0].on
        assert first[1].command == 4 and first[1].half_us == round(2 * CAL.neutral_us)
        assert spin_until(executor, lambda: any(
            s.level == DiagnosticStatus.OK for _, s in probe.statuses), 10.0)
        target = math.radians(20.0)
        start = time.monotonic()
        for _ in range(60):  # 1.2 s at 50 Hz
            probe.send(target)
            spin_until(executor, lambda: False, 0.02)
        pulses = absolute_pulses(board, start)
        assert pulses and pulses[-1] == pytest.approx(CAL.pulse_us(target), abs=0.5)
        # the pot follows: the measured angle reaches the setpoint (through the board's own
        # mapping, which differs from the shipped calibration by a few percent)
        angle = probe.measured[-1][1]
        assert abs(angle - target) < math.radians(3.0), math.degrees(angle)
        # far outside, NaN and infinite: the limit pulse, and nothing for the bad ones
        start = time.monotonic()
        for value in (10.0, -10.0, math.nan, math.inf):
            probe.send(value)
            spin_until(executor, lambda: False, 0.05)
        # (waited for: on a loaded host the last pulse and the WARN take longer than the sends)
        assert spin_until(executor, lambda: len(absolute_pulses(board, start)) >= 2 and any(
            'ignored tail/servo_setpoint' in s.message for _, s in probe.statuses), 10.0)
        spin_until(executor, lambda: False, 0.5)  # and any pulse that should not come
        pulses = absolute_pulses(board, start)
        if pulses and abs(pulses[-1] - CAL.neutral_us) <= 0.5:
            pulses.pop()  # the watchdog's centring, once the setpoints stopped
        assert pulses in ([CAL.max_us, CAL.min_us], [CAL.min_us, CAL.max_us]), pulses
        for pulse in absolute_pulses(board, 0.0):
            assert CAL.min_us <= pulse <= CAL.max_us
        assert any('ignored tail/servo_setpoint' in s.message for _, s in probe.statuses)


def test_the_watchdog_centres_once_and_enable_makes_the_tail_limp(tmp_path: Path) -> None:
    # presence is not under test: a long time-out keeps a loaded machine's telemetry gap (the
    # emulator shares this process) from flapping it, mostly; a flap is accounted for below
    with board_and_bridge(tmp_path, NS, 'watchdog_ms:=300.0', 'presence_timeout_ms:=3000.0') as (
            board, _), ros_node('probe', NS) as (node, executor):
        probe = Probe(node)
        assert spin_until(executor, lambda: bool(probe.measured), 30.0)
        for _ in range(10):
            last_sent = time.monotonic()
            probe.send(math.radians(15.0))
            spin_until(executor, lambda: False, 0.02)
        last_setpoint = time.monotonic()
        neutral_half_us = round(2 * CAL.neutral_us)

        def centred() -> bool:  # the last command the board got is the neutral
            moves = [c for _, c in board.log.commands if c.command == 4]
            return bool(moves) and moves[-1].half_us == neutral_half_us

        # the watchdog's 300 ms, and the neutral's way to the board on a loaded machine; then
        # long enough to see it hold (no second neutral, no move)
        assert spin_until(executor, centred, 15.0)
        spin_until(executor, lambda: False, 1.0)
        # timed from the last move the board got: on a loaded machine a setpoint can reach it
        # after the probe sent its last one
        last_move = max(t for t, c in board.log.commands
                        if c.command == 4 and c.half_us != neutral_half_us)
        after = [c for t, c in board.log.commands if t > last_move]
        neutral = [t for t, c in board.log.commands
                   if t > last_move and c.command == 4 and c.half_us == neutral_half_us]
        # nothing but neutral after the last move; neutral once, then hold. A presence flap
        # may legitimately add exactly its own packets: a neutral when the board is lost, and
        # servo on + neutral when it is back
        assert all(c.half_us == neutral_half_us for c in after if c.command == 4)
        statuses = probe.statuses
        losses = sum(1 for (_, a), (t, b) in itertools.pairwise(statuses)
                     if t > last_move and b.level == DiagnosticStatus.ERROR != a.level
                     and b.message.startswith('board lost'))
        restarts = sum(1 for c in after if c.command == 0 and c.on)
        assert len(neutral) == 1 + losses + restarts, (losses, restarts)
        # 300 ms after the bridge got the last setpoint, so after the probe sent it; the
        # emulator stamps a command when it reads it, and a loaded one reads the last move and
        # the neutral together: its stamps bound the neutral's delay from above only. (A board
        # lost in the meantime is centred at once: CI saw that neutral 0.17 s after the last)
        if not losses:
            assert neutral[0] - last_sent > 0.2, neutral[0] - last_sent
        # (and not long after the last move: 300 ms and a loaded machine's delays)
        assert neutral[0] - last_move < 5.0, neutral[0] - last_move
        assert board.log.commands[-1][1].half_us == neutral_half_us
        assert probe.level_since(last_setpoint, DiagnosticStatus.WARN) is not None
        # the operator's stop: limp, and setpoints no longer go out
        assert probe.enable.wait_for_service(10.0)
        future = probe.enable.call_async(SetBool.Request(data=False))
        assert spin_until(executor, future.done, 10.0) and future.result().success
        assert spin_until(executor, lambda: not board.servo_on, 5.0)
        start = time.monotonic()
        for _ in range(10):
            probe.send(math.radians(10.0))
            spin_until(executor, lambda: False, 0.02)
        assert absolute_pulses(board, start) == []
        future = probe.enable.call_async(SetBool.Request(data=True))
        assert spin_until(executor, future.done, 10.0) and future.result().success
        assert spin_until(executor, lambda: board.servo_on, 5.0)


def test_a_board_lost_mid_run_is_an_error_at_once_and_comes_back(tmp_path: Path) -> None:
    with board_and_bridge(tmp_path, NS) as (board, _), ros_node('probe', NS) as (node, executor):
        probe = Probe(node)
        assert spin_until(executor, lambda: bool(probe.measured), 30.0)
        assert spin_until(executor, lambda: probe.level_since(0.0, DiagnosticStatus.OK)
                          is not None, 10.0)
        # telemetry stops, the Pololu port still takes writes: ERROR and a neutral command
        silent_wall = time.time()
        board.silence(True)
        silent_at = time.monotonic()
        assert spin_until(executor, lambda: probe.level_since(
            silent_at, DiagnosticStatus.ERROR) is not None, 5.0)
        # 100 ms presence time-out, on the bridge's own stamp; the margin is for a loaded
        # 2-core machine
        error_after = probe.stamped_since(silent_wall, DiagnosticStatus.ERROR) - silent_wall
        assert error_after < 0.2 + 0.15, error_after
        assert spin_until(executor, lambda: any(
            c.command == 4 and c.half_us == round(2 * CAL.neutral_us)
            for t, c in board.log.commands if t > silent_at), 5.0)
        board.silence(False)
        back = time.monotonic()
        assert spin_until(executor, lambda: probe.level_since(back, DiagnosticStatus.OK)
                          is not None, 5.0)
        # the whole board goes (both ports vanish) and comes back at the same paths
        gone_wall = time.time()
        board.stop()
        gone = time.monotonic()
        assert spin_until(executor, lambda: probe.level_since(
            gone, DiagnosticStatus.ERROR) is not None, 5.0)
        assert probe.stamped_since(gone_wall, DiagnosticStatus.ERROR) - gone_wall < 0.35
        board.start()
        back = time.monotonic()
        n = len(probe.measured)
        assert spin_until(executor, lambda: probe.level_since(
            back, DiagnosticStatus.OK) is not None and len(probe.measured) > n + 10, 20.0)
        # reconnected: the start-up packets again
        assert any(c.command == 0 and c.on for t, c in board.log.commands if t > back)


def test_absent_board_and_absent_mode_keep_the_node_up(tmp_path: Path) -> None:
    ports = tmp_path / 'ports'
    ports.mkdir()
    args = [str(BIN / 'hardware_bridge'), '--ros-args', '-r', f'__ns:={NS}',
            '-p', f'pololu_port:={ports / "pololu"}', '-p', f'pic_port:={ports / "pic"}']
    bridge = subprocess.Popen(args, env=ros_env(tmp_path), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT)
    board = FakeBoard(BoardModel(), ports)
    try:
        with ros_node('probe', NS) as (node, executor):
            probe = Probe(node)
            assert spin_until(executor, lambda: any(
                'board absent' in s.message for _, s in probe.statuses), 20.0)
            assert bridge.poll() is None
            board.start()  # plugged in late: found by the back-off
            assert spin_until(executor, lambda: len(probe.measured) > 10, 20.0)
    finally:
        codes = stop({'bridge': bridge})
        board.stop()
    assert codes['bridge'] == 0
    # mode absent: no port is opened (the board's ports stay free), the status says so
    board.start()
    commands_before = len(board.log.commands)
    absent = subprocess.Popen([*args, '-p', 'mode:=absent'], env=ros_env(tmp_path),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        with ros_node('probe2', NS) as (node, executor):
            probe = Probe(node)
            assert spin_until(executor, lambda: any(
                'mode absent' in s.message for _, s in probe.statuses), 20.0)
            spin_until(executor, lambda: False, 0.5)
            assert probe.measured == [] and len(board.log.commands) == commands_before
    finally:
        codes = stop({'absent': absent})
        board.stop()
    assert codes['absent'] == 0
    for bad in ('pololu_baud:=57600', 'mode:=bogus'):
        done = subprocess.run([*args, '-p', bad], env=ros_env(tmp_path), capture_output=True,
                              text=True, timeout=60, check=False)
        assert done.returncode == 2, done.stdout + done.stderr


def test_calibration_against_the_emulator_recovers_its_mapping(tmp_path: Path) -> None:
    """robosalmon calibrate-servo against robosalmon fake-board: the file it writes holds the
    emulator's own mapping, and the limits keep the margin inside its end stops."""
    model = BoardModel()  # what robosalmon fake-board emulates
    robosalmon = str(REPO / '.venv' / 'bin' / 'robosalmon')
    board = subprocess.Popen([robosalmon, 'fake-board', '--link-dir', str(tmp_path / 'p')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = tmp_path / 'servo_calibration.yaml'
    try:
        assert board.stdout is not None and board.stdout.readline().startswith('pololu: ')
        done = subprocess.run(
            [robosalmon, 'calibrate-servo', '--pololu-port', str(tmp_path / 'p' / 'pololu'),
             '--pic-port', str(tmp_path / 'p' / 'pic'), '--dwell-s', '0.15', '--out', str(out)],
            capture_output=True, text=True, timeout=300, check=False)
    finally:
        board.send_signal(2)
        board.wait(timeout=30)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f'wrote {out}' in done.stdout
    cal = load_calibration(out)
    # within a degree of servo travel (the sweep reads a servo still settling)
    assert cal.neutral_us == pytest.approx(model.neutral_us, abs=8.0)
    assert cal.us_per_rad == pytest.approx(model.us_per_rad, rel=0.03)
    assert cal.adc_at_neutral == pytest.approx(model.adc_at_neutral, abs=3.0)
    stop_low = model.neutral_us + model.us_per_rad * model.stop_low_rad
    stop_high = model.neutral_us + model.us_per_rad * model.stop_high_rad
    assert stop_low + 40.0 <= cal.min_us <= stop_low + 80.0
    assert stop_high - 80.0 <= cal.max_us <= stop_high - 40.0
    # no telemetry (two pseudo-terminals with nothing behind them): a clear error, exit 1
    fds = [os.openpty() for _ in range(2)]
    try:
        done = subprocess.run(
            [robosalmon, 'calibrate-servo', '--pololu-port', os.ttyname(fds[0][1]),
             '--pic-port', os.ttyname(fds[1][1]), '--out', str(tmp_path / 'x.yaml')],
            capture_output=True, text=True, timeout=120, check=False)
    finally:
        for fd in (fd for pair in fds for fd in pair):
            os.close(fd)
    assert done.returncode == 1 and 'no pot telemetry' in done.stderr, done.stderr
    # a file that is no serial device is refused before the sweep, exit 2
    (tmp_path / 'dead').touch()
    done = subprocess.run(
        [robosalmon, 'calibrate-servo', '--pololu-port', str(tmp_path / 'dead'),
         '--pic-port', '/dev/null', '--out',
         str(tmp_path / 'x.yaml')], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2 and 'is not a serial device' in done.stderr, done.stderr


def _calibrate_with_board_stopped(tmp: Path, after_steps: int,
                                  stopped_s: float | None) -> tuple[int, str, float]:
    """calibrate-servo against fake-board, the board frozen (SIGSTOP) once the sweep has done
    after_steps steps: for stopped_s, or for good (None). Returns exit code, output and the
    seconds from the freeze to the exit."""
    robosalmon = str(REPO / '.venv' / 'bin' / 'robosalmon')
    board = subprocess.Popen([robosalmon, 'fake-board', '--link-dir', str(tmp / 'p')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    output: list[str] = []
    try:
        assert board.stdout is not None and board.stdout.readline().startswith('pololu: ')
        calibrate = subprocess.Popen(
            [robosalmon, 'calibrate-servo', '--pololu-port', str(tmp / 'p' / 'pololu'),
             '--pic-port', str(tmp / 'p' / 'pic'), '--dwell-s', '0.15',
             '--out', str(tmp / 'servo_calibration.yaml')],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert calibrate.stdout is not None
        steps = 0
        frozen_at = math.inf
        for line in calibrate.stdout:
            output.append(line)
            steps += ' -> ' in line
            if steps == after_steps and frozen_at == math.inf:
                board.send_signal(19)  # SIGSTOP
                frozen_at = time.monotonic()
                if stopped_s is not None:
                    time.sleep(stopped_s)
                    board.send_signal(18)  # SIGCONT
        code = calibrate.wait(timeout=120)
        return code, ''.join(output), time.monotonic() - frozen_at
    finally:
        board.send_signal(18)
        board.send_signal(2)
        try:
            board.wait(timeout=30)
        except subprocess.TimeoutExpired:  # a board that ignored SIGINT must not outlive the test
            board.kill()
            board.wait()
            raise


def test_calibration_rides_out_a_stalled_board_and_names_one_that_stopped(
        tmp_path: Path) -> None:
    """A board (or emulator on a loaded host) that stalls for longer than a dwell's half does
    not fail the sweep: the step waits for its readings. One whose telemetry stops for good is
    one clear line, exit 1, TELEMETRY_GAP_S after the last frame."""
    code, output, _ = _calibrate_with_board_stopped(tmp_path / 'stall', 5, 0.6)
    assert code == 0, output
    cal = load_calibration(tmp_path / 'stall' / 'servo_calibration.yaml')
    assert cal.neutral_us == pytest.approx(BoardModel().neutral_us, abs=8.0)
    code, output, waited_s = _calibrate_with_board_stopped(tmp_path / 'dead', 3, None)
    assert code == 1, output
    assert 'telemetry stopped during the sweep' in output and 'Traceback' not in output
    assert TELEMETRY_GAP_S <= waited_s < TELEMETRY_GAP_S + 20.0


def test_heading_hold_runs_on_the_imu_when_nothing_publishes_odom(tmp_path: Path) -> None:
    """heading_controller with heading_source imu, fed by the bridge from HEADING frames (the
    emulator's sensor reads 30 deg): it holds the first heading, and turns either way for a
    reference on either side."""
    with board_and_bridge(tmp_path, NS) as _, ros_node('probe', NS) as (node, executor):
        controller = subprocess.Popen(
            [str(BIN / 'heading_controller'), '--ros-args', '-r', f'__ns:={NS}',
             '-p', 'heading_source:=imu', '-p', 'lockstep:=false'], env=ros_env(tmp_path),
            stdout=(tmp_path / 'controller.log').open('wb'), stderr=subprocess.STDOUT)
        offsets: list[float] = []
        node.create_subscription(TailCommand, 'tail/command', lambda d: offsets.append(
            wire.decode_tail_command(d).values[2]), STREAM_QOS, raw=True)
        ref_pub = node.create_publisher(HeadingReference, 'guidance/heading_reference',
                                        STREAM_QOS)
        try:
            assert spin_until(executor, lambda: len(offsets) > 50, 30.0), 'no tail/command'
            # heading hold: the reference is the first heading, the sensor does not move
            assert max(abs(o) for o in offsets[-20:]) < math.radians(0.5)
            turns = {}
            for side, yaw_ned_deg in (('starboard', 50.0), ('port', 10.0)):
                n = len(offsets)
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline:
                    ref_pub.publish(wire.encode_heading_reference(
                        time.time_ns(), frames.ned_yaw_to_enu_yaw(math.radians(yaw_ned_deg)),
                        0.0, 'map'))
                    spin_until(executor, lambda: False, 0.02)
                turns[side] = offsets[-1]
                assert len(offsets) > n + 20
            assert abs(turns['starboard']) > math.radians(2.0)
            assert turns['starboard'] * turns['port'] < 0.0, turns
        finally:
            codes = stop({'controller': controller})
        assert codes['controller'] == 0, (tmp_path / 'controller.log').read_text()
    done = subprocess.run([str(BIN / 'heading_controller'), '--ros-args', '-p',
                           'heading_source:=imu'], env=ros_env(tmp_path), capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 2 and 'lockstep false' in done.stderr


def test_a_hil_mission_swims_with_the_emulated_servo(tmp_path: Path) -> None:
    """robosalmon mission --hil against robosalmon fake-board (separate processes, real PTYs):
    the simulated body swims with the servo the pot measures; the mission completes close to
    the pure core's time for the same mission."""
    mission = tmp_path / 'hil.yaml'
    mission.write_text('duration_s: 60.0\nwaypoints: [{north_m: 3.0, east_m: 0.5}]\n')
    robosalmon = REPO / '.venv' / 'bin' / 'robosalmon'
    board = subprocess.Popen([str(robosalmon), 'fake-board', '--link-dir', str(tmp_path / 'p')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert board.stdout is not None
        lines = [board.stdout.readline().strip(), board.stdout.readline().strip()]
        assert lines == [f'pololu: {tmp_path / "p" / "pololu"}', f'pic: {tmp_path / "p" / "pic"}']
        with socket.socket() as s:  # the live view comes along (issue 17)
            s.bind(('127.0.0.1', 0))
            port = s.getsockname()[1]
        done = subprocess.run(
            [str(robosalmon), 'mission', str(mission), '--hil', '--out', str(tmp_path / 'run'),
             '--pololu-port', str(tmp_path / 'p' / 'pololu'),
             '--pic-port', str(tmp_path / 'p' / 'pic'), '--domain-id',
             os.environ['ROS_DOMAIN_ID'], '--foxglove', '--foxglove-port', str(port)],
            env=ros_env(tmp_path), capture_output=True, text=True, timeout=300, check=False)
    finally:
        board.send_signal(2)
        board.wait(timeout=30)
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['mission_completed'] and summary['waypoints_reached'] == 1
    assert summary['provenance']['graph'] == 'hil'
    assert summary['provenance']['live_view_port'] == port
    assert summary['provenance']['node_exit_codes']['foxglove_bridge'] == 0
    assert summary['servo_energy_j'] is None  # the real servo's electrics are not measured
    core = run_scenario(load_scenario(mission))
    assert core.mission_time_s is not None
    # real time on a loaded 2-core machine: a late plant timer slows the simulated body
    assert summary['mission_time_s'] == pytest.approx(core.mission_time_s, rel=0.25)
    assert summary['mean_surge_m_s'] == pytest.approx(0.185, rel=0.15)
    # the servo in the bag is the measured one, following the setpoints
    bag = open_bag(tmp_path / 'run' / 'bag')
    assert bag.topics['/robosalmon/tail/servo_measured'].count > 500
    # its own stop closes the ports: no error about them (it said "the Pololu port is gone")
    assert 'port is gone' not in (tmp_path / 'run' / 'hardware_bridge.log').read_text()


def test_garbage_on_the_telemetry_line_is_counted_and_survived(tmp_path: Path) -> None:
    import random

    from robosalmon_ros.board import pic_telemetry as pic

    with board_and_bridge(tmp_path, NS) as (board, bridge), \
            ros_node('probe', NS) as (node, executor):
        probe = Probe(node)
        assert spin_until(executor, lambda: len(probe.measured) > 20, 30.0)
        rng = random.Random(7)
        frame = bytearray(pic.encode_pot_sample(0, 0, 1023))
        frame[9] ^= 0x10  # a bit flip: the CRC must catch it
        for _ in range(20):
            board.inject(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60))))
            board.inject(bytes(frame) + pic.SYNC + b'\x01\x01\x40')  # a cut, lying header
            spin_until(executor, lambda: False, 0.03)
        n = len(probe.measured)
        assert spin_until(executor, lambda: len(probe.measured) > n + 50, 10.0)
        assert bridge.poll() is None

        def counter(key: str) -> int:
            for _, status in reversed(probe.statuses):
                values = {kv.key: kv.value for kv in status.values}
                if key in values:
                    return int(values[key])
            return 0

        assert spin_until(executor, lambda: counter('crc_errors') >= 10, 5.0)
        assert counter('skipped_bytes') > 200
        # no corrupt sample got through: every measured angle is one the servo can take
        low, high = sorted((CAL.angle_of_adc_rad(0), CAL.angle_of_adc_rad(1023)))
        assert all(low <= a <= high and abs(a) < math.radians(10.0)
                   for _, a, _ in probe.measured)


def test_a_hil_mission_fails_when_the_board_goes_away(tmp_path: Path) -> None:
    mission = tmp_path / 'hil.yaml'
    mission.write_text('duration_s: 120.0\nwaypoints: [{north_m: 20.0, east_m: 0.0}]\n')
    board = FakeBoard(BoardModel(), tmp_path / 'p')
    board.start()
    proc = None
    try:
        with ros_node('hil_watch', '/robosalmon') as (node, executor):
            active: list[bool] = []
            node.create_subscription(
                GuidanceStatus, 'guidance/status',
                lambda s: active.append(s.state == GuidanceStatus.STATE_ACTIVE), STREAM_QOS)
            proc = subprocess.Popen(
                [str(REPO / '.venv' / 'bin' / 'robosalmon'), 'mission', str(mission), '--hil',
                 '--out', str(tmp_path / 'run'), '--pololu-port', str(tmp_path / 'p' / 'pololu'),
                 '--pic-port', str(tmp_path / 'p' / 'pic'), '--domain-id',
                 os.environ['ROS_DOMAIN_ID']],
                env=ros_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            # swimming: the mission runs (not still starting, however long that takes here)
            assert spin_until(executor, lambda: any(active) or proc.poll() is not None, 120.0)
            spin_until(executor, lambda: False, 3.0)
        board.stop()
        gone = time.monotonic()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        board.stop()
    assert proc.returncode == 1, err
    # whichever side the bridge misses first: the Pololu port or the telemetry
    assert 'hardware_bridge: ' in err and ('board lost' in err or 'port is gone' in err), err
    assert time.monotonic() - gone < 60.0
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['mission_completed'] is False
    assert summary['end_reason'] == 'failed'  # not 'duration': it did not run out of time
    assert 'hardware_bridge' in summary['provenance']['failure']


def test_a_pot_glitch_is_never_published_and_its_warning_clears(tmp_path: Path) -> None:
    """The HIL glitch of issue 14 (ADC 0, then 1023 1 us later), on the real line: no
    impossible angle or rate reaches tail/servo_measured; a WARN at once, OK again after."""
    from robosalmon_ros.board import pic_telemetry as pic
    from robosalmon_ros.board.bridge import BridgeConfig

    low, high = CAL.travel_angles_rad()
    bound = BridgeConfig().glitch_rate_rad_s
    with board_and_bridge(tmp_path, NS) as (board, bridge), \
            ros_node('probe', NS) as (node, executor):
        probe = Probe(node)
        assert spin_until(executor, lambda: len(probe.measured) > 20, 30.0)
        assert spin_until(executor, lambda: bool(probe.statuses) and probe.statuses[-1][
            1].level == DiagnosticStatus.OK, 10.0)
        t_us = board.pic_time_us()
        board.inject(pic.encode_pot_sample(7, t_us, 0) + pic.encode_pot_sample(8, t_us + 1, 1023))
        glitch = time.monotonic()

        def warned_of_the_pot() -> bool:  # (a loaded machine may WARN of a clock jump first)
            return any('pot' in s.message for t, s in probe.statuses
                       if t >= glitch and s.level == DiagnosticStatus.WARN)

        assert spin_until(executor, warned_of_the_pot, 10.0), [
            s.message for t, s in probe.statuses if t >= glitch]
        assert spin_until(executor, lambda: probe.level_since(glitch + 0.5, DiagnosticStatus.OK)
                          is not None, 15.0)
        assert bridge.poll() is None
        assert all(low <= a <= high and abs(r) <= bound for _, a, r in probe.measured)


def test_a_bad_calibration_file_is_one_clear_line_not_a_traceback(tmp_path: Path) -> None:
    """Bytes that are not UTF-8 in the calibration file: the bridge exits 2 with one line; a
    HIL mission says so at once (it used to wait 60 s for the board and call it absent)."""
    bad = tmp_path / 'servo_calibration.yaml'
    bad.write_bytes(b'neutral_us: 1500.0\nfitted_from: "\xff\xfe"\n')
    done = subprocess.run([str(BIN / 'hardware_bridge'), '--ros-args', '-r', f'__ns:={NS}',
                           '-p', f'calibration_file:={bad}', '-p', 'mode:=absent'],
                          env=ros_env(tmp_path), capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 2 and 'not UTF-8' in done.stderr, done.stderr
    assert 'Traceback' not in done.stderr
    mission = tmp_path / 'hil.yaml'
    mission.write_text('duration_s: 5.0\nwaypoints: [{north_m: 3.0, east_m: 0.5}]\n')
    done = subprocess.run(
        [str(REPO / '.venv' / 'bin' / 'robosalmon'), 'mission', str(mission), '--hil',
         '--out', str(tmp_path / 'run'), '--pololu-port', str(tmp_path / 'none0'),
         '--pic-port', str(tmp_path / 'none1'), '--calibration-file', str(bad)],
        env=ros_env(tmp_path),
        capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2 and 'Traceback' not in done.stderr, done.stderr
    assert f'{bad}: not UTF-8' in done.stderr, done.stderr
    # calibrate-servo: an --out it could not write is said before the sweep, not after it
    done = subprocess.run(
        [str(REPO / '.venv' / 'bin' / 'robosalmon'), 'calibrate-servo', '--pololu-port',
         str(tmp_path / 'none0'), '--pic-port', str(tmp_path / 'none1'),
         '--out', str(tmp_path / 'no' / 'cal.yaml')], capture_output=True, text=True,
        timeout=60, check=False)
    assert done.returncode == 2 and 'no folder' in done.stderr, done.stderr


def test_a_hil_bridge_that_cannot_start_ends_the_start_up_at_once(tmp_path: Path) -> None:
    from robosalmon_ros.missions.realtime import HilPorts, run_hil_mission

    mission = tmp_path / 'hil.yaml'
    mission.write_text('duration_s: 5.0\nwaypoints: [{north_m: 3.0, east_m: 0.5}]\n')
    began = time.monotonic()
    outcome = run_hil_mission(load_scenario(mission), tmp_path / 'run', HilPorts(
        str(tmp_path / 'none0'), str(tmp_path / 'none1'), pololu_baud=57600),
        domain_id=int(os.environ['ROS_DOMAIN_ID']), startup_timeout_s=60.0)
    assert outcome.failure is not None and 'hardware_bridge exited with code 2' in \
        outcome.failure and 'pololu_baud' in outcome.failure, outcome.failure
    assert time.monotonic() - began < 45.0  # not the 60 s wait for an absent board
    # a start-up that failed ran no mission: its idle plant's ticks are no run to write
    assert len(outcome.result.log) == 0
    # the shore side with no vehicle on the network: the same, naming what it waited for
    outcome = run_hil_mission(load_scenario(mission), tmp_path / 'shore', None,
                              domain_id=int(os.environ['ROS_DOMAIN_ID']), startup_timeout_s=3.0,
                              remote_vehicle=True)
    assert outcome.failure is not None and 'the vehicle did not come up' in outcome.failure
    assert 'servo_measured' in outcome.failure, outcome.failure
    assert len(outcome.result.log) == 0


def test_the_drivers_warning_clears_when_bad_commands_stop() -> None:
    """tail_servo_driver: one bad tail/command and then silence must not leave a WARN."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from robosalmon_ros.nodes.tail_servo_driver import TailServoDriver
    from robosalmon_ros.runtime.diagnostics import PASSING_HOLD_S as WARN_HOLD_S

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = TailServoDriver(context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        start = time.monotonic()
        node.on_command(wire.encode_tail_command(0, math.nan, 1.0, 0.0))
        assert node.diag.level == DiagnosticStatus.WARN
        assert spin_until(executor, lambda: node.diag.level == DiagnosticStatus.OK,
                          WARN_HOLD_S + 5.0)
        assert time.monotonic() - start >= WARN_HOLD_S  # held, not dropped at once
        assert node.diag.message == 'waiting for tail/command'
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)

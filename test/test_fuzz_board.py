"""Bounded, seeded fuzz of hardware_bridge (issue 14): random bad frames on the PIC line, and
bad setpoints, through real pseudo-terminals (the board emulator) against a real node process.

Each round injects one to four bad inputs at once and checks: the node is still running; a
WARN or ERROR on /diagnostics within WARN_WITHIN_S; back to OK once the input stops (within
the bridge's hold plus a margin for a loaded machine). Throughout: every Pololu packet the
bridge writes stays inside the calibration, every published angle inside the servo's travel and
every rate within the glitch bound, and the stamps of tail/servo_measured and imu/data never go
backwards. Bounded by MAX_ROUNDS and BUDGET_S (whichever comes first); the tally is printed
(``pytest -s``) and every count of a failure must be zero.
"""

import math
import random
import subprocess
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from graph_helpers import BIN, ros_env, ros_node, spin_until, stop
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from robosalmon_ros.board import pic_telemetry as pic
from robosalmon_ros.board.bridge import WARN_HOLD_NS, BridgeConfig
from robosalmon_ros.hardware.fake_board import BoardModel, FakeBoard
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import wire
from robosalmon_ros.interface.config import load_calibration
from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.runtime.ticks import stamp_ns

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

NS = '/fuzz'
SEED = 1414
MAX_ROUNDS = 18
BUDGET_S = 15.0  # fuzzing proper; start-up and shutdown add about 5 s
WARN_WITHIN_S = 1.0
CLEAR_WITHIN_S = WARN_HOLD_NS / 1e9 + 3.0
CAL = load_calibration()
TRAVEL = CAL.travel_angles_rad()
RATE_BOUND = BridgeConfig().glitch_rate_rad_s
ADC_OUTSIDE = [*range(0, 295), *range(730, 1024)]  # beyond the travel (about 304..720)


class Watcher:
    """The test's node: good setpoints at 50 Hz (so the watchdog stays quiet), the bridge's
    status, and what it publishes, checked as it arrives."""

    def __init__(self, node: Node) -> None:
        self.statuses: list[tuple[float, DiagnosticStatus]] = []
        self.breaches: list[str] = []
        self.measured = 0
        self.last_stamp = {'servo': -1, 'imu': -1}
        self.pub = node.create_publisher(JointState, 'tail/servo_setpoint', STREAM_QOS)
        node.create_subscription(JointState, 'tail/servo_measured', self.on_measured,
                                 STREAM_QOS, raw=True)
        node.create_subscription(Imu, 'imu/data', self.on_imu, STREAM_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 50)
        self.t0 = time.monotonic()
        node.create_timer(0.02, self.send_good)

    def send_good(self) -> None:
        angle = math.radians(20.0) * math.sin(time.monotonic() - self.t0)
        self.pub.publish(m.joint_state_bytes(angle, 0.0, time.time_ns()))

    def stamp(self, topic: str, value: int) -> None:
        if value < self.last_stamp[topic]:
            self.breaches.append(f'{topic} stamp went back {self.last_stamp[topic] - value} ns')
        self.last_stamp[topic] = value

    def on_measured(self, data: bytes) -> None:
        msg = wire.decode_joint_state(data)
        angle, rate = m.servo_from_joint_state(msg)
        self.measured += 1
        self.stamp('servo', msg.stamp_ns)
        if not TRAVEL[0] <= angle <= TRAVEL[1] or not abs(rate) <= RATE_BOUND:
            self.breaches.append(f'published angle {angle} rad, rate {rate} rad/s')

    def on_imu(self, msg: Imu) -> None:
        self.stamp('imu', stamp_ns(msg.header.stamp))

    def on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == f'{NS}/hardware_bridge':
                self.statuses.append((time.monotonic(), status))

    def first_since(self, since: float, ok: bool) -> float | None:
        for t, status in self.statuses:
            if t >= since and (status.level == DiagnosticStatus.OK) == ok:
                return t
        return None

    def level_now(self) -> bytes | None:
        return self.statuses[-1][1].level if self.statuses else None


def pot(board: FakeBoard, rng: random.Random, adc: int, t_us: int | None = None,
        flags: int = 0) -> bytes:
    return pic.encode_pot_sample(rng.randrange(256),
                                 board.pic_time_us() if t_us is None else t_us, adc, flags)


def wild_time(board: FakeBoard, rng: random.Random) -> int:
    """A PIC time at least 2 s away from the emulator's clock (either way, modulo 2^32)."""
    return (board.pic_time_us() + rng.randrange(2_000_000, 2**32 - 2_000_000)) % 2**32


def bad_input(kind: str, board: FakeBoard, rng: random.Random) -> bytes:
    """The bytes of one bad input on the PIC line."""
    here = 505  # about the emulator's pot near the middle of the sine (20 deg is 80 counts)
    if kind == 'pot outside the travel':
        return pot(board, rng, rng.choice(ADC_OUTSIDE))
    if kind == 'clock jump':
        return pot(board, rng, here + rng.randrange(-60, 61), wild_time(board, rng))
    if kind == 'heading clock jump':
        return pic.encode_heading(rng.randrange(256), wild_time(board, rng),
                                  rng.randrange(-18000, 18001), rng.randrange(-2**15, 2**15))
    if kind == 'pot flags':
        return pot(board, rng, here, flags=rng.randrange(1, 8))
    if kind == 'PIC error':
        text = ''.join(chr(rng.randrange(32, 127)) for _ in range(rng.randrange(32)))
        return pic.encode_error(rng.randrange(256), text)
    if kind == 'PIC reset':
        return pic.encode_hello(1, 100, 5000, rng.choice((pic.HELLO_FLAG_BROWN_OUT,
                                                          pic.HELLO_FLAG_BOOT, 0x0C, 0x0F)))
    if kind == 'garbage':
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
    if kind == 'bit flip':
        frame = bytearray(pot(board, rng, here))
        frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
        return bytes(frame)
    if kind == 'truncated frame':
        frame = pot(board, rng, here)
        return frame[:rng.randrange(1, len(frame))]
    if kind == 'bad field':  # a good CRC around a payload the field checks refuse
        return rng.choice((
            pic.encode_frame(pic.MSG_POT_SAMPLE, bytes([0, 0, 0, 0, 0, 0xFF, 0x07, 0])),
            pic.encode_frame(pic.MSG_POT_SAMPLE, bytes(rng.randrange(256) for _ in range(5))),
            pic.encode_frame(rng.choice((0x00, 0x04, 0x55, 0x81)), b'\x01\x02'),
            pic.encode_frame(pic.MSG_HEADING, bytes([0, 0, 0, 0, 0, 0xFF, 0x7F, 0, 0, 0]))))
    raise AssertionError(kind)


LINE_KINDS = ('pot outside the travel', 'clock jump', 'heading clock jump', 'pot flags',
              'PIC error', 'PIC reset', 'garbage', 'bit flip', 'truncated frame', 'bad field')
SETPOINT_KINDS = ('setpoint not finite', 'setpoint beyond the limits', 'setpoint garbage')


def bad_setpoint(kind: str, rng: random.Random) -> bytes:
    stamp = time.time_ns()
    if kind == 'setpoint not finite':
        return m.joint_state_bytes(rng.choice((math.nan, math.inf, -math.inf)), 0.0, stamp)
    if kind == 'setpoint beyond the limits':
        return m.joint_state_bytes(rng.choice((1.0, -1.0)) * rng.uniform(1.0, 1e9), 0.0, stamp)
    return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60)))


def test_random_bad_input_is_warned_cleared_and_never_breaks_the_bridge(
        tmp_path: Path) -> None:
    rng = random.Random(SEED)
    board = FakeBoard(BoardModel(heading=True), tmp_path / 'ports')
    board.start()
    bridge = subprocess.Popen(
        [str(BIN / 'hardware_bridge'), '--ros-args', '-r', f'__ns:={NS}',
         '-p', f'pololu_port:={tmp_path / "ports" / "pololu"}',
         '-p', f'pic_port:={tmp_path / "ports" / "pic"}'],
        env=ros_env(tmp_path), stdout=(tmp_path / 'bridge.log').open('wb'),
        stderr=subprocess.STDOUT)
    cases: Counter[str] = Counter()
    failures: Counter[str] = Counter()
    notes: list[str] = []
    rounds = 0
    worst_warn_s = 0.0
    try:
        with ros_node('fuzzer', NS) as (node, executor):
            watch = Watcher(node)

            def until(predicate: Callable[[], bool], timeout_s: float) -> bool:
                return spin_until(executor, predicate, timeout_s)

            assert until(lambda: watch.measured > 20, 30.0), 'no telemetry'
            assert until(lambda: watch.level_now() == DiagnosticStatus.OK, 15.0), \
                watch.statuses[-1][1].message if watch.statuses else 'no status'
            deadline = time.monotonic() + BUDGET_S
            while rounds < MAX_ROUNDS and time.monotonic() < deadline:
                rounds += 1
                kinds = [rng.choice(LINE_KINDS + SETPOINT_KINDS)
                         for _ in range(rng.randrange(1, 5))]
                cases.update(kinds)
                injected = time.monotonic()
                for kind in kinds:
                    if kind in SETPOINT_KINDS:
                        watch.pub.publish(bad_setpoint(kind, rng))
                    else:
                        board.inject(bad_input(kind, board, rng))
                measured = watch.measured

                def seen(ok: bool, since: float = injected) -> bool:
                    return watch.first_since(since, ok=ok) is not None

                if not until(lambda: seen(False), WARN_WITHIN_S):
                    failures['no WARN within 1 s'] += 1
                    notes.append(f'round {rounds}: {kinds}: no WARN')
                else:
                    warned = watch.first_since(injected, ok=False)
                    assert warned is not None
                    worst_warn_s = max(worst_warn_s, warned - injected)
                if not until(lambda: seen(True) and watch.level_now() == DiagnosticStatus.OK,
                             CLEAR_WITHIN_S):
                    failures['WARN did not clear'] += 1
                    notes.append(f'round {rounds}: {kinds}: stuck at '
                                 f'{watch.statuses[-1][1].message!r}')
                if bridge.poll() is not None:
                    failures['crash'] += 1
                    break
                if watch.measured <= measured:
                    failures['hang (no telemetry published)'] += 1
            bad_pulses = [c.half_us / 2.0 for _, c in list(board.log.commands)
                          if c.command == 4 and c.half_us is not None
                          and not CAL.min_us <= c.half_us / 2.0 <= CAL.max_us]
            failures['Pololu pulse outside the calibration'] += len(bad_pulses)
            failures['published value out of bounds / stamp back'] += len(watch.breaches)
            notes += watch.breaches[:5]
    finally:
        code = stop({'bridge': bridge})['bridge']
        board.stop()
    print(f'\nfuzz (seed {SEED}): {rounds} rounds, {sum(cases.values())} bad inputs '
          f'({dict(cases)}); worst WARN latency {worst_warn_s:.3f} s; failures '
          f'{dict(+failures) or "none"}')
    assert code == 0, (tmp_path / 'bridge.log').read_text()[-3000:]
    assert rounds >= 5, 'the machine is too slow for the budget'
    assert +failures == Counter(), notes

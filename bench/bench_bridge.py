"""Benchmark of the hardware bridge against the board emulator on real pseudo-terminals.

Prints, measured in this run, median and p99 (ms) of:
* setpoint -> wire: a ``tail/servo_setpoint`` published by this process until the emulator has
  decoded the Pololu packet it caused (each setpoint a distinct pulse, matched by pulse);
* telemetry -> measured: a POT_SAMPLE frame written by the emulator until this process receives
  the ``tail/servo_measured`` it caused (matched to the newest frame written before it);
and the same two paths without ROS as the baseline: the bridge's serial transport
(hardware/serial_port.py) and parser alone in this process, on the same emulator. The ratio says
what the node and DDS add.

Run: .venv/bin/python bench/bench_bridge.py [--seconds S] [--domain-id N]
"""

import argparse
import bisect
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_graph import env as bench_env  # the benches' one loopback environment

REPO = Path(__file__).resolve().parent.parent
BIN = REPO / 'install' / 'robosalmon_ros' / 'lib' / 'robosalmon_ros'
RATE_HZ = 50.0


def angles(n: int) -> list[float]:
    """Distinct setpoints inside the calibrated limits (each a different half-us pulse)."""
    return [-0.6 + 1.2 * k / n for k in range(n)]


def stats(values_ms: list[float]) -> tuple[float, float, int]:
    a = np.array(values_ms)
    return float(np.median(a)), float(np.percentile(a, 99)), len(a)


def setpoint_latencies(sent: dict[int, float], board_log: list[tuple[float, object]]
                       ) -> list[float]:
    out = []
    for t, command in board_log:
        half_us = getattr(command, 'half_us', None)
        if getattr(command, 'command', None) == 4 and half_us in sent:
            out.append((t - sent.pop(half_us)) * 1e3)
    return out


def frame_latencies(frame_times: list[float], arrivals: list[float]) -> list[float]:
    frames = sorted(frame_times)
    out = []
    for t in arrivals:
        i = bisect.bisect_right(frames, t) - 1
        if i >= 0:
            out.append((t - frames[i]) * 1e3)
    return out


def baseline(seconds: float, tmp: Path) -> tuple[list[float], list[float]]:
    """The transport and parser alone: SerialPort.send -> decoded, frame -> parsed."""
    from robosalmon_ros.board.bridge import setpoint_packet
    from robosalmon_ros.board.pic_telemetry import TelemetryParser
    from robosalmon_ros.hardware.fake_board import FakeBoard
    from robosalmon_ros.hardware.serial_port import SerialPort
    from robosalmon_ros.interface.config import load_calibration

    cal = load_calibration()
    board = FakeBoard(link_dir=tmp / 'base')
    board.start()
    pololu = SerialPort(str(tmp / 'base' / 'pololu'), 9600)
    pic = SerialPort(str(tmp / 'base' / 'pic'), 115200)
    pololu.start()
    pic.start()
    parser = TelemetryParser()
    arrivals: list[float] = []
    sent: dict[int, float] = {}
    try:
        while not (pololu.status.connected and pic.status.connected):
            time.sleep(0.01)
        time.sleep(0.5)
        pic.drain()
        n = int(seconds * RATE_HZ)
        start = time.monotonic()
        board.log.frame_times.clear()
        for k, angle in enumerate(angles(n)):
            packet, pulse = setpoint_packet(cal, 0, angle)
            sent[round(2 * pulse)] = time.monotonic()
            pololu.send(packet)
            # the node's poll, here a tight 1 ms loop: what the transport itself costs
            while time.monotonic() < start + (k + 1) / RATE_HZ:
                for received_ns, chunk in pic.drain():
                    arrivals += [received_ns * 1e-9] * len(parser.feed(chunk))
                time.sleep(0.001)
        time.sleep(0.2)
    finally:
        pololu.stop()
        pic.stop()
        board.stop()
    return (setpoint_latencies(sent, list(board.log.commands)),
            frame_latencies(list(board.log.frame_times), arrivals))


def through_the_bridge(seconds: float, tmp: Path, domain: int) -> tuple[list[float],
                                                                         list[float]]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from robosalmon_ros.board.bridge import setpoint_packet
    from robosalmon_ros.hardware.fake_board import FakeBoard
    from robosalmon_ros.interface import messages as m
    from robosalmon_ros.interface.config import load_calibration
    from robosalmon_ros.interface.topics import STREAM_QOS

    cal = load_calibration()
    board = FakeBoard(link_dir=tmp / 'ports')
    board.start()
    env = bench_env(domain, tmp)
    bridge = subprocess.Popen(
        [str(BIN / 'hardware_bridge'), '--ros-args', '-p',
         f'pololu_port:={tmp / "ports" / "pololu"}', '-p', f'pic_port:={tmp / "ports" / "pic"}',
         '-p', 'watchdog_ms:=5000.0'], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                                           'FASTDDS_DEFAULT_PROFILES_FILE')})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('bench_bridge', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    arrivals: list[float] = []
    sent: dict[int, float] = {}
    pub = node.create_publisher(JointState, 'tail/servo_setpoint', STREAM_QOS)
    node.create_subscription(JointState, 'tail/servo_measured',
                             lambda _d: arrivals.append(time.monotonic()), STREAM_QOS, raw=True)
    try:
        deadline = time.monotonic() + 30.0
        while (len(arrivals) < 50 or pub.get_subscription_count() < 1) and (
                time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.01)
        arrivals.clear()
        board.log.frame_times.clear()
        n = int(seconds * RATE_HZ)
        start = time.monotonic()
        for k, angle in enumerate(angles(n)):
            _, pulse = setpoint_packet(cal, 0, angle)
            sent[round(2 * pulse)] = time.monotonic()
            pub.publish(m.joint_state_bytes(angle, 0.0, time.time_ns()))
            while time.monotonic() < start + (k + 1) / RATE_HZ:
                executor.spin_once(timeout_sec=0.001)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        bridge.send_signal(2)
        bridge.wait(timeout=20)
        board.stop()
    return (setpoint_latencies(sent, list(board.log.commands)),
            frame_latencies(list(board.log.frame_times), arrivals))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--domain-id', type=int, default=93)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        base = baseline(args.seconds, tmp)
        bridged = through_the_bridge(args.seconds, tmp, args.domain_id)
    print(f'hardware bridge latency, {args.seconds:.0f} s at {RATE_HZ:.0f} Hz setpoints and '
          '100 Hz telemetry (ms)')
    print(f'{"path":30s} {"baseline med/p99 (n)":>26s} {"bridge med/p99 (n)":>26s} '
          f'{"ratio (median)":>15s}')
    for name, b, r in (('setpoint -> wire', base[0], bridged[0]),
                       ('telemetry -> servo_measured', base[1], bridged[1])):
        if not b or not r:
            print(f'{name:30s} no samples (baseline {len(b)}, bridge {len(r)})')
            continue
        bm, bp, bn = stats(b)
        rm, rp, rn = stats(r)
        ratio = rm / bm if bm > 0 else math.inf
        print(f'{name:30s} {bm:9.3f} / {bp:7.3f} ({bn:5d}) {rm:9.3f} / {rp:7.3f} ({rn:5d}) '
              f'{ratio:14.1f}x')
    print("baseline: the bridge's serial transport and parser alone, no ROS; bridge: the "
          'hardware_bridge process, over DDS')


if __name__ == '__main__':
    sys.exit(main())

"""Benchmark of the node graph: lock-step real-time factor and real-time latency.

Prints, measured in this run:
* the real-time factor of the same mission on the pure core (`robosalmon sim`), on the graph
  composed in one process, and on the graph as separate processes, with the ratios, for each of
  ``--rounds`` rounds and their medians;
* the same for the bare tick chain (``bare_chain.py``: the graph's lock-step links relaying a
  header, no computation), in one process and as five, and the graph's share of it: what DDS
  and rclpy allow on this machine, in the same round, since the machine's speed drifts;
* in real-time mode (wall clock, latest-value inputs), the latency from ``odom`` to the
  ``tail/command`` it causes, median and p99, seen from a probe node.

Run: .venv/bin/python bench/bench_graph.py [--sim-seconds S] [--domain-id N] [--rounds R]
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
BIN = REPO / 'install' / 'robosalmon_ros' / 'lib' / 'robosalmon_ros'
NODES = ('plant_simulator', 'current_disturbance', 'los_guidance', 'heading_controller',
         'tail_servo_driver')
BARE_TICKS = 5000


def env(domain: int, tmp: Path) -> dict[str, str]:
    e = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
             ROS_LOG_DIR=str(tmp / 'log'),
             FASTDDS_DEFAULT_PROFILES_FILE=str(REPO / 'config' / 'fastdds.xml'),
             MPLBACKEND='Agg')
    e.pop('RMW_IMPLEMENTATION', None)
    return e


def timed_run(args: list[str], e: dict[str, str], out: Path) -> tuple[float, float]:
    """Real-time factors of one run: sim seconds over the command's wall seconds (start-up,
    run, shutdown, collection), and over the lock-step phase alone (tick 0 to the last tick;
    the whole run for the pure core)."""
    done = subprocess.run([str(ROBOSALMON), *args, '--out', str(out)], env=e,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f'{args} failed: {done.stderr[-2000:]}')
    summary = json.loads((out / 'summary.json').read_text())
    provenance = summary['provenance']
    sim_s = summary['end_time_s']
    run_s = provenance.get('phase_wall_time_s', {}).get('run_s', provenance['wall_time_s'])
    return sim_s / provenance['wall_time_s'], sim_s / run_s


def bare_chain(e: dict[str, str], domain: int, one_process: bool) -> float:
    """Real-time factor of the bare tick chain (``bare_chain.py``), 100 s of ticks."""
    args = [sys.executable, str(REPO / 'bench' / 'bare_chain.py'), '--domain-id', str(domain),
            '--ticks', str(BARE_TICKS)]
    done = subprocess.run([*args, '--one-process'] if one_process else args, env=e,
                          capture_output=True, text=True, check=False, timeout=600)
    if done.returncode != 0:
        raise SystemExit(f'the bare chain failed: {done.stderr[-2000:]}')
    return float(done.stdout.split()[-1])


def latency(domain: int, tmp: Path, seconds: float) -> tuple[float, float, int]:
    """odom -> tail/command latency in real-time mode (ms): median, p99, samples."""
    e = env(domain, tmp)
    procs = [subprocess.Popen(
        [str(BIN / n), '--ros-args', '--params-file', str(REPO / 'config' / 'sim.yaml'),
         '-p', 'lockstep:=false', '-p', 'use_sim_time:=false', '-r', '__ns:=/bench'],
        env=e, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for n in NODES]
    code = f"""
import time, rclpy, json
from rclpy.node import Node
from rclpy.experimental import EventsExecutor
from nav_msgs.msg import Odometry
from robosalmon_msgs.msg import TailCommand
from robosalmon_ros.interface.topics import STREAM_QOS
from robosalmon_ros.runtime.ticks import stamp_ns
rclpy.init()
n = Node('probe', namespace='/bench')
odom, cmd = {{}}, {{}}
def arrival(store):
    return lambda m: store.setdefault(stamp_ns(m.header.stamp), time.perf_counter())
n.create_subscription(Odometry, 'odom', arrival(odom), STREAM_QOS)
n.create_subscription(TailCommand, 'tail/command', arrival(cmd), STREAM_QOS)
ex = EventsExecutor(); ex.add_node(n)
t0 = time.perf_counter()
while time.perf_counter() - t0 < {seconds + 8.0}:
    ex.spin_once(timeout_sec=0.05)
lat = [1e3 * (cmd[k] - odom[k]) for k in cmd if k in odom]
print(json.dumps(lat[len(lat) // 5:]))
"""
    try:
        done = subprocess.run([sys.executable, '-c', code], env=e, capture_output=True,
                              text=True, check=True)
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait(timeout=20)
    lat = np.array(json.loads(done.stdout.strip().splitlines()[-1]))
    return float(np.median(lat)), float(np.percentile(lat, 99)), lat.size


def table_row(row: tuple[float, ...]) -> str:
    core, one, one_whole, procs, procs_whole, bare_one, bare_procs = row
    return (f'{core:7.1f} x {one:9.1f} x ({one_whole:5.1f} x) {procs:8.1f} x '
            f'({procs_whole:5.1f} x) {bare_one:11.1f} x / {bare_procs:5.1f} x '
            f'{one / bare_one:16.2f} {procs / bare_procs:6.2f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sim-seconds', type=float, default=250.0,
                        help='mission time-out; the square mission completes at about 208 s')
    parser.add_argument('--domain-id', type=int, default=90)
    parser.add_argument('--rounds', type=int, default=3,
                        help='rounds of the five runs (core, one process, processes, the bare '
                        'chain in one process and as five), one after the other; the '
                        "machine's speed drifts: medians are printed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        mission = tmp / 'mission.yaml'
        mission.write_text(
            f'duration_s: {args.sim_seconds}\nrecord: false\n'  # the graph alone
            'waypoints: [{north_m: 10.0, east_m: 0.0}, {north_m: 10.0, east_m: 10.0},'
            ' {north_m: 0.0, east_m: 10.0}, {north_m: 0.0, east_m: 0.0}]\n')
        e = env(args.domain_id, tmp)
        rounds = []
        print('== real-time factor, the square mission (about 208 s): lock-step phase '
              '(whole command) ==')
        print('round   pure core   graph, one process   graph, processes   bare chain, one / '
              'processes   graph/bare: one  procs')
        for r in range(args.rounds):
            core, _ = timed_run(['sim', str(mission)], e, tmp / 'sim')
            single = timed_run(['mission', str(mission), '--single-process', '--domain-id',
                                str(args.domain_id)], e, tmp / 'single')
            procs = timed_run(['mission', str(mission), '--domain-id', str(args.domain_id)],
                              e, tmp / 'procs')
            bare_one = bare_chain(e, args.domain_id, one_process=True)
            bare_procs = bare_chain(e, args.domain_id, one_process=False)
            row = (core, single[1], single[0], procs[1], procs[0], bare_one, bare_procs)
            rounds.append(row)
            print(f'{r + 1:5d} {table_row(row)}', flush=True)
        med = np.median(np.array(rounds), axis=0)
        print(f'median {table_row(tuple(med))}')
        print(f'core / one process: {med[0] / med[1]:.1f}; targets: one process >= 40 x '
              f'(median {med[1]:.1f} x), processes >= 15 x (median {med[3]:.1f} x)')
        median, p99, n = latency(args.domain_id + 1, tmp, 10.0)
        print('\n== real-time mode: odom -> tail/command latency (separate processes) ==')
        print(f'median {median:.2f} ms, p99 {p99:.2f} ms over {n} ticks (target p99 < 2 ms)')


if __name__ == '__main__':
    main()

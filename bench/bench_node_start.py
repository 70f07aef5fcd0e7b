"""Benchmark of a node's start-up: from its executable against forked from a fork server.

Prints, measured in this run (the exec'd start-up is the baseline of the ratios):
* for each node measured, the wall seconds from the start until the node is on the graph
  (seen by a probe node over DDS) and the CPU seconds the node process had used by then
  (/proc/PID/stat), started from its installed executable (``ROBOSALMON_NODE_START=exec``, as
  ``ros2 run`` does) and forked from a warm fork server (runtime/forkserver.py); the ratios
  forked / exec'd;
* the fork server's own start-up (load until its first child is forked): CPU and wall, which a
  command pays once;
* a whole ``robosalmon mission`` (the square, cut to ``--duration`` s): its wall time and the
  CPU of the command and all its processes, both ways.

Run: .venv/bin/python bench/bench_node_start.py [--rounds R] [--duration S]
"""

import argparse
import os
import re
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
NODES = ('heading_controller', 'plant_simulator', 'los_guidance')
TICKS_PER_S = os.sysconf('SC_CLK_TCK')


def cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rpartition(')')[2].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S


def start_once(node: str, forked: bool, folder: Path, probe: object) -> tuple[float, float]:
    """(wall s until on the graph, CPU s by then) of one start of ``node``."""
    from robosalmon_ros.runtime.supervisor import Supervisor, ros_environment

    env = ros_environment(int(os.environ['ROS_DOMAIN_ID']), folder / 'log')
    env['ROBOSALMON_NODE_START'] = 'fork' if forked else 'exec'
    children = Supervisor(folder, env, ['--ros-args', '-p', 'lockstep:=false', '-r',
                                        f'__ns:=/bench{os.getpid()}'])
    if forked:  # a warm server: its own start-up is measured apart
        warm = children.start('warm', node=node)
        warm.send_signal(signal.SIGINT)
        warm.wait(timeout=60.0)
    began = time.perf_counter()
    proc = children.start(node)
    while node not in {n for n, _ in probe.get_node_names_and_namespaces()}:  # type: ignore[attr-defined]
        if proc.poll() is not None or time.perf_counter() - began > 60.0:
            raise SystemExit(f'{node} did not come up (see {children.log(node)})')
        time.sleep(0.005)
    wall = time.perf_counter() - began
    used = cpu_s(proc.pid)
    children.stop()
    return wall, used


def server_start() -> tuple[float, float]:
    """(wall s, CPU s) of a fork server's load, until it forked its first child."""
    from robosalmon_ros.runtime.forkserver import ForkServer

    with tempfile.TemporaryDirectory() as folder:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        began = time.perf_counter()
        server = ForkServer(dict(os.environ), Path(folder) / 'server.log')
        with open(os.devnull, 'wb') as null:
            child = server.start('world_clock', ['world_clock', '--ros-args', '-p',
                                                 'vehicles:=[]'], dict(os.environ),
                                 null.fileno())
        wall = time.perf_counter() - began
        assert child is not None, server.problem
        child.kill()
        child.wait()
        server.close()
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def mission(forked: bool, duration_s: float) -> tuple[float, float]:
    """(wall s, CPU s of the command and its processes) of the square cut short."""
    with tempfile.TemporaryDirectory() as folder:
        scenario = Path(folder) / 'square.yaml'
        text = (REPO / 'config' / 'scenarios' / 'square_mission.yaml').read_text()
        scenario.write_text(re.sub(r'^duration_s:.*$', f'duration_s: {duration_s}', text,
                                   flags=re.M))
        env = dict(os.environ, ROBOSALMON_NODE_START='fork' if forked else 'exec')
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        began = time.perf_counter()
        subprocess.run([str(REPO / '.venv' / 'bin' / 'robosalmon'), 'mission', str(scenario),
                        '--out', f'{folder}/run', '--no-plot'], env=env, check=False,
                       capture_output=True)
        wall = time.perf_counter() - began
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--duration', type=float, default=20.0)
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='bench-node-start-'))
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C ends the bench
    probe = rclpy.create_node('bench_node_start_probe')
    print(f'{"node":20s} {"exec wall":>10s} {"fork wall":>10s} {"ratio":>6s} '
          f'{"exec CPU":>9s} {"fork CPU":>9s} {"ratio":>6s}')
    with tempfile.TemporaryDirectory() as folder:
        for node in NODES:
            figures = {}
            for forked in (False, True):
                runs = [start_once(node, forked, Path(folder) / f'{node}{forked}{i}', probe)
                        for i in range(args.rounds)]
                figures[forked] = (statistics.median(w for w, _ in runs),
                                   statistics.median(c for _, c in runs))
            (ew, ec), (fw, fc) = figures[False], figures[True]
            print(f'{node:20s} {ew:10.3f} {fw:10.3f} {fw / ew:6.2f} {ec:9.3f} {fc:9.3f} '
                  f'{fc / ec:6.2f}')
    probe.destroy_node()
    rclpy.shutdown()
    loads = [server_start() for _ in range(args.rounds)]
    print(f'fork server load (once per command): wall {statistics.median(w for w, _ in loads):.3f}'
          f' s, CPU {statistics.median(c for _, c in loads):.3f} s')
    runs = {forked: [mission(forked, args.duration) for _ in range(args.rounds)]
            for forked in (False, True)}
    (ew, ec), (fw, fc) = ((statistics.median(w for w, _ in runs[f]),
                           statistics.median(c for _, c in runs[f])) for f in (False, True))
    print(f'mission, square cut to {args.duration:g} s: exec wall {ew:.2f} s CPU {ec:.2f} s; '
          f'forked wall {fw:.2f} s CPU {fc:.2f} s; ratios wall {fw / ew:.2f} CPU {fc / ec:.2f}')


if __name__ == '__main__':
    sys.path.insert(0, str(REPO))
    main()

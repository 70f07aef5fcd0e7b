"""Benchmark of the live view: the lock-step real-time factor of a mission on the graph without
the Foxglove bridge, and with the bridge and one client subscribed to every channel, in the
same run (the machine's speed drifts), with their ratio (issue 17 asks for >= 0.85).

Prints per round and the medians: sim seconds over the lock-step phase's wall seconds, each
way; the messages the client received and its rate.

Run: .venv/bin/python bench/bench_foxglove.py [--rounds R] [--domain-id N]
"""

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'test'))
from bench_graph import env  # noqa: E402 - this folder is the script's
from foxglove_client import FoxgloveClient  # noqa: E402

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
SCENARIO = REPO / 'config' / 'scenarios' / 'square_mission.yaml'


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


class Watcher(threading.Thread):
    """One client that subscribes to every channel as it appears, until stopped."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.stop = threading.Event()
        self.received = 0
        self.channels = 0

    def run(self) -> None:
        try:
            client = FoxgloveClient(f'ws://127.0.0.1:{self.port}', connect_timeout_s=60)
        except OSError:
            return
        subscribed: set[str] = set()
        while not self.stop.is_set():
            try:
                client.pump(0.2)
            except Exception:
                break
            new = sorted(set(client.channels) - subscribed)
            if new:
                client.subscribe(*new)
                subscribed.update(new)
        self.received = sum(len(v) for v in client.messages.values())
        self.channels = len(subscribed)
        client.close()


def run(args: list[str], e: dict[str, str], out: Path, port: int | None) -> tuple[float, int]:
    watcher = Watcher(port) if port is not None else None
    if watcher is not None:
        args = [*args, '--foxglove', '--foxglove-port', str(port)]
        watcher.start()
    done = subprocess.run([str(ROBOSALMON), *args, '--out', str(out)], env=e,
                          capture_output=True, text=True, check=False)
    if watcher is not None:
        watcher.stop.set()
        watcher.join(10)
    if done.returncode != 0:
        raise SystemExit(f'{args} failed: {done.stderr[-2000:]}')
    summary = json.loads((out / 'summary.json').read_text())
    run_s = summary['provenance']['phase_wall_time_s']['run_s']
    got = watcher.received if watcher is not None else 0
    if watcher is not None:
        print(f'    client: {watcher.channels} channels, {got} messages '
              f'({got / run_s:.0f}/s)')
    return summary['end_time_s'] / run_s, got


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--domain-id', type=int, default=88)
    a = parser.parse_args()
    without, with_client = [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        e = env(a.domain_id, tmp)
        base = ['mission', str(SCENARIO), '--domain-id', str(a.domain_id)]
        for r in range(a.rounds):
            t0 = time.monotonic()
            plain, _ = run(base, e, tmp / f'plain{r}', None)
            live, _ = run(base, e, tmp / f'live{r}', free_port())
            without.append(plain)
            with_client.append(live)
            print(f'round {r + 1}: lock-step real-time factor without the bridge {plain:.1f}, '
                  f'with one client on every channel {live:.1f}: ratio {live / plain:.2f} '
                  f'({time.monotonic() - t0:.0f} s)')
    m0, m1 = float(np.median(without)), float(np.median(with_client))
    print(f'median: without {m0:.1f}, with {m1:.1f}: ratio {m1 / m0:.2f} (issue 17: >= 0.85)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

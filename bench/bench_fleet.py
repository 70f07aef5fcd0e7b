"""Benchmark of several fish in one world: the lock-step real-time factor of one, two and four
fish under the world clock, in one run (the machine's speed drifts), against the one-fish graph
of its own time (no world clock) measured in the same round, and the cost of each additional
fish; and each world composed in one process (``--single-process``) beside its processes.

Each world is N copies of a straight 60 s mission side by side (their own namespaces, PID, the
cruise gait); every vehicle of a world runs every tick, so a world of N fish does N times the
work of one, plus the world clock's two messages a tick a fish.

Prints per round and the medians: the real-time factor (sim seconds over the lock-step phase's
wall seconds) of each world, its ratio to the one fish of its own time, and the wall seconds an
additional fish adds per sim second.

Run: .venv/bin/python bench/bench_fleet.py [--rounds R] [--domain-id N]
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'bench'))
from bench_graph import env  # noqa: E402 - this folder is the script's

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
DURATION_S = 60.0
FISH = (1, 2, 4)
ONE: dict[str, Any] = {'duration_s': DURATION_S, 'controller': {'type': 'pid'},
                       'heading_steps': [{'t_s': 5.0, 'yaw_deg': 20.0}]}


def world(n: int) -> dict[str, Any]:
    return {**ONE, 'vehicles': [{'namespace': f'fish{i + 1}', 'initial': {'east_m': 5.0 * i}}
                                for i in range(n)]}


def run(doc: dict[str, Any], e: dict[str, str], out: Path, domain: int,
        *options: str) -> float:
    """Lock-step wall seconds of one mission."""
    path = out.with_suffix('.yaml')
    path.write_text(yaml.safe_dump(doc))
    done = subprocess.run([str(ROBOSALMON), 'mission', str(path), '--domain-id', str(domain),
                           '--out', str(out), '--no-plot', *options], env=e,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f'{path} failed: {done.stderr[-2000:]}')
    listing = out / ('world.json' if 'vehicles' in doc else 'summary.json')
    prov = json.loads(listing.read_text())['provenance']
    return float(prov['phase_wall_time_s']['run_s'])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--domain-id', type=int, default=89)
    a = parser.parse_args()
    own: list[float] = []
    worlds: dict[int, list[float]] = {n: [] for n in FISH}
    composed: dict[int, list[float]] = {n: [] for n in FISH}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        e = env(a.domain_id, tmp)
        for r in range(a.rounds):
            t0 = time.monotonic()
            base = run(ONE, e, tmp / f'own{r}', a.domain_id)
            own.append(DURATION_S / base)
            line = [f'round {r + 1}: one fish of its own time {DURATION_S / base:.1f}x']
            for n in FISH:
                wall = run(world(n), e, tmp / f'world{n}_{r}', a.domain_id)
                worlds[n].append(DURATION_S / wall)
                one = run(world(n), e, tmp / f'composed{n}_{r}', a.domain_id,
                          '--single-process')
                composed[n].append(DURATION_S / one)
                line.append(f'{n} fish {DURATION_S / wall:.1f}x ({base / wall:.2f}; '
                            f'composed {DURATION_S / one:.1f}x)')
            print(', '.join(line) + f' ({time.monotonic() - t0:.0f} s)', flush=True)
    m_own = float(np.median(own))
    print(f'median real-time factor: one fish of its own time {m_own:.1f}x')
    medians = {n: float(np.median(worlds[n])) for n in FISH}
    for n in FISH:
        print(f'  {n} fish under the world clock: {medians[n]:.1f}x '
              f'(ratio to one fish of its own time {medians[n] / m_own:.2f}; the world runs '
              f'{n * medians[n]:.1f} fish-seconds per wall second)')
    # wall seconds per sim second of a world of n fish: 1 / rtf(n)
    one = 1.0 / medians[1]
    for n in FISH[1:]:
        extra = (1.0 / medians[n] - one) / (n - 1)
        print(f'  each fish beyond the first, up to {n}: +{extra * 1000:.0f} ms of wall time per '
              f'sim second ({extra / one:.2f} of one fish)')
    print(f'  the world clock itself (one fish): ratio {medians[1] / m_own:.2f} to one fish of '
          'its own time')
    for n in FISH:
        c = float(np.median(composed[n]))
        print(f'  {n} fish composed in one process: {c:.1f}x ({c / medians[n]:.2f} times its '
              'processes)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

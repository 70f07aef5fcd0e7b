"""Missions under load: a two-fish world (config/missions/two_fish_square.yaml, cut to
``--duration`` s) and a HIL mission against the board emulator, each run ``--rounds`` times in
a row with ``--busy`` busy loops beside them, after one idle run of each as the baseline of
this machine in this run.

A world used to fail on a loaded machine for a fish whose run had ended ("no complete tick
3888 for 20 s"); what counts here is that every loaded run passes (exit 0). Prints each run's
result and wall seconds, and per kind the median wall time loaded over idle.

Run: .venv/bin/python bench/missions_under_load.py [--rounds 3] [--busy 8] [--domain-id N]
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'bench'))
from bench_graph import env  # noqa: E402 - this folder is the script's

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
WORLD = REPO / 'config' / 'missions' / 'two_fish_square.yaml'
HIL = 'duration_s: 12.0\nheading_steps: [{t_s: 2.0, yaw_deg: 20.0}]\n'


def world_run(tmp: Path, e: dict[str, str], out: Path, duration_s: float) -> tuple[int, str]:
    import yaml

    doc = {**yaml.safe_load(WORLD.read_text()), 'duration_s': duration_s}
    path = tmp / 'world.yaml'
    path.write_text(yaml.safe_dump(doc))
    done = subprocess.run([str(ROBOSALMON), 'mission', str(path), '--out', str(out),
                           '--no-plot'], env=e, capture_output=True, text=True, check=False)
    # a fish that cannot reach its last waypoint in the cut run times out (exit 1): only a
    # FAILED line is a failure of the run
    failed = [line for line in done.stderr.splitlines() if 'FAILED' in line]
    return (1 if failed or done.returncode not in (0, 1) else 0), (failed or [''])[0]


def hil_run(tmp: Path, e: dict[str, str], out: Path) -> tuple[int, str]:
    mission = tmp / 'hil.yaml'
    mission.write_text(HIL)
    links = out.parent / f'{out.name}_board'
    board = subprocess.Popen([str(ROBOSALMON), 'fake-board', '--link-dir', str(links)], env=e,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert board.stdout is not None
        board.stdout.readline()
        board.stdout.readline()
        done = subprocess.run(
            [str(ROBOSALMON), 'mission', str(mission), '--hil', '--pololu-port',
             str(links / 'pololu'), '--pic-port', str(links / 'pic'), '--out', str(out),
             '--no-plot'], env=e, capture_output=True, text=True, check=False)
    finally:
        board.send_signal(signal.SIGINT)
        board.wait(timeout=30)
    failed = [line for line in done.stderr.splitlines() if 'FAILED' in line]
    return done.returncode, (failed or [done.stderr.strip()[-200:] if done.returncode else ''])[0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--busy', type=int, default=8)
    parser.add_argument('--duration', type=float, default=40.0)
    parser.add_argument('--domain-id', type=int, default=171)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='missions_under_load_'))
    e = env(args.domain_id, tmp)
    kinds = {'world': lambda out: world_run(tmp, e, out, args.duration),
             'hil': lambda out: hil_run(tmp, e, out)}
    walls: dict[tuple[str, bool], list[float]] = {}
    failures = 0

    def run(kind: str, loaded: bool, i: int) -> None:
        nonlocal failures
        began = time.monotonic()
        code, line = kinds[kind](tmp / f'{kind}_{"load" if loaded else "idle"}_{i}')
        wall = time.monotonic() - began
        walls.setdefault((kind, loaded), []).append(wall)
        failures += loaded and code != 0
        print(f'{kind:5s} {"loaded" if loaded else "idle  "} {i}: exit {code} in {wall:6.1f} s'
              + (f'  {line}' if code else ''), flush=True)

    for kind in kinds:
        run(kind, False, 0)
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(args.busy)]
    try:
        for i in range(1, args.rounds + 1):
            for kind in kinds:
                run(kind, True, i)
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    for kind in kinds:
        idle = float(np.median(walls[(kind, False)]))
        loaded = float(np.median(walls[(kind, True)]))
        print(f'{kind}: idle {idle:.1f} s, loaded (median of {args.rounds}) {loaded:.1f} s, '
              f'ratio {loaded / idle:.2f}')
    print(f'loaded runs failed: {failures} of {args.rounds * len(kinds)} ({os.cpu_count()} '
          f'cores, {args.busy} busy loops)')
    return 1 if failures else 0


if __name__ == '__main__':
    raise SystemExit(main())

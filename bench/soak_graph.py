"""Soak of graph start-ups: short missions, again and again, with Fast DDS's type propagation
off (the shipped config/fastdds.xml) and on (the same profile without the property), in one
run, alternating, so that the machine's drift falls on both alike.

Each round starts a lock-step mission of the five nodes and the recorder (separate
processes; a 2 s heading step) and, every ``--hil-every`` rounds, a HIL mission of 3 s against
the board emulator (``robosalmon fake-board``: the bridge too). A node killed by a signal
(SIGSEGV in the type lookup's reply thread is what crashed nodes of the suite) shows as a
negative exit code in the run's summary, or as a mission that did not exit 0: both are
counted, per profile, with the node and signal.

Prints per round and, per profile: node starts, deaths by signal, the median start-up (wall
seconds from the command's start to tick 0) and the median lock-step real-time factor (sim
seconds over the lock-step phase's wall seconds), and the ratios off/on.

Run: .venv/bin/python bench/soak_graph.py [--rounds R] [--hil-every K] [--domain-id N]
"""

import argparse
import json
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
PROFILE = REPO / 'config' / 'fastdds.xml'
LOCKSTEP = 'duration_s: 2.0\nheading_steps: [{t_s: 0.5, yaw_deg: 20.0}]\n'
HIL = 'duration_s: 3.0\nheading_steps: [{t_s: 1.0, yaw_deg: 20.0}]\n'
PROPERTY = '<name>fastdds.type_propagation</name>'


def profile_with_type_propagation(tmp: Path) -> Path:
    """The shipped profile without its type propagation property (Fast DDS's default: on)."""
    text = PROFILE.read_text()
    start = text.index('<propertiesPolicy>')
    end = text.index('</propertiesPolicy>') + len('</propertiesPolicy>')
    assert PROPERTY in text[start:end]
    path = tmp / 'fastdds_type_propagation_on.xml'
    path.write_text(text[:start] + text[end:])
    return path


class Tally:
    """One profile's counts and timings."""

    def __init__(self) -> None:
        self.node_starts = 0
        self.deaths: list[str] = []
        self.failures: list[str] = []  # runs that failed without a death: said, not counted
        self.startup_s: list[float] = []
        self.speed: list[float] = []

    def add(self, out: Path, code: int, stderr: str, hil: bool) -> str:
        summary_path = out / 'summary.json'
        if not summary_path.is_file():
            if code < 0:
                self.deaths.append(f'{out.name}: the mission {signal.Signals(-code).name}')
            else:
                self.failures.append(f'{out.name}: exit {code}: {stderr[-300:]!r}')
            return f'exit {code}, no summary'
        summary = json.loads(summary_path.read_text())
        prov = summary['provenance']
        codes = prov.get('node_exit_codes') or {}
        self.node_starts += len(codes) + 1  # and the command's own participant
        for name, node_code in codes.items():
            if node_code is None or node_code < 0:
                how = 'killed by the mission' if node_code is None else \
                    signal.Signals(-node_code).name
                self.deaths.append(f'{out.name}: {name} {how}')
        if code < 0:
            self.deaths.append(f'{out.name}: the mission {signal.Signals(-code).name}')
        phases = prov.get('phase_wall_time_s', {})
        if not hil and phases.get('run_s'):
            self.startup_s.append(float(phases['startup_s']))
            self.speed.append(float(summary['end_time_s']) / float(phases['run_s']))
        return f'exit {code}, startup {phases.get("startup_s", float("nan")):.2f} s'


def mission(scenario: Path, out: Path, e: dict[str, str], domain: int,
            extra: list[str]) -> tuple[int, str]:
    done = subprocess.run([str(ROBOSALMON), 'mission', str(scenario), '--out', str(out),
                           '--no-plot', '--domain-id', str(domain), *extra], env=e,
                          capture_output=True, text=True, check=False, timeout=600)
    return done.returncode, done.stderr


def hil_mission(scenario: Path, out: Path, e: dict[str, str],
                domain: int) -> tuple[int, str]:
    board = subprocess.Popen([str(ROBOSALMON), 'fake-board', '--link-dir', str(out) + '_ports'],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert board.stdout is not None
        board.stdout.readline()
        board.stdout.readline()  # both links are up
        return mission(scenario, out, e, domain, [
            '--hil', '--pololu-port', f'{out}_ports/pololu', '--pic-port', f'{out}_ports/pic'])
    finally:
        board.send_signal(signal.SIGINT)
        board.wait(timeout=30)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=20, help='rounds per profile')
    parser.add_argument('--hil-every', type=int, default=5,
                        help='a HIL mission every K rounds (0: none)')
    parser.add_argument('--domain-id', type=int, default=91)
    a = parser.parse_args()
    tallies = {'off': Tally(), 'on': Tally()}
    started = time.monotonic()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        lockstep = tmp / 'lockstep.yaml'
        lockstep.write_text(LOCKSTEP)
        hil = tmp / 'hil.yaml'
        hil.write_text(HIL)
        profiles = {'off': PROFILE, 'on': profile_with_type_propagation(tmp)}
        for r in range(a.rounds):
            for name in (('off', 'on') if r % 2 == 0 else ('on', 'off')):
                e = env(a.domain_id, tmp)
                e['FASTDDS_DEFAULT_PROFILES_FILE'] = str(profiles[name])
                out = tmp / f'{name}_{r}'
                code, err = mission(lockstep, out, e, a.domain_id, [])
                said = tallies[name].add(out, code, err, hil=False)
                if a.hil_every and (r + 1) % a.hil_every == 0:
                    code, err = hil_mission(hil, tmp / f'{name}_hil_{r}', e, a.domain_id)
                    said += '; HIL ' + tallies[name].add(tmp / f'{name}_hil_{r}', code, err,
                                                        hil=True)
                print(f'round {r + 1} type propagation {name}: {said}', flush=True)
    print(f'\n{a.rounds} rounds a profile in {time.monotonic() - started:.0f} s')
    for name, tally in tallies.items():
        print(f'type propagation {name}: {tally.node_starts} node starts, '
              f'{len(tally.deaths)} deaths by signal; median start-up '
              f'{np.median(tally.startup_s):.2f} s, median lock-step '
              f'{np.median(tally.speed):.1f}x real time')
        for death in tally.deaths:
            print(f'  {death}')
        for failure in tally.failures:
            print(f'  failed (no death): {failure}')
    off, on = tallies['off'], tallies['on']
    print(f'off/on: start-up {np.median(off.startup_s) / np.median(on.startup_s):.2f}, '
          f'lock-step speed {np.median(off.speed) / np.median(on.speed):.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

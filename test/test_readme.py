"""Every shell line the README shows runs as shown (issue 13).

The README's ```bash blocks run in order, line by line, in a scratch folder that links the
checkout's config/ and install/, with .venv/bin on PATH and this worker's ROS domain: a line
ending in '&' runs in the background (those in a row start together, and the next line waits
until they have started up) and gets SIGINT at the end of its block, the last started first,
each waited for (exit 0 expected);
a line marked '# until Ctrl-C' gets SIGINT after a few seconds; every other line must exit 0.
A block preceded by '<!-- not-run: reason -->' is skipped and listed with its reason.
"""

import math
import os
import re
import select
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from graph_helpers import REPO, ros_env

from robosalmon_ros.runtime.signals import process_stat

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

README = REPO / 'README.md'
NOT_RUN = re.compile(r'<!-- not-run: (.+?) -->')
UNTIL_CTRL_C = '# until Ctrl-C'
# a background program has started up once its CPU time grows by less than SETTLED_CPU_S a
# second for SETTLED_FOR_S (polled every SETTLE_POLL_S), or BACKGROUND_SETTLE_MAX_S has passed
SETTLED_CPU_S = 0.15
SETTLED_FOR_S = 0.5
SETTLE_POLL_S = 0.1
BACKGROUND_SETTLE_MAX_S = 30.0
CTRL_C_AFTER_S = 2.0  # after its first line
LINE_TIMEOUT_S = 600.0


@dataclass
class Block:
    line: int
    commands: list[str]
    not_run: str | None = None
    info: str = ''
    text: list[str] = field(default_factory=list)


def readme_blocks() -> list[Block]:
    blocks: list[Block] = []
    lines = README.read_text().splitlines()
    i = 0
    pending: str | None = None
    while i < len(lines):
        line = lines[i]
        match = NOT_RUN.search(line)
        if match:
            pending = match.group(1)
        elif line.startswith('```'):
            block = Block(i + 1, [], pending, line[3:].strip())
            i += 1
            while i < len(lines) and not lines[i].startswith('```'):
                block.text.append(lines[i])
                stripped = lines[i].strip()
                if stripped and not stripped.startswith('#'):
                    block.commands.append(stripped)
                i += 1
            blocks.append(block)
            pending = None
        elif line.strip():
            pending = None
        i += 1
    return blocks


def test_every_command_block_is_a_shell_block_or_marked() -> None:
    for block in readme_blocks():
        commands = [c for c in block.commands if re.match(r'(robosalmon|ros2|make|install/)', c)]
        if commands:
            assert block.info == 'bash', f'README line {block.line}: a command block not bash'
        if block.not_run is not None:
            assert len(block.not_run) > 10, f'README line {block.line}: say why it is not run'


def _cpu_s(pid: int) -> float | None:
    """The CPU seconds process ``pid`` has used (None: it is gone)."""
    fields = process_stat(pid)
    if fields is None:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _settled(procs: list[subprocess.Popen[str]]) -> None:
    """Until each of ``procs`` has started up: its CPU time has grown by less than
    SETTLED_CPU_S over SETTLED_FOR_S (the idle of a spinning node, an emulator waiting for
    bytes), or it has ended; within BACKGROUND_SETTLE_MAX_S. A user's pasted block starts
    them all at once; the lines after them may then rely on their peers being up, as the
    user who waits a moment does."""
    deadline = time.monotonic() + BACKGROUND_SETTLE_MAX_S
    last = {p.pid: _cpu_s(p.pid) for p in procs}
    quiet = {p.pid: 0.0 for p in procs}
    while time.monotonic() < deadline:
        time.sleep(SETTLE_POLL_S)
        for p in procs:
            now = _cpu_s(p.pid)
            before = last[p.pid]
            if now is None or p.poll() is not None:
                quiet[p.pid] = math.inf
            elif before is not None and now - before < SETTLED_CPU_S * SETTLE_POLL_S:
                quiet[p.pid] += SETTLE_POLL_S
            else:
                quiet[p.pid] = 0.0
            last[p.pid] = now
        if all(q >= SETTLED_FOR_S for q in quiet.values()):
            return


def _run_block(block: Block, cwd: Path, env: dict[str, str]) -> list[str]:
    """Run one block; returns the failures (command, exit code, output). Background lines in
    a row start together, and the next line waits until they have started up."""
    failures = []
    background: list[tuple[str, subprocess.Popen[str]]] = []
    starting: list[tuple[str, subprocess.Popen[str]]] = []

    def settle() -> None:
        _settled([proc for _, proc in starting])
        for shell, proc in starting:
            if proc.poll() is not None:
                failures.append(f'{shell}: exited {proc.returncode} at once:\n'
                                f'{proc.communicate()[0]}')
        starting.clear()

    try:
        for command in block.commands:
            shell = command.split(UNTIL_CTRL_C)[0].strip()
            if shell.endswith('&'):
                proc = subprocess.Popen(f'exec {shell[:-1].strip()}', shell=True, cwd=cwd,
                                        env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
                background.append((shell, proc))
                starting.append((shell, proc))
                continue
            settle()
            began = time.monotonic()
            proc = subprocess.Popen(f'exec {shell}', shell=True, cwd=cwd, env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            first = ''
            if UNTIL_CTRL_C in command:
                # Ctrl-C once it runs (its first line out), as a user would: on a loaded host
                # its start (imports, discovery) can outlast any fixed wait
                ready, _, _ = select.select([proc.stdout], [], [], LINE_TIMEOUT_S)
                first = proc.stdout.readline() if ready and proc.stdout else ''
                time.sleep(CTRL_C_AFTER_S)
                proc.send_signal(signal.SIGINT)
            try:
                out, _ = proc.communicate(timeout=LINE_TIMEOUT_S)
                out = first + out
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
                failures.append(f'{shell}: did not end within {LINE_TIMEOUT_S:.0f} s\n{out}')
                continue
            if proc.returncode != 0 or 'Traceback' in out:
                failures.append(f'{shell}: exit {proc.returncode}\n{out[-3000:]}')
            print(f'{time.monotonic() - began:6.1f} s  {shell}')  # (pytest -rP shows them)
        settle()  # a block that ends in background lines: they run before its Ctrl-C
    finally:
        # stopped as one stops services by hand, the last started first, each waited for (a
        # Dask worker outlives its scheduler this way, as it must)
        for shell, proc in reversed(background):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            try:
                out, _ = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
                failures.append(f'{shell}: did not stop on SIGINT\n{out[-3000:]}')
                continue
            if proc.returncode != 0 or 'Traceback' in out:
                failures.append(f'{shell}: exit {proc.returncode} after SIGINT\n{out[-3000:]}')
    return failures


RUN_PATH = re.compile(r'runs/readme/([^/\s]+)')


def readme_chains() -> list[list[Block]]:
    """The bash blocks to run, in groups that run in order in one scratch folder: a block that
    names a path under runs/readme/ which an earlier block names too (its output, say) joins
    that block's group. The groups are independent tests, so pytest-xdist can balance its
    workers around them (one test of 7 minutes could not be)."""
    chains: list[tuple[set[str], list[Block]]] = []
    for block in readme_blocks():
        if block.info != 'bash' or block.not_run is not None:
            continue
        paths = {m.group(1) for c in block.commands for m in RUN_PATH.finditer(c)}
        joined = [chain for chain in chains if chain[0] & paths]
        if not joined:
            chains.append((paths, [block]))
            continue
        first = joined[0]
        for other in joined[1:]:  # a block that joins two groups merges them, in README order
            first[0].update(other[0])
            first[1].extend(other[1])
            chains.remove(other)
        first[0].update(paths)
        first[1].append(block)
        first[1].sort(key=lambda b: b.line)
    return [blocks for _, blocks in chains]


# what the lines wrote is there (each checked in the group whose block names it)
WRITTEN = ('runs/readme/square/summary.json', 'runs/readme/report/report.html',
           'runs/readme/recovered/metadata.yaml', 'runs/readme/recorded/metadata.yaml',
           'runs/readme/hil/summary.json', 'runs/readme/servo_calibration.yaml',
           'runs/readme/fleet/ilos/summary.json', 'runs/readme/fit/fit.yaml',
           'runs/readme/study/results.csv', 'runs/readme/live/summary.json')


# a shipped world that the README runs whole, on the graph (composed in one process, or not)
# into runs/readme/<graph> and with sim into runs/readme/<sim>: its fish must swim as in sim
# (test_fleet runs the shipped worlds cut short as processes; this run is the whole one)
SAME_TRACKS = {'three_fish_laws': ('fleet', 'fleet_sim')}


def worlds_the_readme_runs_whole() -> set[str]:
    """The shipped worlds of SAME_TRACKS whose both runs the README's lines hold."""
    lines = {c for chain in readme_chains() for b in chain for c in b.commands}
    worlds = set()
    for world, (graph, sim) in SAME_TRACKS.items():
        mission = f'robosalmon mission config/missions/{world}.yaml --out runs/readme/{graph}'
        if ({mission, f'{mission} --single-process'} & lines
                and f'robosalmon sim config/missions/{world}.yaml --out runs/readme/{sim}'
                in lines):
            worlds.add(world)
    return worlds


def assert_same_tracks(graph: Path, sim: Path) -> None:
    """Each vehicle's track on the graph is its track in sim, to 1 mm."""
    import json

    import numpy as np

    names = [v['folder'] for v in json.loads((graph / 'world.json').read_text())['vehicles']]
    assert names, graph
    for name in names:
        got = np.genfromtxt(graph / name / 'trajectory.csv', delimiter=',', names=True)
        want = np.genfromtxt(sim / name / 'trajectory.csv', delimiter=',', names=True)
        assert len(got) == len(want) > 10, name
        for column in ('north_m', 'east_m', 'yaw_rad'):
            assert float(np.max(np.abs(got[column] - want[column]))) < 1e-3, (name, column)


def test_the_readme_runs_at_least_twenty_lines_and_says_why_it_skips_the_others() -> None:
    ran = sum(len(b.commands) for chain in readme_chains() for b in chain)
    assert ran >= 20, ran
    skipped = [b for b in readme_blocks() if b.info == 'bash' and b.not_run is not None]
    print('not run:', *[f'README line {b.line}: {b.not_run}' for b in skipped], sep='\n  ')
    # every checked output is written by a block that runs
    named = {m.group(0) for chain in readme_chains() for b in chain for c in b.commands
             for m in RUN_PATH.finditer(c)}
    for path in WRITTEN:
        assert RUN_PATH.match(path) and RUN_PATH.match(path).group(0) in named, path


@pytest.mark.timeout(1500)
@pytest.mark.parametrize('chain', readme_chains(),
                         ids=lambda chain: f'line{chain[0].line}')
def test_every_readme_line_runs_as_shown(chain: list[Block], tmp_path: Path) -> None:
    for name in ('config', 'install'):
        (tmp_path / name).symlink_to(REPO / name)
    env = ros_env(tmp_path)
    env['PATH'] = f'{REPO / ".venv" / "bin"}{os.pathsep}{env.get("PATH", "")}'
    for block in chain:
        failures = _run_block(block, tmp_path, env)
        assert failures == [], f'README line {block.line}:\n' + '\n'.join(failures)
    named = {m.group(0) for b in chain for c in b.commands for m in RUN_PATH.finditer(c)}
    for path in WRITTEN:
        match = RUN_PATH.match(path)
        if match and match.group(0) in named:
            assert (tmp_path / path).is_file(), path
    for world in worlds_the_readme_runs_whole():
        graph, sim = SAME_TRACKS[world]
        if f'runs/readme/{graph}' in named:
            assert_same_tracks(tmp_path / 'runs' / 'readme' / graph,
                               tmp_path / 'runs' / 'readme' / sim)

"""Signals to the commands (README "Exit codes"): `mission` and `sim` write the ticks run and exit
130 on SIGINT (to the command or to its whole process group, as a terminal's Ctrl-C sends it) and
143 on SIGTERM; a `mission` killed with SIGKILL leaves no node running, and `recover` finishes
its bag."""

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from graph_helpers import ROBOSALMON, descendants, node_processes, ros_env

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

# far waypoints: the mission runs its whole duration (about 10x real time on the graph)
MISSION = ('duration_s: 150.0\n'
           'waypoints: [{north_m: 60.0, east_m: 0.0}, {north_m: 60.0, east_m: 60.0}]\n')


def running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie waits for init, which may never reap it)."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    state = next(line for line in status.splitlines() if line.startswith('State:'))
    return 'Z' not in state.split()[1]


def kill_and_wait_for(proc: subprocess.Popen[Any], nodes: list[int]) -> list[int]:
    """SIGKILL to the command, then the nodes still running 30 s later: each takes its
    SIGTERM and tears down (up to its own 5 s teardown watchdog, six at once on two cores),
    and what counts is that none is left."""
    proc.kill()
    proc.wait(timeout=10.0)
    deadline = time.monotonic() + 30.0
    while [n for n in nodes if running(n)] and time.monotonic() < deadline:
        time.sleep(0.1)
    return [n for n in nodes if running(n)]


def wait_for_progress(proc: subprocess.Popen[str], stderr: Path, timeout_s: float,
                      past_s: float = 0.0) -> None:
    """Until the command reports sim time beyond ``past_s`` (its progress lines: one as the
    run starts, then one a quarter); ``past_s`` below 0: the run has started."""
    deadline = time.monotonic() + timeout_s
    while max((float(t) for t in re.findall(r'sim t = +([0-9.]+)', stderr.read_text())),
              default=-math.inf) <= past_s:
        assert proc.poll() is None, stderr.read_text()
        assert time.monotonic() < deadline, f'no progress in {timeout_s} s: {stderr.read_text()}'
        time.sleep(0.2)


def start_mission(tmp: Path, out: Path, text: str = MISSION, *options: str
                  ) -> tuple[subprocess.Popen[str], Path]:
    scenario = tmp / 'far.yaml'
    scenario.write_text(text)
    stderr = tmp / 'stderr.txt'
    proc = subprocess.Popen(
        [str(ROBOSALMON), 'mission', str(scenario), '--out', str(out), '--domain-id',
         os.environ['ROS_DOMAIN_ID'], *options], env=ros_env(tmp), stdout=subprocess.PIPE,
        stderr=stderr.open('w'), text=True, start_new_session=True)
    return proc, stderr


def assert_finalized(out: Path, signal_name: str) -> None:
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['end_reason'] == 'interrupted'
    assert summary['provenance']['interrupted_by'] == signal_name
    rows = (out / 'trajectory.csv').read_text().splitlines()
    assert len(rows) > 100  # the header and the ticks run (10 Hz rows), not an empty file
    assert float(rows[-1].split(',')[0]) == pytest.approx(summary['end_time_s'], abs=0.11)
    assert (out / 'plot.png').stat().st_size > 0


@pytest.mark.parametrize(('how', 'code'), [('command', 130), ('group', 130), ('term', 143)])
def test_a_signalled_mission_writes_its_ticks_and_exits_128_plus_the_signal(
        tmp_path: Path, how: str, code: int) -> None:
    out = tmp_path / 'run'
    proc, stderr = start_mission(tmp_path, out)
    try:
        wait_for_progress(proc, stderr, 120.0)
        nodes = node_processes(proc.pid)
        assert len(nodes) == 6  # five nodes and the recorder
        family = descendants(proc.pid)  # and the fork server they came from
        # each node in a group of its own: a terminal's Ctrl-C reaches the command only
        assert all(os.getpgid(n) != os.getpgid(proc.pid) for n in nodes)
        if how == 'group':
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGTERM if how == 'term' else signal.SIGINT)
        stdout, _ = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, stderr.read_text()
    assert 'interrupted at t =' in stdout
    assert 'Traceback' not in stderr.read_text()
    assert_finalized(out, 'SIGTERM' if how == 'term' else 'SIGINT')
    assert not [n for n in family if running(n)]


def test_a_killed_mission_leaves_no_node_and_recover_finishes_its_bag(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    out = tmp_path / 'run'
    proc, stderr = start_mission(tmp_path, out)
    try:
        wait_for_progress(proc, stderr, 120.0)
        assert len(node_processes(proc.pid)) == 6
        family = descendants(proc.pid)  # the nodes and the fork server
        left = kill_and_wait_for(proc, family)
    finally:
        for n in descendants(proc.pid):
            os.kill(n, signal.SIGKILL)
    assert not left, f'nodes still running 30 s after the command was killed: {left}'
    done = subprocess.run([str(ROBOSALMON), 'recover', str(out / 'bag'), '--out',
                           str(tmp_path / 'recovered')], capture_output=True, text=True,
                          timeout=120.0, check=False)
    assert done.returncode == 0, done.stderr
    with AnyReader([tmp_path / 'recovered']) as reader:
        odom = [c for c in reader.connections if c.topic.endswith('/odom')]
        assert odom and sum(1 for _ in reader.messages(connections=odom)) > 100


def test_a_signalled_sim_writes_its_ticks_and_exits_130(tmp_path: Path) -> None:
    scenario = tmp_path / 'long.yaml'
    scenario.write_text('duration_s: 8000.0\n'
                        'waypoints: [{north_m: 5000.0, east_m: 0.0}]\n')
    out = tmp_path / 'run'
    stderr = tmp_path / 'stderr.txt'
    proc = subprocess.Popen([str(ROBOSALMON), 'sim', str(scenario), '--out', str(out)],
                            stdout=subprocess.PIPE, stderr=stderr.open('w'), text=True)
    try:
        wait_for_progress(proc, stderr, 300.0)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr.read_text()
    assert 'interrupted by SIGINT' in stderr.read_text()
    assert_finalized(out, 'SIGINT')


def test_a_signalled_hil_mission_stops_the_servo_and_writes_its_run(tmp_path: Path) -> None:
    """`mission --hil` against the emulated board: Ctrl-C only set a flag that nothing read
    (the servo beat on to the end of duration_s); it ends the run now, with exit 130."""
    robosalmon = str(ROBOSALMON)
    board = subprocess.Popen([robosalmon, 'fake-board', '--link-dir', str(tmp_path / 'p')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    scenario = tmp_path / 'hil.yaml'
    scenario.write_text('duration_s: 40.0\nwaypoints: [{north_m: 30.0, east_m: 0.5}]\n')
    stderr = tmp_path / 'stderr.txt'
    proc = None
    try:
        assert board.stdout is not None
        board.stdout.readline()
        board.stdout.readline()  # both links are up
        proc = subprocess.Popen(
            [robosalmon, 'mission', str(scenario), '--hil', '--out', str(tmp_path / 'run'),
             '--pololu-port', str(tmp_path / 'p' / 'pololu'), '--pic-port',
             str(tmp_path / 'p' / 'pic'), '--domain-id', os.environ['ROS_DOMAIN_ID']],
            env=ros_env(tmp_path), stdout=subprocess.PIPE, stderr=stderr.open('w'), text=True)
        wait_for_progress(proc, stderr, 120.0)  # a quarter of duration_s: 10 s in
        nodes = descendants(proc.pid)
        began = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60.0)
        stopped_s = time.monotonic() - began
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        board.send_signal(signal.SIGINT)
        board.wait(timeout=30)
    assert proc.returncode == 130, stderr.read_text()
    assert stopped_s < 25.0  # not the 30 s of duration_s still to run
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['end_reason'] == 'interrupted'
    assert summary['provenance']['interrupted_by'] == 'SIGINT'
    assert not [n for n in nodes if running(n)]


def test_a_sigint_the_kernel_hands_to_a_thread_still_stops_fake_board(tmp_path: Path) -> None:
    """A process-directed signal may go to any thread (it did, after a SIGCONT); fake-board's
    main thread slept on an untimed wait and never ran its handler. tgkill sends the SIGINT
    to the emulator's thread."""
    import ctypes

    board = subprocess.Popen([str(ROBOSALMON), 'fake-board', '--link-dir', str(tmp_path / 'p')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert board.stdout is not None and board.stdout.readline().startswith('pololu: ')
        threads = [int(t) for t in os.listdir(f'/proc/{board.pid}/task') if int(t) != board.pid]
        assert threads, 'the emulator runs in a thread of its own'
        libc = ctypes.CDLL(None, use_errno=True)
        sys_tgkill = 234  # x86_64
        assert libc.syscall(sys_tgkill, board.pid, threads[0], signal.SIGINT) == 0
        assert board.wait(timeout=10) == 0
    finally:
        if board.poll() is None:
            board.kill()
            board.wait()


def test_the_tick_source_stops_first_then_the_graph_then_the_recorder(tmp_path: Path) -> None:
    """A plant still ticking while the other nodes take SIGINT ran the graph on past the run's
    end (a bag with 116 ticks too many on a loaded host): it is stopped, and waited for,
    first."""
    from robosalmon_ros.runtime.supervisor import Supervisor

    script = ('import signal, sys, time\n'
              'def stop(*_):\n'
              '    open(sys.argv[1], "a").write(f"{sys.argv[2]} {time.monotonic()}\\n")\n'
              '    time.sleep(0.3)\n'
              '    sys.exit(0)\n'
              'signal.signal(signal.SIGINT, stop)\n'
              'while True: time.sleep(0.05)\n')
    order = tmp_path / 'order.txt'
    children = Supervisor(tmp_path, dict(os.environ))
    for name in ('los_guidance', 'mcap_recorder', 'plant_simulator', 'heading_controller'):
        children.start(name, command=[sys.executable, '-c', script, str(order), name])
    time.sleep(1.0)
    assert children.stop() == dict.fromkeys(
        ('los_guidance', 'mcap_recorder', 'plant_simulator', 'heading_controller'), 0)
    stopped = [line.split() for line in order.read_text().splitlines()]
    names = [name for name, _ in stopped]
    assert names[0] == 'plant_simulator' and names[-1] == 'mcap_recorder'
    times = {name: float(t) for name, t in stopped}
    # the plant had exited (0.3 s after its SIGINT) before the others got theirs
    others = min(times['los_guidance'], times['heading_controller'])
    assert others >= times['plant_simulator'] + 0.25


def test_a_child_that_still_ignores_sigint_gets_it_once_it_listens(tmp_path: Path) -> None:
    """A command started in the background (or by a pytest-xdist worker started so) ignores
    SIGINT, and so does each node it starts until the node's Python sets a handler: a stop in
    that window lost its SIGINT (CI: a plant killed 15 s later). The stop waits until the child
    listens. The child here takes 0.5 s to set its handler."""
    from robosalmon_ros.runtime.signals import signal_ignored
    from robosalmon_ros.runtime.supervisor import Supervisor

    script = ('import signal, sys, time\n'
              'time.sleep(0.5)\n'
              'signal.signal(signal.SIGINT, lambda *_: sys.exit(0))\n'
              'while True: time.sleep(0.05)\n')
    children = Supervisor(tmp_path, dict(os.environ))
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job's
    try:
        proc = children.start('plant_simulator', command=[sys.executable, '-c', script])
    finally:
        signal.signal(signal.SIGINT, before)
    assert signal_ignored(proc.pid, signal.SIGINT)
    assert children.stop(timeout_s=5.0) == {'plant_simulator': 0}


@pytest.mark.parametrize('command', ['record', 'replay'])
def test_a_killed_record_or_replay_leaves_no_node(tmp_path: Path, command: str) -> None:
    """SIGKILL to `robosalmon record` or `replay`: the node it started gets SIGTERM from the
    kernel and ends as on Ctrl-C (the recorder finalizes its bag). Before, the recorder lived
    on with parent 1 and the replayer kept playing onto the graph."""
    from bag_helpers import write_bag

    if command == 'record':
        words = ['record', '--out', str(tmp_path / 'recorded')]
        started = tmp_path / 'recorded' / 'recorded_0.mcap'
    else:
        write_bag(tmp_path / 'bag', 50, ('odom',))
        words = ['replay', str(tmp_path / 'bag'), '--loop', '--rate', '0.5']
        started = None
    log = tmp_path / 'log.txt'  # the node writes to it too
    proc = subprocess.Popen([str(ROBOSALMON), *words], env=ros_env(tmp_path),
                            stdout=log.open('w'), stderr=subprocess.STDOUT,
                            start_new_session=True)
    nodes: list[int] = []
    try:
        deadline = time.monotonic() + 60.0
        while not nodes or (started is not None and not started.exists()):
            assert proc.poll() is None and time.monotonic() < deadline, proc.returncode
            time.sleep(0.1)
            nodes = descendants(proc.pid)
        left = kill_and_wait_for(proc, nodes)
    finally:
        for n in nodes:
            if running(n):
                os.kill(n, signal.SIGKILL)
    assert not left, f'{command}: its node still runs 30 s after the command was killed'
    if command == 'record':  # finalized on SIGTERM
        assert f'closed {tmp_path / "recorded"}' in log.read_text(), log.read_text()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_fake_board_leaves_no_link_to_a_freed_pseudo_terminal(tmp_path: Path,
                                                              sig: signal.Signals) -> None:
    """fake-board's links DIR/pololu and DIR/pic and its pid file go on SIGINT and SIGTERM;
    after a SIGKILL they stay, and vehicle, mission --hil and calibrate-servo refuse a link
    whose emulator is gone (exit 2 naming it) instead of opening whatever owns that pty now."""
    links = tmp_path / 'board'
    board = subprocess.Popen([str(ROBOSALMON), 'fake-board', '--link-dir', str(links)],
                             env=ros_env(tmp_path), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        assert board.stdout is not None and board.stdout.readline().startswith('pololu: ')
        assert board.stdout.readline().startswith('pic: ')
        # the pid and the process's start time: a pid reused by another program is no emulator
        assert (links / 'fake-board.pid').read_text().split()[0] == str(board.pid)
        board.send_signal(sig)
        board.wait(timeout=30)
    finally:
        if board.poll() is None:
            board.kill()
            board.wait()
    ports = ['--pololu-port', str(links / 'pololu'), '--pic-port', str(links / 'pic')]
    if sig != signal.SIGKILL:
        assert board.returncode == 0
        assert sorted(p.name for p in links.iterdir()) == []
        return
    assert (links / 'pololu').is_symlink() and (links / 'fake-board.pid').is_file()
    for words in (['vehicle', *ports], ['calibrate-servo', *ports],
                  ['mission', '--hil', *ports, '--out', str(tmp_path / 'run')]):
        done = subprocess.run([str(ROBOSALMON), *words], env=ros_env(tmp_path),
                              capture_output=True, text=True, timeout=120, check=False)
        assert done.returncode == 2, (words, done.stderr)
        assert f'{links / "pololu"} is a link left by a fake-board that is gone' in done.stderr

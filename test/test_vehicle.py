"""`robosalmon vehicle` (issue 18): the vehicle computer's half of the graph, on the board
emulator's pseudo-terminals. With a file of heading steps it runs the tank manoeuvre on the
PIC's heading and records the bag that `robosalmon fit` takes."""

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from graph_helpers import REPO, ROBOSALMON, failed_line, ros_env
from test_signals import wait_for_progress

from robosalmon_ros.bag.reader import open_bag
from robosalmon_ros.interface import wire

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

TANK = REPO / 'config' / 'scenarios' / 'tank_heading_step.yaml'


@pytest.fixture()
def board(tmp_path: Path) -> Path:
    links = tmp_path / 'board'
    proc = subprocess.Popen([str(ROBOSALMON), 'fake-board', '--link-dir', str(links),
                             '--heading', '--yaw-deg', '30'], env=ros_env(tmp_path),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while not (links / 'pic').exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    yield links
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)


def test_the_tank_manoeuvre_runs_on_the_vehicle_and_is_recorded_for_the_fit(
        board: Path, tmp_path: Path) -> None:
    out = tmp_path / 'tank'
    done = subprocess.run(
        [str(ROBOSALMON), 'vehicle', str(TANK), '--pololu-port', str(board / 'pololu'),
         '--pic-port', str(board / 'pic'), '--out', str(out)], env=ros_env(tmp_path),
        capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f'robosalmon fit {out / "bag"}' in done.stdout
    bag = open_bag(out / 'bag')
    counts = {name: t.count for name, t in bag.topics.items()}
    for topic in ('imu/data', 'tail/servo_measured', 'tail/command', 'tail/servo_setpoint',
                  'guidance/heading_reference'):
        assert counts.get(f'/robosalmon/{topic}', 0) > 20, counts
    # the vehicle's own namespace only (and the world's topics)
    assert all(name.startswith('/robosalmon/') or name in ('/diagnostics', '/clock')
               for name in counts), counts
    # the step of the file (20 deg NED at t = 3 s) as the reference, ENU on the wire
    refs = [wire.decode_heading_reference(m.data) for m in
            bag.messages(['/robosalmon/guidance/heading_reference'])]
    assert refs and all(math.isclose(r.values[0], math.radians(90.0 - 20.0), abs_tol=1e-9)
                        for r in refs)
    first_ref = refs[0].stamp_ns
    # before the step the controller holds the heading it found (30 deg): offset ~0; after it,
    # the 10 deg error makes it steer
    commands = [wire.decode_tail_command(m.data) for m in
                bag.messages(['/robosalmon/tail/command'])]
    after = [abs(c.values[2]) for c in commands if c.stamp_ns > first_ref + 500_000_000]
    assert after and max(after) > math.radians(1.0), max(after or [0.0])
    # the fit reads it: heading and servo found (exit 2 would name what is missing)
    fit = subprocess.run([str(ROBOSALMON), 'fit', '--no-plot', str(out / 'bag'), '--out',
                          str(tmp_path / 'fit')], env=ros_env(tmp_path), capture_output=True,
                         text=True, timeout=300, check=False)
    assert fit.returncode in (0, 1), fit.stdout + fit.stderr
    assert 'Traceback' not in fit.stderr and 'not recorded' not in fit.stderr


def test_bad_input_to_the_vehicle_command_is_exit_2(tmp_path: Path) -> None:
    world = tmp_path / 'world.yaml'
    world.write_text('vehicles: [{namespace: a}, {namespace: b}]\n')
    (tmp_path / 'link').symlink_to(tmp_path / 'y')  # (neither there: one name for the other)
    for args, says in (
            ([], 'the following arguments are required: --pololu-port, --pic-port'),
            ([str(world), '--pololu-port', 'x', '--pic-port', 'y'], 'several vehicles'),
            (['--pololu-port', 'x', '--pic-port', 'y', '--namespace', '9x'],
             'is not a ROS namespace'),
            (['--pololu-port', 'x', '--pic-port', 'y', '--peers', ' , '], 'at least one host'),
            (['--pololu-port', 'x', '--pic-port', 'y', '--peers', 'nosuchhost.invalid'],
             "cannot resolve 'nosuchhost.invalid'"),
            (['--pololu-port', 'x', '--pic-port', 'y', '--peers', '10.0.0.1:7400'],
             'no port, no IPv6'),
            (['--pololu-port', 'x', '--pic-port', 'y', '--peers', '10.0.0.1,255.255.255.255'],
             '255.255.255.255 is the limited broadcast address'),
            (['--pololu-port', '', '--pic-port', 'y'], 'an empty one names none'),
            (['--pololu-port', 'x', '--pic-port', 'x'], 'are one port'),
            (['--pololu-port', str(tmp_path / 'link'), '--pic-port', str(tmp_path / 'y')],
             'are one device'),
            (['--pololu-port', str(tmp_path), '--pic-port', 'y'], 'is not a serial device'),
            (['--pololu-port', 'x', '--pic-port', '/dev/null'], 'not a terminal'),
            (['--pololu-port', 'x', '--pic-port', 'y', '--calibration-file', str(world)],
             'servo calibration')):
        done = subprocess.run([str(ROBOSALMON), 'vehicle', *args], env=ros_env(tmp_path),
                              capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 2, (args, done.stderr)
        assert says in done.stderr and 'Traceback' not in done.stderr, done.stderr
    env = {**ros_env(tmp_path), 'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    done = subprocess.run([str(ROBOSALMON), 'topic', 'list'], env=env, capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 2 and 'rmw_fastrtps_cpp only' in done.stderr


def test_a_board_that_sends_no_heading_runs_no_manoeuvre(tmp_path: Path) -> None:
    """The emulator without --heading: no imu/data, so no manoeuvre to run and record (it used
    to say 'recorded' over a bag the fit refuses)."""
    links = tmp_path / 'board'
    board = subprocess.Popen([str(ROBOSALMON), 'fake-board', '--link-dir', str(links)],
                             env=ros_env(tmp_path), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while not (links / 'pic').exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        done = subprocess.run(
            [str(ROBOSALMON), 'vehicle', str(TANK), '--pololu-port', str(links / 'pololu'),
             '--pic-port', str(links / 'pic'), '--out', str(tmp_path / 'tank')],
            env=ros_env(tmp_path), capture_output=True, text=True, timeout=120, check=False)
    finally:
        board.send_signal(signal.SIGINT)
        board.wait(timeout=30)
    assert done.returncode == 1, done.stdout + done.stderr
    assert 'no imu/data within 10 s' in done.stderr and 'recorded' not in done.stdout
    assert 'Traceback' not in done.stderr


@pytest.mark.parametrize('sig', [signal.SIGKILL, signal.SIGINT])
def test_the_shore_fails_soon_when_the_vehicle_leaves(board: Path, tmp_path: Path,
                                                      sig: signal.Signals) -> None:
    """`robosalmon vehicle` killed (no status from its nodes) or stopped (its nodes off the
    graph) mid-run: the shore's `mission --hil --remote-vehicle` fails saying the vehicle
    left, end_reason failed (it used to swim on to its time-out, 26 s, warning of an old servo
    measurement). One host, loopback DDS: the two-host link is test_two_hosts'."""
    import json

    mission = tmp_path / 'far.yaml'
    mission.write_text('duration_s: 120.0\nwaypoints: [{north_m: 60.0, east_m: 0.0}]\n')
    env = ros_env(tmp_path)
    vehicle = subprocess.Popen(
        [str(ROBOSALMON), 'vehicle', '--pololu-port', str(board / 'pololu'), '--pic-port',
         str(board / 'pic'), '--out', str(tmp_path / 'vehicle')], env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    stderr = tmp_path / 'shore.txt'
    shore = subprocess.Popen(
        [str(ROBOSALMON), 'mission', str(mission), '--hil', '--remote-vehicle', '--out',
         str(tmp_path / 'shore')], env=env, stdout=subprocess.DEVNULL,
        stderr=stderr.open('w'))
    try:
        wait_for_progress(shore, stderr, 120.0, past_s=-1.0)  # it runs
        time.sleep(1.0)
        if sig == signal.SIGKILL:  # the command and its nodes, at once, as a power cut
            nodes = Path(f'/proc/{vehicle.pid}/task/{vehicle.pid}/children').read_text()
            for pid in (vehicle.pid, *map(int, nodes.split())):
                os.kill(pid, signal.SIGKILL)
        else:
            vehicle.send_signal(sig)
        shore.wait(timeout=120)
    finally:
        for proc in (shore, vehicle):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    text = stderr.read_text()
    assert shore.returncode == 1, text
    assert 'the vehicle left' in failed_line(text), text
    summary = json.loads((tmp_path / 'shore' / 'summary.json').read_text())
    assert summary['end_reason'] == 'failed' and summary['mission_completed'] is False


def test_a_missing_port_and_swapped_ports_are_said_while_the_vehicle_waits(
        board: Path, tmp_path: Path) -> None:
    """`robosalmon vehicle` with a port that does not exist, and with the two ports given
    swapped: each says so at once and its bridge's status keeps saying it (both used to start
    'running, waiting for the shore' as if all were well)."""
    runs = {
        'missing': ['--pololu-port', '/dev/nonexistent1', '--pic-port', '/dev/nonexistent0'],
        'swapped': ['--pololu-port', str(board / 'pic'), '--pic-port', str(board / 'pololu')],
    }
    wanted = {'missing': ('--pic-port /dev/nonexistent0 does not exist (yet',
                          '--pololu-port /dev/nonexistent1 does not exist (yet',
                          'the PIC port: cannot open /dev/nonexistent0',
                          'the Pololu port: cannot open /dev/nonexistent1'),
              'swapped': ('are --pololu-port and --pic-port swapped?',)}
    procs = {}
    logs = {name: tmp_path / f'{name}.txt' for name in runs}
    try:
        for name, ports in runs.items():  # (in two namespaces: one ROS graph)
            procs[name] = subprocess.Popen(
                [str(ROBOSALMON), 'vehicle', *ports, '--namespace', name, '--out',
                 str(tmp_path / name)], env=ros_env(tmp_path), stdout=subprocess.DEVNULL,
                stderr=logs[name].open('w'))
        deadline = time.monotonic() + 90
        while not all(all(w in logs[n].read_text() for w in wanted[n]) for n in runs):
            assert all(p.poll() is None for p in procs.values()), {
                n: logs[n].read_text() for n in runs}
            assert time.monotonic() < deadline, {n: logs[n].read_text() for n in runs}
            time.sleep(0.2)
    finally:
        for proc in procs.values():
            proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            proc.wait(timeout=60)
    for name in runs:
        text = logs[name].read_text()
        assert 'hardware_bridge: WARN: board absent' in text, text
        assert 'Traceback' not in text

"""One world clock for several fish (issue 18): every vehicle's tick k before any vehicle's
tick k + 1, a stalled vehicle named, and hand-started plants that never publish two /clocks.
(A module of its own: its graphs must not share a ROS domain with test_fleet's.)"""

import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import (
    ROBOSALMON,
    failed_line,
    ros_env,
    ros_node,
    spin_until,
    start_node,
    stop,
)
from test_fleet import TWO_FISH, write
from test_signals import wait_for_progress

from robosalmon_ros.interface import topics, wire
from robosalmon_ros.runtime.forkserver import NodeProcess
from robosalmon_ros.runtime.ticks import tick_ns

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

FISH = ('/fish1', '/fleet/fish2')


def watch_odom(node: Any, seen: list[tuple[str, int, int]]) -> None:
    """Record (namespace, tick, source timestamp) of every odom of both fish: the writer's
    clock at the publish (one machine), so the order is the plants', not the deliveries'."""
    tick = tick_ns(50.0)
    for ns in FISH:
        node.create_subscription(
            topics.ODOM.msg_type, f'{ns}/odom',
            lambda data, info, ns=ns: seen.append(
                (ns, round(wire.stamp_of(data) / tick), int(info['source_timestamp']))),
            topics.ODOM.qos, raw=True)


def assert_lock_step(seen: list[tuple[str, int, int]], at_least: int) -> None:
    """Every fish sent odom (k) before any fish sent odom (k + 1) (a resent tick 0 counts at its
    last sending)."""
    first: dict[int, dict[str, int]] = {}
    last: dict[int, dict[str, int]] = {}
    for ns, k, src in seen:
        first.setdefault(k, {})[ns] = min(first.get(k, {}).get(ns, src), src)
        last.setdefault(k, {})[ns] = max(last.get(k, {}).get(ns, src), src)
    both = sorted(k for k in first if len(first[k]) == len(FISH))
    assert len(both) > at_least, both[-3:]
    for k in both:
        if k + 1 in first and len(first[k + 1]) == len(FISH):
            assert max(last[k].values()) < min(first[k + 1].values()), (k, last[k],
                                                                        first[k + 1])


def child_pid(pattern: str) -> int | None:
    found = subprocess.run(['pgrep', '-f', pattern], capture_output=True, text=True,
                           check=False).stdout.split()
    return int(found[0]) if found else None


def test_every_fish_runs_tick_k_before_any_runs_k_plus_1_and_a_stall_is_named(
        tmp_path: Path) -> None:
    doc = {**TWO_FISH, 'duration_s': 300.0, 'vehicles': [
        {**vehicle, 'waypoints': [{'north_m': 80.0, 'east_m': 5.0 * i}]}
        for i, vehicle in enumerate(TWO_FISH['vehicles'])]}
    out = tmp_path / 'run'
    seen: list[tuple[str, int, int]] = []
    from foxglove_client import FoxgloveClient, free_port

    port = free_port()
    with ros_node('order_probe', '/') as (node, executor):
        watch_odom(node, seen)
        # with the live view: one bridge shows every fish
        mission = subprocess.Popen(
            [str(ROBOSALMON), 'mission', str(write(tmp_path / 'w.yaml', doc)), '--out',
             str(out), '--foxglove', '--foxglove-port', str(port)], env=ros_env(tmp_path),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert spin_until(executor, lambda: len(seen) > 600, 180.0), seen[-5:]
            with FoxgloveClient(f'ws://127.0.0.1:{port}', connect_timeout_s=60) as client:
                want = {f'{ns}/{leaf}' for ns in FISH for leaf in ('odom', 'scene',
                                                                  'transforms')}
                client.until(lambda: want <= set(client.channels), 60, 'every fish')
            executor.spin_once(timeout_sec=0.1)
            driver = child_pid('tail_servo_driver.*__ns:=/fleet/fish2')
            assert driver is not None
            os.kill(driver, signal.SIGKILL)
            _, stderr = mission.communicate(timeout=120)
        finally:
            if mission.poll() is None:
                mission.kill()
                mission.wait()
    assert_lock_step(seen, 200)
    assert mission.returncode == 1, stderr
    assert 'FAILED' in stderr and '/fleet/fish2' in stderr, stderr
    assert 'no sim/ready from /fleet/fish2' in stderr or (
        'fleet_fish2/tail_servo_driver exited' in stderr), stderr
    assert 'Traceback' not in stderr
    # only fish2's monitor speaks of fish2's node
    assert not [line for line in stderr.splitlines()
                if 'fish1.robosalmon_mission' in line and 'exited' in line], stderr
    # fish2 failed; fish1 was stopped for it (it neither failed nor ran out of time)
    fish1 = json.loads((out / 'fish1' / 'summary.json').read_text())
    fish2 = json.loads((out / 'fleet_fish2' / 'summary.json').read_text())
    assert (fish2['end_reason'], fish2['provenance']['stopped_by']) == ('failed', None)
    assert '/fleet/fish2' in fish2['provenance']['failure']
    assert (fish1['end_reason'], fish1['provenance']['failure'],
            fish1['provenance']['stopped_by']) == ('stopped', None, ['/fleet/fish2'])
    world = json.loads((out / 'world.json').read_text())
    assert [v['end_reason'] for v in world['vehicles']] == ['stopped', 'failed']


def statuses(node: object, executor: object, names: set[str], timeout_s: float
             ) -> dict[str, str]:
    """The latest message of each status in ``names`` on /diagnostics."""
    got: dict[str, str] = {}

    def take(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name in names:
                got[status.name] = status.message

    node.create_subscription(DiagnosticArray, '/diagnostics', take,  # type: ignore[attr-defined]
                             topics.DIAGNOSTICS.qos)
    spin_until(executor, lambda: len(got) == len(names), timeout_s)  # type: ignore[arg-type]
    return got


def test_hand_started_plants_of_their_own_time_never_run_two_clocks(tmp_path: Path) -> None:
    for ns in ('fish1', 'fish2'):
        (tmp_path / ns).mkdir()
    procs = {ns: start_node('plant_simulator', ns, tmp_path / ns.strip('/'), '-p',
                            'start:=auto') for ns in ('/fish1', '/fish2')}
    try:
        with ros_node('clock_probe', '/') as (node, executor):
            names = {'/fish1/plant_simulator', '/fish2/plant_simulator'}
            deadline = time.monotonic() + 60
            got: dict[str, str] = {}
            while time.monotonic() < deadline:
                got = statuses(node, executor, names, 5.0)
                # (the graph names a new publisher's node a moment after it shows the endpoint)
                if len(got) == 2 and all(f'/clock is published by {other} too' in got[name]
                                         for name, other in zip(sorted(names),
                                                                sorted(names)[::-1],
                                                                strict=True)):
                    break
            assert '/clock is published by /fish2/plant_simulator too' in got[
                '/fish1/plant_simulator'], got
            assert '/clock is published by /fish1/plant_simulator too' in got[
                '/fish2/plant_simulator'], got
            assert 'time_master world' in got['/fish1/plant_simulator']
            # neither started: no odom of tick 0 went out
            assert node.count_publishers('/clock') == 2
    finally:
        codes = stop(procs)
    assert set(codes.values()) == {0}, codes


@pytest.mark.parametrize('namespaces', [['fish1', 'fish2']])
def test_hand_started_fish_share_one_world_clock(tmp_path: Path, namespaces: list[str]) -> None:
    procs: dict[str, NodeProcess] = {}
    for ns in namespaces:
        folder = tmp_path / ns
        folder.mkdir()
        for name in ('plant_simulator', 'current_disturbance', 'los_guidance',
                     'heading_controller', 'tail_servo_driver'):
            extra = ('-p', 'time_master:=world') if name == 'plant_simulator' else ()
            procs[f'{ns}/{name}'] = start_node(name, f'/{ns}', folder, *extra)
    vehicles = '[' + ','.join(f'/{ns}' for ns in namespaces) + ']'
    procs['world_clock'] = start_node('world_clock', '/', tmp_path, '-p',
                                      f'vehicles:={vehicles}')
    ticks: dict[str, int] = {}
    tick = tick_ns(50.0)
    try:
        with ros_node('world_probe', '/') as (node, executor):
            for ns in namespaces:
                node.create_subscription(
                    topics.ODOM.msg_type, f'/{ns}/odom',
                    lambda data, ns=ns: ticks.__setitem__(
                        ns, round(wire.stamp_of(data) / tick)),
                    topics.ODOM.qos, raw=True)
            for ns in namespaces:  # as a user starts each fish
                done = subprocess.run([str(ROBOSALMON), 'start', '--namespace', ns,
                                       '--timeout', '60'], env=ros_env(tmp_path),
                                      capture_output=True, text=True, timeout=120,
                                      check=False)
                assert done.returncode == 0, done.stdout + done.stderr
            assert spin_until(executor, lambda: len(ticks) == 2 and min(ticks.values()) > 100,
                              120.0), ticks
            assert abs(ticks['fish1'] - ticks['fish2']) <= 2
            clocks = node.get_publishers_info_by_topic('/clock')
            assert [(i.node_namespace, i.node_name) for i in clocks] == [('/', 'world_clock')]
    finally:
        codes = stop(procs)
    assert set(codes.values()) == {0}, codes


def test_a_stray_grant_never_lets_a_fish_run_ahead(tmp_path: Path) -> None:
    """Somebody else's Clock on /world/tick (one far in the future, one before the run): the
    plants take no grant but the world clock's, the fish stay in lock-step, and the second
    granter is an ERROR that ends the mission, naming it."""
    from rosgraph_msgs.msg import Clock

    from robosalmon_ros.runtime.ticks import ns_stamp

    doc = {**TWO_FISH, 'duration_s': 300.0, 'vehicles': [
        {**vehicle, 'waypoints': [{'north_m': 80.0, 'east_m': 5.0 * i}]}
        for i, vehicle in enumerate(TWO_FISH['vehicles'])]}
    seen: list[tuple[str, int, int]] = []
    tick = tick_ns(50.0)
    with ros_node('stray_granter', '/') as (node, executor):
        watch_odom(node, seen)
        mission = subprocess.Popen(
            [str(ROBOSALMON), 'mission', str(write(tmp_path / 'w.yaml', doc)), '--out',
             str(tmp_path / 'run')], env=ros_env(tmp_path), stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        try:
            assert spin_until(executor, lambda: len(seen) > 200, 180.0), seen[-5:]
            stray = node.create_publisher(Clock, topics.WORLD_TICK.name, topics.WORLD_TICK.qos)
            for stamp_ns in (10**15, 10**15 + tick, 0, 10**15):
                stray.publish(Clock(clock=ns_stamp(stamp_ns)))
            spin_until(executor, lambda: mission.poll() is not None, 60.0)
            _, stderr = mission.communicate(timeout=60)
        finally:
            if mission.poll() is None:
                mission.kill()
                mission.wait()
    assert_lock_step(seen, 100)
    assert max(k for _, k, _ in seen) < 10**6  # nobody ran to the stray tick
    assert mission.returncode == 1, stderr
    # the plants or the world clock say it first: both name the stray node
    assert ('nodes grant /world/tick' in stderr or '/world/tick is granted by' in stderr) \
        and '/stray_granter' in stderr, stderr


def test_a_plant_late_for_tick_0_is_a_warn_then_an_error_that_clears_when_it_comes(
        tmp_path: Path) -> None:
    """Before tick 0 the plants' start-ups differ: a plant not ready ``stall_timeout_s`` after
    the first is a WARN naming it, ``startup_timeout_s`` after it an ERROR, and tick 0 is granted
    (the status OK again) once it comes. The plants' sim/ready are this probe's."""
    from rosgraph_msgs.msg import Clock

    from robosalmon_ros.runtime.ticks import ns_stamp

    clock = start_node('world_clock', '/', tmp_path, '-p', 'vehicles:=[/a, /b]', '-p',
                       'stall_timeout_s:=0.5', '-p', 'startup_timeout_s:=4')
    seen: list[tuple[float, int, str]] = []  # (wall time, level, message) of each change
    grants: list[int] = []
    tick = tick_ns(50.0)
    try:
        with ros_node('late_plants', '/') as (node, executor):
            def take(msg: DiagnosticArray) -> None:
                for status in msg.status:
                    if status.name == '/world_clock' and (
                            not seen or seen[-1][1:] != (status.level[0], status.message)):
                        seen.append((time.monotonic(), status.level[0], status.message))

            node.create_subscription(DiagnosticArray, '/diagnostics', take,
                                     topics.DIAGNOSTICS.qos)
            node.create_subscription(Clock, topics.WORLD_TICK.name,
                                     lambda msg: grants.append(round(
                                         (msg.clock.sec * 10**9 + msg.clock.nanosec) / tick)),
                                     topics.WORLD_TICK.qos)
            ready = {ns: node.create_publisher(Clock, f'{ns}/{topics.TICK_READY.name}',
                                               topics.TICK_READY.qos) for ns in ('/a', '/b')}
            assert spin_until(executor, lambda: all(
                p.get_subscription_count() == 1 for p in ready.values()) and seen, 60.0), seen
            first_at = time.monotonic()
            ready['/a'].publish(Clock(clock=ns_stamp(0)))
            assert spin_until(executor, lambda: seen[-1][1] == 2, 60.0), seen
            warned = [s for s in seen if s[1] == 1]
            assert warned and 'waiting for /b to be ready for tick 0' in warned[0][2], seen
            error_at, _, error = seen[-1]
            assert 'stalled before tick 0: /b not ready' in error, seen
            # (the status reaches the probe up to a report late: 1 s, more when loaded)
            assert 4.0 <= error_at - first_at <= 4.0 + 6.0, seen
            assert warned[0][0] < error_at and grants == [], (seen, grants)
            ready['/b'].publish(Clock(clock=ns_stamp(0)))
            assert spin_until(executor, lambda: grants == [0] and seen[-1][1] == 0, 30.0), (
                seen, grants)
            assert seen[-1][2] == 'running 2 plants in lock-step', seen
            ready['/a'].publish(Clock(clock=ns_stamp(tick)))
            ready['/b'].publish(Clock(clock=ns_stamp(tick)))
            assert spin_until(executor, lambda: grants[-1:] == [1], 30.0), grants
    finally:
        codes = stop({'world_clock': clock})
    assert codes == {'world_clock': 0}, codes


@pytest.mark.parametrize('sig', [signal.SIGKILL, signal.SIGSTOP])
def test_a_dead_or_frozen_world_clock_is_named(tmp_path: Path, sig: signal.Signals) -> None:
    """SIGKILL to the world clock mid-run: the FAILED line names it at once (the run used to end
    37 s later on 'no complete tick'); SIGSTOP: named once it has sent no status for
    CLOCK_SILENT_S (a fish was blamed: '/fish1: no complete tick 287', the other 'stopped' by
    it). Each fish ends 'failed' (none ran out of time, none is at fault)."""
    doc = {**TWO_FISH, 'duration_s': 300.0, 'vehicles': [
        {**vehicle, 'waypoints': [{'north_m': 80.0, 'east_m': 5.0 * i}]}
        for i, vehicle in enumerate(TWO_FISH['vehicles'])]}
    out = tmp_path / 'run'
    stderr = tmp_path / 'stderr.txt'
    mission = subprocess.Popen(
        [str(ROBOSALMON), 'mission', str(write(tmp_path / 'w.yaml', doc)), '--out', str(out)],
        env=ros_env(tmp_path), stdout=subprocess.DEVNULL, stderr=stderr.open('w'), text=True)
    try:
        wait_for_progress(mission, stderr, 180.0, past_s=-1.0)  # it runs
        clock = child_pid(f'robosalmon_ros/world_clock --ros-args .*{out}')
        assert clock is not None
        os.kill(clock, sig)
        mission.wait(timeout=120)
    finally:
        if mission.poll() is None:
            mission.kill()
            mission.wait()
    text = stderr.read_text()
    assert mission.returncode == 1, text
    failed = failed_line(text)
    said = ('world_clock exited with code -9' if sig == signal.SIGKILL else
            'FAILED: /world_clock: no status for')
    assert said in failed, text
    assert 'no complete tick' not in failed, text
    world = json.loads((out / 'world.json').read_text())
    assert [v['end_reason'] for v in world['vehicles']] == ['failed', 'failed']
    assert [v['stopped_by'] for v in world['vehicles']] == [None, None]
    if sig == signal.SIGSTOP:  # continued after its SIGINT, it stopped as asked, not killed
        assert world['provenance']['node_exit_codes']['world_clock'] == 0, world['provenance']


def test_a_second_writer_of_a_plants_ready_holds_every_grant_and_is_named(
        tmp_path: Path) -> None:
    """A stray /b/sim/ready writer 500 ticks ahead: while it is there no tick is granted and
    the world clock's status is an ERROR naming both writers, the stray with its host and pid
    (from its own status); once it goes, what came meanwhile is forgotten and the plants'
    readiness, said again (as a waiting plant does every second), counts. (It let one fish
    finish its mission while the other stood 80 s behind, named only as an unknown node.)"""
    import socket

    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from robosalmon_ros.runtime.diagnostics import Diagnostics
    from robosalmon_ros.runtime.ticks import ns_stamp

    clock = start_node('world_clock', '/', tmp_path, '-p', 'vehicles:=[/a, /b]', forked=False)
    statuses: list[tuple[int, str]] = []
    grants: list[int] = []
    tick = tick_ns(50.0)
    try:
        with ros_node('plants', '/') as (node, executor):
            def take(msg: DiagnosticArray) -> None:
                statuses.extend((s.level[0], s.message) for s in msg.status
                                if s.name == '/world_clock')

            node.create_subscription(DiagnosticArray, '/diagnostics', take,
                                     topics.DIAGNOSTICS.qos)
            node.create_subscription(Clock, topics.WORLD_TICK.name, lambda msg: grants.append(
                round((msg.clock.sec * 10**9 + msg.clock.nanosec) / tick)),
                topics.WORLD_TICK.qos)
            ready = {ns: node.create_publisher(Clock, f'{ns}/{topics.TICK_READY.name}',
                                               topics.TICK_READY.qos) for ns in ('/a', '/b')}
            assert spin_until(executor, lambda: all(
                p.get_subscription_count() == 1 for p in ready.values()), 60.0)
            for k in (0, 1):
                for p in ready.values():
                    p.publish(Clock(clock=ns_stamp(k * tick)))
                assert spin_until(executor, lambda k=k: grants[-1:] == [k], 30.0), grants
            stray_node = Node('stray_plant', namespace='/b', context=node.context)
            Diagnostics(stray_node)  # its status says its host and pid, as this project's do
            executor.add_node(stray_node)
            stray = stray_node.create_publisher(Clock, topics.TICK_READY.name,
                                                topics.TICK_READY.qos)
            assert spin_until(executor, lambda: any(
                level == 2 and '/b/stray_plant (host' in text for level, text in statuses),
                30.0), statuses[-3:]
            error = next(text for level, text in statuses
                         if level == 2 and '/b/stray_plant (host' in text)
            assert '/b/sim/ready' in error and '/plants' in error, error
            assert f'host {socket.gethostname()}, pid {os.getpid()}' in error, error
            stray.publish(Clock(clock=ns_stamp(502 * tick)))
            for p in ready.values():
                p.publish(Clock(clock=ns_stamp(2 * tick)))
            spin_until(executor, lambda: False, 1.5)
            assert grants[-1] == 1, grants  # nothing granted while the stray is there
            stray_node.destroy_publisher(stray)
            assert spin_until(executor, lambda: statuses[-1][0] == 0, 30.0), statuses[-3:]
            assert grants[-1] == 1, grants  # /b's readiness of the stray's time is forgotten
            for p in ready.values():
                p.publish(Clock(clock=ns_stamp(2 * tick)))
            assert spin_until(executor, lambda: grants[-1:] == [2], 30.0), grants
            # the plants' own readiness, not the stray's 502
            ready['/a'].publish(Clock(clock=ns_stamp(3 * tick)))
            spin_until(executor, lambda: False, 1.0)
            assert grants[-1] == 2, grants
            executor.remove_node(stray_node)
            stray_node.destroy_node()
    finally:
        codes = stop({'world_clock': clock})
    assert codes == {'world_clock': 0}, codes

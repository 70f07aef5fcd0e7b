"""Faults a running graph meets (issue 14), on real node processes over DDS: a reader that never
takes its messages, a second plant in the namespace, publishers of the wrong type. No node exits;
the fault is named on /diagnostics; `robosalmon mission` ends with exit 1 and that reason, or
(a wrong type, which matches no reader) completes with an intact recording."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_helpers import BIN, REPO, ROBOSALMON, ros_env
from test_signals import start_mission, wait_for_progress

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

INTRUDER = """
import sys, time, rclpy
from geometry_msgs.msg import Point
from std_msgs.msg import String
from robosalmon_ros.interface.topics import STREAM_QOS
rclpy.init()
node = rclpy.create_node('intruder', namespace='/robosalmon')
point = node.create_publisher(Point, 'tail/state', STREAM_QOS)
text = node.create_publisher(String, 'odom', STREAM_QOS)
print('up', flush=True)
while rclpy.ok():
    point.publish(Point(x=1.0))
    text.publish(String(data='not odometry'))
    time.sleep(0.1)
"""


def mission_result(proc: subprocess.Popen[str], stderr: Path, timeout_s: float
                   ) -> tuple[int, str, str]:
    try:
        stdout, _ = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, stdout, stderr.read_text()


def test_a_reader_that_never_takes_its_messages_is_named_and_the_plant_lives(
        tmp_path: Path) -> None:
    """A suspended `topic echo` on odom: the plant's publish failed after its history filled
    and the plant exited 1, blamed on a silent input. Now the plant tries again, reports the
    topic and the reader after stall_timeout_s, and the mission exits 1 with that reason."""
    out = tmp_path / 'run'
    # long enough for the writer's history to fill (tens of seconds) before the end
    proc, stderr = start_mission(tmp_path, out, 'duration_s: 600.0\n'
                                 'waypoints: [{north_m: 900.0, east_m: 0.0}]\n')
    echo = None
    try:
        wait_for_progress(proc, stderr, 120.0, past_s=-1.0)  # it runs
        # a reader that does not take is a live process (a stuck callback): its DDS threads
        # still announce it. A stopped one announces nothing, and after the lease (20 s) the
        # graph forgets it and the writer goes on, before the history filled and the stall
        # was reported on a slow run: give the stopped echo a lease that outlasts the test
        profile = tmp_path / 'long_lease.xml'
        profile.write_text((REPO / 'config' / 'fastdds.xml').read_text().replace(
            '<leaseAnnouncement>', '<leaseDuration><sec>600</sec></leaseDuration>\n'
            '            <leaseAnnouncement>'))
        echo_env = {**ros_env(tmp_path), 'FASTDDS_DEFAULT_PROFILES_FILE': str(profile)}
        echo = subprocess.Popen(
            [str(ROBOSALMON), 'topic', 'echo', '/robosalmon/odom', '--wait', '60',
             '--domain-id', os.environ['ROS_DOMAIN_ID']], env=echo_env,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        assert echo.stdout is not None
        assert echo.stdout.readline(), 'the echo read nothing'  # it is matched and reading
        time.sleep(2.0)  # and the graph knows its node's name (ros_discovery_info)
        echo.send_signal(signal.SIGSTOP)
        code, _, err = mission_result(proc, stderr, 180.0)
    finally:
        if echo is not None:
            echo.kill()
            echo.wait()
    assert code == 1, err
    assert 'cannot publish /robosalmon/odom for' in err
    assert 'a reader is not taking its messages' in err
    assert '/robosalmon_echo (not of the graph)' in err, err
    plant_log = (out / 'plant_simulator.log').read_text()
    assert 'Traceback' not in plant_log
    summary = (out / 'summary.json').read_text()
    assert '"node_exit_codes"' in summary and '"plant_simulator": 0' in summary


def test_a_second_plant_in_the_namespace_is_an_error_naming_both(tmp_path: Path) -> None:
    """A second plant went unnoticed: it is a WARN at once and, once it has lasted
    SECOND_PUBLISHER_ERROR_S (longer than a killed node's endpoints linger), an ERROR naming
    both, which ends the mission with exit 1."""
    out = tmp_path / 'run'
    # long enough for the ERROR (25 s of wall time after the second plant is up, which on a
    # loaded machine takes 15 s to start; the composed graph swims 20x real time); the graph
    # composed in one process (the plants' endpoints are the same), which spins a core less
    # while it waits
    proc, stderr = start_mission(tmp_path, out, 'duration_s: 3600.0\n'
                                 'waypoints: [{north_m: 2700.0, east_m: 0.0}]\n',
                                 '--single-process', '--no-plot')
    log = (tmp_path / 'plant2.log').open('wb')
    second = None
    try:
        wait_for_progress(proc, stderr, 120.0, past_s=-1.0)  # it runs
        second = subprocess.Popen(
            [str(BIN / 'plant_simulator'), '--ros-args', '-r', '__ns:=/robosalmon', '-r',
             '__node:=plant2'], env=ros_env(tmp_path), stdout=log, stderr=subprocess.STDOUT)
        code, _, err = mission_result(proc, stderr, 180.0)
        assert second.poll() is None  # nodes never exit on input
    finally:
        if second is not None:
            second.send_signal(signal.SIGINT)
            second_code = second.wait(timeout=30.0)
    assert code == 1, err
    # each named with where it runs (from its status): two vehicles started on two hosts in
    # one namespace said the same node name twice
    here = socket.gethostname()
    assert (f'has 2 publishers (/robosalmon/plant2 (host {here}, pid {second.pid}), '
            f'/robosalmon/plant_simulator (host {here}, pid {proc.pid}))') in err, err
    assert 'a lock-step stream takes one' in err
    assert second_code == 0


def test_publishers_of_the_wrong_type_corrupt_no_recording(tmp_path: Path) -> None:
    """A Point on tail/state and a String on odom, up before the graph: the recorder stored
    tail/state as Point (TailState lost) and rosbags refused the bag ('hash mismatch'). The
    graph's types are the registry's now; each node that meets them WARNs naming the node."""
    from rosbags.highlevel import AnyReader

    intruder = subprocess.Popen([sys.executable, '-c', INTRUDER], env=ros_env(tmp_path),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert intruder.stdout is not None and intruder.stdout.readline() == 'up\n'
        time.sleep(1.0)  # discovered before the recorder starts
        scenario = tmp_path / 'short.yaml'
        scenario.write_text('duration_s: 20.0\n'
                            'waypoints: [{north_m: 60.0, east_m: 0.0}]\n')
        done = subprocess.run(
            [str(ROBOSALMON), 'mission', str(scenario), '--out', str(tmp_path / 'run'),
             '--domain-id', os.environ['ROS_DOMAIN_ID']], env=ros_env(tmp_path),
            capture_output=True, text=True, timeout=300, check=False)
        assert intruder.poll() is None
    finally:
        intruder.kill()
        intruder.wait()
    # the mission times out before its far waypoint (exit 1), but nothing failed
    assert 'FAILED' not in done.stderr, done.stderr
    assert 'timed out before the last waypoint' in done.stderr
    with AnyReader([tmp_path / 'run' / 'bag']) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types['/robosalmon/tail/state'] == 'robosalmon_msgs/msg/TailState'
        assert types['/robosalmon/odom'] == 'nav_msgs/msg/Odometry'
        counts = {t: 0 for t in types}
        warned = False
        for connection, _, raw in reader.messages():
            counts[connection.topic] += 1
            if connection.topic == '/diagnostics':
                for status in reader.deserialize(raw, connection.msgtype).status:
                    warned |= ('has a publisher of geometry_msgs/msg/Point (/robosalmon/intruder)'
                               in status.message)
    assert counts['/robosalmon/tail/state'] >= 1000  # 50 Hz for 20 s: every tick recorded
    assert counts['/robosalmon/tail/state'] >= counts['/robosalmon/odom'] - 2
    assert warned


def test_a_burst_of_goals_is_answered_every_one_and_its_excess_rejected(tmp_path: Path) -> None:
    """50 follow_waypoints goals at once: 39 were never answered (the action's request queue
    held 10). Every goal is answered now: at most GOALS_QUEUED_MAX accepted (each preempts the
    one before, whose result says so), the rest rejected."""
    from builtin_interfaces.msg import Time
    from graph_helpers import ros_node
    from rclpy.action import ActionClient

    from robosalmon_msgs.action import FollowWaypoints
    from robosalmon_ros.core.guidance import Waypoint
    from robosalmon_ros.interface import messages as m
    from robosalmon_ros.interface.topics import GOALS_QUEUED_MAX, REQUEST_QOS

    log = (tmp_path / 'guidance.log').open('wb')
    guidance = subprocess.Popen([str(BIN / 'los_guidance'), '--ros-args', '-r',
                                 '__ns:=/robosalmon'], env=ros_env(tmp_path), stdout=log,
                                stderr=subprocess.STDOUT)
    try:
        with ros_node('burst', '/robosalmon') as (node, executor):
            # the client's own request writers keep 10 by default and would drop the rest of
            # a burst before it left this process: a burst needs the deeper queue on both ends
            client = ActionClient(node, FollowWaypoints, 'follow_waypoints',
                                  goal_service_qos_profile=REQUEST_QOS,
                                  result_service_qos_profile=REQUEST_QOS,
                                  cancel_service_qos_profile=REQUEST_QOS)
            assert client.wait_for_server(timeout_sec=60.0)
            goals = []
            for i in range(50):
                goal = FollowWaypoints.Goal()
                goal.path = m.path_from_waypoints(
                    (Waypoint(10.0 + i, 0.0), Waypoint(20.0 + i, 5.0)), Time())
                goals.append(client.send_goal_async(goal))
            deadline = time.monotonic() + 30.0
            while not all(g.done() for g in goals) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
            # (once, in a clean-clone run on a loaded host, one goal went unanswered: the
            # node's log says whether it ever saw it)
            assert all(g.done() for g in goals), (
                f'{sum(not g.done() for g in goals)} unanswered: goals '
                f'{[i for i, g in enumerate(goals) if not g.done()]}; los_guidance log:\n'
                + (tmp_path / 'guidance.log').read_text(errors='replace')[-6000:])
            accepted = [g.result() for g in goals if g.result().accepted]
            # a queue of GOALS_QUEUED_MAX frees as the preempted goals finish
            assert GOALS_QUEUED_MAX <= len(accepted) < 50
            results = [handle.get_result_async() for handle in accepted]
            deadline = time.monotonic() + 30.0
            while sum(r.done() for r in results) < len(results) - 1 and (
                    time.monotonic() < deadline):
                executor.spin_once(timeout_sec=0.1)
            finished = [r.result().result.message for r in results if r.done()]
            # the one goal still running has no result yet; every other was preempted
            assert finished == ['preempted by a new goal'] * (len(results) - 1), finished
        assert guidance.poll() is None
    finally:
        guidance.send_signal(signal.SIGINT)
        assert guidance.wait(timeout=30.0) == 0
    assert b'rejected a follow_waypoints goal' in (tmp_path / 'guidance.log').read_bytes()

"""The graph split between the vehicle and the shore over DDS (issue 18): two network namespaces
joined by a veth pair stand for the two computers. The vehicle side (`robosalmon vehicle`, on
the board emulator) runs in one, the shore side (`robosalmon mission --hil --remote-vehicle`) in
the other, on the UDP-only profile (config/fastdds_network.xml; shared memory would cross the
namespaces past the link). The HIL mission completes across the link, the shore's bag holds the
vehicle's topics, and a 2 s cut of the link is survived: the vehicle's controller commands
offset 0, the tail's centre line goes to neutral, and an ERROR is on the vehicle's
/diagnostics until the link is back."""

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_helpers import REPO, ROBOSALMON, ros_env
from netns_helpers import netns_available, two_hosts

REASON = netns_available()
pytestmark = [pytest.mark.graph, pytest.mark.skipif(
    REASON is not None, reason=f'no network namespaces: {REASON}')]

PYTHON = REPO / '.venv' / 'bin' / 'python'
# on the vehicle: what its controller commands and its driver sends, the shore's odom as it
# arrives, and the vehicle's nodes' statuses
PROBE = """
import json, sys, time
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.messages import servo_from_joint_state

rclpy.init()
node = Node('vehicle_probe', namespace='/robosalmon')
out = open(sys.argv[1], 'w', buffering=1)

def line(**fields):
    out.write(json.dumps({'t': time.monotonic(), **fields}) + '\\n')

node.create_subscription(topics.TAIL_COMMAND.msg_type, topics.TAIL_COMMAND.name,
                         lambda d: line(offset=wire.decode_tail_command(d).values[2]),
                         topics.TAIL_COMMAND.qos, raw=True)
node.create_subscription(topics.SERVO_SETPOINT.msg_type, topics.SERVO_SETPOINT.name,
                         lambda d: line(setpoint=servo_from_joint_state(
                             wire.decode_joint_state(d))[0]),
                         topics.SERVO_SETPOINT.qos, raw=True)

node.create_subscription(topics.ODOM.msg_type, topics.ODOM.name, lambda d: line(odom=1),
                         topics.ODOM.qos, raw=True)

def diagnostics(msg):
    for status in msg.status:
        if status.name.startswith('/robosalmon/'):
            line(status=status.name, level=int(status.level[0]), message=status.message)

node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics, topics.DIAGNOSTICS.qos)
print('probe up', flush=True)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""
# the fish starts 90 deg off its leg: it is turning hard (a large offset) when the link is cut
MISSION = {'duration_s': 120.0, 'initial': {'yaw_deg': 90.0},
           'guidance': {'acceptance_radius_m': 1.0},
           'waypoints': [{'north_m': 3.0, 'east_m': 0.0}]}
CUT_AFTER_S = 2.5  # wall seconds after the mission's start
CUT_S = 2.0


def records(path: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_a_hil_mission_across_two_hosts_survives_a_cut_link(tmp_path: Path) -> None:
    mission = tmp_path / 'mission.yaml'
    mission.write_text(yaml.safe_dump(MISSION))
    (tmp_path / 'probe.py').write_text(PROBE)
    links = tmp_path / 'board'
    links.mkdir()
    env = ros_env(tmp_path)
    network = ['--discovery', 'subnet']
    procs: dict[str, subprocess.Popen[str]] = {}
    with two_hosts('rsh') as hosts:
        vehicle = hosts.exec_prefix('vehicle')
        try:
            procs['board'] = subprocess.Popen(
                [*vehicle, str(ROBOSALMON), 'fake-board', '--link-dir', str(links)], env=env,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            deadline = time.monotonic() + 30
            while not (links / 'pic').exists() and time.monotonic() < deadline:
                time.sleep(0.1)
            procs['vehicle'] = subprocess.Popen(
                [*vehicle, str(ROBOSALMON), 'vehicle', '--pololu-port', str(links / 'pololu'),
                 '--pic-port', str(links / 'pic'), '--out', str(tmp_path / 'vehicle'),
                 *network], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True)
            procs['probe'] = subprocess.Popen(
                [*vehicle, str(PYTHON), str(tmp_path / 'probe.py'), str(tmp_path / 'seen')],
                env=hosts.env('vehicle', env), stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, text=True)
            before = hosts.packets('shore')
            shore = subprocess.Popen(
                [*hosts.exec_prefix('shore'), str(ROBOSALMON), 'mission', str(mission),
                 '--hil', '--remote-vehicle', '--out', str(tmp_path / 'shore'), *network],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            procs['shore'] = shore
            # the mission has started once the vehicle's controller steers on the shore's odom
            deadline = time.monotonic() + 120
            started = None
            while started is None and time.monotonic() < deadline and shore.poll() is None:
                time.sleep(0.2)
                seen = records(tmp_path / 'seen') if (tmp_path / 'seen').exists() else []
                turning = [r for r in seen if 'offset' in r and abs(float(r['offset'])) > 0.05]
                if turning:
                    started = float(turning[0]['t'])
            assert started is not None, shore.stderr.read() if shore.poll() is not None else ''
            time.sleep(max(0.0, started + CUT_AFTER_S - time.monotonic()))
            cut_at, restored_at = hosts.cut(CUT_S)  # (the span it was surely down)
            out, err = shore.communicate(timeout=240)
            after = hosts.packets('shore')
        finally:
            for name in ('probe', 'vehicle', 'board', 'shore'):
                proc = procs.get(name)
                if proc is not None and proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(timeout=30)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
    assert shore.returncode == 0, out + err
    # every DDS packet crossed the link: the counters rose by thousands
    assert after[0] - before[0] > 2000 and after[1] - before[1] > 2000, (before, after)
    summary = json.loads((tmp_path / 'shore' / 'summary.json').read_text())
    assert summary['mission_completed'] is True
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / 'shore' / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    for topic in ('tail/command', 'tail/servo_setpoint', 'tail/servo_measured'):
        assert counts.get(f'/robosalmon/{topic}', 0) > 100, counts
    seen = records(tmp_path / 'seen')
    offsets = [(float(r['t']), float(r['offset'])) for r in seen if 'offset' in r]
    turning = [abs(o) for t, o in offsets if cut_at - 1.0 < t < cut_at]
    assert turning and max(turning) > 0.05, 'the fish was not turning when the link was cut'
    # input_timeout_s (0.5 s) after the last odom, offset 0 until the link is back
    cut_offsets = [o for t, o in offsets if cut_at + 0.8 < t < restored_at - 0.1]
    assert cut_offsets and all(o == 0.0 for o in cut_offsets), cut_offsets[:10]
    # and no beat: the driver's setpoints at neutral within 1 s of the cut, until it is back
    setpoints = np.array([float(r['setpoint']) for r in seen if 'setpoint' in r
                          and cut_at + 1.0 < float(r['t']) < restored_at - 0.1])
    before_cut = np.array([float(r['setpoint']) for r in seen if 'setpoint' in r
                           and cut_at - 1.0 < float(r['t']) < cut_at])
    assert setpoints.size > 20 and float(np.max(np.abs(setpoints))) < 1e-3, setpoints[:10]
    assert float(np.ptp(before_cut)) > 0.1  # (it was beating)
    errors = [r for r in seen if r.get('status') == '/robosalmon/heading_controller'
              and r.get('level') == 2 and cut_at < float(r['t']) < restored_at + 1.0]
    assert errors and 'no odom for 0.5 s' in str(errors[0]['message']), errors
    # it clears once odom is back, and stays clear (until the shore's plant has stopped: up to
    # seconds before the shore's command has written its run and exited). The first odom after
    # the link is back takes what DDS takes to send again: 2.5 s on a loaded machine
    last_odom = max(float(r['t']) for r in seen if 'odom' in r)
    back = [r for r in seen if r.get('status') == '/robosalmon/heading_controller'
            and restored_at < float(r['t']) < last_odom]
    cleared = next((i for i, r in enumerate(back) if int(r['level']) < 2), None)
    assert cleared is not None, back[:3]
    assert all(int(r['level']) < 2 for r in back[cleared:]), back[cleared:cleared + 3]
    first_odom_back = min(float(r['t']) for r in seen if 'odom' in r and
                          float(r['t']) > restored_at)
    assert float(back[cleared]['t']) - first_odom_back < 1.5, (back[cleared], first_odom_back)


def test_static_peers_find_each_other_across_the_link(tmp_path: Path) -> None:
    """--peers (ROS_STATIC_PEERS, unicast discovery), as where multicast does not pass: a
    recorder on the vehicle is seen from the shore, and two processes on one host still find
    each other."""
    env = ros_env(tmp_path)
    with two_hosts('rsp') as hosts:
        vehicle, shore = hosts.exec_prefix('vehicle'), hosts.exec_prefix('shore')
        to_shore = ['--peers', hosts.address('shore')]
        to_vehicle = ['--peers', hosts.address('vehicle')]
        recorder = subprocess.Popen(
            [*vehicle, str(ROBOSALMON), 'record', '--out', str(tmp_path / 'bag'), *to_shore],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            before = hosts.packets('shore')
            # (the recorder's status on /diagnostics, once a second)
            seen = subprocess.run(
                [*shore, str(ROBOSALMON), 'topic', 'echo', '/diagnostics', '--once',
                 '--timeout', '30', '--wait', '20', *to_vehicle], env=env,
                capture_output=True, text=True, timeout=90, check=False)
            assert seen.returncode == 0, seen.stdout + seen.stderr
            assert 'mcap_recorder' in seen.stdout
            local = subprocess.run(
                [*vehicle, str(ROBOSALMON), 'topic', 'echo', '/diagnostics', '--once',
                 '--timeout', '30', '--wait', '20', *to_shore], env=env,
                capture_output=True, text=True, timeout=90, check=False)
            assert local.returncode == 0, local.stdout + local.stderr
            after = hosts.packets('shore')
            assert after[1] - before[1] > 20, (before, after)
        finally:
            recorder.send_signal(signal.SIGINT)
            assert recorder.wait(timeout=30) == 0, recorder.stderr.read()

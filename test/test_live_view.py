"""The live view (issue 17): a real WebSocket client speaking Foxglove's protocol to the bridge
of a running `robosalmon mission --foxglove`; the robot description; the shipped layout;
`mission --realtime`."""

import itertools
import json
import math
import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from foxglove_client import FoxgloveClient, free_port
from graph_helpers import REPO, ros_env
from rclpy.serialization import serialize_message

from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.servo import ServoParams
from robosalmon_ros.core.tail import tail_geometry, tail_pose
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.robot import joint_limits, joint_names, urdf_text
from robosalmon_ros.live.layout import layout_topics

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
NS = '/robosalmon'
# a mission that keeps the fish busy while the tests look (the far waypoints take hours)
LONG_MISSION = {
    'duration_s': 36000.0,
    'waypoints': [{'north_m': 2000.0, 'east_m': 0.0}, {'north_m': 2000.0, 'east_m': 2000.0}],
}


def name(topic: Any) -> str:
    return topics.qualified(NS, topic.name)


@pytest.fixture(scope='module')
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """`robosalmon mission --foxglove` on a long mission, and a connected client."""
    tmp = tmp_path_factory.mktemp('live')
    scenario = tmp / 'long.yaml'
    scenario.write_text(yaml.safe_dump(LONG_MISSION))
    port = free_port()
    log = (tmp / 'mission.log').open('wb')
    proc = subprocess.Popen(
        [str(ROBOSALMON), 'mission', str(scenario), '--foxglove', '--foxglove-port', str(port),
         '--domain-id', os.environ['ROS_DOMAIN_ID'], '--out', str(tmp / 'run'),
         # composed: the view's subject is the bridge (its own process either way), and the
         # long mission spins one core, not two, while the module's tests run
         '--single-process', '--no-plot'],
        env=ros_env(tmp), stdout=log, stderr=subprocess.STDOUT)
    client = FoxgloveClient(f'ws://127.0.0.1:{port}', connect_timeout_s=60)
    try:
        client.until(lambda: {name(topics.ODOM), name(topics.GUIDANCE_STATUS)}
                     <= set(client.channels), 60, 'the graph topics as channels')
        yield {'client': client, 'port': port, 'proc': proc, 'tmp': tmp}
    finally:
        client.close()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def test_the_client_sees_every_channel_with_its_schema(live: dict[str, Any]) -> None:
    client = live['client']
    assert client.info['capabilities'] and 'clientPublish' in client.info['capabilities']
    assert {'cdr'} == set(client.info['supportedEncodings'])
    expected = {name(t) for t in (topics.ODOM, topics.GUIDANCE_STATUS, topics.TAIL_STATE,
                                  topics.TAIL_COMMAND, topics.HEADING_REFERENCE,
                                  topics.JOINT_STATES, topics.MARKERS,
                                  topics.ROBOT_DESCRIPTION, topics.WAYPOINTS)}
    expected |= {topics.DIAGNOSTICS.name, name(topics.TRANSFORMS), name(topics.SCENE)}
    # topics are picked up as discovery finds them (every discovery_period_s)
    client.until(lambda: expected <= set(client.channels), 30, f'the channels {expected}')
    for topic in expected - {name(topics.TRANSFORMS), name(topics.SCENE)}:
        ch = client.channels[topic]
        assert ch['encoding'] == 'cdr' and ch['schemaEncoding'] == 'ros2msg', ch
    assert client.channels[name(topics.ODOM)]['schemaName'] == 'nav_msgs/msg/Odometry'
    assert client.channels[name(topics.TRANSFORMS)]['schemaName'] == 'foxglove.FrameTransforms'
    assert client.channels[name(topics.SCENE)]['schemaName'] == 'foxglove.SceneUpdate'
    assert name(topics.SIM_START) in client.services
    # nothing of the graph's internals: no hidden topics, no /parameter_events
    assert not any('/_' in t or t.endswith('parameter_events') for t in client.channels)


def test_odom_and_guidance_status_decode_from_the_advertised_schemas(live: dict[str, Any]
                                                                     ) -> None:
    client = live['client']
    odom, status = name(topics.ODOM), name(topics.GUIDANCE_STATUS)
    client.subscribe(odom, status)
    client.until(lambda: len(client.received(odom)) > 3 and client.received(status), 30,
                 'odom and guidance/status')
    msg = client.decode(odom, client.received(odom)[-1][1])
    assert msg.header.frame_id == 'map' and msg.child_frame_id == 'base_link'
    q = msg.pose.pose.orientation
    assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-6
    assert msg.twist.twist.linear.x > 0.0  # swimming
    got = client.decode(status, client.received(status)[-1][1])
    assert got.law == 'pursuit' and got.waypoint_count in (1, 2)
    # the sim stamps go forward; the lock-step graph runs faster than real time, and a
    # channel sends at most max_rate_hz (30) a second of wall time, the latest message
    stamps = [client.decode(odom, d).header.stamp for _, d in client.received(odom)]
    ns = [s.sec * 10**9 + s.nanosec for s in stamps]
    assert ns == sorted(ns)
    count0 = len(client.received(odom))
    client.pump(2.0)
    assert len(client.received(odom)) - count0 <= 2.0 * 30 * 1.1 + 2


def test_the_transform_and_scene_channels_draw_the_fish(live: dict[str, Any]) -> None:
    client = live['client']
    tf, sc = name(topics.TRANSFORMS), name(topics.SCENE)
    client.subscribe(tf, sc)
    def mission_drawn() -> bool:  # (the latched path may come after the first scene)
        return bool(client.received(tf) and client.received(sc)) and any(
            e.id == 'robosalmon/waypoints' and e.spheres for e in client.decode_protobuf(
                sc, client.received(sc)[-1][1]).entities)
    client.until(mission_drawn, 30, 'transforms, and a scene with the mission')
    msg = client.decode_protobuf(tf, client.received(tf)[-1][1])
    pairs = [(t.parent_frame_id, t.child_frame_id) for t in msg.transforms]
    chain = ['map', 'robosalmon/base_link', *(f'robosalmon/tail_link_{i}' for i in range(1, 11)),
             'robosalmon/fin']
    assert pairs == list(itertools.pairwise(chain))
    scene = client.decode_protobuf(sc, client.received(sc)[-1][1])
    ids = {e.id for e in scene.entities}
    assert {'robosalmon/hull', 'robosalmon/fin', 'robosalmon/tail_link_10',
            'robosalmon/waypoints', 'robosalmon/track'} <= ids
    hull = next(e for e in scene.entities if e.id == 'robosalmon/hull')
    size = hull.spheres[0].size
    assert (size.x, size.y) == pytest.approx((0.85, 2 * VehicleParams().semi_axis_b_m))
    waypoints = next(e for e in scene.entities if e.id == 'robosalmon/waypoints')
    assert len(waypoints.spheres) == len(waypoints.lines) >= 1  # each with its circle


def test_tail_joint_states_carry_the_urdf_joint_names(live: dict[str, Any]) -> None:
    client = live['client']
    joints = name(topics.JOINT_STATES)
    client.subscribe(joints)
    client.until(lambda: client.received(joints), 30, 'tail/joint_states')
    msg = client.decode(joints, client.received(joints)[-1][1])
    assert tuple(msg.name) == joint_names(VehicleParams())
    limits = joint_limits(VehicleParams(), ServoParams())
    assert all(abs(a) <= lim.angle_rad + 1e-9 for a, lim in zip(msg.position, limits,
                                                                 strict=True))


def _path(points: list[tuple[float, float]]) -> bytes:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    msg = PathMsg()
    msg.header.frame_id = 'map'
    for x, y in points:
        pose = PoseStamped()
        pose.header.frame_id = 'map'
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return bytes(serialize_message(msg))


def test_a_path_published_by_the_client_becomes_the_mission(live: dict[str, Any]) -> None:
    client = live['client']
    status = name(topics.GUIDANCE_STATUS)
    if not client.received(status):
        client.subscribe(status)
    channel = client.advertise(name(topics.WAYPOINTS), 'nav_msgs/msg/Path')
    client.publish(channel, _path([(1500.0, 1500.0)]))  # (hours away, as the mission's)

    def following_it() -> bool:  # (QUEUED first: a path waits for the next tick)
        last = client.received(status)[-1:]
        got = client.decode(status, last[0][1]) if last else None
        return got is not None and got.waypoint_count == 1 and got.state == 1
    client.until(following_it, 30, 'guidance/status ACTIVE with waypoint_count 1')
    got = client.decode(status, client.received(status)[-1][1])
    assert got.active_index == 0 and got.distance_m > 1.0  # on the new path


def test_publishing_on_any_other_topic_or_garbage_is_refused(live: dict[str, Any]) -> None:
    client = live['client']
    before = len(client.statuses)
    setpoint = client.advertise(name(topics.SERVO_SETPOINT), 'sensor_msgs/msg/JointState')
    client.publish(setpoint, b'\x00\x01\x00\x00' + b'\x00' * 40)
    client.until(lambda: any('refused' in s['message'] and 'servo_setpoint' in s['message']
                             for s in client.statuses[before:]), 10, 'the refusal')
    wrong_type = client.advertise(name(topics.WAYPOINTS), 'std_msgs/msg/String')
    client.publish(wrong_type, b'\x00\x01\x00\x00\x03\x00\x00\x00ab\x00')
    client.until(lambda: any('must be nav_msgs/msg/Path' in s['message']
                             for s in client.statuses[before:]), 10, 'the type refusal')
    path = client.advertise(name(topics.WAYPOINTS), 'nav_msgs/msg/Path')
    client.publish(path, b'\x00\x01\x00\x00garbage')
    client.until(lambda: any('is no nav_msgs/msg/Path' in s['message']
                             for s in client.statuses[before:]), 10, 'the garbage refusal')
    # the graph never saw a second writer of the setpoint: the plant still runs
    odom = name(topics.ODOM)
    if not client.received(odom):
        client.subscribe(odom)
    n = len(client.received(odom))
    client.until(lambda: len(client.received(odom)) > n + 5, 20, 'odom going on')
    assert live['proc'].poll() is None


def test_a_path_guidance_would_refuse_is_refused_and_churn_costs_nothing(
        live: dict[str, Any]) -> None:
    """A NaN pose or a 10 001-pose path is refused at the bridge with guidance's reason; a
    client flipping its subscriptions a thousand times and sending a path 200 times costs
    the bridge one (un)subscription per channel and one path per pump: it keeps serving."""
    client = FoxgloveClient(f'ws://127.0.0.1:{live["port"]}')  # its own: the SDK may drop it
    client.until(lambda: name(topics.ODOM) in client.channels, 20, 'channels')
    before = len(client.statuses)
    bad = client.advertise(name(topics.WAYPOINTS), 'nav_msgs/msg/Path')
    client.publish(bad, _path([(1.0, 2.0), (math.nan, 0.0)]))
    client.until(lambda: any('not finite' in s['message'] for s in client.statuses[before:]),
                 10, 'the NaN refusal')
    huge = client.advertise(name(topics.WAYPOINTS), 'nav_msgs/msg/Path')
    client.publish(huge, _path([(float(i), 0.0) for i in range(10_001)]))
    client.until(lambda: any('more than a mission may have' in s['message']
                             for s in client.statuses[before:]), 20, 'the size refusal')
    channels = [c['id'] for c in client.channels.values()]
    path = client.advertise(name(topics.WAYPOINTS), 'nav_msgs/msg/Path')
    try:  # (the SDK drops a client whose requests outrun it: that is its right)
        for i in range(300):
            client.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': 10_000 + i * 100 + j, 'channelId': c} for j, c in enumerate(channels)]}))
            client.ws.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [
                10_000 + i * 100 + j for j in range(len(channels))]}))
        for _ in range(200):
            client.publish(path, _path([(150.0, 150.0)]))
    except Exception:  # the connection closed
        pass
    client.close()
    # the bridge answers at once after the churn: a fresh client gets odom
    with FoxgloveClient(f'ws://127.0.0.1:{live["port"]}') as fresh:
        odom = name(topics.ODOM)
        fresh.until(lambda: odom in fresh.channels, 20, 'channels')
        began = time.monotonic()
        sub = fresh.subscribe(odom)[odom]
        fresh.until(lambda: fresh.messages.get(sub), 20, 'odom after the churn')
        assert time.monotonic() - began < 10.0
    log = (live['tmp'] / 'run' / 'foxglove_bridge.log').read_text(errors='replace')
    assert log.count('a path of 1 poses sent') < 150  # not one per message sent


def test_a_flood_of_advertisements_is_bounded_and_said_once_a_second(
        live: dict[str, Any]) -> None:
    """200,000 refused advertisements made a 35 MB log of 182,001 lines and a 306 MiB bridge:
    a client's channels beyond CLIENT_CHANNELS_MAX are ignored (it is told once), and a
    refusal repeated within a second is counted into the next line."""
    from robosalmon_ros.live.bridge import CLIENT_CHANNELS_MAX

    log_path = live['tmp'] / 'run' / 'foxglove_bridge.log'
    lines_before = log_path.read_text(errors='replace').count('\n')
    client = FoxgloveClient(f'ws://127.0.0.1:{live["port"]}')
    try:
        client.until(lambda: name(topics.ODOM) in client.channels, 20, 'channels')
        for _ in range(2000):
            client.advertise(name(topics.SERVO_SETPOINT), 'sensor_msgs/msg/JointState')
        client.until(lambda: any(f'more than {CLIENT_CHANNELS_MAX} channels' in s['message']
                                 for s in client.statuses), 20, 'the bound said')
        # the bridge still serves: a fresh client gets odom
        with FoxgloveClient(f'ws://127.0.0.1:{live["port"]}') as fresh:
            odom = name(topics.ODOM)
            fresh.until(lambda: odom in fresh.channels, 20, 'channels')
            sub = fresh.subscribe(odom)[odom]
            fresh.until(lambda: fresh.messages.get(sub), 20, 'odom after the flood')
    finally:
        client.close()
    time.sleep(2.5)  # the held count is said at the next pump after its second
    text = log_path.read_text(errors='replace')
    added = text.count('\n') - lines_before
    assert added < 60, added  # a line a second at most for the flood, not 2000
    assert 'more refused in 1 s' in text, text[-2000:]
    assert len([s for s in client.statuses if 'channels of one client' in s['message']]) == 1


def test_the_sim_start_service_answers(live: dict[str, Any]) -> None:
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import Trigger

    client = live['client']
    call = client.call(name(topics.SIM_START), bytes(serialize_message(Trigger.Request())))
    client.until(lambda: call in client.responses or call in client.failures, 20, 'the answer')
    assert call in client.responses, client.failures
    answer = deserialize_message(client.responses[call], Trigger.Response)
    assert answer.success and answer.message  # the plant runs already: it says so


def test_a_foreign_page_is_refused_and_a_client_past_the_front_cannot_steer(
        live: dict[str, Any]) -> None:
    import psutil
    from std_srvs.srv import Trigger
    from websockets.exceptions import InvalidStatus

    url = f'ws://127.0.0.1:{live["port"]}'
    with pytest.raises(InvalidStatus) as refused:
        FoxgloveClient(url, origin='http://evil.example.com')
    assert refused.value.response.status_code == 403
    app = FoxgloveClient(url, origin='https://app.foxglove.dev')
    app.until(lambda: name(topics.ODOM) in app.channels, 20, 'channels for the app')
    app.close()
    # the SDK's own port, the bridge's other listening socket (loopback, any port)
    bridge = next(p for p in psutil.Process(live['proc'].pid).children(recursive=True)
                  if 'foxglove_bridge' in ' '.join(p.cmdline()))
    ports = {c.laddr.port for c in bridge.net_connections('tcp')
             if c.status == psutil.CONN_LISTEN} - {live['port']}
    assert len(ports) == 1 and all(
        c.laddr.ip == '127.0.0.1' for c in bridge.net_connections('tcp')
        if c.status == psutil.CONN_LISTEN and c.laddr.port in ports), ports
    with FoxgloveClient(f'ws://127.0.0.1:{ports.pop()}') as past:
        past.until(lambda: name(topics.SIM_START) in past.services, 20, 'the services')
        channel = past.advertise(name(topics.WAYPOINTS), 'nav_msgs/msg/Path')
        past.publish(channel, _path([(5.0, 5.0), (6.0, 6.0), (7.0, 7.0)]))
        call = past.call(name(topics.SIM_START), bytes(serialize_message(Trigger.Request())))
        past.until(lambda: call in past.failures or call in past.responses, 20, 'the answer')
        assert 'did not come through the front' in past.failures.get(call, ''), past.responses
    log_path = live['tmp'] / 'run' / 'foxglove_bridge.log'
    end = time.monotonic() + 10
    while time.monotonic() < end:  # (a refusal within a second of another is counted later)
        log = log_path.read_text(errors='replace')
        if 'did not come through the front: ignored' in log:
            break
        time.sleep(0.2)
    assert "Origin 'http://evil.example.com' is not in allowed_origins" in log
    assert 'did not come through the front: ignored' in log
    # the path went nowhere: guidance never had three waypoints
    client = live['client']
    status = name(topics.GUIDANCE_STATUS)
    if not client.received(status):
        client.subscribe(status)
    client.pump(1.0)
    counts = {client.decode(status, data).waypoint_count for _, data in client.received(status)}
    assert counts and 3 not in counts, counts


def test_bad_clients_are_dropped_and_the_others_served(live: dict[str, Any]) -> None:
    port = live['port']
    url = f'ws://127.0.0.1:{port}'
    garbage = FoxgloveClient(url)
    garbage.ws.send('{"op": "subscribe", "subscriptions": [{"id": "x"}]} garbage')
    garbage.ws.send(b'\xff\x00\x01')
    garbage.pump(1.0)
    assert any(s['level'] == 2 for s in garbage.statuses)  # told, not served garbage
    big = FoxgloveClient(url)
    with pytest.raises(Exception):  # noqa: B017 - the server closes the connection
        big.ws.send(b'\x01' + b'\x00' * (17 << 20))
        big.pump(3.0)
        big.ws.recv(timeout=3.0)
    many = [FoxgloveClient(url) for _ in range(40)]
    for c in many:
        c.close()
    fresh = FoxgloveClient(url)
    fresh.until(lambda: name(topics.ODOM) in fresh.channels, 20, 'channels')
    fresh.subscribe(name(topics.ODOM))
    fresh.until(lambda: len(fresh.received(name(topics.ODOM))) > 3, 20, 'odom')
    fresh.close()
    garbage.close()
    assert live['proc'].poll() is None
    # each drop is a line of the bridge's log
    log = (live['tmp'] / 'run' / 'foxglove_bridge.log').read_text(errors='replace')
    assert 'Message too long' in log and 'Invalid message' in log


# ---- the robot description -------------------------------------------------------------------
def test_the_shipped_urdf_parses_and_its_joints_are_the_models() -> None:
    import yourdfpy

    path = REPO / 'urdf' / 'robosalmon.urdf'
    vehicle, servo = VehicleParams(), ServoParams()
    assert path.read_text() == urdf_text(vehicle, servo)
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert tuple(robot.actuated_joint_names) == joint_names(vehicle)
    for joint_name, limit in zip(joint_names(vehicle), joint_limits(vehicle, servo),
                                 strict=True):
        joint = robot.joint_map[joint_name]
        assert joint.limit.upper == pytest.approx(limit.angle_rad, rel=1e-5)
        assert joint.limit.lower == pytest.approx(-limit.angle_rad, rel=1e-5)
    # the joints' limits are the tail at the servo's limit: the last joint bends most
    assert math.degrees(joint_limits(vehicle, servo)[-1].angle_rad) > 9.0
    # the chain puts the trailing edge where the model's kinematics does (FLU: y = -y_FRD)
    pose = tail_pose(tail_geometry(vehicle), math.radians(30.0))
    robot.update_cfg(np.array(pose.joint_angles_rad))
    tip = robot.get_transform('fin', 'base_link') @ np.array([vehicle.fin_chord_m, 0, 0, 1])
    assert tip[:2] == pytest.approx([pose.x_m, -pose.y_m], abs=1e-6)


def test_the_shipped_layout_reads_only_topics_the_graph_has() -> None:
    doc = json.loads((REPO / 'config' / 'foxglove' / 'robosalmon.json').read_text())
    assert {'configById', 'layout'} <= set(doc)
    known = {topics.qualified(NS, t.name) for t in (*topics.TOPICS, *topics.LIVE_CHANNELS)}
    assert layout_topics() <= known, layout_topics() - known
    kinds = {panel.split('!')[0] for panel in doc['configById']}
    assert {'3D', 'Plot', 'DiagnosticSummary'} <= kinds


def test_one_bridge_shows_several_fish(tmp_path: Path) -> None:
    """namespaces: each fish its own transforms, scene and sim/start; no graph needed."""
    from graph_helpers import BIN

    port = free_port()
    bridge = subprocess.Popen(
        [str(BIN / 'foxglove_bridge'), '--ros-args', '-p', f'port:={port}',
         '-p', 'namespaces:=[/fish1, fish2]'], env=ros_env(tmp_path),
        stdout=(tmp_path / 'bridge.log').open('wb'), stderr=subprocess.STDOUT)
    try:
        with FoxgloveClient(f'ws://127.0.0.1:{port}', connect_timeout_s=60) as client:
            want = {f'/fish{i}/{c.name}' for i in (1, 2) for c in topics.LIVE_CHANNELS}
            client.until(lambda: want <= set(client.channels), 30, 'both fish')
            assert {'/fish1/sim/start', '/fish2/sim/start'} <= set(client.services)
            call = client.call('/fish2/sim/start', b'\x00\x01\x00\x00\x00')
            client.until(lambda: call in client.failures, 20, 'the failure')
            assert 'is the plant running' in client.failures[call]  # no plant: said, not hung
    finally:
        bridge.send_signal(signal.SIGINT)
        code = bridge.wait(30)
    assert code == 0, (tmp_path / 'bridge.log').read_text()


@pytest.mark.parametrize('mission', [[], [str(REPO / 'config' / 'missions' /
                                              'two_fish_square.yaml')]],
                         ids=['one fish', 'a world'])
def test_mission_foxglove_on_a_taken_port_is_bad_input_before_the_run(
        tmp_path: Path, mission: list[str]) -> None:
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([str(ROBOSALMON), 'mission', *mission, '--foxglove',
                               '--foxglove-port',
                               str(port), '--out', str(tmp_path / 'run')],
                              env=ros_env(tmp_path), capture_output=True, text=True,
                              timeout=120, check=False)
    assert done.returncode == 2 and f'port {port} on 127.0.0.1 is not free' in done.stderr
    assert not (tmp_path / 'run').exists()


def test_mission_foxglove_port_needs_foxglove(tmp_path: Path) -> None:
    done = subprocess.run([str(ROBOSALMON), 'mission', '--foxglove-port', '9000', '--out',
                           str(tmp_path / 'run')], env=ros_env(tmp_path), capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 2 and '--foxglove-port needs --foxglove' in done.stderr


# ---- the vehicle's RViz topics from hardware_bridge -------------------------------------------
def test_hardware_bridge_shows_the_measured_tail_to_rviz(tmp_path: Path) -> None:
    """On the vehicle: robot_description (latched) and tail/joint_states from the pot, only
    once somebody reads them."""
    from graph_helpers import board_and_bridge, ros_node, spin_until
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from robosalmon_ros.core.tail import joint_angles_rad
    from robosalmon_ros.interface import messages as m

    ns = '/vehicle'
    with board_and_bridge(tmp_path, ns), ros_node('rviz_probe', ns) as (node, executor):
        got: dict[str, list[Any]] = {'description': [], 'joints': [], 'measured': []}
        node.create_subscription(String, topics.ROBOT_DESCRIPTION.name,
                                 got['description'].append, topics.ROBOT_DESCRIPTION.qos)
        node.create_subscription(JointState, topics.SERVO_MEASURED.name,
                                 got['measured'].append, topics.SERVO_MEASURED.qos)
        setpoint = node.create_publisher(JointState, topics.SERVO_SETPOINT.name,
                                         topics.SERVO_SETPOINT.qos)
        assert spin_until(executor, lambda: bool(got['description'] and got['measured']),
                          30.0), (tmp_path / 'bridge.log').read_text()
        assert got['description'][0].data == urdf_text(VehicleParams(), ServoParams())
        node.create_subscription(JointState, topics.JOINT_STATES.name,
                                 got['joints'].append, QoSProfile(depth=10))
        target = math.radians(25.0)

        def held() -> bool:
            setpoint.publish(m.joint_state_bytes(target, 0.0, time.time_ns()))
            return bool(got['joints']) and abs(got['measured'][-1].position[0]
                                               - target) < math.radians(3.0)
        assert spin_until(executor, held, 20.0)
        spin_until(executor, lambda: False, 0.5)
        last = got['joints'][-1]
        assert tuple(last.name) == joint_names(VehicleParams())
        expected, _ = joint_angles_rad(tail_geometry(VehicleParams()),
                                       got['measured'][-1].position[0])
        assert list(last.position) == pytest.approx(expected, abs=math.radians(0.5))


# ---- the scene's geometry, pure ---------------------------------------------------------------
def _planar(transform: Any) -> np.ndarray:
    yaw = 2.0 * math.atan2(transform.rotation.z, transform.rotation.w)
    out = np.eye(3)
    out[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    out[:2, 2] = [transform.translation.x, transform.translation.y]
    return out


@pytest.mark.parametrize(('beta_deg', 'yaw_rad'), [(0.0, 0.0), (20.0, 0.8), (-35.0, -2.5)])
def test_the_transforms_put_the_trailing_edge_where_the_model_does(beta_deg: float,
                                                                   yaw_rad: float) -> None:
    """map -> base_link -> links -> fin, composed, ends at tail/state's fin tip (base_link
    FLU: y = -y_FRD) turned by the odom yaw."""
    from foxglove.messages import FrameTransforms
    from foxglove_client import decode_protobuf

    from robosalmon_ros.live.scene import transforms

    vehicle = VehicleParams()
    pose = tail_pose(tail_geometry(vehicle), math.radians(beta_deg))
    q = (0.0, 0.0, math.sin(yaw_rad / 2), math.cos(yaw_rad / 2))
    schema = FrameTransforms.get_schema()
    msg = decode_protobuf(schema.name, schema.data, transforms(
        vehicle, '/fleet/fish1', 7, (3.0, -4.0, 0.0), q, pose.joint_angles_rad).encode())
    assert msg.transforms[0].child_frame_id == 'fleet/fish1/base_link'
    composed = np.eye(3)
    for t in msg.transforms:
        composed = composed @ _planar(t)
    tip = composed @ np.array([vehicle.fin_chord_m, 0.0, 1.0])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    expected = np.array([3.0, -4.0]) + np.array([[c, -s], [s, c]]) @ [pose.x_m, -pose.y_m]
    assert tip[:2] == pytest.approx(expected, abs=1e-9)


def test_markers_draw_waypoints_circles_and_a_track_without_bad_points() -> None:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from visualization_msgs.msg import Marker

    from robosalmon_ros.interface.view import TRACK_SPACING_M, ViewState, markers

    def path_of(*points: tuple[float, float], frame: str = 'map') -> PathMsg:
        path = PathMsg()
        path.header.frame_id = frame
        for x, y in points:
            pose = PoseStamped()
            pose.pose.position.x, pose.pose.position.y = x, y
            path.poses.append(pose)
        return path

    view = ViewState(acceptance_radius_m=0.5)
    assert view.set_path(path_of((1.0, 2.0), (4.0, 5.0))) == ''
    assert np.array(view.waypoints) == pytest.approx(np.array([[1.0, 2.0], [4.0, 5.0]]))
    # what guidance refuses is not drawn either: the drawing stays
    assert 'not finite' in view.set_path(path_of((1.0, 2.0), (math.nan, 0.0)))
    assert 'frame_id' in view.set_path(path_of((7.0, 7.0), frame='odom'))
    assert 'beyond' in view.set_path(path_of((3.0, 1e300)))
    assert np.array(view.waypoints) == pytest.approx(np.array([[1.0, 2.0], [4.0, 5.0]]))
    for i in range(100):
        view.add_position(0.01 * i, 0.0)
    view.add_position(math.inf, 0.0)
    view.add_position(1e12, 0.0)
    gaps = np.diff([x for x, _ in view.track])
    assert 0.99 / TRACK_SPACING_M * 0.8 <= len(view.track) <= 0.99 / TRACK_SPACING_M + 1
    assert min(gaps) >= TRACK_SPACING_M - 1e-12
    assert max(x for x, _ in view.track) <= 0.99  # the infinite and absurd ones not drawn
    out = markers(view, '/fish2', 1_500_000_000).markers
    assert out[0].action == Marker.DELETEALL
    by_ns = {(mk.ns, mk.id): mk for mk in out[1:]}
    spheres = by_ns[('fish2/waypoints', 0)]
    assert spheres.type == Marker.SPHERE_LIST and len(spheres.points) == 2
    circle = by_ns[('fish2/acceptance', 1)]
    radii = {round(math.hypot(p.x - 4.0, p.y - 5.0), 9) for p in circle.points}
    assert radii == {0.5}
    track = by_ns[('fish2/track', 0)]
    assert track.type == Marker.LINE_STRIP and len(track.points) == len(view.track)
    assert all(mk.header.frame_id == 'map' and mk.header.stamp.sec == 1 for mk in out[1:])

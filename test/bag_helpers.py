"""Synthetic bags for the bag tool tests: written with our BagWriter from wire-encoded messages."""

import math
from pathlib import Path

import yaml
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from robosalmon_ros.bag.writer import BagWriter
from robosalmon_ros.core.guidance import Waypoint
from robosalmon_ros.interface import wire
from robosalmon_ros.interface.messages import path_from_waypoints
from robosalmon_ros.runtime.ticks import ns_stamp

TICK_NS = 20_000_000  # 50 Hz
SPEED_M_S = 0.2  # due north


def qos(durability: str) -> str:
    """One publisher's QoS as rosbag2 (metadata version 9) and mcap_recorder write it."""
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    return yaml.safe_dump([{
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable', 'durability': durability,
        'deadline': infinite, 'lifespan': infinite, 'liveliness': 'automatic',
        'liveliness_lease_duration': infinite, 'avoid_ros_namespace_conventions': False}],
        sort_keys=False)


def odom_at(k: int) -> bytes:
    """Swimming north at SPEED_M_S (ENU: +y), heading north (ENU yaw pi/2)."""
    t = k * TICK_NS / 1e9
    half = math.pi / 4
    return wire.encode_odometry(k * TICK_NS, 'map', 'base_link',
                                (0.0, SPEED_M_S * t, 0.0, 0.0, 0.0, math.sin(half),
                                 math.cos(half)), (SPEED_M_S, 0.0, 0.0, 0.0, 0.0, 0.0))


def write_bag(folder: Path, ticks: int, topics: tuple[str, ...] = ('odom', 'command'),
              ns: str = '/fish', chunk_size: int = 1024 * 1024) -> BagWriter:
    """A bag of ``ticks`` ticks: odom, tail/command (20 deg at 1 Hz, offset 5 deg), tail/state,
    latched waypoints at t = 0, /clock every 5 ticks, as ``topics`` says; chunks of
    ``chunk_size`` bytes (uncompressed)."""
    bag = BagWriter(folder, chunk_size=chunk_size)
    infos = {}
    if 'waypoints' in topics:
        infos['waypoints'] = bag.add_topic(f'{ns}/waypoints', 'nav_msgs/msg/Path',
                                           qos('transient_local'))
        path = path_from_waypoints((Waypoint(10.0, 0.0), Waypoint(10.0, 5.0)), ns_stamp(0))
        bag.write(infos['waypoints'], 0, 0, serialize_message(path))
    kinds = {'odom': 'nav_msgs/msg/Odometry', 'command': 'robosalmon_msgs/msg/TailCommand',
             'state': 'robosalmon_msgs/msg/TailState', 'clock': 'rosgraph_msgs/msg/Clock'}
    names = {'odom': f'{ns}/odom', 'command': f'{ns}/tail/command', 'state': f'{ns}/tail/state',
             'clock': '/clock'}
    for key in ('odom', 'command', 'state', 'clock'):
        if key in topics:
            infos[key] = bag.add_topic(names[key], kinds[key], qos('volatile'))
    for k in range(ticks):
        stamp = k * TICK_NS
        if 'clock' in infos and k % 5 == 0:
            clock = serialize_message(Clock(clock=ns_stamp(stamp)))
            bag.write(infos['clock'], stamp, stamp, clock)
        if 'odom' in infos:
            bag.write(infos['odom'], stamp, stamp, odom_at(k))
        if 'command' in infos:
            bag.write(infos['command'], stamp, stamp, wire.encode_tail_command(
                stamp, 1.0, math.radians(20.0), math.radians(5.0)))
        if 'state' in infos:
            values = [0.0] * 22
            values[21] = 0.01 * k  # servo energy, J
            bag.write(infos['state'], stamp, stamp,
                      wire.encode_tail_state(stamp, 'base_link', values))
    bag.close()
    return bag


def chunk_messages(mcap_file: Path) -> list[tuple[int, int, list[tuple[str, int, int, bytes]]]]:
    """Per chunk of a finalized file, read with mcap's own reader (the test's oracle): its
    offset, its record length and its messages (topic, log time, publish time, data)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    out = []
    with mcap_file.open('rb') as stream:
        summary = make_reader(stream).get_summary()
        assert summary is not None
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            stream.seek(index.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(stream))
            messages = [(summary.channels[r.channel_id].topic, r.log_time, r.publish_time,
                         bytes(r.data))
                        for r in breakup_chunk(chunk, validate_crc=True)
                        if isinstance(r, Message)]
            out.append((index.chunk_start_offset, index.chunk_length, messages))
    return out

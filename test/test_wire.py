"""The CDR codecs of the tick's messages against rclpy's serialization and hand-built vectors."""

import contextlib
import math
import random
import struct

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from robosalmon_msgs.msg import GuidanceStatus, HeadingReference, TailCommand, TailState
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import wire

# frame ids of every length modulo 8, so every alignment case is hit
FRAMES = ('', 'm', 'map', 'base', 'abcde', 'base_lk', 'abcdefg', 'base_link', 'x' * 13)


def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def assert_same_bytes(ours: bytes, theirs: bytes) -> None:
    """rclpy leaves padding bytes uninitialised and may append a few spare bytes: every byte we
    write is theirs, except padding, which we write as zero."""
    assert len(theirs) >= len(ours) and len(theirs) - len(ours) < 16
    differ = [i for i, (a, b) in enumerate(zip(ours, theirs, strict=False)) if a != b]
    assert all(ours[i] == 0 for i in differ), differ


def random_odometry(rng: random.Random, frame_id: str, child: str) -> tuple[Odometry, int]:
    ns = rng.randrange(0, 2**31 * 1_000_000_000)
    msg = Odometry()
    msg.header.stamp = stamp(ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (rng.uniform(-1e3, 1e3) for _ in range(3))
    o = p.orientation
    o.x, o.y, o.z, o.w = (rng.uniform(-1, 1) for _ in range(4))
    t = msg.twist.twist
    t.linear.x, t.linear.y, t.linear.z = (rng.uniform(-2, 2) for _ in range(3))
    t.angular.x, t.angular.y, t.angular.z = (rng.uniform(-2, 2) for _ in range(3))
    return msg, ns


def test_odometry_matches_rclpy_both_ways() -> None:
    rng = random.Random(7)
    for frame_id in FRAMES:
        for child in FRAMES:
            msg, ns = random_odometry(rng, frame_id, child)
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
            ours = wire.encode_odometry(ns, frame_id, child, (p.x, p.y, p.z, o.x, o.y, o.z, o.w),
                                        (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))
            theirs = serialize_message(msg)
            assert_same_bytes(ours, theirs)
            assert deserialize_message(ours, Odometry) == msg
            back = wire.decode_odometry(theirs)
            assert back == wire.Odometry(ns, frame_id, child, (p.x, p.y, p.z),
                                         (o.x, o.y, o.z, o.w), (lin.x, lin.y, lin.z),
                                         (ang.x, ang.y, ang.z))


def test_fixed_layout_messages_match_rclpy() -> None:
    rng = random.Random(3)
    for frame_id in FRAMES:
        ns = rng.randrange(0, 10**15)
        v = [rng.uniform(-5, 5) for _ in range(22)]
        cmd = TailCommand(frequency_hz=v[0], amplitude_rad=v[1], offset_rad=v[2])
        ref = HeadingReference(yaw_rad=v[3], yaw_rate_rad_s=v[4])
        twist = TwistStamped()
        tl, ta = twist.twist.linear, twist.twist.angular
        tl.x, tl.y, tl.z, ta.x, ta.y, ta.z = v[5:11]
        state = TailState()
        (state.servo_angle_rad, state.servo_rate_rad_s, state.servo_current_a,
         state.servo_voltage_v, state.servo_setpoint_rad) = v[:5]
        state.joint_angles_rad = v[5:15]
        (state.fin_tip_x_m, state.fin_tip_y_m, state.fin_angle_rad, state.thrust_n,
         state.lateral_force_n, state.yaw_moment_n_m, state.servo_energy_j) = v[15:]
        cases = (
            (cmd, wire.encode_tail_command(ns, *v[:3], frame_id=frame_id),
             wire.decode_tail_command, tuple(v[:3])),
            (ref, wire.encode_heading_reference(ns, v[3], v[4], frame_id),
             wire.decode_heading_reference, tuple(v[3:5])),
            (twist, wire.encode_twist_stamped(ns, frame_id, v[5:8], v[8:11]),
             wire.decode_twist_stamped, tuple(v[5:11])),
            (state, wire.encode_tail_state(ns, frame_id, v), wire.decode_tail_state, tuple(v)),
        )
        for msg, ours, decode, values in cases:
            msg.header.stamp = stamp(ns)
            msg.header.frame_id = frame_id
            theirs = serialize_message(msg)
            assert_same_bytes(ours, theirs)
            assert deserialize_message(ours, type(msg)) == msg
            assert decode(theirs) == wire.Stamped(ns, frame_id, values)


def test_variable_layout_messages_match_rclpy() -> None:
    for frame_id in FRAMES:
        for names in ((), ('tail_servo',), ('a', 'bcd', 'tail_servo')):
            for position in ((), (0.1,), (0.1, -0.2, 0.3)):
                for velocity in ((), (0.5,)):
                    msg = JointState(name=list(names), position=list(position),
                                     velocity=list(velocity))
                    msg.header.stamp = stamp(11)
                    msg.header.frame_id = frame_id
                    ours = wire.encode_joint_state(11, names, position, velocity, (), frame_id)
                    assert_same_bytes(ours, serialize_message(msg))
                    assert deserialize_message(ours, JointState) == msg
                    assert wire.decode_joint_state(serialize_message(msg)) == (
                        11, frame_id, names, position, velocity, ())
        for law in ('', 'ilos', 'pursuit', 'lookahead'):
            for text in ('', 'x', 'queued 4 waypoints'):
                status = GuidanceStatus(state=2, law=law, active_index=3, waypoint_count=4,
                                        distance_m=1.5, cross_track_m=-0.25, message=text)
                status.header.stamp = stamp(9)
                status.header.frame_id = frame_id
                ours = wire.encode_guidance_status(9, 2, law, 3, 4, 1.5, -0.25, text, frame_id)
                assert_same_bytes(ours, serialize_message(status))
                assert deserialize_message(ours, GuidanceStatus) == status
                assert wire.decode_guidance_status(serialize_message(status)) == (
                    9, frame_id, 2, law, 3, 4, 1.5, -0.25, text)


def test_byte_exact_vectors() -> None:
    # built by hand from the CDR rules: encapsulation, stamp, frame id, padding, fields
    cmd = bytes.fromhex(
        '00010000' '01000000' '0065cd1d' '04000000' '6d617000'
        '000000000000f03f' '000000000000d03f' '000000000000e0bf')
    assert wire.encode_tail_command(1_500_000_000, 1.0, 0.25, -0.5, 'map') == cmd
    assert wire.decode_tail_command(cmd) == wire.Stamped(1_500_000_000, 'map',
                                                         (1.0, 0.25, -0.5))
    joint = bytes.fromhex(
        '00010000' '00000000' '00000000' '01000000' '00' '000000'  # header, '' and padding
        '01000000' '0b000000' '7461696c5f736572766f00' '00'  # ['tail_servo'], padding
        '01000000' '9a9999999999b93f'  # position [0.1] (already aligned to 8)
        '00000000' '00000000')  # no velocity, no effort
    assert wire.encode_joint_state(0, ('tail_servo',), (0.1,)) == joint
    assert wire.decode_joint_state(joint).position == (0.1,)
    setpoint = wire.decode_joint_state(m.joint_state_bytes(0.1, -0.5, 0))
    assert m.servo_from_joint_state(setpoint) == (0.1, -0.5)


def test_a_stream_whose_frame_ids_change_is_read_message_by_message() -> None:
    """The decoders remember the last frame ids of each type (and the encoders their layouts):
    frames of the same length that alternate, and a string that grows, still read back."""
    frames = ('map', 'odm', 'map', 'base_link', 'map', 'map')
    for i, frame_id in enumerate(frames):
        child = frames[-1 - i]
        data = wire.encode_odometry(i, frame_id, child, (1.0 * i, 2, 3, 0, 0, 0, 1),
                                    (i, 0, 0, 0, 0, 0))
        back = wire.decode_odometry(data)
        assert (back.stamp_ns, back.frame_id, back.child_frame_id, back.position[0]) == (
            i, frame_id, child, 1.0 * i)
        cmd = wire.decode_tail_command(wire.encode_tail_command(i, 1.0, 0.1 * i, 0.0, frame_id))
        assert cmd == wire.Stamped(i, frame_id, (1.0, 0.1 * i, 0.0))
        status = wire.decode_guidance_status(
            wire.encode_guidance_status(i, 1, frame_id, i, 4, 1.0, -1.0, child, frame_id))
        assert (status.frame_id, status.law, status.active_index, status.message) == (
            frame_id, frame_id, i, child)


def test_state_translation_to_enu_flu() -> None:
    """The plant's NED/FRD state goes out as ENU/FLU and comes back unchanged."""
    import numpy as np

    x = np.zeros(16)
    x[0], x[1], x[2] = 3.0, -4.0, 0.5  # north, east, down
    x[5] = math.radians(30.0)  # NED yaw
    x[6], x[7], x[11] = 0.4, 0.05, -0.1  # u, v (starboard), r
    odom = deserialize_message(m.odometry_bytes(x, 20_000_000), Odometry)
    assert (odom.header.frame_id, odom.child_frame_id) == ('map', 'base_link')
    assert odom.pose.pose.position.x == pytest.approx(-4.0)  # east
    assert odom.pose.pose.position.y == pytest.approx(3.0)  # north
    assert odom.pose.pose.position.z == pytest.approx(-0.5)  # up
    assert odom.twist.twist.linear.y == pytest.approx(-0.05)  # port positive
    assert odom.twist.twist.angular.z == pytest.approx(0.1)
    meas = m.measurement_from_odometry(wire.decode_odometry(m.odometry_bytes(x, 0)))
    assert (meas.north_m, meas.east_m, meas.down_m) == pytest.approx((3.0, -4.0, 0.5))
    assert meas.yaw_rad == pytest.approx(math.radians(30.0))
    assert (meas.u_m_s, meas.v_m_s, meas.r_rad_s) == pytest.approx((0.4, 0.05, -0.1))


def test_wrong_frames_are_an_error() -> None:
    good = wire.encode_odometry(0, 'map', 'base_link', (0, 0, 0, 0, 0, 0, 1), (0,) * 6)
    m.measurement_from_odometry(wire.decode_odometry(good))
    for frame_id, child in (('odom', 'base_link'), ('map', 'imu'), ('', '')):
        bad = wire.encode_odometry(0, frame_id, child, (0, 0, 0, 0, 0, 0, 1), (0,) * 6)
        with pytest.raises(wire.WireError, match='frames'):
            m.measurement_from_odometry(wire.decode_odometry(bad))
    with pytest.raises(wire.WireError, match='frame'):
        m.current_from_twist(wire.decode_twist_stamped(
            wire.encode_twist_stamped(0, 'base_link', (1.0, 0.0, 0.0))))


DECODERS = (wire.decode_odometry, wire.decode_tail_state, wire.decode_tail_command,
            wire.decode_heading_reference, wire.decode_twist_stamped, wire.decode_joint_state,
            wire.decode_guidance_status)


def valid_messages() -> list[bytes]:
    return [
        wire.encode_odometry(5, 'map', 'base_link', (1,) * 7, (2,) * 6),
        wire.encode_tail_state(5, 'base_link', (0.5,) * 22),
        wire.encode_tail_command(5, 1.0, 0.2, 0.1),
        wire.encode_heading_reference(5, 0.3, 0.0, 'map'),
        wire.encode_twist_stamped(5, 'map', (0.1, 0.2, 0.0)),
        wire.encode_joint_state(5, ('tail_servo',), (0.1,), (0.2,)),
        wire.encode_guidance_status(5, 1, 'ilos', 1, 4, 2.0, 0.1, 'hello'),
    ]


def test_malformed_bytes_raise_wire_error() -> None:
    cmd = wire.encode_tail_command(5, 1.0, 0.2, 0.1)
    with pytest.raises(wire.WireError, match='little-endian CDR'):
        wire.decode_tail_command(b'\x00\x00' + cmd[2:])  # big-endian encapsulation
    with pytest.raises(wire.WireError, match='ends at byte'):
        wire.decode_tail_command(cmd[:-1])
    with pytest.raises(wire.WireError, match='malformed string'):
        wire.decode_tail_command(cmd[:12] + struct.pack('<I', 1000) + cmd[16:])
    no_nul = wire.encode_heading_reference(5, 0.3, 0.0, 'map')
    with pytest.raises(wire.WireError, match='malformed string'):
        wire.decode_heading_reference(no_nul[:19] + b'x' + no_nul[20:])
    not_utf8 = bytearray(no_nul)
    not_utf8[16] = 0xff
    with pytest.raises(wire.WireError, match='UTF-8'):
        wire.decode_heading_reference(bytes(not_utf8))
    joint = bytearray(wire.encode_joint_state(5, ('tail_servo',), (0.1,)))
    joint[20:24] = struct.pack('<I', 2**31)  # the name count
    with pytest.raises(wire.WireError, match='names'):
        wire.decode_joint_state(bytes(joint))
    with pytest.raises(wire.WireError, match='too short'):
        wire.stamp_of(b'\x00\x01\x00\x00')


def test_truncated_and_random_bytes_never_raise_anything_else() -> None:
    """Each message needs all its bytes; noise gives a WireError or some decoded values, never
    another exception."""
    rng = random.Random(11)
    for data, own_decoder in zip(valid_messages(), DECODERS, strict=True):
        own_decoder(data)
        for cut in range(len(data)):
            with pytest.raises(wire.WireError):
                own_decoder(data[:cut])
        for decode in DECODERS:
            for _ in range(50):
                noisy = bytearray(data)
                for _ in range(3):
                    noisy[rng.randrange(len(noisy))] = rng.randrange(256)
                with contextlib.suppress(wire.WireError):
                    decode(bytes(noisy))

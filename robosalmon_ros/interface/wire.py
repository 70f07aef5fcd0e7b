"""CDR encoders and decoders for the messages of the lock-step tick.

The tick's messages go over raw (serialized) publishers and subscriptions: building and converting
rclpy message objects cost 10-70 us each (an Odometry, with its two covariance arrays, 70 us to
receive), several times the rest of a tick. These functions write and read the same bytes as
``rclpy.serialization`` (plain CDR, little-endian, as rmw_fastrtps sends it; the tests check them
byte for byte) for the fixed layouts of our messages.

CDR rules used here: a 4-byte encapsulation header (``00 01 00 00``: CDR, little-endian), then
the fields in order, each aligned to its size counted from the end of that header; a string is a
uint32 length (including the NUL), the bytes and a NUL; a sequence is a uint32 count and its
elements; a fixed array has no count.

Stamps are integer nanoseconds (``header.stamp``: int32 sec, uint32 nanosec).
"""

import functools
import struct
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.units import NS_PER_S

CDR_LE = b'\x00\x01\x00\x00'

_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_POSE_AND_TWIST = struct.Struct('<7d288x6d')  # pose, pose covariance, twist
_TAIL_STATE = struct.Struct('<22d')
_TAIL_COMMAND = struct.Struct('<3d')
_HEADING_REFERENCE = struct.Struct('<2d')
_TWIST = struct.Struct('<6d')
_STATUS_NUMBERS = struct.Struct('<II')
_STATUS_DOUBLES = struct.Struct('<2d')


class WireError(RoboSalmonError):
    """Bytes that are not a well-formed CDR message of the expected type, or a message whose
    frame ids are not the expected ones."""


class Odometry(NamedTuple):
    """nav_msgs/Odometry without its covariances: position (m), orientation (quaternion x, y, z,
    w), linear (m/s) and angular (rad/s) velocity, in the message's own frames."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    linear: tuple[float, float, float]
    angular: tuple[float, float, float]


class Stamped(NamedTuple):
    """A header and the float64 fields that follow it, in message order."""

    stamp_ns: int
    frame_id: str
    values: tuple[float, ...]


class JointStateWire(NamedTuple):
    stamp_ns: int
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class GuidanceStatusWire(NamedTuple):
    stamp_ns: int
    frame_id: str
    state: int
    law: str
    active_index: int
    waypoint_count: int
    distance_m: float
    cross_track_m: float
    message: str


# ---- writing ------------------------------------------------------------------------------------
def _string(text: str, offset: int) -> bytes:
    """A CDR string starting at ``offset`` (its uint32 length aligned to 4)."""
    raw = text.encode() + b'\x00'
    return bytes((-offset) % 4) + _U32.pack(len(raw)) + raw


@functools.lru_cache(maxsize=256)
def _layout(strings: tuple[str, ...], fields: str) -> tuple[struct.Struct, bytes]:
    """The packer of a message that starts with a Header, and its constant bytes ``mid``:
    ``packer.pack(CDR_LE, sec, nanosec, mid, *values)``.

    ``mid`` holds ``strings`` (the frame id, then any strings before the fields, such as
    ``child_frame_id``) and the padding that aligns the fields to 8; ``fields`` are struct codes
    (float64s, and pad bytes for zero arrays). Cached: a stream's frame ids rarely change.
    """
    mid = b''
    for text in strings:
        mid += _string(text, 8 + len(mid))  # CDR offset 8: after the stamp
    mid += bytes((-(8 + len(mid))) % 8)
    return struct.Struct(f'<4siI{len(mid)}s{fields}'), mid


def _stamped(stamp_ns: int, strings: tuple[str, ...], fields: str, values: Sequence[float]
             ) -> bytes:
    packer, mid = _layout(strings, fields)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(CDR_LE, sec, nanosec, mid, *values)


def encode_odometry(stamp_ns: int, frame_id: str, child_frame_id: str,
                    pose: Sequence[float], twist: Sequence[float]) -> bytes:
    """nav_msgs/Odometry with zero covariances.

    Args:
        pose: position x, y, z (m) and orientation quaternion x, y, z, w.
        twist: linear x, y, z (m/s) and angular x, y, z (rad/s), in ``child_frame_id``.
    """
    return _stamped(stamp_ns, (frame_id, child_frame_id), '7d288x6d288x', (*pose, *twist))


def encode_tail_state(stamp_ns: int, frame_id: str, values: Sequence[float]) -> bytes:
    """robosalmon_msgs/TailState: its 22 float64 fields in message order (the 10 joint angles
    as the sixth to fifteenth)."""
    return _stamped(stamp_ns, (frame_id,), '22d', values)


def encode_tail_command(stamp_ns: int, frequency_hz: float, amplitude_rad: float,
                        offset_rad: float, frame_id: str = '') -> bytes:
    """robosalmon_msgs/TailCommand."""
    return _stamped(stamp_ns, (frame_id,), '3d', (frequency_hz, amplitude_rad, offset_rad))


def encode_heading_reference(stamp_ns: int, yaw_rad: float, yaw_rate_rad_s: float,
                             frame_id: str) -> bytes:
    """robosalmon_msgs/HeadingReference (ENU yaw, rad; yaw rate, rad/s)."""
    return _stamped(stamp_ns, (frame_id,), '2d', (yaw_rad, yaw_rate_rad_s))


def encode_twist_stamped(stamp_ns: int, frame_id: str, linear: Sequence[float],
                         angular: Sequence[float] = (0.0, 0.0, 0.0)) -> bytes:
    """geometry_msgs/TwistStamped."""
    return _stamped(stamp_ns, (frame_id,), '6d', (*linear, *angular))


def encode_joint_state(stamp_ns: int, name: Sequence[str], position: Sequence[float],
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = '') -> bytes:
    """sensor_msgs/JointState."""
    packer, (c0, c1, c2) = _joint_state_layout(
        frame_id, tuple(name), (len(position), len(velocity), len(effort)))
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(CDR_LE, sec, nanosec, c0, *position, c1, *velocity, c2, *effort)


@functools.lru_cache(maxsize=64)
def _joint_state_layout(frame_id: str, names: tuple[str, ...], counts: tuple[int, int, int]
                        ) -> tuple[struct.Struct, tuple[bytes, ...]]:
    """The packer of a JointState and the constant bytes before each of its three float64
    sequences (the strings, the counts, the padding):
    ``pack(CDR_LE, sec, nanosec, c0, *position, c1, *velocity, c2, *effort)``."""
    chunk = _string(frame_id, 8)  # CDR offset 8: after the stamp
    chunk += bytes((-(8 + len(chunk))) % 4) + _U32.pack(len(names))
    offset = 8 + len(chunk)
    for item in names:
        piece = _string(item, offset)
        chunk += piece
        offset += len(piece)
    fmt = '<4siI'
    consts = []
    for n in counts:
        pad4 = (-offset) % 4
        chunk += bytes(pad4) + _U32.pack(n)
        offset += pad4 + 4
        if n:
            pad8 = (-offset) % 8
            chunk += bytes(pad8)
            offset += pad8 + 8 * n
        consts.append(chunk)
        fmt += f'{len(chunk)}s{n}d'
        chunk = b''
    return struct.Struct(fmt), tuple(consts)


def encode_guidance_status(stamp_ns: int, state: int, law: str, active_index: int,
                           waypoint_count: int, distance_m: float, cross_track_m: float,
                           message: str = '', frame_id: str = '') -> bytes:
    """robosalmon_msgs/GuidanceStatus."""
    packer, (c0, c1, c2, c3) = _status_layout(frame_id, law, message)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(CDR_LE, sec, nanosec, c0, state, c1, active_index, waypoint_count, c2,
                       distance_m, cross_track_m, c3)


@functools.lru_cache(maxsize=64)
def _status_layout(frame_id: str, law: str, message: str
                   ) -> tuple[struct.Struct, tuple[bytes, ...]]:
    """The packer of a GuidanceStatus and its constant pieces: the frame id; the law and the
    padding to the uint32s; the padding to the float64s; the message."""
    c0 = _string(frame_id, 8)  # CDR offset 8: after the stamp
    offset = 8 + len(c0) + 1  # the state byte
    c1 = _string(law, offset)
    offset += len(c1)
    c1 += bytes((-offset) % 4)
    offset += (-offset) % 4 + 8  # the two uint32s
    c2 = bytes((-offset) % 8)
    offset += len(c2) + 16  # the two float64s
    c3 = _string(message, offset)
    fmt = f'<4siI{len(c0)}sB{len(c1)}sII{len(c2)}s2d{len(c3)}s'
    return struct.Struct(fmt), (c0, c1, c2, c3)


# ---- reading ------------------------------------------------------------------------------------
# Offsets below count from the start of the buffer; CDR alignment counts from byte 4.
def _aligned(pos: int, size: int) -> int:
    return pos + (-(pos - 4)) % size


def _string_at(data: bytes, pos: int) -> tuple[str, int]:
    """The CDR string whose length field is at (or after padding from) ``pos``; and the offset
    after it."""
    pos = _aligned(pos, 4)
    (length,) = _U32.unpack_from(data, pos)
    start, end = pos + 4, pos + 4 + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        raise WireError(f'malformed string of length {length} at byte {pos}')
    try:
        return bytes(data[start:end - 1]).decode(), end
    except UnicodeDecodeError as exc:
        raise WireError(f'string at byte {start} is not UTF-8: {exc}') from None


# (what, offset) -> (the bytes from that offset to the end of the strings read there, the
# strings, that end); see _remembered
_REMEMBERED: dict[tuple[str, int], tuple[bytes, tuple[str, ...], int]] = {}


def _remembered(what: str, data: bytes, start: int,
                parse: Callable[[bytes, int], tuple[tuple[str, ...], int]]
                ) -> tuple[tuple[str, ...], int]:
    """``parse(data, start)``: strings and the offset after them. The last result for each
    ``what`` and offset is remembered with its bytes, and a message with the same bytes there (a
    stream's frame ids rarely change) is not parsed again."""
    key = (what, start)
    last = _REMEMBERED.get(key)
    if last is not None and data[start:last[2]] == last[0]:
        return last[1], last[2]
    found, end = parse(data, start)
    if len(_REMEMBERED) > 64:  # a few types and frame-id lengths at most in practice
        _REMEMBERED.clear()
    _REMEMBERED[key] = (bytes(data[start:end]), found, end)
    return found, end


def _strings_at(data: bytes, pos: int, count: int) -> tuple[tuple[str, ...], int]:
    strings = []
    for _ in range(count):
        text, pos = _string_at(data, pos)
        strings.append(text)
    return tuple(strings), pos


def _header_at(data: bytes, what: str, count: int = 1) -> tuple[int, tuple[str, ...], int]:
    """(stamp ns, the ``count`` strings after the stamp, offset after them) of a message that
    starts with a Header (its frame id is the first string); the strings are remembered."""
    if len(data) < 17 or data[:2] != CDR_LE[:2]:
        raise WireError(f'{what}: not a little-endian CDR message '
                        f'({len(data)} bytes, starts {bytes(data[:4]).hex()})')
    sec, nanosec = _STAMP.unpack_from(data, 4)
    found, pos = _remembered(what, data, 12, lambda d, p: _strings_at(d, p, count))
    return sec * NS_PER_S + nanosec, found, pos


def _unpack_at(packer: struct.Struct, data: bytes, pos: int, what: str) -> tuple[Any, ...]:
    if pos + packer.size > len(data):
        raise WireError(f'{what} ends at byte {len(data)}; its fields need {pos + packer.size}')
    return packer.unpack_from(data, pos)


def stamp_of(data: bytes) -> int:
    """header.stamp (ns) of a serialized message whose first field is a Header."""
    if len(data) < 12:
        raise WireError(f'{len(data)} bytes are too short for a stamped message')
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return int(sec) * NS_PER_S + int(nanosec)


def decode_odometry(data: bytes) -> Odometry:
    """nav_msgs/Odometry (covariances skipped)."""
    try:
        stamp, (frame_id, child), pos = _header_at(data, 'Odometry', 2)
    except struct.error as exc:
        raise WireError(f'Odometry: {exc}') from None
    pos = _aligned(pos, 8)
    f = _unpack_at(_POSE_AND_TWIST, data, pos, 'Odometry')
    if pos + _POSE_AND_TWIST.size + 288 > len(data):
        raise WireError('Odometry ends inside its twist covariance')
    return Odometry(stamp, frame_id, child, (f[0], f[1], f[2]), (f[3], f[4], f[5], f[6]),
                    (f[7], f[8], f[9]), (f[10], f[11], f[12]))


def _decode_doubles(data: bytes, packer: struct.Struct, what: str) -> Stamped:
    try:
        stamp, (frame_id,), pos = _header_at(data, what)
    except struct.error as exc:
        raise WireError(f'{what}: {exc}') from None
    return Stamped(stamp, frame_id, _unpack_at(packer, data, _aligned(pos, 8), what))


def decode_tail_state(data: bytes) -> Stamped:
    """robosalmon_msgs/TailState: the 22 float64 fields in message order."""
    return _decode_doubles(data, _TAIL_STATE, 'TailState')


def decode_tail_command(data: bytes) -> Stamped:
    """robosalmon_msgs/TailCommand: (frequency_hz, amplitude_rad, offset_rad)."""
    return _decode_doubles(data, _TAIL_COMMAND, 'TailCommand')


def decode_heading_reference(data: bytes) -> Stamped:
    """robosalmon_msgs/HeadingReference: (yaw_rad, yaw_rate_rad_s), ENU."""
    return _decode_doubles(data, _HEADING_REFERENCE, 'HeadingReference')


def decode_twist_stamped(data: bytes) -> Stamped:
    """geometry_msgs/TwistStamped: (linear x, y, z, angular x, y, z)."""
    return _decode_doubles(data, _TWIST, 'TwistStamped')


def decode_joint_state(data: bytes) -> JointStateWire:
    """sensor_msgs/JointState."""
    try:
        stamp, (frame_id,), pos = _header_at(data, 'JointState')
        names, pos = _remembered('JointState names', data, pos, _names_at)
        sequences: list[tuple[float, ...]] = []
        for _ in range(3):
            pos = _aligned(pos, 4)
            (n,) = _U32.unpack_from(data, pos)
            pos += 4
            if n == 0:
                sequences.append(())
                continue
            pos = _aligned(pos, 8)
            if pos + 8 * n > len(data):
                raise WireError(f'JointState: a sequence of {n} float64 runs past the end')
            sequences.append(struct.unpack_from(f'<{n}d', data, pos))
            pos += 8 * n
    except struct.error as exc:
        raise WireError(f'JointState: {exc}') from None
    return JointStateWire(stamp, frame_id, names, *sequences)


def _names_at(data: bytes, pos: int) -> tuple[tuple[str, ...], int]:
    """The string sequence (count, strings) at ``pos`` of a JointState, and the offset after
    it."""
    pos = _aligned(pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    if count > len(data):
        raise WireError(f'JointState claims {count} names in {len(data)} bytes')
    return _strings_at(data, pos + 4, count)


def decode_guidance_status(data: bytes) -> GuidanceStatusWire:
    """robosalmon_msgs/GuidanceStatus."""
    try:
        stamp, (frame_id,), pos = _header_at(data, 'GuidanceStatus')
        state = data[pos]
        law, pos = _string_at(data, pos + 1)
        pos = _aligned(pos, 4)
        active_index, waypoint_count = _unpack_at(_STATUS_NUMBERS, data, pos, 'GuidanceStatus')
        pos = _aligned(pos + 8, 8)
        distance, cross_track = _unpack_at(_STATUS_DOUBLES, data, pos, 'GuidanceStatus')
        message, _ = _string_at(data, pos + 16)
    except (struct.error, IndexError) as exc:
        raise WireError(f'GuidanceStatus: {exc}') from None
    return GuidanceStatusWire(stamp, frame_id, state, law, active_index, waypoint_count,
                              distance, cross_track, message)


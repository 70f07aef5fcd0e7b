"""RSP/1, the PIC18F2480 -> host telemetry protocol (hardware.md §5): encoders and parser.

Frame (all multi-byte fields little-endian, as the PIC18 stores them)::

    offset 0   2  sync A5 5A
           2   1  version (1)
           3   1  msg_type
           4   1  len N (0..32)
           5   N  payload
           5+N 2  CRC-16/CCITT-FALSE over version..payload (sync excluded), low byte first

CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, xorout 0; check("123456789") =
0x29B1.

Payloads:

* POT_SAMPLE (0x01, N = 8): u8 seq, u32 t_us, u16 adc (0..1023, bits 10..15 zero), u8 flags
  (bit 0 ADC saturated / open pot suspected, bit 1 UART overrun seen, bit 2 brown-out reset
  since the last HELLO; bits 3..7 zero).
* HELLO (0x02, N = 7): u16 fw_version, u16 tick_hz (sample rate, Hz), u16 adc_vref_mv (ADC
  reference, mV), u8 flags (bit 0 ADC saturated / open pot suspected, bit 1 UART overrun seen,
  bit 2 brown-out reset since the last HELLO, bit 3 boot: the first HELLO since a reset of any
  kind; bits 4..7 zero). HELLO carries no time.
* HEADING (0x03, N = 10): u8 seq, u32 t_us, i16 yaw_cdeg (NED yaw, 0.01 deg, -18000..18000),
  i16 yaw_rate_cdeg_s (0.01 deg/s, positive = yaw to starboard), u8 flags (bit 0 sensor not
  calibrated; bits 1..7 zero).
* ERROR (0x7F, N = 1..32): u8 code, then 0..31 bytes of ASCII text (no terminator).

Sequence numbers are per message type: POT_SAMPLE and HEADING each count their own u8 seq.
``t_us`` is one free-running PIC clock (us, u32, wraps every 2^32 us = 71.6 min) shared by all
timed frames; the parser unwraps it.

The host -> PIC direction (0x81 SET_RATE, 0x82 REQUEST_HELLO) uses the same framing:
:func:`encode_frame` writes it; the parser rejects those types (the PIC never sends them).

Pure: no I/O.
"""

import struct
from collections.abc import Callable
from dataclasses import dataclass

from robosalmon_ros.core.errors import RoboSalmonError

SYNC = b'\xa5\x5a'
VERSION = 1
MAX_LEN = 32
HEADER_LEN = 5  # sync, version, msg_type, len
CRC_LEN = 2
MAX_FRAME_LEN = HEADER_LEN + MAX_LEN + CRC_LEN  # 39

MSG_POT_SAMPLE = 0x01
MSG_HELLO = 0x02
MSG_HEADING = 0x03
MSG_ERROR = 0x7F
MSG_SET_RATE = 0x81  # host -> PIC, u16 Hz
MSG_REQUEST_HELLO = 0x82  # host -> PIC, no payload

ADC_MAX = 1023
YAW_CDEG_MAX = 18000
ERROR_TEXT_MAX = MAX_LEN - 1
T_US_MODULUS = 1 << 32

POT_FLAG_ADC_SATURATED = 0x01
POT_FLAG_UART_OVERRUN = 0x02
POT_FLAG_BROWN_OUT = 0x04
POT_FLAGS_DEFINED = 0x07
HELLO_FLAG_BROWN_OUT = 0x04
HELLO_FLAG_BOOT = 0x08
HELLO_FLAGS_DEFINED = 0x0F
HEADING_FLAG_UNCALIBRATED = 0x01
HEADING_FLAGS_DEFINED = 0x01

_POT = struct.Struct('<BIHB')
_HELLO = struct.Struct('<HHHB')
_HEADING = struct.Struct('<BIhhB')
_CRC = struct.Struct('<H')


class TelemetryError(RoboSalmonError, ValueError):
    """A telemetry field is out of range for its type (encoders)."""


# ---- CRC ----------------------------------------------------------------------------------------
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``; pass a previous result as ``crc`` to continue it."""
    table = _TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


# ---- payloads -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PotSample:
    """POT_SAMPLE: seq (u8), PIC time of the ADC sample (us, u32), pot counts 0..1023, flags."""

    seq: int
    t_us: int
    adc: int
    flags: int = 0


@dataclass(frozen=True)
class Heading:
    """HEADING: seq (u8), sample time (us, u32), NED yaw (0.01 deg, -18000..18000), yaw rate
    (0.01 deg/s, positive to starboard), flags (bit 0 not calibrated)."""

    seq: int
    t_us: int
    yaw_cdeg: int
    yaw_rate_cdeg_s: int
    flags: int = 0


@dataclass(frozen=True)
class Hello:
    """HELLO: firmware version, sample rate (Hz), ADC reference (mV), flags (bit 2 brown-out
    reset since the last HELLO, bit 3 first HELLO since a reset)."""

    fw_version: int
    tick_hz: int
    adc_vref_mv: int
    flags: int = 0

    @property
    def is_reset(self) -> bool:
        """True when the PIC reports a reset (brown-out or boot) since its last HELLO."""
        return bool(self.flags & (HELLO_FLAG_BROWN_OUT | HELLO_FLAG_BOOT))


@dataclass(frozen=True)
class ErrorReport:
    """ERROR: an error code (u8) and up to 31 ASCII characters."""

    code: int
    text: str


Payload = PotSample | Heading | Hello | ErrorReport


@dataclass(frozen=True)
class Frame:
    """One accepted frame: its type, decoded payload and the unwrapped PIC time (us; None for
    HELLO and ERROR, which carry no time)."""

    msg_type: int
    payload: Payload
    t_us_unwrapped: int | None


# ---- encoding -----------------------------------------------------------------------------------
def _field(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TelemetryError(f'{name} must be an integer, got {value!r}')
    if not low <= value <= high:
        raise TelemetryError(f'{name} must be in {low}..{high}, got {value}')
    return value


def _flags(value: object, defined: int) -> int:
    flags = _field('flags', value, 0, 0xFF)
    if flags & ~defined:
        raise TelemetryError(f'flags 0x{flags:02x} set reserved bits (defined: 0x{defined:02x})')
    return flags


def encode_frame(msg_type: int, payload: bytes) -> bytes:
    """A whole frame: sync, version 1, ``msg_type`` (0..255), len, payload, CRC.

    No check of the payload against the type: tests use it to build invalid frames.
    """
    kind = _field('msg_type', msg_type, 0, 0xFF)
    if len(payload) > MAX_LEN:
        raise TelemetryError(f'payload of {len(payload)} bytes exceeds MAX_LEN = {MAX_LEN}')
    body = bytes((VERSION, kind, len(payload))) + bytes(payload)
    return SYNC + body + _CRC.pack(crc16_ccitt_false(body))


def encode_pot_sample(seq: int, t_us: int, adc: int, flags: int = 0) -> bytes:
    """A POT_SAMPLE frame (15 bytes)."""
    return encode_frame(MSG_POT_SAMPLE, _POT.pack(
        _field('seq', seq, 0, 0xFF), _field('t_us', t_us, 0, 0xFFFFFFFF),
        _field('adc', adc, 0, ADC_MAX), _flags(flags, POT_FLAGS_DEFINED)))


def encode_heading(seq: int, t_us: int, yaw_cdeg: int, yaw_rate_cdeg_s: int,
                   flags: int = 0) -> bytes:
    """A HEADING frame (17 bytes)."""
    return encode_frame(MSG_HEADING, _HEADING.pack(
        _field('seq', seq, 0, 0xFF), _field('t_us', t_us, 0, 0xFFFFFFFF),
        _field('yaw_cdeg', yaw_cdeg, -YAW_CDEG_MAX, YAW_CDEG_MAX),
        _field('yaw_rate_cdeg_s', yaw_rate_cdeg_s, -0x8000, 0x7FFF),
        _flags(flags, HEADING_FLAGS_DEFINED)))


def encode_hello(fw_version: int, tick_hz: int, adc_vref_mv: int, flags: int = 0) -> bytes:
    """A HELLO frame (14 bytes)."""
    return encode_frame(MSG_HELLO, _HELLO.pack(
        _field('fw_version', fw_version, 0, 0xFFFF), _field('tick_hz', tick_hz, 0, 0xFFFF),
        _field('adc_vref_mv', adc_vref_mv, 0, 0xFFFF), _flags(flags, HELLO_FLAGS_DEFINED)))


def encode_error(code: int, text: str) -> bytes:
    """An ERROR frame: ``code`` (u8) and 0..31 ASCII characters."""
    number = _field('code', code, 0, 0xFF)
    if not isinstance(text, str) or not text.isascii():
        raise TelemetryError(f'text must be an ASCII str, got {text!r}')
    if len(text) > ERROR_TEXT_MAX:
        raise TelemetryError(f'text must be at most {ERROR_TEXT_MAX} characters, got {len(text)}')
    return encode_frame(MSG_ERROR, bytes((number,)) + text.encode('ascii'))


def encode_payload(payload: Payload) -> bytes:
    """The frame of a payload object (range-checked like the encoders above)."""
    if isinstance(payload, PotSample):
        return encode_pot_sample(payload.seq, payload.t_us, payload.adc, payload.flags)
    if isinstance(payload, Heading):
        return encode_heading(payload.seq, payload.t_us, payload.yaw_cdeg,
                              payload.yaw_rate_cdeg_s, payload.flags)
    if isinstance(payload, Hello):
        return encode_hello(payload.fw_version, payload.tick_hz, payload.adc_vref_mv,
                            payload.flags)
    return encode_error(payload.code, payload.text)


# ---- decoding -----------------------------------------------------------------------------------
def _decode_pot(data: bytes) -> Payload | None:
    if len(data) != _POT.size:
        return None
    seq, t_us, adc, flags = _POT.unpack(data)
    if adc > ADC_MAX or flags & ~POT_FLAGS_DEFINED:
        return None
    return PotSample(seq, t_us, adc, flags)


def _decode_hello(data: bytes) -> Payload | None:
    if len(data) != _HELLO.size:
        return None
    fw_version, tick_hz, vref, flags = _HELLO.unpack(data)
    if flags & ~HELLO_FLAGS_DEFINED:
        return None
    return Hello(fw_version, tick_hz, vref, flags)


def _decode_heading(data: bytes) -> Payload | None:
    if len(data) != _HEADING.size:
        return None
    seq, t_us, yaw, rate, flags = _HEADING.unpack(data)
    if abs(yaw) > YAW_CDEG_MAX or flags & ~HEADING_FLAGS_DEFINED:
        return None
    return Heading(seq, t_us, yaw, rate, flags)


def _decode_error(data: bytes) -> Payload | None:
    if not data or not data[1:].isascii():
        return None
    return ErrorReport(data[0], data[1:].decode('ascii'))


_DECODERS: dict[int, Callable[[bytes], Payload | None]] = {
    MSG_POT_SAMPLE: _decode_pot,
    MSG_HELLO: _decode_hello,
    MSG_HEADING: _decode_heading,
    MSG_ERROR: _decode_error,
}


def decode_payload(msg_type: int, payload: bytes) -> Payload | None:
    """The payload object of a CRC-checked frame, or None when it fails the field checks (an
    unknown type, the wrong length for its type, adc > 1023, yaw outside +-18000, reserved
    flag bits set, non-ASCII error text)."""
    decoder = _DECODERS.get(msg_type)
    return None if decoder is None else decoder(payload)


class TelemetryParser:
    """Incremental RSP/1 parser (hardware.md §5.2): bytes in, accepted frames out.

    Rules, applied from the start of the buffer:

    1. Search for ``A5 5A``; the bytes before it are dropped. A lone trailing ``A5`` is kept.
    2. With the 3 header bytes in: version != 1 or len > 32 -> drop ONE byte, search again (a
       false sync inside a payload must not swallow the real frame after it).
    3. With the whole frame in: CRC mismatch -> count ``bad_crc``, drop one byte, search again.
    4. CRC good: decode and apply the field checks (:func:`decode_payload`); a frame failing
       them is counted in ``rejected`` and removed whole, a good one is emitted and removed.

    The result and the counters do not depend on how the stream is chunked. Between calls the
    buffer holds less than one maximal frame (39 bytes).

    Counters:

    * ``frames``: frames accepted;
    * ``bad_crc``: CRC mismatches; ``bad_header``: syncs with version != 1 or len > 32;
    * ``rejected``: CRC-good frames failing the field checks (or of an unknown type);
    * ``skipped_bytes``: every byte dropped, i.e. not part of an accepted frame (bytes before a
      sync, the one byte dropped at a bad header or CRC, and the bytes of rejected frames), so
      that bytes fed = bytes of accepted frames + ``skipped_bytes`` + ``pending``;
    * ``drops``: sequence gaps, per type (POT_SAMPLE and HEADING each have their own u8 seq):
      with ``expected = (last + 1) % 256``, ``drops += (seq - expected) % 256``. A duplicated
      frame (seq == last) therefore counts as a gap of 255; a rejected frame, whose seq is not
      read, shows as a drop of 1 at the next good frame;
    * ``hellos``: HELLO frames accepted; ``resets``: HELLOs reporting a PIC reset (flag bit 2,
      brown-out, or bit 3, boot).

    Every HELLO clears the seq expectations (the next frame of each type starts a new count and
    is never a drop): the PIC may have restarted. A reset HELLO also restarts the time
    unwrapping. A HELLO without a reset flag does not, so a PIC that sends HELLO periodically
    (§5.2) keeps one continuous unwrapped clock.

    Time: ``t_us_unwrapped`` of a timed frame (POT_SAMPLE, HEADING) is the previous timed
    frame's value plus the step of the raw u32 clock taken modulo 2^32 in
    [-2^31, 2^31): a backwards raw step of more than 2^31 us is a wrap, a smaller one a sample
    older than the previous (HEADING and POT_SAMPLE interleave). The first timed frame, and the
    first after a reset HELLO, has ``t_us_unwrapped = t_us``.
    """

    def __init__(self) -> None:
        self.frames = 0
        self.bad_crc = 0
        self.bad_header = 0
        self.rejected = 0
        self.skipped_bytes = 0
        self.drops = 0
        self.hellos = 0
        self.resets = 0
        self._buffer = b''
        self._last_seq: dict[int, int] = {}
        self._last_raw_us: int | None = None
        self._last_unwrapped_us = 0

    @property
    def pending(self) -> int:
        """Bytes held for the next feed (an incomplete frame or a trailing A5)."""
        return len(self._buffer)

    def feed(self, data: bytes) -> list[Frame]:
        """Parse ``data`` (any chunk of the stream); returns the frames it completed."""
        buf = self._buffer + bytes(data)
        n = len(buf)
        pos = 0
        out: list[Frame] = []
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                keep = n - 1 if n > pos and buf[n - 1] == SYNC[0] else n
                self.skipped_bytes += keep - pos
                pos = keep
                break
            self.skipped_bytes += start - pos
            pos = start
            if n - pos < HEADER_LEN:
                break
            version, msg_type, length = buf[pos + 2], buf[pos + 3], buf[pos + 4]
            if version != VERSION or length > MAX_LEN:
                self.bad_header += 1
                self.skipped_bytes += 1
                pos += 1
                continue
            end = pos + HEADER_LEN + length + CRC_LEN
            if end > n:
                break
            (crc,) = _CRC.unpack_from(buf, end - CRC_LEN)
            if crc != crc16_ccitt_false(buf[pos + 2:end - CRC_LEN]):
                self.bad_crc += 1
                self.skipped_bytes += 1
                pos += 1
                continue
            payload = decode_payload(msg_type, buf[pos + HEADER_LEN:end - CRC_LEN])
            if payload is None:
                self.rejected += 1
                self.skipped_bytes += end - pos
            else:
                self.frames += 1
                out.append(Frame(msg_type, payload, self._account(payload)))
            pos = end
        self._buffer = buf[pos:]
        return out

    def _account(self, payload: Payload) -> int | None:
        """Sequence and clock bookkeeping of an accepted payload; its unwrapped time."""
        if isinstance(payload, Hello):
            self.hellos += 1
            self._last_seq.clear()
            if payload.is_reset:
                self.resets += 1
                self._last_raw_us = None
            return None
        if isinstance(payload, ErrorReport):
            return None
        kind = MSG_POT_SAMPLE if isinstance(payload, PotSample) else MSG_HEADING
        last = self._last_seq.get(kind)
        if last is not None:
            self.drops += (payload.seq - (last + 1)) % 256
        self._last_seq[kind] = payload.seq
        if self._last_raw_us is None:
            unwrapped = payload.t_us
        else:
            step = (payload.t_us - self._last_raw_us) % T_US_MODULUS
            if step >= T_US_MODULUS // 2:
                step -= T_US_MODULUS
            unwrapped = self._last_unwrapped_us + step
        self._last_raw_us = payload.t_us
        self._last_unwrapped_us = unwrapped
        return unwrapped

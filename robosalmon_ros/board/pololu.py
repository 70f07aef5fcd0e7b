"""Pololu Micro Serial Servo Controller (2005, item #207 "SSC03A"): packet encoder and decoder.

Pololu mode (blue protocol jumper removed), hardware.md §1. Every packet is

    0x80 (start), 0x01 (device type), command 0..5, servo 0..127, data1[, data2]

and every byte after the start byte is <= 0x7F:

=== =================== ===== ==========================================================
cmd name                bytes data
=== =================== ===== ==========================================================
0   set parameters      5     bit 6 servo on, bit 5 reversed (commands 2, 3 only), bits
                              4..0 range (default 15)
1   set speed           5     0 = no limit; s = s x 50 us/s of pulse-width change
2   set position, 7-bit 5     position 0..127, through neutral, range and direction
3   set position, 8-bit 6     data1 = bit 7 of the position, data2 = its low 7 bits
4   set position, abs.  6     half-us 500..5500 (250..2750 us); data1 = value >> 7,
                              data2 = value & 0x7F (**high part first**)
5   set neutral         6     as 4; default 3000 (1500 us); affects commands 2 and 3
=== =================== ===== ==========================================================

This is *not* the Maestro protocol (quarter-us, low part first, 0x84): an encoder written from
Maestro examples sends garbage to this controller. Mini SSC II mode (jumper on) is the 3-byte
``FF servo position`` packet of :func:`mini_ssc`.

The device-type-2 packet (``80 02 base``: renumber the servos, stored in EEPROM) is deliberately
not offered: the bridge must never send it.

Pure: no I/O. Encoders raise :class:`PololuError` naming the argument at fault; they never
return a byte > 0x7F after the start byte.
"""

import math
import numbers
import operator
from dataclasses import dataclass
from typing import SupportsIndex

from robosalmon_ros.core.errors import RoboSalmonError

START = 0x80
DEVICE = 0x01
MINI_SSC_SYNC = 0xFF

HALF_US_MIN = 500  # 250 us
HALF_US_MAX = 5500  # 2750 us
HALF_US_NEUTRAL = 3000  # the controller's default neutral, 1500 us
PULSE_US_MIN = HALF_US_MIN / 2.0
PULSE_US_MAX = HALF_US_MAX / 2.0

SERVO_MAX = 127  # Pololu mode: a 7-bit servo number
MINI_SSC_SERVO_MAX = 15  # 0..7 ~90 deg of travel, 8..15 the same outputs with ~180 deg
MINI_SSC_POSITION_MAX = 254  # 0xFF is the sync byte
RANGE_DEFAULT = 15
RANGE_MAX = 31
SPEED_US_PER_S_PER_UNIT = 50.0

CMD_SET_PARAMETERS = 0
CMD_SET_SPEED = 1
CMD_SET_POSITION_7BIT = 2
CMD_SET_POSITION_8BIT = 3
CMD_SET_POSITION_ABSOLUTE = 4
CMD_SET_NEUTRAL = 5

# data bytes per command (the packet is 4 + this long)
DATA_BYTES: dict[int, int] = {0: 1, 1: 1, 2: 1, 3: 2, 4: 2, 5: 2}
COMMAND_NAMES: dict[int, str] = {
    0: 'set parameters', 1: 'set speed', 2: 'set position 7-bit', 3: 'set position 8-bit',
    4: 'set position absolute', 5: 'set neutral',
}

_ON_BIT = 0x40
_REVERSE_BIT = 0x20
_RANGE_MASK = 0x1F


class PololuError(RoboSalmonError, ValueError):
    """An argument of a Pololu packet is out of range or of the wrong type."""


def _int_arg(name: str, value: object, low: int, high: int) -> int:
    """``value`` as an int in [low, high] (bool refused), else PololuError naming ``name``."""
    if isinstance(value, bool):
        raise PololuError(f'{name} must be an integer, got the bool {value!r}')
    if not isinstance(value, SupportsIndex):
        raise PololuError(f'{name} must be an integer, got {value!r}')
    number = operator.index(value)
    if not low <= number <= high:
        raise PololuError(f'{name} must be in {low}..{high}, got {number}')
    return number


def _bool_arg(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise PololuError(f'{name} must be a bool, got {value!r}')
    return value


def _packet(command: int, servo: object, *data: int) -> bytes:
    number = _int_arg('servo', servo, 0, SERVO_MAX)
    return bytes((START, DEVICE, command, number, *data))


def _split14(value: int) -> tuple[int, int]:
    """A 14-bit value as (high 7 bits, low 7 bits): the controller's order."""
    return value >> 7, value & 0x7F


def set_parameters(servo: int, on: bool, reverse: bool = False,
                   range_: int = RANGE_DEFAULT) -> bytes:
    """Command 0: switch the output on (pulses sent) or off (limp), direction and range.

    ``reverse`` mirrors commands 2 and 3 about neutral; ``range_`` (0..31) scales them (step =
    range_ x 0.5 us for the 8-bit command). Neither affects command 4.
    """
    data = _RANGE_MASK & _int_arg('range_', range_, 0, RANGE_MAX)
    if _bool_arg('on', on):
        data |= _ON_BIT
    if _bool_arg('reverse', reverse):
        data |= _REVERSE_BIT
    return _packet(CMD_SET_PARAMETERS, servo, data)


def set_speed(servo: int, speed: int) -> bytes:
    """Command 1: limit the pulse-width slew to ``speed`` x 50 us/s (0 = no limit, 1..127)."""
    return _packet(CMD_SET_SPEED, servo, _int_arg('speed', speed, 0, 127))


def set_position_7bit(servo: int, position: int) -> bytes:
    """Command 2: position 0..127 (centre 63.5), mapped through neutral, range, direction."""
    return _packet(CMD_SET_POSITION_7BIT, servo, _int_arg('position', position, 0, 127))


def set_position_8bit(servo: int, position: int) -> bytes:
    """Command 3: position 0..255; at range 15 and neutral 1500 us, about 540 + 7.5 p us."""
    value = _int_arg('position', position, 0, 255)
    return _packet(CMD_SET_POSITION_8BIT, servo, value >> 7, value & 0x7F)


def set_position_absolute(servo: int, half_us: int) -> bytes:
    """Command 4: pulse width in half-us, 500..5500 (250..2750 us), high 7 bits first.

    Clamp to the servo's calibrated limits before calling (core/servo_calibration.py): the
    controller's range is far wider than the servo's.
    """
    value = _int_arg('half_us', half_us, HALF_US_MIN, HALF_US_MAX)
    return _packet(CMD_SET_POSITION_ABSOLUTE, servo, *_split14(value))


def set_neutral(servo: int, half_us: int) -> bytes:
    """Command 5: the neutral of commands 2 and 3, half-us 500..5500, encoded as command 4."""
    value = _int_arg('half_us', half_us, HALF_US_MIN, HALF_US_MAX)
    return _packet(CMD_SET_NEUTRAL, servo, *_split14(value))


def mini_ssc(servo: int, position: int) -> bytes:
    """Mini SSC II mode (protocol jumper on): ``FF servo position``.

    ``servo`` 0..7 gives about 90 deg of travel, 8..15 the same outputs with about 180 deg;
    ``position`` 0..254 (127 ~ centre; 255 would be the sync byte).
    """
    number = _int_arg('servo', servo, 0, MINI_SSC_SERVO_MAX)
    value = _int_arg('position', position, 0, MINI_SSC_POSITION_MAX)
    return bytes((MINI_SSC_SYNC, number, value))


def pulse_us_to_half_us(pulse_us: float) -> int:
    """A pulse width (us) in the controller's half-us units, rounded to the nearest (halves up).

    PololuError when ``pulse_us`` is NaN, infinite or outside 250..2750 us.
    """
    given: object = pulse_us  # checked at run time: callers pass numpy scalars, or worse
    if isinstance(given, bool) or not isinstance(given, numbers.Real):
        raise PololuError(f'pulse_us must be a number, got {given!r}')
    value = float(given)
    if not math.isfinite(value):
        raise PololuError(f'pulse_us must be finite, got {value!r}')
    if not PULSE_US_MIN <= value <= PULSE_US_MAX:
        raise PololuError(
            f'pulse_us must be in {PULSE_US_MIN:g}..{PULSE_US_MAX:g} us, got {value:g}')
    return math.floor(2.0 * value + 0.5)


# ---- decoding -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PololuCommand:
    """One decoded Pololu-mode packet: command 0..5, servo 0..127 and its 1 or 2 data bytes.

    The decoder checks the framing only; :meth:`to_bytes` re-encodes with the encoders' range
    checks (PololuError for, e.g., an absolute position outside 500..5500 half-us).
    """

    command: int
    servo: int
    data: tuple[int, ...]

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, f'command {self.command}')

    @property
    def half_us(self) -> int | None:
        """Commands 4 and 5: the pulse width in half-us (data1 << 7 | data2); else None."""
        if self.command in (CMD_SET_POSITION_ABSOLUTE, CMD_SET_NEUTRAL):
            return self.data[0] << 7 | self.data[1]
        return None

    @property
    def pulse_us(self) -> float | None:
        """Commands 4 and 5: the pulse width in us; else None."""
        half = self.half_us
        return None if half is None else half / 2.0

    @property
    def on(self) -> bool | None:
        """Command 0: True when the output is switched on; else None."""
        if self.command == CMD_SET_PARAMETERS:
            return bool(self.data[0] & _ON_BIT)
        return None

    @property
    def reverse(self) -> bool | None:
        """Command 0: True when commands 2 and 3 are mirrored; else None."""
        if self.command == CMD_SET_PARAMETERS:
            return bool(self.data[0] & _REVERSE_BIT)
        return None

    @property
    def range_(self) -> int | None:
        """Command 0: the range 0..31; else None."""
        if self.command == CMD_SET_PARAMETERS:
            return self.data[0] & _RANGE_MASK
        return None

    @property
    def speed(self) -> int | None:
        """Command 1: the speed limit, 0 (none) or 1..127 x 50 us/s; else None."""
        return self.data[0] if self.command == CMD_SET_SPEED else None

    @property
    def position(self) -> int | None:
        """Commands 2 (0..127) and 3 (data1 << 7 | data2, 0..255 when well formed); else None."""
        if self.command == CMD_SET_POSITION_7BIT:
            return self.data[0]
        if self.command == CMD_SET_POSITION_8BIT:
            return self.data[0] << 7 | self.data[1]
        return None

    def to_bytes(self) -> bytes:
        """The packet again, through the range-checked encoders."""
        if self.command == CMD_SET_PARAMETERS:
            return set_parameters(self.servo, bool(self.on), bool(self.reverse),
                                  self.range_ or 0)
        if self.command == CMD_SET_SPEED:
            return set_speed(self.servo, self.data[0])
        if self.command == CMD_SET_POSITION_7BIT:
            return set_position_7bit(self.servo, self.data[0])
        if self.command == CMD_SET_POSITION_8BIT:
            if self.data[0] > 1:
                raise PololuError(f'8-bit position data1 must be 0 or 1, got {self.data[0]}')
            return set_position_8bit(self.servo, self.data[0] << 7 | self.data[1])
        if self.command == CMD_SET_POSITION_ABSOLUTE:
            return set_position_absolute(self.servo, self.data[0] << 7 | self.data[1])
        if self.command == CMD_SET_NEUTRAL:
            return set_neutral(self.servo, self.data[0] << 7 | self.data[1])
        raise PololuError(f'unknown command {self.command}')


class PololuDecoder:
    """Incremental decoder of the Pololu-mode byte stream (what the bridge sends the board).

    Feed it chunks of any size; it returns the packets completed so far. A bad byte (a byte >
    0x7F after the start byte, a device byte other than 0x01, a command other than 0..5) aborts
    the packet; the decoder then skips to the next 0x80. A 0x80 always starts a new packet, so a
    stray 0x80 costs at most the packet it interrupts. The framing alone is checked: the data
    values are not (see :meth:`PololuCommand.to_bytes`).

    Counters: ``commands`` (packets decoded) and ``bad_bytes`` (bytes thrown away: the bytes of
    an aborted packet and any byte outside a packet; a 0x80 that aborts one packet is the start
    of the next and is not counted).
    """

    def __init__(self) -> None:
        self.commands = 0
        self.bad_bytes = 0
        self._packet = bytearray()  # the bytes of the packet in progress (from 0x80), or empty

    @property
    def pending(self) -> int:
        """Bytes of an incomplete packet held for the next feed."""
        return len(self._packet)

    def feed(self, data: bytes) -> list[PololuCommand]:
        out: list[PololuCommand] = []
        packet = self._packet
        for byte in data:
            if byte == START:
                self.bad_bytes += len(packet)
                packet[:] = b'\x80'
                continue
            if not packet:
                self.bad_bytes += 1  # outside a packet
                continue
            n = len(packet)
            good = byte <= 0x7F and (
                (n == 1 and byte == DEVICE) or (n == 2 and byte in DATA_BYTES) or n >= 3)
            if not good:
                self.bad_bytes += n + 1
                packet.clear()
                continue
            packet.append(byte)
            if n >= 3 and len(packet) == 4 + DATA_BYTES[packet[2]]:
                out.append(PololuCommand(packet[2], packet[3], tuple(packet[4:])))
                self.commands += 1
                packet.clear()
        return out

"""Pololu Micro Serial Servo Controller packets (hardware.md §1): golden bytes, limits, decoder."""

import math
import random
from collections.abc import Callable

import pytest

from robosalmon_ros.board import pololu
from robosalmon_ros.board.pololu import PololuCommand, PololuDecoder, PololuError

# hardware.md §1, "Worked packets" (servo 0)
WORKED = [
    ('servo on, forward, range 15', pololu.set_parameters(0, on=True), '80 01 00 00 4F'),
    ('speed limit 10', pololu.set_speed(0, 10), '80 01 01 00 0A'),
    ('7-bit position 64', pololu.set_position_7bit(0, 64), '80 01 02 00 40'),
    ('8-bit position 200', pololu.set_position_8bit(0, 200), '80 01 03 00 01 48'),
    ('absolute 1000 us', pololu.set_position_absolute(0, 2000), '80 01 04 00 0F 50'),
    ('absolute 1500 us', pololu.set_position_absolute(0, 3000), '80 01 04 00 17 38'),
    ('absolute 2000 us', pololu.set_position_absolute(0, 4000), '80 01 04 00 1F 20'),
    ('neutral 1500 us', pololu.set_neutral(0, 3000), '80 01 05 00 17 38'),
]


@pytest.mark.parametrize(('intent', 'packet', 'expected'), WORKED, ids=[w[0] for w in WORKED])
def test_worked_packets(intent: str, packet: bytes, expected: str) -> None:
    assert packet == bytes.fromhex(expected)


def test_constants() -> None:
    assert (pololu.START, pololu.DEVICE) == (0x80, 0x01)
    assert (pololu.HALF_US_MIN, pololu.HALF_US_MAX) == (500, 5500)


def test_more_vectors() -> None:
    # the 3000 -> 23, 56 split of a third-party driver, on servo 5
    assert pololu.set_position_absolute(5, 3000) == bytes.fromhex('80 01 04 05 17 38')
    assert pololu.set_position_absolute(127, 500) == bytes.fromhex('80 01 04 7F 03 74')
    assert pololu.set_position_absolute(0, 5500) == bytes.fromhex('80 01 04 00 2A 7C')
    assert pololu.set_parameters(1, on=False) == bytes.fromhex('80 01 00 01 0F')
    assert pololu.set_parameters(2, on=True, reverse=True, range_=31) == bytes.fromhex(
        '80 01 00 02 7F')
    assert pololu.set_parameters(3, on=False, reverse=True, range_=0) == bytes.fromhex(
        '80 01 00 03 20')
    assert pololu.set_speed(0, 0) == bytes.fromhex('80 01 01 00 00')
    assert pololu.set_speed(0, 127) == bytes.fromhex('80 01 01 00 7F')
    assert pololu.set_position_8bit(0, 255) == bytes.fromhex('80 01 03 00 01 7F')
    assert pololu.set_position_8bit(0, 127) == bytes.fromhex('80 01 03 00 00 7F')
    assert pololu.set_position_8bit(0, 128) == bytes.fromhex('80 01 03 00 01 00')


def test_mini_ssc() -> None:
    assert pololu.mini_ssc(0, 127) == bytes.fromhex('FF 00 7F')
    assert pololu.mini_ssc(8, 0) == bytes.fromhex('FF 08 00')
    assert pololu.mini_ssc(15, 254) == bytes.fromhex('FF 0F FE')
    for servo, position, name in ((16, 0, 'servo'), (-1, 0, 'servo'), (0, 255, 'position'),
                                  (0, -1, 'position'), (0, 1.0, 'position')):
        with pytest.raises(PololuError, match=name):
            pololu.mini_ssc(servo, position)  # type: ignore[arg-type]


Encoder = Callable[[int, int], bytes]
LIMITS: list[tuple[str, Encoder, str, int, int]] = [
    ('speed', pololu.set_speed, 'speed', 0, 127),
    ('7bit', pololu.set_position_7bit, 'position', 0, 127),
    ('8bit', pololu.set_position_8bit, 'position', 0, 255),
    ('absolute', pololu.set_position_absolute, 'half_us', 500, 5500),
    ('neutral', pololu.set_neutral, 'half_us', 500, 5500),
]


@pytest.mark.parametrize(('label', 'encode', 'name', 'low', 'high'), LIMITS,
                         ids=[lim[0] for lim in LIMITS])
def test_argument_limits(label: str, encode: Encoder, name: str, low: int, high: int) -> None:
    for value in (low, high):
        for servo in (0, 127):
            packet = encode(servo, value)
            assert packet[0] == 0x80 and all(b <= 0x7F for b in packet[1:])
    for value in (low - 1, high + 1):
        with pytest.raises(PololuError, match=rf'{name} must be in {low}\.\.{high}'):
            encode(0, value)
    for value in (float(low), True, None, str(low)):
        with pytest.raises(PololuError, match=f'{name} must be an integer'):
            encode(0, value)  # type: ignore[arg-type]
    for servo in (-1, 128):
        with pytest.raises(PololuError, match=r'servo must be in 0\.\.127'):
            encode(servo, low)
    with pytest.raises(PololuError, match='servo must be an integer'):
        encode(1.0, low)  # type: ignore[arg-type]


def test_set_parameters_limits() -> None:
    for range_ in (-1, 32):
        with pytest.raises(PololuError, match='range_'):
            pololu.set_parameters(0, on=True, range_=range_)
    with pytest.raises(PololuError, match='on must be a bool'):
        pololu.set_parameters(0, on=1)  # type: ignore[arg-type]
    with pytest.raises(PololuError, match='reverse must be a bool'):
        pololu.set_parameters(0, on=True, reverse=0)  # type: ignore[arg-type]
    with pytest.raises(PololuError, match='servo'):
        pololu.set_parameters(128, on=True)


def test_never_a_high_byte_after_start() -> None:
    rng = random.Random(1)
    for _ in range(2000):
        servo = rng.randrange(128)
        packet = rng.choice([
            pololu.set_parameters(servo, rng.random() < 0.5, rng.random() < 0.5,
                                  rng.randrange(32)),
            pololu.set_speed(servo, rng.randrange(128)),
            pololu.set_position_7bit(servo, rng.randrange(128)),
            pololu.set_position_8bit(servo, rng.randrange(256)),
            pololu.set_position_absolute(servo, rng.randrange(500, 5501)),
            pololu.set_neutral(servo, rng.randrange(500, 5501)),
        ])
        assert packet[:2] == b'\x80\x01' and max(packet[1:]) <= 0x7F


def test_pulse_us_to_half_us() -> None:
    assert pololu.pulse_us_to_half_us(1500.0) == 3000
    assert pololu.pulse_us_to_half_us(1500.24) == 3000
    assert pololu.pulse_us_to_half_us(1500.25) == 3001  # halves round up
    assert pololu.pulse_us_to_half_us(1500.74) == 3001
    assert pololu.pulse_us_to_half_us(1500.75) == 3002
    assert pololu.pulse_us_to_half_us(250.0) == 500
    assert pololu.pulse_us_to_half_us(2750) == 5500
    for bad in (249.99, 2750.01, -1500.0, math.nan, math.inf, -math.inf):
        with pytest.raises(PololuError, match='pulse_us'):
            pololu.pulse_us_to_half_us(bad)
    with pytest.raises(PololuError, match='pulse_us'):
        pololu.pulse_us_to_half_us('1500')  # type: ignore[arg-type]


# ---- decoder ------------------------------------------------------------------------------------
def random_packet(rng: random.Random) -> tuple[bytes, PololuCommand]:
    servo = rng.randrange(128)
    kind = rng.randrange(6)
    if kind == 0:
        on, reverse, range_ = rng.random() < 0.5, rng.random() < 0.5, rng.randrange(32)
        packet = pololu.set_parameters(servo, on, reverse, range_)
        return packet, PololuCommand(0, servo, (packet[4],))
    if kind in (1, 2):
        value = rng.randrange(128)
        encode = pololu.set_speed if kind == 1 else pololu.set_position_7bit
        return encode(servo, value), PololuCommand(kind, servo, (value,))
    value = rng.randrange(256) if kind == 3 else rng.randrange(500, 5501)
    encode = {3: pololu.set_position_8bit, 4: pololu.set_position_absolute,
              5: pololu.set_neutral}[kind]
    return encode(servo, value), PololuCommand(kind, servo, (value >> 7, value & 0x7F))


def feed_chunked(decoder: PololuDecoder, stream: bytes, rng: random.Random,
                 max_chunk: int = 9) -> list[PololuCommand]:
    out: list[PololuCommand] = []
    pos = 0
    while pos < len(stream):
        size = rng.randint(1, max_chunk)
        out += decoder.feed(stream[pos:pos + size])
        pos += size
    return out


def test_decoded_fields() -> None:
    decoder = PololuDecoder()
    stream = b''.join(packet for _, packet, _ in WORKED)
    stream += pololu.set_parameters(9, on=False, reverse=True, range_=3)
    got = decoder.feed(stream)
    assert [c.command for c in got] == [0, 1, 2, 3, 4, 4, 4, 5, 0]
    assert (got[0].on, got[0].reverse, got[0].range_, got[0].servo) == (True, False, 15, 0)
    assert (got[8].on, got[8].reverse, got[8].range_, got[8].servo) == (False, True, 3, 9)
    assert got[1].speed == 10 and got[1].on is None and got[1].half_us is None
    assert got[2].position == 64 and got[3].position == 200 and got[3].half_us is None
    assert [c.half_us for c in got[4:8]] == [2000, 3000, 4000, 3000]
    assert got[5].pulse_us == 1500.0 and got[0].pulse_us is None
    assert got[0].position is None and got[4].position is None and got[4].speed is None
    assert [c.to_bytes() for c in got[:8]] == [packet for _, packet, _ in WORKED]
    assert (decoder.commands, decoder.bad_bytes, decoder.pending) == (9, 0, 0)


def test_decoder_round_trip_any_chunking() -> None:
    rng = random.Random(11)
    pairs = [random_packet(rng) for _ in range(3000)]
    assert {c.command for _, c in pairs} == set(range(6))
    stream = b''.join(packet for packet, _ in pairs)
    for max_chunk in (1, 7, 64):
        decoder = PololuDecoder()
        got = feed_chunked(decoder, stream, rng, max_chunk)
        assert got == [c for _, c in pairs]
        assert [c.to_bytes() for c in got] == [packet for packet, _ in pairs]
        assert (decoder.commands, decoder.bad_bytes, decoder.pending) == (len(pairs), 0, 0)


def test_incomplete_packet_waits() -> None:
    decoder = PololuDecoder()
    packet = pololu.set_position_absolute(3, 3000)
    assert decoder.feed(packet[:5]) == [] and decoder.pending == 5
    assert decoder.feed(packet[5:]) == [PololuCommand(4, 3, (0x17, 0x38))]


def test_resync_after_garbage_without_start_bytes() -> None:
    """Garbage between packets (any byte but 0x80) is thrown away, byte for byte, and every
    packet after it is recovered."""
    rng = random.Random(5)
    pairs = [random_packet(rng) for _ in range(1000)]
    stream = bytearray()
    garbage_total = 0
    for packet, _ in pairs:
        if rng.random() < 0.3:
            garbage = bytes(rng.choice([b for b in range(256) if b != 0x80])
                            for _ in range(rng.randint(1, 12)))
            stream += garbage
            garbage_total += len(garbage)
        stream += packet
    decoder = PololuDecoder()
    assert feed_chunked(decoder, bytes(stream), rng) == [c for _, c in pairs]
    assert decoder.bad_bytes == garbage_total


def is_subsequence(needle: list[PololuCommand], haystack: list[PololuCommand]) -> bool:
    it = iter(haystack)
    return all(any(x == y for y in it) for x in needle)


def test_garbage_with_start_bytes_costs_at_most_the_packet_it_overlaps() -> None:
    """Garbage of any bytes (0x80 often) goes in at random places, also inside packets: every
    packet whose bytes stayed together is still decoded, in order. A bogus 0x80 can add commands
    of its own (garbage that happens to frame), never hide a later packet."""
    rng = random.Random(9)
    pairs = [random_packet(rng) for _ in range(2000)]
    stream = bytearray()
    intact: list[PololuCommand] = []
    hit = 0
    for packet, command in pairs:
        if rng.random() < 0.25:
            garbage = bytes(rng.choice([0x80, 0x01, rng.randrange(256)])
                            for _ in range(rng.randint(1, 8)))
            cut = rng.randrange(len(packet) + 1)  # 0 or len: between packets
            stream += packet[:cut] + garbage + packet[cut:]
            if cut in (0, len(packet)):
                intact.append(command)
            else:
                hit += 1
        else:
            stream += packet
            intact.append(command)
    assert hit > 100
    decoder = PololuDecoder()
    got = feed_chunked(decoder, bytes(stream), rng)
    assert is_subsequence(intact, got)
    assert len(got) >= len(intact)
    assert decoder.bad_bytes > 0


def test_bad_bytes_abort_the_packet() -> None:
    good = pololu.set_position_absolute(0, 3000)
    decoder = PololuDecoder()
    # device 0x02 (servo-number configuration, or a whole packet for device 2), an unknown
    # command 6, a data byte > 0x7F
    for bad in (b'\x80\x02\x00', b'\x80\x02\x04\x00\x17\x38', b'\x80\x01\x06\x00\x00',
                b'\x80\x01\x04\x00\x90\x38'):
        assert decoder.feed(bad + good) == [PololuCommand(4, 0, (0x17, 0x38))]
    assert decoder.bad_bytes == 3 + 6 + 5 + 6
    # a 0x80 inside a packet starts a new one: only the interrupted bytes are lost
    assert decoder.feed(good[:4] + good) == [PololuCommand(4, 0, (0x17, 0x38))]
    assert decoder.bad_bytes == 20 + 4
    assert decoder.commands == 5


def test_to_bytes_checks_ranges() -> None:
    with pytest.raises(PololuError, match='half_us'):
        PololuCommand(4, 0, (0x7F, 0x7F)).to_bytes()
    with pytest.raises(PololuError, match='data1'):
        PololuCommand(3, 0, (2, 0)).to_bytes()
    with pytest.raises(PololuError, match='unknown command'):
        PololuCommand(6, 0, (0,)).to_bytes()

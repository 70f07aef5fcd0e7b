"""RSP/1 PIC telemetry (hardware.md §5): CRC, golden frames, parser rules, fuzz, seq and time."""

import random
import struct

import pytest

from robosalmon_ros.board import pic_telemetry as t
from robosalmon_ros.board.pic_telemetry import (
    ErrorReport,
    Frame,
    Heading,
    Hello,
    PotSample,
    TelemetryError,
    TelemetryParser,
)

# hardware.md §5.1 test vectors
POT_VECTORS = [
    ((0, 0, 512, 0), 'a5 5a 01 01 08 00 00 00 00 00 00 02 00 9e 2c'),
    ((1, 1_000_000, 1023, 0), 'a5 5a 01 01 08 01 40 42 0f 00 ff 03 00 5a ce'),
    ((255, 0xFFFFFFFF, 0, 1), 'a5 5a 01 01 08 ff ff ff ff ff 00 00 01 50 2e'),
]


def test_crc_check_value() -> None:
    assert t.crc16_ccitt_false(b'123456789') == 0x29B1
    assert t.crc16_ccitt_false(b'') == 0xFFFF
    # continuing a CRC over a split buffer gives the CRC of the whole
    assert t.crc16_ccitt_false(b'6789', t.crc16_ccitt_false(b'12345')) == 0x29B1


def test_constants() -> None:
    assert (t.SYNC, t.VERSION, t.MAX_LEN, t.ADC_MAX) == (b'\xa5\x5a', 1, 32, 1023)
    assert (t.MSG_POT_SAMPLE, t.MSG_HELLO, t.MSG_HEADING, t.MSG_ERROR) == (1, 2, 3, 0x7F)


@pytest.mark.parametrize(('fields', 'expected'), POT_VECTORS)
def test_pot_sample_vectors(fields: tuple[int, int, int, int], expected: str) -> None:
    frame = bytes.fromhex(expected)
    assert t.encode_pot_sample(*fields) == frame
    parser = TelemetryParser()
    assert parser.feed(frame) == [Frame(t.MSG_POT_SAMPLE, PotSample(*fields), fields[1])]


def test_other_vectors() -> None:
    # built by hand: header 01 <type> <len>, little-endian payload, CRC low byte first
    hello = t.encode_hello(0x0102, 200, 5000, 0x0C)
    body = bytes.fromhex('01 02 07' '02 01' 'c8 00' '88 13' '0c')
    assert hello == t.SYNC + body + struct.pack('<H', t.crc16_ccitt_false(body))
    heading = t.encode_heading(7, 0x01020304, -18000, -1, 1)
    body = bytes.fromhex('01 03 0a' '07' '04 03 02 01' 'b0 b9' 'ff ff' '01')
    assert heading == t.SYNC + body + struct.pack('<H', t.crc16_ccitt_false(body))
    error = t.encode_error(3, 'adc')
    body = bytes.fromhex('01 7f 04' '03' '61 64 63')
    assert error == t.SYNC + body + struct.pack('<H', t.crc16_ccitt_false(body))
    assert len(hello) == 14 and len(heading) == 17 and len(t.encode_error(0, '')) == 8


ROUND_TRIP: list[tuple[t.Payload, int, int | None]] = [
    (PotSample(3, 123_456, 700, 0b110), t.MSG_POT_SAMPLE, 123_456),
    (Heading(9, 123_500, 17999, -32768, 1), t.MSG_HEADING, 123_500),
    (Heading(10, 123_600, -18000, 32767, 0), t.MSG_HEADING, 123_600),
    (Hello(65535, 200, 4096, 0), t.MSG_HELLO, None),
    (ErrorReport(255, 'x' * 31), t.MSG_ERROR, None),
    (ErrorReport(0, ''), t.MSG_ERROR, None),
]


def test_round_trip_all_types() -> None:
    stream = b''.join(t.encode_payload(p) for p, _, _ in ROUND_TRIP)
    parser = TelemetryParser()
    assert parser.feed(stream) == [Frame(kind, p, when) for p, kind, when in ROUND_TRIP]
    assert (parser.frames, parser.bad_crc, parser.rejected, parser.skipped_bytes) == (6, 0, 0, 0)
    assert (parser.drops, parser.hellos, parser.resets, parser.pending) == (0, 1, 0, 0)


def test_encoder_limits() -> None:
    cases = [
        (lambda: t.encode_pot_sample(256, 0, 0), 'seq'),
        (lambda: t.encode_pot_sample(-1, 0, 0), 'seq'),
        (lambda: t.encode_pot_sample(0, 2**32, 0), 't_us'),
        (lambda: t.encode_pot_sample(0, -1, 0), 't_us'),
        (lambda: t.encode_pot_sample(0, 0, 1024), 'adc'),
        (lambda: t.encode_pot_sample(0, 0, 512.0), 'adc'),  # type: ignore[arg-type]
        (lambda: t.encode_pot_sample(0, 0, True), 'adc'),  # type: ignore[arg-type]
        (lambda: t.encode_pot_sample(0, 0, 0, 8), 'reserved'),
        (lambda: t.encode_heading(0, 0, 18001, 0), 'yaw_cdeg'),
        (lambda: t.encode_heading(0, 0, -18001, 0), 'yaw_cdeg'),
        (lambda: t.encode_heading(0, 0, 0, 32768), 'yaw_rate_cdeg_s'),
        (lambda: t.encode_heading(0, 0, 0, 0, 2), 'reserved'),
        (lambda: t.encode_hello(65536, 0, 0), 'fw_version'),
        (lambda: t.encode_hello(0, -1, 0), 'tick_hz'),
        (lambda: t.encode_hello(0, 0, 70000), 'adc_vref_mv'),
        (lambda: t.encode_hello(0, 0, 0, 0x10), 'reserved'),
        (lambda: t.encode_error(256, ''), 'code'),
        (lambda: t.encode_error(0, 'x' * 32), 'at most 31'),
        (lambda: t.encode_error(0, 'café'), 'ASCII'),
        (lambda: t.encode_frame(256, b''), 'msg_type'),
        (lambda: t.encode_frame(1, bytes(33)), 'MAX_LEN'),
    ]
    for call, word in cases:
        with pytest.raises(TelemetryError, match=word):
            call()


# ---- parser rules -------------------------------------------------------------------------------
def test_lone_trailing_sync_byte_is_kept() -> None:
    frame = t.encode_pot_sample(1, 10, 20)
    parser = TelemetryParser()
    assert parser.feed(b'\x00\x11' + frame[:1]) == []
    assert (parser.skipped_bytes, parser.pending) == (2, 1)
    assert parser.feed(frame[1:]) == [Frame(1, PotSample(1, 10, 20), 10)]
    # a trailing byte that is not A5 is dropped at once
    assert parser.feed(b'\x5a') == [] and parser.pending == 0 and parser.skipped_bytes == 3


def test_bad_header_drops_one_byte() -> None:
    """A fake sync claiming len 33, or version 2, just before a real frame: only one byte is
    dropped per try, so the real frame right behind survives."""
    frame = t.encode_pot_sample(1, 10, 20)
    for fake in (b'\xa5\x5a\x01\x01\x21', b'\xa5\x5a\x02\x01\x08'):
        parser = TelemetryParser()
        assert parser.feed(fake + frame) == [Frame(1, PotSample(1, 10, 20), 10)]
        assert (parser.bad_header, parser.skipped_bytes, parser.bad_crc) == (1, 5, 0)


def test_false_sync_inside_a_payload_does_not_swallow_the_next_frame() -> None:
    """A5 5A 01 01 20 inside garbage announces a 32-byte frame that would cover the real one:
    the CRC fails and one byte is dropped, not 39."""
    frame = t.encode_pot_sample(2, 30, 40)
    parser = TelemetryParser()
    got = parser.feed(b'\xa5\x5a\x01\x01\x20' + frame + bytes(20))
    assert got == [Frame(1, PotSample(2, 30, 40), 30)]
    assert parser.bad_crc == 1 and parser.skipped_bytes == 5 + 20


def test_bad_crc_counted() -> None:
    frame = bytearray(t.encode_pot_sample(1, 10, 20))
    frame[8] ^= 0x10
    parser = TelemetryParser()
    assert parser.feed(bytes(frame) + t.encode_pot_sample(2, 20, 20)) == [
        Frame(1, PotSample(2, 20, 20), 20)]
    assert (parser.bad_crc, parser.skipped_bytes, parser.frames) == (1, 15, 1)


def test_field_checks_reject() -> None:
    """CRC-good frames that fail the field checks are counted as rejected and skipped whole."""
    bad = [
        t.encode_frame(t.MSG_POT_SAMPLE, struct.pack('<BIHB', 0, 0, 1024, 0)),  # adc > 1023
        t.encode_frame(t.MSG_POT_SAMPLE, struct.pack('<BIHB', 0, 0, 0x8000, 0)),  # bit 15
        t.encode_frame(t.MSG_POT_SAMPLE, struct.pack('<BIHB', 0, 0, 5, 0x08)),  # reserved flag
        t.encode_frame(t.MSG_POT_SAMPLE, struct.pack('<BIHBB', 0, 0, 5, 0, 0)),  # 9 bytes
        t.encode_frame(t.MSG_POT_SAMPLE, struct.pack('<BIH', 0, 0, 5)),  # 7 bytes
        t.encode_frame(t.MSG_HEADING, struct.pack('<BIhhB', 0, 0, 18001, 0, 0)),  # yaw
        t.encode_frame(t.MSG_HEADING, struct.pack('<BIhhB', 0, 0, -18001, 0, 0)),
        t.encode_frame(t.MSG_HEADING, struct.pack('<BIhhB', 0, 0, 0, 0, 2)),  # reserved flag
        t.encode_frame(t.MSG_HEADING, struct.pack('<BIhh', 0, 0, 0, 0)),  # 9 bytes
        t.encode_frame(t.MSG_HELLO, struct.pack('<HHHB', 1, 100, 5000, 0x10)),  # reserved
        t.encode_frame(t.MSG_HELLO, struct.pack('<HHH', 1, 100, 5000)),  # 6 bytes
        t.encode_frame(t.MSG_ERROR, b''),  # no code
        t.encode_frame(t.MSG_ERROR, b'\x01\xff'),  # not ASCII
        t.encode_frame(0x04, b''),  # unknown types
        t.encode_frame(t.MSG_REQUEST_HELLO, b''),
    ]
    good = t.encode_pot_sample(0, 5, 1023)
    parser = TelemetryParser()
    assert parser.feed(b''.join(bad) + good) == [Frame(1, PotSample(0, 5, 1023), 5)]
    assert (parser.rejected, parser.bad_crc, parser.frames) == (len(bad), 0, 1)
    assert parser.skipped_bytes == sum(len(b) for b in bad)


def test_truncated_frames() -> None:
    """A frame cut short and followed by the next costs only itself; one cut at the end of the
    stream waits (less than one frame is buffered)."""
    frames = [t.encode_pot_sample(i, 100 * i, i) for i in range(4)]
    parser = TelemetryParser()
    got = parser.feed(frames[0] + frames[1][:9] + frames[2] + frames[3][:14])
    assert got == [Frame(1, PotSample(i, 100 * i, i), 100 * i) for i in (0, 2)]
    assert parser.pending == 14 and parser.drops == 1
    assert parser.feed(frames[3][14:]) == [Frame(1, PotSample(3, 300, 3), 300)]
    # the cut frame's 9 bytes: its sync and header are retried byte by byte
    assert parser.skipped_bytes == 9 and parser.bad_crc == 1


def test_duplicated_frame_counts_255_drops() -> None:
    """A duplicate is accepted again (it is a good frame) and its seq looks like a wrap-around
    gap of 255: drops += 255. Documented in TelemetryParser."""
    a, b = t.encode_pot_sample(7, 1000, 1), t.encode_pot_sample(8, 2000, 2)
    parser = TelemetryParser()
    got = parser.feed(a + a + b)
    assert [f.payload for f in got] == [PotSample(7, 1000, 1), PotSample(7, 1000, 1),
                                        PotSample(8, 2000, 2)]
    assert parser.drops == 255 and parser.frames == 3


def test_seq_gaps_per_type() -> None:
    parser = TelemetryParser()
    stream = b''.join([
        t.encode_pot_sample(250, 1, 0),
        t.encode_heading(0, 2, 0, 0),
        t.encode_pot_sample(251, 3, 0),
        t.encode_heading(1, 4, 0, 0),  # the two types interleave without gaps
        t.encode_pot_sample(254, 5, 0),  # 252, 253 lost
        t.encode_pot_sample(1, 6, 0),  # 255, 0 lost (across the u8 wrap)
        t.encode_heading(5, 7, 0, 0),  # 2, 3, 4 lost
        t.encode_error(1, 'no seq'),
    ])
    assert len(parser.feed(stream)) == 8
    assert parser.drops == 2 + 2 + 3


def test_hello_clears_seq_and_counts_resets() -> None:
    parser = TelemetryParser()
    frames = parser.feed(t.encode_pot_sample(10, 1000, 0) + t.encode_hello(1, 100, 5000)
                         + t.encode_pot_sample(0, 2000, 0) + t.encode_pot_sample(1, 3000, 0))
    assert len(frames) == 4 and parser.drops == 0 and parser.resets == 0 and parser.hellos == 1
    # a plain HELLO keeps the clock: the PIC may send one every second
    assert [f.t_us_unwrapped for f in frames] == [1000, None, 2000, 3000]
    parser.feed(t.encode_hello(1, 100, 5000, t.HELLO_FLAG_BROWN_OUT)
                + t.encode_pot_sample(50, 10, 0) + t.encode_hello(1, 100, 5000, t.HELLO_FLAG_BOOT)
                + t.encode_hello(1, 100, 5000, 0x0C) + t.encode_pot_sample(51, 20, 0))
    assert (parser.resets, parser.hellos, parser.drops) == (3, 4, 0)
    assert parser.feed(t.encode_pot_sample(53, 30, 0))[0].t_us_unwrapped == 30
    assert parser.drops == 1


def test_timestamp_unwrap() -> None:
    wrap = 2**32
    parser = TelemetryParser()
    raw = [wrap - 3000, wrap - 1000, 500, 2500]
    stream = b''.join(t.encode_pot_sample(i, r, 0) for i, r in enumerate(raw))
    # a HEADING sampled before the wrap but sent after it, then one after
    stream += t.encode_heading(0, wrap - 500, 0, 0) + t.encode_heading(1, 3000, 0, 0)
    stream += t.encode_pot_sample(4, 4000, 0)
    times = [f.t_us_unwrapped for f in parser.feed(stream)]
    assert times == [wrap - 3000, wrap - 1000, wrap + 500, wrap + 2500, wrap - 500,
                     wrap + 3000, wrap + 4000]
    # a second wrap, in two steps of 2^31 - 1 us (the largest step still taken as forward)
    step = 2**31 - 1
    got = parser.feed(t.encode_pot_sample(5, (4000 + step) % wrap, 0)
                      + t.encode_pot_sample(6, (4000 + 2 * step) % wrap, 0))
    assert [f.t_us_unwrapped for f in got] == [wrap + 4000 + step, wrap + 4000 + 2 * step]
    # a backwards step of exactly 2^31 is not a wrap (only more than 2^31 is)
    base = wrap + 4000 + 2 * step
    got = parser.feed(t.encode_pot_sample(7, (base - 2**31) % wrap, 0))
    assert got[0].t_us_unwrapped == base - 2**31
    # a reset HELLO restarts the unwrapping
    got = parser.feed(t.encode_hello(1, 100, 5000, t.HELLO_FLAG_BOOT)
                      + t.encode_pot_sample(0, 77, 0))
    assert [f.t_us_unwrapped for f in got] == [None, 77]


# ---- fuzz ---------------------------------------------------------------------------------------
def random_payload(rng: random.Random, seqs: dict[str, int], t_us: int) -> t.Payload:
    roll = rng.random()
    if roll < 0.6:
        seqs['pot'] = (seqs['pot'] + 1) % 256
        return PotSample(seqs['pot'], t_us, rng.randrange(1024), rng.randrange(8))
    if roll < 0.95:
        seqs['heading'] = (seqs['heading'] + 1) % 256
        return Heading(seqs['heading'], t_us, rng.randint(-18000, 18000),
                       rng.randint(-32768, 32767), rng.randrange(2))
    text = ''.join(rng.choice('abcdefgh Z') for _ in range(rng.randrange(32)))
    return ErrorReport(rng.randrange(256), text)


def test_fuzz_no_corrupt_frame_accepted() -> None:
    """§5.2: 2000 frames, 5 % with one random bit flipped, 5 % followed by 1..19 garbage bytes,
    fed in random 1..40-byte chunks. Every accepted frame is one sent intact; every intact frame
    is recovered, in order (single-bit errors are always caught by the CRC, and the parser never
    drops more than one byte at a bad header or CRC, so garbage and a broken frame cost only
    themselves). The test is seeded: it checks fixed streams, so it cannot flake."""
    for seed in range(3):
        rng = random.Random(seed)
        seqs = {'pot': 0, 'heading': 0}
        stream = bytearray()
        sent_intact: list[t.Payload] = []
        timed: dict[type, list[bool]] = {PotSample: [], Heading: []}  # intact, per type
        t_us = 2**32 - 5_000_000  # the clock wraps during the run
        for _ in range(2000):
            t_us = (t_us + rng.randrange(1000, 10000)) % 2**32
            payload = random_payload(rng, seqs, t_us)
            frame = bytearray(t.encode_payload(payload))
            intact = True
            if rng.random() < 0.05:
                bit = rng.randrange(8 * len(frame))
                frame[bit // 8] ^= 1 << (bit % 8)
                intact = False
            else:
                sent_intact.append(payload)
            if not isinstance(payload, ErrorReport):
                timed[type(payload)].append(intact)
            stream += frame
            if rng.random() < 0.05:
                stream += bytes(rng.randrange(256) for _ in range(rng.randint(1, 19)))
        parser = TelemetryParser()
        got: list[Frame] = []
        pos = 0
        while pos < len(stream):
            size = rng.randint(1, 40)
            got += parser.feed(bytes(stream[pos:pos + size]))
            assert parser.pending < t.MAX_FRAME_LEN
            pos += size
        assert [f.payload for f in got] == sent_intact
        assert parser.frames == len(sent_intact) and parser.rejected == 0
        # drops: the lost frames of each type between its first and last frame received
        lost = 0
        for flags in timed.values():
            first, last = flags.index(True), len(flags) - flags[::-1].index(True)
            lost += flags[first:last].count(False)
        assert parser.drops == lost > 50
        assert parser.bad_crc > 0
        accepted_bytes = sum(len(t.encode_payload(f.payload)) for f in got)
        assert accepted_bytes + parser.skipped_bytes + parser.pending == len(stream)
        times = [f.t_us_unwrapped for f in got if f.t_us_unwrapped is not None]
        assert times == sorted(times) and times[-1] > 2**32  # unwrapped across the wrap


def test_byte_at_a_time_equals_one_feed() -> None:
    rng = random.Random(42)
    stream = bytearray()
    for i in range(300):
        stream += t.encode_pot_sample(i % 256, 1000 * i, rng.randrange(1024))
        if i % 7 == 0:
            stream += bytes(rng.randrange(256) for _ in range(rng.randint(1, 19)))
            stream += b'\xa5\x5a\x01'  # a dangling false sync
        if i % 11 == 0:
            stream[-3] ^= 0x40
        if i % 50 == 0:
            stream += t.encode_hello(1, 100, 5000, t.HELLO_FLAG_BROWN_OUT if i else 0)
    whole, single = TelemetryParser(), TelemetryParser()
    frames_whole = whole.feed(bytes(stream))
    frames_single = [f for b in stream for f in single.feed(bytes((b,)))]
    assert frames_single == frames_whole and len(frames_whole) > 250
    counters = ('frames', 'bad_crc', 'bad_header', 'rejected', 'skipped_bytes', 'drops',
                'hellos', 'resets', 'pending')
    assert [getattr(single, c) for c in counters] == [getattr(whole, c) for c in counters]
    assert whole.bad_crc > 0 and whole.resets == 5

"""A bounded fuzz of the bag reader (issue 14): bit flips, random bytes, cuts and deleted bytes
in real MCAP files from our BagWriter. Every case: no exception but BagError, no hang, every
message of an undamaged chunk read back identical (found again after a shift, too), nothing
altered read, and a named problem whenever a message is lost. Some cases also go through the
report and recover, and rosbags reads the recovered copy. Seeded: a failing case names its
seed and number, and reruns alone the same way. Bounded by count and by time."""

import random
import signal
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from bag_helpers import chunk_messages, write_bag
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from robosalmon_ros.bag.reader import open_bag
from robosalmon_ros.bag.recover import recover
from robosalmon_ros.bag.report import write_report
from robosalmon_ros.bag.writer import BagError

SEED = 14
MIN_CASES = 40  # always run, whatever the time
MAX_CASES = 300
TIME_BUDGET_S = 20.0  # then stop, after MIN_CASES
CASE_TIMEOUT_S = 30  # one read that takes longer is a hang
EVERY_REPORT = 20  # every n-th case also goes through report and recover

Msg = tuple[str, int, int, bytes]


class HangError(Exception):
    """A read that does not answer within its deadline."""


@contextmanager
def deadline(seconds: int) -> Iterator[None]:
    def expire(_signum: int, _frame: object) -> None:
        raise HangError(f'no answer within {seconds} s')

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def mutate(rng: random.Random, data: bytes) -> tuple[bytes, list[tuple[int, int]], int, str]:
    """(damaged bytes, the damaged ranges of the original, bytes deleted at the last range's
    start (0: none), what was done)."""
    out = bytearray(data)
    kind = rng.choice(('flips', 'bytes', 'cut', 'delete', 'flips+cut'))
    ranges: list[tuple[int, int]] = []
    deleted = 0
    if 'flips' in kind:
        for _ in range(rng.randrange(1, 9)):
            pos = rng.randrange(len(out))
            out[pos] ^= 1 << rng.randrange(8)
            ranges.append((pos, pos + 1))
    if kind == 'bytes':
        pos = rng.randrange(len(out))
        run = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 65)))
        out[pos:pos + len(run)] = run
        ranges.append((pos, pos + len(run)))
    if 'cut' in kind:
        at = rng.randrange(8, len(out))
        del out[at:]
        ranges.append((at, len(data)))
    if kind == 'delete':
        at = rng.randrange(8, len(out) - 16)
        deleted = rng.randrange(1, 17)
        del out[at:at + deleted]
        ranges.append((at, at + deleted))
    return bytes(out), ranges, deleted, kind


def hit(ranges: list[tuple[int, int]], start: int, end: int) -> bool:
    return any(a < end and start < b for a, b in ranges)


@pytest.fixture(scope='module')
def originals(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two bags: 7 chunks, and 25 smaller ones."""
    out = []
    for name, chunk_bytes in (('seven', 512 * 1024), ('many', 128 * 1024)):
        folder = tmp_path_factory.mktemp('fuzz') / name
        write_bag(folder, 3000, ('waypoints', 'odom', 'command', 'state'), chunk_size=chunk_bytes)
        out.append(folder / f'{name}_0.mcap')
    return out


def test_fuzzed_bags_read_every_intact_chunk(tmp_path: Path, originals: list[Path]) -> None:
    rng = random.Random(SEED)
    sources = [(p, p.read_bytes(), chunk_messages(p)) for p in originals]
    tally: Counter[str] = Counter()
    started = time.monotonic()
    case = 0
    while case < MAX_CASES and (case < MIN_CASES
                                or time.monotonic() - started < TIME_BUDGET_S):
        case += 1
        source, data, chunks = sources[case % len(sources)]
        damaged, ranges, deleted, kind = mutate(rng, data)
        label = f'case {case} (seed {SEED}, {kind} {ranges} in {source.name})'
        path = tmp_path / f'case{case % 4}.mcap'
        path.write_bytes(damaged)
        summary_at = chunks[-1][0] + chunks[-1][1]  # the data after the last chunk
        definitions_intact = not hit(ranges, chunks[0][0], chunks[0][0] + chunks[0][1]) or (
            not hit(ranges, summary_at, len(data)))
        try:
            with deadline(CASE_TIMEOUT_S):
                bag = open_bag(path)
                read: list[Msg] = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data)
                                   for m in bag.messages()]
        except BagError:
            tally['bag error'] += 1
            continue
        except HangError:
            pytest.fail(f'{label}: hang')
        except Exception as exc:
            pytest.fail(f'{label}: crash {type(exc).__name__}: {exc}')
        every = [m for _, _, msgs in chunks for m in msgs]
        intact = [m for off, length, msgs in chunks
                  if not hit(ranges, off, off + length + (deleted if off >= ranges[-1][0]
                                                           else 0)) for m in msgs]
        # nothing altered: what is read was written; all of it when nothing is missing
        assert not Counter(read) - Counter(every), f'{label}: altered messages read'
        assert [m[1] for m in read] == sorted(m[1] for m in read), f'{label}: out of order'
        if len(read) < len(every):
            assert bag.problems, f'{label}: {len(every) - len(read)} messages lost, unnamed'
        if definitions_intact:
            lost = Counter(intact) - Counter(read)
            assert not lost, f'{label}: {sum(lost.values())} intact messages not read back'
        tally['read'] += 1
        tally['lossless' if len(read) == len(every) else 'lossy'] += 1
        if case % EVERY_REPORT == 0:
            with deadline(3 * CASE_TIMEOUT_S):
                write_report(path, tmp_path / f'report{case}', ['fuzz'])
                if not read:
                    continue
                recover(path, tmp_path / f'recovered{case}')
                store = get_typestore(Stores.ROS2_KILTED)
                with AnyReader([tmp_path / f'recovered{case}'], default_typestore=store) as r:
                    copied = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]
            typed = {t.name for t in bag.topics.values() if t.type}  # recover needs a type
            assert copied == [(t, log, d) for t, log, _, d in read if t in typed], (
                f'{label}: recovered copy')
            tally['reported and recovered'] += 1
    print(f'fuzzed {case} cases: {dict(tally)}; crashes 0, hangs 0, intact messages lost 0')
    assert tally['read'] > 0, tally

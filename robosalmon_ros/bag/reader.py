"""Reading bags: a rosbag2 folder (``metadata.yaml`` and its ``.mcap`` files) or a bare ``.mcap``.

What can be read is read, and what could not is said in :attr:`Bag.problems`:
* a folder without a readable ``metadata.yaml`` is read from the ``.mcap`` files in it;
* every file is scanned record by record when it is opened. Each chunk is decompressed (within
  bounds) and checked against its CRC, so a damaged chunk is named and skipped and every intact
  chunk after it is still read: the scan finds the next chunk by its header (or the summary's
  chunk index), not by the damaged record's length. The summary section, checked against the
  footer's CRC, adds the chunks and channel definitions the scan could not reach;
* a file without a summary section (a recorder killed before it finalized, a truncated copy)
  is read the same way, and said to be unfinalized (what ``robosalmon recover`` indexes);
* unknown message types are the player's and the report's concern, not the reader's.

No rclpy here: the bytes stay serialized (CDR). Times are integer nanoseconds.
"""

import heapq
import io
import mmap
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import lz4.frame  # type: ignore[import-untyped]
import yaml
import zstandard
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Footer, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.units import NS_PER_S

MAGIC = b'\x89MCAP0\r\n'
RECORD_HEAD = struct.Struct('<BQ')  # opcode, length of the body
FOOTER = struct.Struct('<BQQQI')  # opcode, length, summary start, summary offset start, CRC
MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
CHUNK_HEAD = struct.Struct('<QQQII')  # start, end, uncompressed size, CRC, compression length
CHUNK_FIXED_BYTES = CHUNK_HEAD.size + 8  # and the data length after the compression name
COMPRESSIONS = ('', 'lz4', 'zstd')
# a chunk claiming more than this uncompressed is damaged (the writers make 1 MiB chunks); it
# bounds what one damaged length field can make the reader allocate
MAX_CHUNK_BYTES = 1 << 30
KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
MAX_METADATA_BYTES = 16 << 20  # rosbag2's metadata.yaml is a few kB


class BagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass(frozen=True)
class BagTopic:
    """A recorded topic: ROS type ``pkg/msg/Type``, the publishers' QoS as recorded (rosbag2
    YAML), the type hash, the schema text (``ros2msg``) and how many messages were read."""

    name: str
    type: str
    offered_qos_profiles: str
    type_hash: str
    definition: str
    count: int


class RecordError(RoboSalmonError):
    """A record that does not parse (a damaged length, a cut, a bad string)."""


@dataclass
class _Chunk:
    """A chunk found in a file: where, its log times (of its messages when intact, else its
    header's) and, when intact, how many messages of each channel it holds."""

    offset: int
    start_ns: int
    end_ns: int
    counts: dict[int, int] | None  # None: damaged
    reason: str = ''


@dataclass
class _File:
    path: Path
    complete: bool  # finalized and undamaged: a valid summary and every chunk intact
    chunks: list[_Chunk]
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    loose: list[tuple[int, int, int, BagMessage]]  # outside chunks: log time, offset, channel

    @property
    def topics(self) -> dict[str, BagTopic]:
        counts: dict[int, int] = {}
        for chunk in self.chunks:
            for cid, n in (chunk.counts or {}).items():
                counts[cid] = counts.get(cid, 0) + n
        for _, _, cid, _ in self.loose:
            counts[cid] = counts.get(cid, 0) + 1
        out: dict[str, BagTopic] = {}
        for cid, channel in self.channels.items():
            known = out.get(channel.topic)
            topic = _topic(channel, self.schemas.get(channel.schema_id), counts.get(cid, 0))
            out[channel.topic] = topic if known is None else BagTopic(
                known.name, known.type, known.offered_qos_profiles, known.type_hash,
                known.definition, known.count + topic.count)
        return out


@dataclass
class Bag:
    """An opened bag. ``messages()`` iterates in log-time order across the files."""

    path: Path
    files: list[_File] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def topics(self) -> dict[str, BagTopic]:
        merged: dict[str, BagTopic] = {}
        for f in self.files:
            for name, topic in f.topics.items():
                known = merged.get(name)
                merged[name] = topic if known is None else BagTopic(
                    name, known.type, known.offered_qos_profiles, known.type_hash,
                    known.definition, known.count + topic.count)
        return merged

    @property
    def complete(self) -> bool:
        return all(f.complete for f in self.files)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The messages of the intact chunks in log-time order; a chunk that no longer reads
        back (the file changed since it was opened) is skipped with a line in ``problems``."""
        wanted = None if topics is None else set(topics)
        streams = [_file_messages(f, wanted, self.problems) for f in self.files]
        yield from heapq.merge(*streams, key=lambda msg: msg.log_time_ns)


def open_bag(path: Path) -> Bag:
    """Open a rosbag2 folder or an ``.mcap`` file; raises BagError when nothing can be read."""
    path = Path(path)
    bag = Bag(path)
    if path.is_dir():
        mcaps = _bag_files(path, bag.problems)
    elif path.is_file():
        mcaps = [path]
    else:
        raise BagError(f'no bag at {path}')
    for file in mcaps:
        bag.files.append(_open_file(file, bag.problems))
    return bag


def _file_names(meta: Path) -> list[str]:
    """The ``relative_file_paths`` of a rosbag2 ``metadata.yaml``.

    Raises:
        BagError: the file is not that (binary, nested too deep, other keys, other storage).
    """
    try:
        if meta.stat().st_size > MAX_METADATA_BYTES:
            raise BagError(f'{meta.stat().st_size} bytes, not a metadata file')
        doc = yaml.safe_load(meta.read_bytes().decode('utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:
        # RecursionError: a document nested deeper than the parser's recursion allows
        raise BagError(f'{type(exc).__name__}: {str(exc)[:120]}') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError('no rosbag2_bagfile_information mapping')
    storage = info.get('storage_identifier', 'mcap')
    if storage != 'mcap':
        raise BagError(f'storage {str(storage)[:40]!r} is not mcap')
    names = info.get('relative_file_paths')
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise BagError('relative_file_paths is not a list of file names')
    for name in names:
        # a bag's files are in its folder: a name from the file never reaches elsewhere
        if Path(name).is_absolute() or '..' in Path(name).parts:
            raise BagError(f'{name[:80]!r} is not a file of the bag folder')
    return names


def _bag_files(folder: Path, problems: list[str]) -> list[Path]:
    meta = folder / 'metadata.yaml'
    if meta.is_file():
        try:
            names = _file_names(meta)
        except BagError as exc:
            problems.append(f'{meta} is unreadable ({exc}): reading the .mcap files found')
        else:
            files = [folder / n for n in names]
            missing = [str(f) for f in files if not f.is_file()]
            if missing:
                problems.append(f'{meta} names missing files: {", ".join(missing)}')
            present = [f for f in files if f.is_file()]
            if present:
                return present
    else:
        problems.append(f'no metadata.yaml in {folder}: reading the .mcap files found there')
    found = sorted(folder.glob('*.mcap'))
    if not found:
        raise BagError(f'{folder} holds no .mcap file')
    return found


def _topic(channel: Channel, schema: Schema | None, count: int) -> BagTopic:
    return BagTopic(
        name=channel.topic,
        type=schema.name if schema is not None else '',
        offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
        type_hash=channel.metadata.get('topic_type_hash', ''),
        definition=schema.data.decode(errors='replace') if schema is not None else '',
        count=count,
    )


# --- records -----------------------------------------------------------------------------------

class _Cursor:
    """Strict reads from one record's body: nothing past its end."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise RecordError(f'a field of {n} bytes runs past its record')
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def uint(self, size: int) -> int:
        return int.from_bytes(self.take(size), 'little')

    def string(self) -> str:
        try:
            return self.take(self.uint(4)).decode('utf-8')
        except UnicodeDecodeError:
            raise RecordError('a string is not UTF-8') from None


def _schema(body: bytes) -> Schema:
    cur = _Cursor(body)
    return Schema(id=cur.uint(2), name=cur.string(), encoding=cur.string(),
                  data=cur.take(cur.uint(4)))


def _channel(body: bytes) -> Channel:
    cur = _Cursor(body)
    cid, schema_id, topic, encoding = cur.uint(2), cur.uint(2), cur.string(), cur.string()
    meta = _Cursor(cur.take(cur.uint(4)))
    metadata = {}
    while meta.pos < len(meta.data):
        key = meta.string()
        metadata[key] = meta.string()
    return Channel(id=cid, schema_id=schema_id, topic=topic, message_encoding=encoding,
                   metadata=metadata)


def _message(body: bytes) -> tuple[int, int, int, bytes]:
    """(channel id, log time, publish time, data)."""
    if len(body) < MESSAGE_HEAD.size:
        raise RecordError('a message record shorter than its header')
    cid, _seq, log_ns, pub_ns = MESSAGE_HEAD.unpack_from(body)
    return cid, log_ns, pub_ns, body[MESSAGE_HEAD.size:]


def _records(data: bytes) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of each record in a chunk's uncompressed data, which it must fill."""
    pos = 0
    while pos < len(data):
        if pos + RECORD_HEAD.size > len(data):
            raise RecordError('the chunk ends inside a record header')
        opcode, length = RECORD_HEAD.unpack_from(data, pos)
        pos += RECORD_HEAD.size
        if pos + length > len(data):
            raise RecordError(f'a record of {length} bytes runs past the chunk')
        yield opcode, data[pos:pos + length]
        pos += length


@dataclass
class _ChunkHead:
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    data_start: int  # in the record's body
    data_length: int


def _chunk_head(body: bytes | mmap.mmap, start: int, length: int) -> _ChunkHead:
    """The header of the chunk record whose body is ``body[start:start + length]``."""
    if length < CHUNK_FIXED_BYTES:
        raise RecordError('a chunk record shorter than its header')
    start_ns, end_ns, size, crc, clen = CHUNK_HEAD.unpack_from(body, start)
    if clen > 4 or length < CHUNK_FIXED_BYTES + clen:
        raise RecordError(f'a compression name of {clen} bytes')
    at = start + CHUNK_HEAD.size
    compression = bytes(body[at:at + clen]).decode('ascii', errors='replace')
    (data_length,) = struct.unpack_from('<Q', body, at + clen)
    if data_length != length - CHUNK_FIXED_BYTES - clen:
        raise RecordError('the chunk data length does not match its record length')
    return _ChunkHead(start_ns, end_ns, size, crc, compression,
                      CHUNK_FIXED_BYTES + clen, data_length)


def _decompress(head: _ChunkHead, data: bytes) -> bytes:
    """The chunk's records, checked against its size and CRC."""
    if head.compression not in COMPRESSIONS:
        raise RecordError(f'unknown compression {head.compression!r}')
    if head.uncompressed_size > MAX_CHUNK_BYTES:
        raise RecordError(f'it claims {head.uncompressed_size} bytes uncompressed')
    try:
        if head.compression == 'zstd':
            # the frame's own content size decides what zstandard allocates: bound it first
            declared = zstandard.frame_content_size(data)
            if declared not in (-1, head.uncompressed_size):
                raise RecordError('its zstd frame size differs from the chunk size')
            out = zstandard.ZstdDecompressor().decompress(
                data, max_output_size=head.uncompressed_size)
        elif head.compression == 'lz4':
            out = lz4.frame.decompress(data)
        else:
            out = data
    except (zstandard.ZstdError, RuntimeError, ValueError) as exc:  # lz4 raises RuntimeError
        raise RecordError(f'it does not decompress ({str(exc)[:80]})') from None
    if len(out) != head.uncompressed_size:
        raise RecordError(f'{len(out)} bytes uncompressed, {head.uncompressed_size} declared')
    if head.crc and zlib.crc32(out) != head.crc:
        raise RecordError('CRC mismatch')
    return out


class _ChunkContent(NamedTuple):
    schemas: list[Schema]
    channels: list[Channel]
    messages: list[tuple[int, int, int, bytes]]  # channel id, log time, publish time, data


def _chunk_content(view: mmap.mmap, offset: int) -> tuple[_ChunkHead, _ChunkContent]:
    """Read, check and parse the chunk record at ``offset``; raises RecordError."""
    if offset + RECORD_HEAD.size > len(view):
        raise RecordError('the file ends inside its header')
    opcode, length = RECORD_HEAD.unpack_from(view, offset)
    body = offset + RECORD_HEAD.size
    if opcode != Opcode.CHUNK:
        raise RecordError(f'opcode {opcode:#04x} where a chunk was indexed')
    if body + length > len(view):
        raise RecordError('the file ends inside it')
    head = _chunk_head(view, body, length)
    start = body + head.data_start
    data = _decompress(head, bytes(view[start:start + head.data_length]))
    content = _ChunkContent([], [], [])
    for op, rec in _records(data):
        if op == Opcode.MESSAGE:
            content.messages.append(_message(rec))
        elif op == Opcode.CHANNEL:
            content.channels.append(_channel(rec))
        elif op == Opcode.SCHEMA:
            content.schemas.append(_schema(rec))
    return head, content


# --- the scan of a file ------------------------------------------------------------------------

@dataclass
class _Scan:
    """What one pass over a file found."""

    chunks: dict[int, _Chunk] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    loose: list[tuple[int, int, int, int, bytes]] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)

    def add_chunk(self, view: mmap.mmap, offset: int, indexed: tuple[int, int] | None) -> None:
        """Check the chunk at ``offset`` (``indexed``: its log times from the chunk index)."""
        if offset in self.chunks:
            return
        try:
            head, content = _chunk_content(view, offset)
        except (RecordError, struct.error) as exc:
            start, end = indexed or (0, 0)
            self.chunks[offset] = _Chunk(offset, start, end, None, str(exc) or 'unreadable')
            return
        for schema in content.schemas:
            self.schemas.setdefault(schema.id, schema)
        for channel in content.channels:
            self.channels.setdefault(channel.id, channel)
        counts: dict[int, int] = {}
        for cid, _, _, _ in content.messages:
            counts[cid] = counts.get(cid, 0) + 1
        times = [log for _, log, _, _ in content.messages]
        self.chunks[offset] = _Chunk(offset, min(times, default=head.start_ns),
                                     max(times, default=head.end_ns), counts)


def _next_chunk(view: mmap.mmap, start: int, end: int, indexed: list[int]) -> int:
    """The first position at or after ``start`` where a chunk record plausibly starts: an
    indexed chunk offset, or a chunk opcode whose data length matches its record length (an
    8-byte coincidence random bytes do not make). ``end`` when there is none."""
    best = min((o for o in indexed if o >= start), default=end)
    pos = view.find(b'\x06', start, best)
    while pos != -1:
        if pos + RECORD_HEAD.size + CHUNK_FIXED_BYTES <= end:
            (length,) = struct.unpack_from('<Q', view, pos + 1)
            if pos + RECORD_HEAD.size + length <= end:
                try:
                    _chunk_head(view, pos + RECORD_HEAD.size, length)
                except (RecordError, struct.error):
                    pass
                else:
                    return pos
        pos = view.find(b'\x06', pos + 1, best)
    return best


def _summary(view: mmap.mmap) -> tuple[Summary | None, int, str]:
    """(the summary when its CRC holds, where the data section ends, what is wrong)."""
    size = len(view)
    at = size - len(MAGIC) - FOOTER.size
    if at < len(MAGIC) or view[size - len(MAGIC):] != MAGIC:
        return None, size, 'not finalized'
    opcode, length, summary_start, _, crc = FOOTER.unpack_from(view, at)
    if opcode != Opcode.FOOTER or length != FOOTER.size - RECORD_HEAD.size:
        return None, size, 'damaged footer'
    if summary_start == 0:
        return None, at, 'no summary'
    if not len(MAGIC) <= summary_start <= at:
        return None, size, 'damaged footer'
    region = bytes(view[summary_start:at])
    check = zlib.crc32(view[at:at + RECORD_HEAD.size + 16], zlib.crc32(region))
    if crc and check != crc:
        return None, size, 'the summary section fails its CRC'
    summary = Summary()
    try:
        # with the footer: the stream reader ends there (at the end of the bytes it raises)
        for record in StreamReader(io.BytesIO(region + bytes(view[at:at + FOOTER.size])),
                                   skip_magic=True,
                                   record_size_limit=len(region) + FOOTER.size).records:
            if isinstance(record, Footer):
                break
            elif isinstance(record, Schema):
                summary.schemas[record.id] = record
            elif isinstance(record, Channel):
                summary.channels[record.id] = record
            elif isinstance(record, ChunkIndex):
                summary.chunk_indexes.append(record)
            elif isinstance(record, Statistics):
                summary.statistics = record
    except Exception as exc:  # a CRC-less summary that does not parse: mcap's errors vary
        return None, size, f'the summary does not parse ({type(exc).__name__})'
    return summary, summary_start, ''


def _scan(view: mmap.mmap) -> tuple[_Scan, Summary | None, str]:
    scan = _Scan()
    summary, end, summary_problem = _summary(view)
    index = {} if summary is None else {
        ci.chunk_start_offset: (ci.message_start_time, ci.message_end_time)
        for ci in summary.chunk_indexes}
    indexed = sorted(index)
    if view[:len(MAGIC)] != MAGIC:
        scan.unreadable.append('it does not start with the MCAP magic')
    pos = len(MAGIC)
    # after the last record checked (a chunk against its CRC, a definition parsed): a damaged
    # length in a record the scan only skips (an index) may hide the next chunk, so the search
    # for it starts here
    verified = pos
    while pos < end:
        bad = ''
        if pos + RECORD_HEAD.size > end:
            bad = 'the file ends inside a record'
        else:
            opcode, length = RECORD_HEAD.unpack_from(view, pos)
            if opcode not in KNOWN_OPCODES and opcode < 0x80:  # 0x80-0xff: private records
                bad = f'unknown opcode {opcode:#04x}'
            elif pos + RECORD_HEAD.size + length > end:
                bad = 'the file ends inside a record' if end == len(view) else (
                    'a record runs into the summary')
        if not bad:
            body = pos + RECORD_HEAD.size
            if opcode == Opcode.FOOTER:
                break
            try:
                if opcode == Opcode.CHUNK:
                    _chunk_head(view, body, length)  # a plausible chunk: checked in add_chunk
                    scan.add_chunk(view, pos, index.get(pos))
                    intact = scan.chunks[pos].counts is not None
                    verified = max(verified, body + length if intact else pos + 1)
                elif opcode == Opcode.SCHEMA:
                    schema = _schema(bytes(view[body:body + length]))
                    scan.schemas.setdefault(schema.id, schema)
                    verified = body + length
                elif opcode == Opcode.CHANNEL:
                    channel = _channel(bytes(view[body:body + length]))
                    scan.channels.setdefault(channel.id, channel)
                    verified = body + length
                elif opcode == Opcode.MESSAGE:
                    cid, log_ns, pub_ns, data = _message(bytes(view[body:body + length]))
                    scan.loose.append((pos, cid, log_ns, pub_ns, data))
                    verified = body + length
            except (RecordError, struct.error) as exc:
                bad = f'a damaged {Opcode(opcode).name.lower()} record ({exc})'
            else:
                pos = body + length
                continue
        resume = _next_chunk(view, max(verified, len(MAGIC)), end, indexed)
        scan.unreadable.append(f'{bad} at byte {pos}: read on from byte {resume}')
        verified = resume + 1
        pos = resume
    for offset in indexed:  # the chunks the scan could not reach (past a damaged stretch)
        scan.add_chunk(view, offset, index[offset])
    if summary is not None:
        # the summary repeats the definitions: those of the damaged chunks are not lost
        for sid, schema in summary.schemas.items():
            scan.schemas.setdefault(sid, schema)
        for cid, channel in summary.channels.items():
            scan.channels.setdefault(cid, channel)
    return scan, summary, summary_problem


def _open_file(path: Path, problems: list[str]) -> _File:
    try:
        with path.open('rb') as stream:
            if path.stat().st_size == 0:
                raise BagError(f'{path} is not a readable MCAP file (it is empty)')
            with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as view:
                scan, summary, summary_problem = _scan(view)
    except OSError as exc:
        raise BagError(f'cannot read {path}: {exc.strerror or exc}') from None
    chunks = sorted(scan.chunks.values(), key=lambda c: c.offset)
    damaged = [(k, c) for k, c in enumerate(chunks, 1) if c.counts is None]
    orphans: dict[int, int] = {}
    for chunk in chunks:
        for cid, n in (chunk.counts or {}).items():
            if cid not in scan.channels:
                orphans[cid] = orphans.get(cid, 0) + n
    loose = [(log, pos, cid, BagMessage(scan.channels[cid].topic, log, pub, data))
             for pos, cid, log, pub, data in scan.loose if cid in scan.channels]
    read = sum(n for c in chunks for cid, n in (c.counts or {}).items()
               if cid in scan.channels) + len(loose)
    if not scan.channels and not read and (scan.unreadable or damaged):
        reasons = [*scan.unreadable, *(c.reason for _, c in damaged)]
        raise BagError(f'{path} is not a readable MCAP file ({reasons[0][:200]})')
    name = path.name
    for k, chunk in damaged:
        problems.append(
            f'{name}: chunk {k} of {len(chunks)} (byte {chunk.offset}, log time '
            f'{chunk.start_ns / NS_PER_S:.3f} to {chunk.end_ns / NS_PER_S:.3f} s) is damaged '
            f'({chunk.reason}): its messages are lost')
    for stretch in scan.unreadable:
        problems.append(f'{name}: unreadable: {stretch}')
    for cid, n in sorted(orphans.items()):
        problems.append(f'{name}: {n} messages of channel {cid} are lost with its definition')
    if summary is None and summary_problem == 'not finalized':
        problems.append(
            f'{name} was not finalized (a killed recorder or a truncated copy): read {read} '
            'messages from its complete records; `robosalmon recover` writes an indexed copy')
    elif summary is None:
        problems.append(f'{name}: {summary_problem}: read {read} messages record by record')
    elif summary.statistics is not None and summary.statistics.message_count != read:
        problems.append(f'{name}: read {read} of the {summary.statistics.message_count} '
                        'messages its summary counts')
    complete = summary is not None and not damaged and not scan.unreadable and not orphans
    return _File(path, complete, chunks, scan.schemas, scan.channels, loose)


def _file_messages(f: _File, wanted: set[str] | None,
                   problems: list[str]) -> Iterator[BagMessage]:
    """A file's messages in log-time order (ties in file order), the intact chunks decoded one
    at a time as the merge reaches their first log time."""
    ids = {cid for cid, ch in f.channels.items() if wanted is None or ch.topic in wanted}
    heap: list[tuple[int, int, int, BagMessage]] = [
        (log, pos, 0, msg) for log, pos, cid, msg in f.loose if cid in ids]
    heapq.heapify(heap)
    todo = sorted((c for c in f.chunks if c.counts is not None and ids & c.counts.keys()),
                  key=lambda c: (c.start_ns, c.offset))
    if not todo and not heap:
        return
    try:
        stream = f.path.open('rb')
        view = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError) as exc:  # ValueError: the file is empty now
        problems.append(f'{f.path.name} no longer reads ({exc}): its messages are left out')
        return
    with stream, view:
        next_chunk = 0
        while heap or next_chunk < len(todo):
            if next_chunk < len(todo) and (not heap or todo[next_chunk].start_ns <= heap[0][0]):
                chunk = todo[next_chunk]
                next_chunk += 1
                try:
                    _, content = _chunk_content(view, chunk.offset)
                except (RecordError, struct.error, ValueError) as exc:
                    problem = (f'{f.path.name}: the chunk at byte {chunk.offset} no longer '
                               f'reads back ({exc}): its messages are left out')
                    if problem not in problems:
                        problems.append(problem)
                    continue
                for i, (cid, log, pub, data) in enumerate(content.messages):
                    if cid in ids:
                        msg = BagMessage(f.channels[cid].topic, log, pub, data)
                        heapq.heappush(heap, (log, chunk.offset, i, msg))
                continue
            yield heapq.heappop(heap)[3]


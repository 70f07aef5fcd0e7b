"""Reading bags: a rosbag2 folder (``metadata.yaml`` and its ``.mcap`` files) or a bare ``.mcap``.

What can be read is read, and what could not is said in :attr:`Bag.problems`:
* a folder without ``metadata.yaml`` is read from the ``.mcap`` files in it;
* a file without a summary section (a recorder killed before it finalized, a truncated copy)
  is read record by record up to the first damaged one (what ``robosalmon recover`` indexes);
* unknown message types are the player's and the report's concern, not the reader's.

No rclpy here: the bytes stay serialized (CDR). Times are integer nanoseconds.
"""

import contextlib
import heapq
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, NamedTuple

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from robosalmon_ros.bag.writer import BagError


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


@dataclass
class _File:
    path: Path
    complete: bool
    topics: dict[str, BagTopic]
    messages: list[BagMessage] | None  # loaded at open when the file had to be salvaged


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
        """The messages in log-time order; a file damaged inside (a chunk that does not
        decompress, a bad record) ends its stream there with a line in ``problems``."""
        wanted = None if topics is None else set(topics)
        streams = [self._guarded(f, wanted) for f in self.files]
        yield from heapq.merge(*streams, key=lambda msg: msg.log_time_ns)

    def _guarded(self, f: _File, wanted: set[str] | None) -> Iterator[BagMessage]:
        try:
            yield from _file_messages(f, wanted)
        except Exception as exc:  # mcap, zstd and struct errors of a damaged file alike
            problem = (f'{f.path.name} is damaged inside ({type(exc).__name__}: '
                       f'{str(exc)[:120]}): what comes after is not read')
            if problem not in self.problems:
                self.problems.append(problem)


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


def _bag_files(folder: Path, problems: list[str]) -> list[Path]:
    meta = folder / 'metadata.yaml'
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            names = [str(n) for n in info['relative_file_paths']]
            if info.get('storage_identifier', 'mcap') != 'mcap':
                raise BagError(f'{meta}: storage {info["storage_identifier"]!r} is not mcap')
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            problems.append(f'{meta} is unreadable ({exc!r}): reading the .mcap files found')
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


def _open_file(path: Path, problems: list[str]) -> _File:
    try:
        with path.open('rb') as stream:
            indexed = _indexed_topics(stream)
    except OSError as exc:
        raise BagError(f'cannot read {path}: {exc.strerror}') from None
    if indexed is not None:
        return _File(path, True, indexed, None)
    topics, messages, damage = _salvage(path)
    note = f' ({damage})' if damage else ''
    problems.append(
        f'{path.name} was not finalized (a killed recorder or a truncated copy){note}: read '
        f'{len(messages)} messages from its complete records; `robosalmon recover` writes an '
        'indexed copy')
    return _File(path, False, topics, messages)


def _indexed_topics(stream: IO[bytes]) -> dict[str, BagTopic] | None:
    """Topics and counts from the summary section, or None when the file has none."""
    try:
        summary = make_reader(stream).get_summary()
    except Exception:  # any damage to the summary: the file is salvaged record by record
        return None
    if summary is None or summary.statistics is None:
        return None
    counts = summary.statistics.channel_message_counts
    return {
        ch.topic: _topic(ch, summary.schemas.get(ch.schema_id), counts.get(ch.id, 0))
        for ch in summary.channels.values()
    }


def _salvage(path: Path) -> tuple[dict[str, BagTopic], list[BagMessage], str]:
    """Every record up to the first damaged one, read in file order (then sorted)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[BagMessage] = []
    counts: dict[int, int] = {}
    damage = ''
    with path.open('rb') as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    messages.append(BagMessage(
                        channels[record.channel_id].topic, record.log_time,
                        record.publish_time, bytes(record.data)))
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
        except Exception as exc:  # any damage (a cut, bit flips, bad zstd) ends the salvage
            damage = (str(exc) or 'the file ends inside a record')[:200]
    if not channels and not messages and damage:
        raise BagError(f'{path} is not a readable MCAP file ({damage})')
    messages.sort(key=lambda msg: msg.log_time_ns)
    topics = {ch.topic: _topic(ch, schemas.get(ch.schema_id), counts.get(ch.id, 0))
              for ch in channels.values()}
    return topics, messages, damage


def _file_messages(f: _File, wanted: set[str] | None) -> Iterator[BagMessage]:
    if f.messages is not None:
        yield from (m for m in f.messages if wanted is None or m.topic in wanted)
        return
    with f.path.open('rb') as stream, contextlib.closing(stream):
        reader = make_reader(stream)
        for _schema, channel, message in reader.iter_messages(
                topics=None if wanted is None else sorted(wanted), log_time_order=True):
            yield BagMessage(channel.topic, message.log_time, message.publish_time,
                             bytes(message.data))

"""A rosbag2-layout MCAP bag: ``DIR/metadata.yaml`` and ``DIR/<name>_0.mcap``.

Schemas are ``ros2msg`` with the full dependency text, messages ``cdr``; channels carry
``offered_qos_profiles`` and ``topic_type_hash`` metadata as ``ros2 bag record`` writes them;
chunks are zstd-compressed; the summary and statistics sections are written at close.

Bounded loss: the chunk in progress is closed and flushed to the file at least every
``flush_period_s`` (wall clock), so a writer killed without warning loses at most that much, and
the complete chunks read back with mcap's stream reader (``robosalmon recover`` indexes them).
``metadata.yaml`` is written when the bag opens and rewritten, with the counts, at close.

Times are integer nanoseconds.
"""

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.writer import CompressionType, Writer

from robosalmon_ros import __version__
from robosalmon_ros.bag.msgdef import message_definition
from robosalmon_ros.core.errors import RoboSalmonError

ROSBAG2_VERSION = 9


class BagError(RoboSalmonError):
    """A bag that cannot be created, written or read (unwritable folder, full disk, damage)."""


@dataclass
class TopicInfo:
    name: str
    type: str
    offered_qos_profiles: str
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class BagWriter:
    """Writes one bag; every method raises BagError on an I/O failure, after which the bag is
    closed as far as it can be and nothing already written is touched."""

    directory: Path
    flush_period_s: float = 1.0
    chunk_size: int = 1024 * 1024
    topics: dict[str, TopicInfo] = field(default_factory=dict, init=False)
    start_ns: int | None = field(default=None, init=False)
    end_ns: int = field(default=0, init=False)
    _stream: IO[bytes] | None = field(default=None, init=False)
    _writer: Writer | None = field(default=None, init=False)
    _schemas: dict[str, int] = field(default_factory=dict, init=False)
    _last_flush: float = field(default=0.0, init=False)
    _dirty: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        if self.directory.exists() and not self.directory.is_dir():
            raise BagError(f'{self.directory} exists and is not a folder')
        if self.directory.is_dir() and any(self.directory.iterdir()):
            raise BagError(f'{self.directory} exists and is not empty')
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._stream = (self.directory / self.file_name).open('wb')
            self._writer = Writer(self._stream, chunk_size=self.chunk_size,
                                  compression=CompressionType.ZSTD)
            self._writer.start(profile='ros2', library=f'robosalmon_ros {__version__}')
            self._flush()
            self.write_metadata()
        except OSError as exc:
            self._abandon()
            raise BagError(f'cannot create the bag in {self.directory}: {exc}') from None
        self._last_flush = time.monotonic()

    @property
    def file_name(self) -> str:
        return f'{self.directory.name}_0.mcap'

    def add_topic(self, name: str, type_name: str, offered_qos_profiles: str = '',
                  type_hash: str = '', definition: str | None = None) -> TopicInfo:
        """Register a topic (``pkg/msg/Type``); its schema once per type, from ``definition``
        (``ros2msg`` text) when given, else from the installed ``.msg`` files."""
        if name in self.topics:
            return self.topics[name]
        writer = self._require()
        try:
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = writer.register_schema(
                    name=type_name, encoding='ros2msg',
                    data=(message_definition(type_name) if definition is None
                          else definition).encode())
                self._schemas[type_name] = schema_id
            channel_id = writer.register_channel(
                topic=name, message_encoding='cdr', schema_id=schema_id,
                metadata={'offered_qos_profiles': offered_qos_profiles,
                          'topic_type_hash': type_hash})
        except OSError as exc:
            self._abandon()
            raise BagError(f'writing {self.file_name}: {exc}') from None
        info = TopicInfo(name, type_name, offered_qos_profiles, type_hash, channel_id)
        self.topics[name] = info
        self._dirty = True
        return info

    def write(self, topic: TopicInfo, log_time_ns: int, publish_time_ns: int,
              data: bytes) -> None:
        """One serialized message; closes the chunk in progress when it is due."""
        writer = self._require()
        try:
            writer.add_message(channel_id=topic.channel_id, log_time=log_time_ns,
                               publish_time=publish_time_ns, sequence=topic.count, data=data)
        except OSError as exc:
            self._abandon()
            raise BagError(f'writing {self.file_name}: {exc}') from None
        topic.count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        self.end_ns = max(self.end_ns, log_time_ns)
        self._dirty = True
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Close and flush the chunk in progress if the last flush is ``flush_period_s`` old
        (call this from a timer too, so a quiet topic set still gets flushed)."""
        if self._dirty and time.monotonic() - self._last_flush >= self.flush_period_s:
            self._flush()

    def _flush(self) -> None:
        writer = self._require()
        try:
            writer.flush()  # type: ignore[no-untyped-call]
        except OSError as exc:
            self._abandon()
            raise BagError(f'writing {self.file_name}: {exc}') from None
        self._last_flush = time.monotonic()
        self._dirty = False

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def metadata(self) -> dict[str, Any]:
        """The rosbag2 ``metadata.yaml`` content (version 9)."""
        start = self.start_ns or 0
        return {'rosbag2_bagfile_information': {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': max(0, self.end_ns - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': t.name, 'type': t.type, 'serialization_format': 'cdr',
                    'offered_qos_profiles': t.offered_qos_profiles,
                    'type_description_hash': t.type_hash},
                 'message_count': t.count} for t in self.topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': max(0, self.end_ns - start)},
                       'message_count': self.message_count}],
            'custom_data': {},
            'ros_distro': 'kilted',
        }}

    def write_metadata(self) -> None:
        """(Re)write ``metadata.yaml`` atomically (a temporary file, then a rename)."""
        text = yaml.safe_dump(self.metadata(), sort_keys=False)
        tmp = self.directory / 'metadata.yaml.tmp'
        tmp.write_text(text)
        os.replace(tmp, self.directory / 'metadata.yaml')

    def close(self) -> None:
        """Write the summary and statistics, close the file, rewrite ``metadata.yaml``."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                self.metadata(), sort_keys=False)})
            writer.finish()  # type: ignore[no-untyped-call]
            if self._stream is not None:
                self._stream.close()
            self.write_metadata()
        except OSError as exc:
            self._abandon()
            raise BagError(f'closing {self.file_name}: {exc}') from None

    def _require(self) -> Writer:
        if self._writer is None:
            raise BagError(f'the bag {self.directory} is closed')
        return self._writer

    def _abandon(self) -> None:
        """After an I/O error: stop writing; what is on disk stays as it is."""
        self._writer = None
        if self._stream is not None:
            with contextlib.suppress(OSError):
                self._stream.close()
            self._stream = None

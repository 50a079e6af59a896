"""Write a rosbag2 bag (MCAP storage + metadata.yaml) that a crash loses little of.

The MCAP file is written with the ``mcap`` library the way rosbag2's MCAP storage writes it
(profile ``ros2``, one ``ros2msg`` schema per type, ``cdr`` channels carrying
``offered_qos_profiles`` and ``topic_type_hash``, uncompressed chunks), plus what a recovery
needs: every chunk carries the CRC of its records, and :meth:`McapFileWriter.close_chunk`
writes the open chunk to the disk (flush + fsync) whenever the caller decides (the recorder:
at least every half second). A writer that dies leaves every closed chunk readable by
:mod:`fumsnake_runs.file_scan`. A clean :meth:`BagWriter.close` adds the summary
and footer, and metadata.yaml, the same as ``ros2 bag record`` leaves.

Nothing here is thread-safe: one thread owns a writer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import version
import os
from pathlib import Path

import yaml

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
#: A chunk is also closed when its records exceed this size (bytes), as rosbag2 does.
CHUNK_SIZE = 1 << 20
#: rosbag2 bag format version of the metadata.yaml written here (Jazzy).
BAG_VERSION = 9


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: what ``topics_with_message_count`` says about it."""

    name: str
    msgtype: str
    type_hash: str = ''                   # RIHS01 type description hash; '' when unknown
    offered_qos_profiles: tuple = ()      # rosbag2 v9 QoS dicts of the publishers
    serialization_format: str = MESSAGE_ENCODING

    def channel_metadata(self) -> dict[str, str]:
        """The MCAP channel metadata rosbag2 writes for a topic."""
        return {'offered_qos_profiles': qos_text(self.offered_qos_profiles),
                'topic_type_hash': self.type_hash}


@dataclass
class FileInfo:
    """One storage file of a bag, for metadata.yaml."""

    path: str                              # relative to the bag folder
    counts: dict = field(default_factory=dict)   # topic name -> messages
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, topic: str, log_time_ns: int) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns,
                                                                       log_time_ns)
        self.end_ns = log_time_ns if self.end_ns is None else max(self.end_ns, log_time_ns)


def qos_text(profiles) -> str:
    """QoS profiles as rosbag2 stores them in MCAP channel metadata (YAML text)."""
    return yaml.safe_dump(list(profiles), default_flow_style=False, sort_keys=False).strip()


def storage_file_name(bag: Path, index: int = 0) -> str:
    """``<bag>_<index>.mcap``: rosbag2's naming, which ``ros2 bag reindex`` looks for."""
    return f'{Path(bag).name}_{index}.mcap'


def metadata_dict(files: list[FileInfo], topics: list[TopicInfo]) -> dict:
    """rosbag2's ``rosbag2_bagfile_information`` (version 9) for ``files`` and ``topics``."""
    counts = {t.name: sum(f.counts.get(t.name, 0) for f in files) for t in topics}
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    duration = max(ends) - start if ends else 0
    return {
        'version': BAG_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(counts.values()),
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.msgtype,
                                'serialization_format': t.serialization_format,
                                'offered_qos_profiles': list(t.offered_qos_profiles),
                                'type_description_hash': t.type_hash},
             'message_count': counts[t.name]}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [
            {'path': f.path,
             'starting_time': {'nanoseconds_since_epoch': f.start_ns or 0},
             'duration': {'nanoseconds': (f.end_ns - f.start_ns)
                          if f.start_ns is not None else 0},
             'message_count': sum(f.counts.values())}
            for f in files],
        'custom_data': None,
        'ros_distro': 'jazzy',
    }


def write_metadata(bag: Path, files: list[FileInfo], topics: list[TopicInfo]) -> Path:
    """Write ``<bag>/metadata.yaml`` (atomically: a reader never sees half of it)."""
    path = Path(bag) / 'metadata.yaml'
    tmp = path.with_name('metadata.yaml.tmp')
    tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': metadata_dict(files, topics)},
                                  sort_keys=False))
    tmp.replace(path)
    return path


class McapFileWriter:
    """One MCAP storage file of a rosbag2 bag. ``path`` must not exist."""

    def __init__(self, path: Path, *, chunk_size: int = CHUNK_SIZE, fsync: bool = True,
                 library: str = 'fumsnake_dynamics'):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._file = self.path.open('xb')
        self._fsync = fsync
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.NONE, enable_crcs=True)
        self._writer.start(profile=PROFILE, library=f'{library} (mcap {version("mcap")})')
        self._schemas: dict[str, int] = {}
        self._topics: dict[int, TopicInfo] = {}
        self.info = FileInfo(self.path.name)
        self.pending = 0          # messages in the open chunk
        self._flush()

    def add_topic(self, topic: TopicInfo, msgdef: str) -> int:
        """Register a topic; returns its channel id. ``msgdef``: the ros2msg definition text."""
        before = self._file.tell()
        schema_id = self._schemas.get(topic.msgtype)
        if schema_id is None:
            schema_id = self._writer.register_schema(topic.msgtype, SCHEMA_ENCODING,
                                                     msgdef.encode())
            self._schemas[topic.msgtype] = schema_id
        channel_id = self._writer.register_channel(topic.name, topic.serialization_format,
                                                   schema_id, topic.channel_metadata())
        self._topics[channel_id] = topic
        self._written_since(before)
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Append one message (its CDR bytes) to the open chunk."""
        before = self._file.tell()
        self._writer.add_message(channel_id, log_time_ns, data, log_time_ns)
        self.info.add(self._topics[channel_id].name, log_time_ns)
        self.pending += 1
        self._written_since(before)

    def close_chunk(self) -> None:
        """Write the open chunk (if it has messages) and its index, and put them on disk."""
        if self.pending:
            self._writer.flush()
            self.pending = 0
            self._flush()

    def close(self, serialized_metadata: str | None = None) -> FileInfo:
        """Write the last chunk, the rosbag2 metadata record, the summary and the footer."""
        if serialized_metadata is not None:
            self._writer.add_metadata('rosbag2', {'serialized_metadata': serialized_metadata})
        self._writer.finish()
        self._flush()
        self._file.close()
        return self.info

    @property
    def topics(self) -> list[TopicInfo]:
        return list(self._topics.values())

    def _written_since(self, before: int) -> None:
        """The chunk outgrew ``chunk_size`` and the mcap writer wrote it: put it on disk."""
        if self._file.tell() != before:
            self.pending = 0
            self._flush()

    def _flush(self) -> None:
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())


class BagWriter:
    """A new rosbag2 bag folder ``path`` (must not exist) with one MCAP storage file."""

    def __init__(self, path: Path, **options):
        self.path = Path(path)
        self.path.mkdir(parents=True)
        self.file = McapFileWriter(self.path / storage_file_name(self.path), **options)

    def add_topic(self, topic: TopicInfo, msgdef: str) -> int:
        return self.file.add_topic(topic, msgdef)

    def write(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        self.file.write(channel_id, log_time_ns, data)

    def close_chunk(self) -> None:
        self.file.close_chunk()

    @property
    def pending(self) -> int:
        return self.file.pending

    def close(self) -> Path:
        """Close the storage file and write metadata.yaml; returns its path."""
        topics = self.file.topics
        info = self.file.info
        inner = yaml.safe_dump(metadata_dict([info], topics), sort_keys=False)
        self.file.close(inner)
        return write_metadata(self.path, [info], topics)

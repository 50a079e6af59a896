"""Read a rosbag2 MCAP bag record by record, whatever state its recorder left it in.

A recorder that dies (SIGKILL, power loss) leaves no metadata.yaml and no MCAP summary or
footer; a damaged disk leaves a chunk whose bytes no longer match. :class:`BagScan` reads
every storage file of a bag from its first record on, checks every chunk (its length fields,
its decompressed size, its CRC when the writer stored one, every record inside it) and yields
the messages of every chunk that passes; what does not pass is a :class:`Loss` (file, byte
offset, length, the reason, the span of log time it covered and, when the file says, the
messages per topic it held). After a damaged region it finds the next chunk again (from the
summary's chunk index when there is one, else by searching for the next well-formed chunk
record), so everything readable before and after is read. :func:`reindex` makes such a bag a
standard one again, as ``ros2 bag reindex`` does for metadata.yaml: the readable messages are
rewritten into a complete MCAP file (the original is kept beside it as ``<file>.orig``) and
metadata.yaml is rebuilt.

Pure Python (``struct``, ``zlib``, ``mmap``); bag times are nanoseconds since the epoch (MCAP
log time = the recorder's receive time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import mmap
import os
from pathlib import Path
import re
import struct
import zlib

import yaml

from fumsnake_dynamics.analysis.bag_writer import (
    FileInfo,
    McapFileWriter,
    TopicInfo,
    write_metadata,
)
from fumsnake_dynamics.analysis.errors import BagError, UnreadableBag

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, \
    0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0F
#: Opcodes a data section may hold (a damaged DataEnd lets the scan run into the summary).
DATA_OPS = frozenset(range(0x03, 0x10))
#: Footer record (opcode, length, summary start, summary offset start, summary CRC) + magic.
FOOTER_BYTES = 1 + 8 + 20 + len(MAGIC)
#: A chunk's fixed fields: start, end, uncompressed size, CRC, compression length.
_CHUNK_HEAD = struct.Struct('<QQQII')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MESSAGE_HEAD = struct.Struct('<HIQQ')   # channel, sequence, log time, publish time
_COMPRESSIONS = ('', 'zstd', 'lz4')
#: Largest chunk a well-formed header may announce (bytes): beyond this it is damage.
MAX_CHUNK_BYTES = 1 << 32
#: A chunk covering more log time than this is taken as a damaged header (ns).
MAX_CHUNK_SPAN_NS = 3600 * 10**9
BACKUP_SUFFIX = '.orig'


def _count(n: int, noun: str) -> str:
    return f'{n} {noun}' + ('' if n == 1 else 's')


class _Bad(Exception):
    """A record that does not parse (internal: becomes a :class:`Loss`)."""


@dataclass(frozen=True)
class Channel:
    """One MCAP channel of a storage file: a topic with its type and rosbag2 metadata."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    message_encoding: str
    metadata: dict

    def topic_info(self) -> TopicInfo:
        try:
            qos = yaml.safe_load(self.metadata.get('offered_qos_profiles', '')) or []
        except yaml.YAMLError:
            qos = []
        return TopicInfo(self.topic, self.msgtype, self.metadata.get('topic_type_hash', ''),
                         tuple(qos) if isinstance(qos, list) else (), self.message_encoding)


@dataclass
class Loss:
    """A region of a storage file that could not be read, and what it held."""

    file: str
    offset: int                  # byte offset of the region in the file
    length: int                  # bytes
    what: str                    # 'damaged chunk', 'incomplete chunk', 'unreadable bytes', ...
    reason: str
    start_ns: int | None = None  # log-time span the region covered, when known
    end_ns: int | None = None
    messages: dict | None = None  # topic -> messages lost in it, when the file says; else None

    def text(self, t0_ns: int) -> str:
        span = ''
        if self.start_ns is not None and self.end_ns is not None:
            span = f', {(self.start_ns - t0_ns) * 1e-9:.2f}-{(self.end_ns - t0_ns) * 1e-9:.2f} s'
        held = ''
        if self.messages is not None:
            n = sum(self.messages.values())
            held = (f', {_count(n, "message")} on {_count(len(self.messages), "topic")}' if n
                    else ', no messages')
        return (f'{self.what} in {self.file} at byte {self.offset} ({self.length} bytes'
                f'{span}{held}): {self.reason}')

    def as_dict(self) -> dict:
        return {'file': self.file, 'offset': self.offset, 'length': self.length,
                'what': self.what, 'reason': self.reason, 'start_ns': self.start_ns,
                'end_ns': self.end_ns, 'messages': self.messages}


@dataclass
class TopicRecovery:
    topic: str
    msgtype: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    expected: int | None = None   # from the file's statistics (a closed file), else None


@dataclass
class Recovery:
    """What a scan of a bag read, and what it lost."""

    path: Path
    files: list = field(default_factory=list)      # storage file names, in order
    closed: bool = True            # every file has its summary and footer, and metadata.yaml
    metadata_yaml: bool | None = True   # None: one .mcap file was read, not a bag folder
    topics: dict = field(default_factory=dict)     # topic -> TopicRecovery
    losses: list = field(default_factory=list)     # [Loss]
    chunks: int = 0                # chunks read and checked
    read_bytes: dict = field(default_factory=dict)  # file -> (bytes read, file size)
    unknown_channels: dict = field(default_factory=dict)  # 'file: channel id' -> messages
    undecodable: dict = field(default_factory=dict)  # topic -> messages that do not deserialize
    checked: bool = True           # False: read by rosbags (sqlite3, file compression)

    @property
    def complete(self) -> bool:
        """Nothing is missing: every file closed, no damage, every message decodable."""
        return (self.closed and not self.losses and not self.unknown_channels
                and not self.undecodable)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def start_ns(self) -> int | None:
        firsts = [t.first_ns for t in self.topics.values() if t.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [t.last_ns for t in self.topics.values() if t.last_ns is not None]
        return max(lasts) if lasts else None

    @property
    def files_closed(self) -> bool:
        return all(read_to is None for read_to, _ in self.read_bytes.values())

    def lost_messages(self) -> dict | None:
        """topic -> messages lost, when the files say; None when a count is unknown (a file
        that was not closed cannot say what its writer still held)."""
        lost: dict[str, int] = {}
        expected = [t for t in self.topics.values() if t.expected is not None]
        if self.files_closed and expected:
            for t in expected:
                if t.expected > t.count:
                    lost[t.topic] = t.expected - t.count
        elif self.files_closed:
            for loss in self.losses:
                if loss.messages is None:
                    return None
                for topic, n in loss.messages.items():
                    lost[topic] = lost.get(topic, 0) + n
        else:
            return None
        for topic, n in self.undecodable.items():
            lost[topic] = lost.get(topic, 0) + n
        return lost

    def note(self, topic: str, msgtype: str, log_ns: int) -> None:
        t = self.topics.get(topic)
        if t is None:
            t = self.topics[topic] = TopicRecovery(topic, msgtype)
        t.count += 1
        t.first_ns = log_ns if t.first_ns is None else min(t.first_ns, log_ns)
        t.last_ns = log_ns if t.last_ns is None else max(t.last_ns, log_ns)

    def _t0(self, t0_ns) -> int:
        if t0_ns is not None:
            return t0_ns
        starts = [self.start_ns] + [loss.start_ns for loss in self.losses]
        starts = [t for t in starts if t is not None]
        return min(starts) if starts else 0

    def _recovered_text(self, t0: int) -> str:
        if not self.message_count:
            return 'no message'
        return (f'{_count(self.message_count, "message")} on '
                f'{_count(len(self.topics), "topic")}, '
                f'{(self.start_ns - t0) * 1e-9:.2f}-{(self.end_ns - t0) * 1e-9:.2f} s, '
                f'from {self.chunks} checked chunks')

    def problems(self, t0_ns: int | None = None) -> list[str]:
        """Each thing that is missing or damaged, as one phrase."""
        t0 = self._t0(t0_ns)
        out = []
        for name, (read_to, size) in self.read_bytes.items():
            if read_to is not None:
                out.append(f'{name} was not closed (its writer stopped before writing the '
                           f'summary and footer): read up to byte {read_to} of {size}, the end '
                           'of its last complete record')
        if self.metadata_yaml is False:
            out.append('no metadata.yaml')
        out += [loss.text(t0) for loss in self.losses]
        if self.unknown_channels:
            out.append(f'{sum(self.unknown_channels.values())} messages on channels whose '
                       f'definition was lost ({", ".join(self.unknown_channels)})')
        if self.undecodable:
            out.append(f'{sum(self.undecodable.values())} messages that do not deserialize ('
                       + ', '.join(f'{t}: {n}' for t, n in sorted(self.undecodable.items()))
                       + ')')
        return out

    def error_line(self, t0_ns: int | None = None) -> str:
        """One sentence: what is damaged or missing, and what was read nonetheless."""
        t0 = self._t0(t0_ns)
        lost = self.lost_messages()
        lost_text = (f'{_count(sum(lost.values()), "message")} on {_count(len(lost), "topic")}'
                     if lost is not None
                     else 'what the writer had not yet written (the file cannot say how much)'
                     if not self.files_closed else 'an unknown number of messages')
        return (f'{self.path}: partial bag: ' + '; '.join(self.problems(t0)) +
                f'. Lost: {lost_text}. Read: {self._recovered_text(t0)}.')

    def lines(self, t0_ns: int | None = None, *, advice: bool = True) -> list[str]:
        """The summary's section on the bag itself (``advice``: how to repair it)."""
        t0 = self._t0(t0_ns)
        if self.complete:
            how = 'every chunk checked' if self.checked else 'read by rosbags, not checked'
            return [f'Bag: complete ({how}): {self._recovered_text(t0)}']
        out = ['Bag: PARTIAL: analysed what could be read',
               f'  read: {self._recovered_text(t0)}']
        out += [f'  lost: {problem}' for problem in self.problems(t0)]
        lost = self.lost_messages()
        if lost:
            out.append('  messages lost per topic: ' + ', '.join(
                f'{t} {n}' for t, n in sorted(lost.items())))
        elif lost is None:
            out.append('  messages lost per topic: unknown (the file does not say: see each '
                       "stream's last time below)")
        for topic in sorted(self.topics.values(), key=lambda t: t.topic):
            if topic.last_ns is not None:
                out.append(f'  {topic.topic}: read up to {(topic.last_ns - t0) * 1e-9:.2f} s')
        if advice:
            out.append(f'  `ros2 run fumsnake_dynamics reindex {self.path}` makes it a standard '
                       'bag again (the original files are kept)')
        return out

    def as_dict(self) -> dict:
        return {'complete': self.complete, 'closed': self.closed, 'checked': self.checked,
                'metadata_yaml': self.metadata_yaml, 'files': list(self.files),
                'messages': self.message_count, 'chunks': self.chunks,
                'start_ns': self.start_ns, 'end_ns': self.end_ns,
                'losses': [loss.as_dict() for loss in self.losses],
                'lost_messages': self.lost_messages(),
                'unknown_channels': dict(self.unknown_channels),
                'undecodable': dict(self.undecodable),
                'topics': {t.topic: {'count': t.count, 'expected': t.expected,
                                     'first_ns': t.first_ns, 'last_ns': t.last_ns}
                           for t in self.topics.values()}}


class _Reader:
    """Bounded little-endian fields of one record's bytes."""

    __slots__ = ('buf', 'end', 'pos')

    def __init__(self, buf, pos: int, end: int):
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, n: int) -> int:
        start = self.pos
        if n < 0 or start + n > self.end:
            raise _Bad(f'a field runs past the end of its record (byte {start})')
        self.pos = start + n
        return start

    def u16(self) -> int:
        return _U16.unpack_from(self.buf, self._take(2))[0]

    def u32(self) -> int:
        return _U32.unpack_from(self.buf, self._take(4))[0]

    def u64(self) -> int:
        return _U64.unpack_from(self.buf, self._take(8))[0]

    def raw(self, n: int) -> bytes:
        start = self._take(n)
        return bytes(self.buf[start:start + n])

    def string(self) -> str:
        try:
            return self.raw(self.u32()).decode()
        except UnicodeDecodeError as exc:
            raise _Bad(f'a string is not UTF-8 ({exc.reason})') from exc

    def string_map(self) -> dict:
        n = self.u32()
        end = self.pos + n
        if end > self.end:
            raise _Bad('a map runs past the end of its record')
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        if self.pos != end:
            raise _Bad('a map does not end where its length says')
        return out


def _decompress(compression: str, data: bytes) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        from backports import zstd  # what rosbags reads zstd chunks with
        try:
            return zstd.decompress(data)
        except zstd.ZstdError as exc:
            raise _Bad(f'its zstd data does not decompress ({exc})') from exc
    import lz4.frame
    try:
        return lz4.frame.decompress(data)
    except RuntimeError as exc:
        raise _Bad(f'its lz4 data does not decompress ({exc})') from exc


def _u64(buf, pos: int) -> int:
    return _U64.unpack_from(buf, pos)[0]


class _FileScan:
    """One MCAP storage file, read from its first record to the last it can."""

    def __init__(self, path: Path):
        self.path = path
        self.name = path.name
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, tuple[str, str, str]] = {}   # id -> (name, encoding, text)
        self.losses: list[Loss] = []
        self.closed = False
        self.expected: dict[int, int] | None = None          # channel id -> messages
        self.index: list[tuple[int, int, int, int]] = []     # (offset, length, start, end)
        self.chunks = 0
        self.read_to = 0
        self.size = 0
        self.unknown: dict[int, int] = {}
        self.previous_end_ns: int | None = None              # end of the last good chunk
        self._counting = False   # message indexes after a damaged chunk still count for it

    # -- the file as a whole ---------------------------------------------------------------
    def messages(self):
        """Yields (Channel, log time ns, CDR bytes) of every readable message, in file order.

        Raises:
            UnreadableBag: not an MCAP file of ROS 2 messages (magic, header, profile).
        """
        try:
            handle = self.path.open('rb')
        except OSError as exc:
            raise UnreadableBag(f'{self.name}: cannot open ({exc.strerror})') from exc
        with handle:
            self.size = os.fstat(handle.fileno()).st_size
            if self.size < len(MAGIC):
                raise UnreadableBag(f'{self.name}: not an MCAP file ({self.size} bytes)')
            buf = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                yield from self._scan(buf)
            finally:
                buf.close()

    def _scan(self, buf):
        size = self.size
        if buf[:8] != MAGIC:
            raise UnreadableBag(f'{self.name}: not an MCAP file (it starts {buf[:8]!r})')
        data_start = self._header(buf)
        data_end = self._summary(buf, data_start)
        pos, damaged, tail = data_start, None, None
        while pos < data_end:
            if data_end - pos < 9:
                self._tail(buf, pos, data_end)
                tail = pos
                break
            op, length = buf[pos], _u64(buf, pos + 1)
            end = pos + 9 + length
            if op not in DATA_OPS or end > data_end:
                resume = self._resync(buf, pos + 1, data_end)
                if resume is None:
                    self._tail(buf, pos, data_end)
                    tail = pos
                    break
                reason = (f'unknown record type 0x{op:02x}' if op not in DATA_OPS else
                          f'a record of type 0x{op:02x} claims {length} bytes, past the '
                          f'next chunk')
                self._lose(pos, resume - pos, 'unreadable bytes', reason,
                           span=self._gap_span(buf, resume))
                pos, damaged = resume, None
                continue
            if op == OP_CHUNK:
                damaged = None
                try:
                    messages, definitions = self._chunk(buf, pos + 9, end)
                except _Bad as exc:
                    damaged = self._lose(pos, end - pos, 'damaged chunk', str(exc),
                                         span=self._chunk_span(buf, pos, end))
                    self._counting = True
                else:
                    yield from self._accept(messages, definitions)
            elif op == OP_MESSAGE_INDEX:
                if damaged is not None and self._counting:
                    self._count_index(buf, pos + 9, end, damaged)
            else:
                damaged = None
                if op in (OP_SCHEMA, OP_CHANNEL):
                    try:
                        self._definition(op, buf, pos + 9, end, commit=True)
                    except _Bad as exc:
                        self._lose(pos, end - pos, 'damaged definition record', str(exc))
                elif op == OP_MESSAGE:
                    try:
                        cid, log_ns, data = self._message(buf, pos + 9, end)
                    except _Bad as exc:
                        self._lose(pos, end - pos, 'damaged message record', str(exc))
                    else:
                        yield from self._deliver(cid, log_ns, data)
                elif op == OP_DATA_END:
                    pos = end
                    break
            pos = end
        self.read_to = min(pos if tail is None else tail, size)
        for loss in self.losses:
            if isinstance(loss.messages, dict):
                loss.messages = self._by_topic(loss.messages)

    def _header(self, buf) -> int:
        if self.size < 17 or buf[8] != OP_HEADER:
            raise UnreadableBag(f'{self.name}: its MCAP header record is missing or damaged')
        end = 17 + _u64(buf, 9)
        if end > self.size:
            raise UnreadableBag(f'{self.name}: its MCAP header record is damaged')
        try:
            profile = _Reader(buf, 17, end).string()
        except _Bad as exc:
            raise UnreadableBag(f'{self.name}: its MCAP header record is damaged ({exc})') \
                from exc
        if profile != 'ros2':
            raise UnreadableBag(f'{self.name}: MCAP profile {profile!r}, not a ROS 2 bag')
        return end

    def _summary(self, buf, data_start: int) -> int:
        """Read the summary (a cleanly closed file); returns where the data section ends."""
        size = self.size
        footer = size - FOOTER_BYTES
        if footer < data_start or buf[size - 8:size] != MAGIC:
            return size
        if buf[footer] != OP_FOOTER or _u64(buf, footer + 1) != 20:
            self._lose(footer, FOOTER_BYTES, 'damaged footer', 'its footer record is malformed')
            return footer
        summary_start, _, summary_crc = struct.unpack_from('<QQI', buf, footer + 9)
        if summary_start == 0:
            self.closed = True   # closed, without a summary: legal, nothing more to read
            return footer
        if not data_start <= summary_start <= footer:
            self._lose(footer, FOOTER_BYTES, 'damaged footer',
                       f'its summary offset {summary_start} lies outside the file')
            return footer
        if summary_crc and zlib.crc32(buf[summary_start:footer + 25]) != summary_crc:
            self._lose(summary_start, footer - summary_start, 'damaged summary',
                       'CRC mismatch; the data section is read without it')
            return summary_start
        try:
            self._parse_summary(buf, summary_start, footer)
        except _Bad as exc:
            self._lose(summary_start, footer - summary_start, 'damaged summary',
                       f'{exc}; the data section is read without it')
            self.channels.clear()
            self.schemas.clear()
            self.expected, self.index = None, []
            return summary_start
        self.closed = True
        return summary_start

    def _parse_summary(self, buf, pos: int, end: int) -> None:
        while pos < end:
            if end - pos < 9:
                raise _Bad(f'a summary record is cut off at byte {pos}')
            op, length = buf[pos], _u64(buf, pos + 1)
            content, stop = pos + 9, pos + 9 + length
            if stop > end:
                raise _Bad(f'a summary record at byte {pos} runs past the footer')
            if op in (OP_SCHEMA, OP_CHANNEL):
                self._definition(op, buf, content, stop, commit=True)
            elif op == OP_STATISTICS:
                r = _Reader(buf, content, stop)
                r.u64(), r.u16(), r.u32(), r.u32(), r.u32(), r.u32(), r.u64(), r.u64()
                n = r.u32()
                if n % 10:
                    raise _Bad('the statistics record is malformed')
                self.expected = {}
                for _ in range(n // 10):
                    cid = r.u16()
                    self.expected[cid] = r.u64()
            elif op == OP_CHUNK_INDEX:
                r = _Reader(buf, content, stop)
                start_ns, end_ns, offset, chunk_length = r.u64(), r.u64(), r.u64(), r.u64()
                self.index.append((offset, chunk_length, start_ns, end_ns))
            pos = stop
        self.index.sort()

    # -- records ---------------------------------------------------------------------------
    def _definition(self, op: int, buf, pos: int, end: int, *, commit: bool, into=None):
        r = _Reader(buf, pos, end)
        if op == OP_SCHEMA:
            sid = r.u16()
            name, encoding = r.string(), r.string()
            text = r.raw(r.u32()).decode(errors='replace')
            item = ('schema', sid, (name, encoding, text))
        else:
            cid, sid = r.u16(), r.u16()
            topic, encoding = r.string(), r.string()
            metadata = r.string_map()
            item = ('channel', cid, (sid, topic, encoding, metadata))
        if commit:
            self._commit([item])
        elif into is not None:
            into.append(item)

    def _commit(self, definitions) -> None:
        for kind, key, value in definitions:
            if kind == 'schema':
                self.schemas[key] = value
            else:
                sid, topic, encoding, metadata = value
                name, _, text = self.schemas.get(sid, ('', '', ''))
                self.channels[key] = Channel(key, topic, name, text, encoding, metadata)

    def _message(self, buf, pos: int, end: int):
        if end - pos < _MESSAGE_HEAD.size:
            raise _Bad(f'a message record of {end - pos} bytes is too short')
        cid, _, log_ns, _ = _MESSAGE_HEAD.unpack_from(buf, pos)
        return cid, log_ns, bytes(buf[pos + _MESSAGE_HEAD.size:end])

    def _chunk(self, buf, pos: int, end: int):
        """Check one chunk record; returns its messages and its definitions."""
        if end - pos < _CHUNK_HEAD.size:
            raise _Bad(f'a chunk record of {end - pos} bytes is too short')
        start_ns, end_ns, size, crc, clen = _CHUNK_HEAD.unpack_from(buf, pos)
        if clen > 16:
            raise _Bad(f'its compression name is {clen} bytes long')
        r = _Reader(buf, pos + _CHUNK_HEAD.size, end)
        compression = r.raw(clen).decode(errors='replace')
        if compression not in _COMPRESSIONS:
            raise _Bad(f'unknown compression {compression!r}')
        records_length = r.u64()
        if records_length != end - r.pos:
            raise _Bad(f'its records length ({records_length} bytes) does not match the '
                       f'record ({end - r.pos} bytes)')
        if size > MAX_CHUNK_BYTES:
            raise _Bad(f'it claims {size} uncompressed bytes')
        records = _decompress(compression, bytes(buf[r.pos:end]))
        if len(records) != size:
            raise _Bad(f'size mismatch: its header says {size} bytes, its records are '
                       f'{len(records)}')
        if crc:
            actual = zlib.crc32(records)
            if actual != crc:
                raise _Bad(f'CRC mismatch (stored 0x{crc:08x}, its records give 0x{actual:08x})')
        messages, definitions = [], []
        channels = set(self.channels)
        p = 0
        while p < size:
            if size - p < 9:
                raise _Bad(f'a record inside it is cut off at byte {p}')
            op, length = records[p], _u64(records, p + 1)
            stop = p + 9 + length
            if stop > size:
                raise _Bad(f'a record inside it (type 0x{op:02x}) runs past its end')
            if op == OP_MESSAGE:
                cid, log_ns, data = self._message(records, p + 9, stop)
                if not crc and not start_ns <= log_ns <= end_ns:
                    raise _Bad('a message inside it lies outside its time span')
                messages.append((cid, log_ns, data))
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._definition(op, records, p + 9, stop, commit=False, into=definitions)
                if op == OP_CHANNEL:
                    channels.add(definitions[-1][1])
            else:
                raise _Bad(f'a record of type 0x{op:02x} inside it')
            p = stop
        return messages, definitions

    def _accept(self, messages, definitions):
        self._commit(definitions)
        self.chunks += 1
        if messages:
            self.previous_end_ns = max(t for _, t, _ in messages)
        for cid, log_ns, data in messages:
            yield from self._deliver(cid, log_ns, data)

    def _deliver(self, cid: int, log_ns: int, data: bytes):
        channel = self.channels.get(cid)
        if channel is None:
            self.unknown[cid] = self.unknown.get(cid, 0) + 1
        else:
            yield channel, log_ns, data

    def _count_index(self, buf, pos: int, end: int, loss: Loss) -> None:
        """A message index after a damaged chunk: how many messages the chunk held."""
        try:
            r = _Reader(buf, pos, end)
            cid, n = r.u16(), r.u32()
            if n % 16 or pos + 6 + n != end:
                raise _Bad('malformed message index')
        except _Bad:
            loss.messages, self._counting = None, False
            return
        loss.messages = loss.messages or {}
        loss.messages[cid] = loss.messages.get(cid, 0) + n // 16

    def _by_topic(self, per_channel: dict) -> dict:
        out: dict[str, int] = {}
        for cid, n in per_channel.items():
            channel = self.channels.get(cid)
            key = channel.topic if channel else f'channel {cid} of {self.name}'
            out[key] = out.get(key, 0) + n
        return out

    # -- damage ----------------------------------------------------------------------------
    def _lose(self, pos: int, length: int, what: str, reason: str, *, span=None) -> Loss:
        start_ns, end_ns = span if span is not None else (None, None)
        loss = Loss(self.name, pos, length, what, reason, start_ns, end_ns)
        self.losses.append(loss)
        return loss

    def _gap_span(self, buf, resume: int):
        """Unreadable bytes before the chunk at ``resume``: from the end of the last good
        chunk to the start of that one, when both are known."""
        if self.previous_end_ns is None:
            return None
        start_ns = _u64(buf, resume + 9)
        if self.previous_end_ns <= start_ns <= self.previous_end_ns + MAX_CHUNK_SPAN_NS:
            return self.previous_end_ns, start_ns
        return None

    def _chunk_span(self, buf, pos: int, end: int):
        """A damaged chunk's time span: from the summary's index, else its own header."""
        for offset, _, start_ns, end_ns in self.index:
            if offset == pos:
                return start_ns, end_ns
        if end - pos >= 9 + 16:
            start_ns, end_ns = struct.unpack_from('<QQ', buf, pos + 9)
            if start_ns <= end_ns and end_ns - start_ns <= MAX_CHUNK_SPAN_NS and (
                    self.previous_end_ns is None
                    or abs(start_ns - self.previous_end_ns) <= MAX_CHUNK_SPAN_NS):
                return start_ns, end_ns
        return None

    def _tail(self, buf, pos: int, data_end: int) -> None:
        """The bytes from ``pos`` to the end cannot be read: an unfinished or damaged tail."""
        length = data_end - pos
        if length >= 9 and not self.closed and buf[pos] in DATA_OPS:
            op, claimed = buf[pos], 9 + _u64(buf, pos + 1)
            if claimed > length:
                if op == OP_CHUNK:
                    self._lose(pos, length, 'incomplete chunk',
                               f'the writer stopped while writing it ({length} of {claimed} '
                               f'bytes on disk)',
                               span=self._chunk_span(buf, pos, min(data_end, pos + claimed)))
                    return
                if op == OP_MESSAGE_INDEX:
                    loss = self._lose(pos, length, 'incomplete message index',
                                      'the writer stopped after its chunk; no message lost')
                    loss.messages = {}
                    return
                self._lose(pos, length, f'incomplete record (type 0x{op:02x})',
                           f'the writer stopped while writing it ({length} of {claimed} bytes)')
                return
        self._lose(pos, length, 'unreadable bytes',
                   'no well-formed record from here to the end of the data')

    def _resync(self, buf, start: int, data_end: int) -> int | None:
        """The offset of the next chunk that looks whole, at or after ``start``."""
        if self.index:
            return next((offset for offset, _, _, _ in self.index
                         if start <= offset < data_end), None)
        pos = start
        while True:
            pos = buf.find(b'\x06', pos, max(pos, data_end - 9 - _CHUNK_HEAD.size))
            if pos < 0:
                return None
            if self._looks_like_chunk(buf, pos, data_end):
                return pos
            pos += 1

    @staticmethod
    def _looks_like_chunk(buf, pos: int, data_end: int) -> bool:
        length = _u64(buf, pos + 1)
        if length < _CHUNK_HEAD.size + 8 or pos + 9 + length > data_end:
            return False
        start_ns, end_ns, size, _, clen = _CHUNK_HEAD.unpack_from(buf, pos + 9)
        if start_ns > end_ns or end_ns - start_ns > MAX_CHUNK_SPAN_NS or size > MAX_CHUNK_BYTES \
                or clen > 16 or _CHUNK_HEAD.size + clen + 8 > length:
            return False
        head_end = pos + 9 + _CHUNK_HEAD.size + clen
        if bytes(buf[head_end - clen:head_end]).decode(errors='replace') not in _COMPRESSIONS:
            return False
        records_length = _u64(buf, head_end)
        return records_length == length - _CHUNK_HEAD.size - clen - 8 and (
            clen or records_length == size)


def needs_rosbags(path: str | Path) -> bool:
    """A bag this module does not scan (sqlite3 storage, file compression): rosbags reads it."""
    meta_path = Path(path) / 'metadata.yaml'
    if not meta_path.is_file():
        return False
    try:
        info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        return info.get('storage_identifier') != 'mcap' or bool(info.get('compression_mode'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return False   # BagScan reports the unreadable metadata.yaml and reads the .mcap files


def _file_index(name: str) -> tuple:
    match = re.search(r'_(\d+)\.mcap$', name)
    return (int(match.group(1)) if match else -1, name)


class BagScan:
    """Every storage file of a rosbag2 MCAP bag (a folder, or one ``.mcap`` file).

    Iterate :meth:`messages` once; :attr:`recovery` is complete after it.

    Raises:
        UnreadableBag: no such bag, not an MCAP rosbag2, or (from :meth:`messages`) not one
            storage file readable.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.recovery = Recovery(self.path)
        self.files = self._find_files()
        self.recovery.files = [f.name for f in self.files]
        self.topic_infos: dict[str, TopicInfo] = {}
        self.file_infos: dict[str, FileInfo] = {}   # readable files only

    def _find_files(self) -> list[Path]:
        path = self.path
        if path.is_file() and path.suffix == '.mcap':
            self.recovery.metadata_yaml = None
            return [path]
        if not path.is_dir():
            raise UnreadableBag(f'{path}: not a readable rosbag2 (no such folder)')
        meta_path = path / 'metadata.yaml'
        if meta_path.is_file():
            info = self._metadata(meta_path)
            if info is not None:
                storage = info.get('storage_identifier')
                if storage != 'mcap':
                    raise UnreadableBag(f'{path}: storage {storage!r}: only MCAP bags are '
                                        'scanned record by record')
                if info.get('compression_mode'):
                    raise UnreadableBag(f'{path}: {info["compression_mode"]}-compressed bags '
                                        'are not scanned record by record')
                listed = [path / Path(str(p)).name for p in info.get('relative_file_paths', [])]
                missing = [p for p in listed if not p.is_file()]
                for p in missing:
                    self.recovery.losses.append(Loss(p.name, 0, 0, 'missing file',
                                                     'listed in metadata.yaml, not on disk'))
                present = [p for p in listed if p.is_file()]
                if present:
                    return present
        else:
            self.recovery.metadata_yaml = False
        files = sorted(path.glob('*.mcap'), key=lambda p: _file_index(p.name))
        if not files:
            raise UnreadableBag(f'{path}: not a readable rosbag2 (no metadata.yaml and no .mcap '
                                'file)' if not meta_path.is_file() else
                                f'{path}: not a readable rosbag2 (no storage file)')
        return files

    def _metadata(self, meta_path: Path) -> dict | None:
        try:
            info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
            if not isinstance(info, dict):
                raise TypeError('not a mapping')
            return info
        except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
            self.recovery.metadata_yaml = False
            self.recovery.losses.append(Loss('metadata.yaml', 0, meta_path.stat().st_size,
                                             'unreadable metadata.yaml', str(exc),
                                             messages={}))
            return None

    def messages(self):
        """Yields (topic, msgtype, log time ns, CDR bytes) of every readable message."""
        recovery = self.recovery
        readable = 0
        errors = []
        for path in self.files:
            scan = _FileScan(path)
            info = FileInfo(path.name)
            try:
                for channel, log_ns, data in scan.messages():
                    recovery.note(channel.topic, channel.msgtype, log_ns)
                    info.add(channel.topic, log_ns)
                    if channel.topic not in self.topic_infos:
                        self.topic_infos[channel.topic] = channel.topic_info()
                    yield channel, log_ns, data
            except UnreadableBag as exc:
                errors.append(str(exc))
                recovery.losses.append(Loss(path.name, 0, scan.size, 'unreadable file',
                                            str(exc)))
                recovery.closed = False
                continue
            readable += 1
            for channel in scan.channels.values():
                self.topic_infos.setdefault(channel.topic, channel.topic_info())
                topic = recovery.topics.setdefault(
                    channel.topic, TopicRecovery(channel.topic, channel.msgtype))
                if scan.closed and scan.expected is not None:
                    topic.expected = (topic.expected or 0) + scan.expected.get(channel.id, 0)
            recovery.losses += scan.losses
            recovery.chunks += scan.chunks
            recovery.closed = recovery.closed and scan.closed
            recovery.read_bytes[path.name] = (None if scan.closed else scan.read_to, scan.size)
            for cid, n in scan.unknown.items():
                recovery.unknown_channels[f'{path.name}: channel {cid}'] = n
            self.file_infos[path.name] = info
        if not readable:
            raise UnreadableBag(f'{self.path}: not a readable rosbag2 ({"; ".join(errors)})')
        recovery.closed = recovery.closed and recovery.metadata_yaml is not False


def scan(path: str | Path) -> Recovery:
    """Read every message of a bag (checking every chunk) and say what was read and lost.

    Raises:
        UnreadableBag: nothing of it can be read.
    """
    bag = BagScan(path)
    for _ in bag.messages():
        pass
    return bag.recovery


def reindex(path: str | Path) -> Recovery:
    """Make a bag a standard rosbag2 again; returns what the scan read and lost.

    A complete bag only gets its metadata.yaml rewritten (as ``ros2 bag reindex`` does). A
    storage file that was not closed or is damaged is rewritten with everything readable in
    it (a new, complete MCAP file under its own name, the original kept as
    ``<file>.orig``), and metadata.yaml is rebuilt from what the files now hold.

    Raises:
        UnreadableBag: nothing of it can be read (then nothing is changed).
        BagError: a path that is not a bag folder, or the rewritten files cannot be written.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise BagError(f'{folder}: reindex takes a bag folder')
    checked = BagScan(folder)
    for _ in checked.messages():
        pass
    recovery = checked.recovery
    damaged = {loss.file for loss in recovery.losses} | {
        name for name, (read_to, _) in recovery.read_bytes.items() if read_to is not None} | {
        key.split(':')[0] for key in recovery.unknown_channels}
    files = []
    topics: dict[str, TopicInfo] = {}
    for path_ in checked.files:
        info = checked.file_infos.get(path_.name)
        if info is None:
            continue    # unreadable: left as it is, not listed
        if path_.name in damaged:
            info = _rewrite(path_)
        files.append(info)
    for name, topic in checked.topic_infos.items():
        topics.setdefault(name, topic)
    try:
        write_metadata(folder, files, list(topics.values()))
    except OSError as exc:
        raise BagError(f'{folder}: cannot write metadata.yaml ({exc.strerror})') from exc
    return recovery


def _rewrite(path: Path) -> FileInfo:
    """Rewrite one storage file with every readable message; keep the original beside it."""
    tmp = path.with_name(path.name + '.reindex.tmp')
    backup = path.with_name(path.name + BACKUP_SUFFIX)
    n = 1
    while backup.exists():
        n += 1
        backup = path.with_name(f'{path.name}{BACKUP_SUFFIX}{n}')
    scan_ = _FileScan(path)
    try:
        tmp.unlink(missing_ok=True)
        writer = McapFileWriter(tmp, library='fumsnake_dynamics reindex')
        ids: dict[tuple[str, str], int] = {}
        for channel, log_ns, data in scan_.messages():
            key = (channel.topic, channel.msgtype)
            if key not in ids:
                ids[key] = writer.add_topic(channel.topic_info(), channel.msgdef)
            writer.write(ids[key], log_ns, data)
        for channel in scan_.channels.values():
            if (channel.topic, channel.msgtype) not in ids:
                ids[(channel.topic, channel.msgtype)] = writer.add_topic(channel.topic_info(),
                                                                         channel.msgdef)
        info = writer.close()
        path.replace(backup)
        tmp.replace(path)
    except OSError as exc:
        raise BagError(f'{path}: cannot rewrite ({exc.strerror})') from exc
    info.path = path.name
    return info

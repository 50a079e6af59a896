"""Read one MCAP storage file of a rosbag2 bag record by record, whatever state its recorder
left it in (:class:`FileScan`).

A recorder that dies (SIGKILL, power loss) leaves no metadata.yaml and no MCAP summary or
footer; a damaged disk leaves a chunk whose bytes no longer match. :class:`FileScan` reads a
storage file from its first record on, checks every chunk (its length fields, its
decompressed size, its CRC when the writer stored one, every record inside it) and yields the
messages of every chunk that passes; what does not pass is a
:class:`~fumsnake_runs.losses.Loss` (file, byte offset, length, the reason, the span of log
time it covered and, when the file says, the messages per topic it held). After a damaged
region it finds the next chunk again (from the summary's chunk index when there is one, else
by searching for the next well-formed chunk record), so everything readable before and after
is read. A whole bag is :class:`~fumsnake_runs.bag_scan.BagScan`;
:func:`~fumsnake_runs.rewrite.rewrite_bag` makes such a bag a standard one again.

Pure Python (``struct``, ``zlib``, ``mmap``); bag times are nanoseconds since the epoch (MCAP
log time = the recorder's receive time).
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path
import struct
import zlib

from fumsnake_runs.errors import UnreadableBag
from fumsnake_runs.losses import Loss
from fumsnake_runs.mcap_records import (
    CHUNK_HEAD,
    COMPRESSIONS,
    DATA_OPS,
    FOOTER_BYTES,
    MAGIC,
    MAX_CHUNK_BYTES,
    MAX_CHUNK_SPAN_NS,
    MESSAGE_HEAD,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    BadRecord,
    Channel,
    RecordReader,
    decompress,
    u64_at,
)


class FileScan:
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
            op, length = buf[pos], u64_at(buf, pos + 1)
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
                except BadRecord as exc:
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
                    except BadRecord as exc:
                        self._lose(pos, end - pos, 'damaged definition record', str(exc))
                elif op == OP_MESSAGE:
                    try:
                        cid, log_ns, data = self._message(buf, pos + 9, end)
                    except BadRecord as exc:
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
        end = 17 + u64_at(buf, 9)
        if end > self.size:
            raise UnreadableBag(f'{self.name}: its MCAP header record is damaged')
        try:
            profile = RecordReader(buf, 17, end).string()
        except BadRecord as exc:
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
        if buf[footer] != OP_FOOTER or u64_at(buf, footer + 1) != 20:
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
        except BadRecord as exc:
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
                raise BadRecord(f'a summary record is cut off at byte {pos}')
            op, length = buf[pos], u64_at(buf, pos + 1)
            content, stop = pos + 9, pos + 9 + length
            if stop > end:
                raise BadRecord(f'a summary record at byte {pos} runs past the footer')
            if op in (OP_SCHEMA, OP_CHANNEL):
                self._definition(op, buf, content, stop, commit=True)
            elif op == OP_STATISTICS:
                r = RecordReader(buf, content, stop)
                r.u64(), r.u16(), r.u32(), r.u32(), r.u32(), r.u32(), r.u64(), r.u64()
                n = r.u32()
                if n % 10:
                    raise BadRecord('the statistics record is malformed')
                self.expected = {}
                for _ in range(n // 10):
                    cid = r.u16()
                    self.expected[cid] = r.u64()
            elif op == OP_CHUNK_INDEX:
                r = RecordReader(buf, content, stop)
                start_ns, end_ns, offset, chunk_length = r.u64(), r.u64(), r.u64(), r.u64()
                self.index.append((offset, chunk_length, start_ns, end_ns))
            pos = stop
        self.index.sort()

    # -- records ---------------------------------------------------------------------------
    def _definition(self, op: int, buf, pos: int, end: int, *, commit: bool, into=None):
        r = RecordReader(buf, pos, end)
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
        if end - pos < MESSAGE_HEAD.size:
            raise BadRecord(f'a message record of {end - pos} bytes is too short')
        cid, _, log_ns, _ = MESSAGE_HEAD.unpack_from(buf, pos)
        return cid, log_ns, bytes(buf[pos + MESSAGE_HEAD.size:end])

    def _chunk(self, buf, pos: int, end: int):
        """Check one chunk record; returns its messages and its definitions."""
        if end - pos < CHUNK_HEAD.size:
            raise BadRecord(f'a chunk record of {end - pos} bytes is too short')
        start_ns, end_ns, size, crc, clen = CHUNK_HEAD.unpack_from(buf, pos)
        if clen > 16:
            raise BadRecord(f'its compression name is {clen} bytes long')
        r = RecordReader(buf, pos + CHUNK_HEAD.size, end)
        compression = r.raw(clen).decode(errors='replace')
        if compression not in COMPRESSIONS:
            raise BadRecord(f'unknown compression {compression!r}')
        records_length = r.u64()
        if records_length != end - r.pos:
            raise BadRecord(f'its records length ({records_length} bytes) does not match the '
                       f'record ({end - r.pos} bytes)')
        if size > MAX_CHUNK_BYTES:
            raise BadRecord(f'it claims {size} uncompressed bytes')
        records = decompress(compression, bytes(buf[r.pos:end]))
        if len(records) != size:
            raise BadRecord(f'size mismatch: its header says {size} bytes, its records are '
                       f'{len(records)}')
        if crc:
            actual = zlib.crc32(records)
            if actual != crc:
                raise BadRecord(f'CRC mismatch (stored 0x{crc:08x}, its records give '
                                f'0x{actual:08x})')
        messages, definitions = [], []
        channels = set(self.channels)
        p = 0
        while p < size:
            if size - p < 9:
                raise BadRecord(f'a record inside it is cut off at byte {p}')
            op, length = records[p], u64_at(records, p + 1)
            stop = p + 9 + length
            if stop > size:
                raise BadRecord(f'a record inside it (type 0x{op:02x}) runs past its end')
            if op == OP_MESSAGE:
                cid, log_ns, data = self._message(records, p + 9, stop)
                if not crc and not start_ns <= log_ns <= end_ns:
                    raise BadRecord('a message inside it lies outside its time span')
                messages.append((cid, log_ns, data))
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._definition(op, records, p + 9, stop, commit=False, into=definitions)
                if op == OP_CHANNEL:
                    channels.add(definitions[-1][1])
            else:
                raise BadRecord(f'a record of type 0x{op:02x} inside it')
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
            r = RecordReader(buf, pos, end)
            cid, n = r.u16(), r.u32()
            if n % 16 or pos + 6 + n != end:
                raise BadRecord('malformed message index')
        except BadRecord:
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
        start_ns = u64_at(buf, resume + 9)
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
            op, claimed = buf[pos], 9 + u64_at(buf, pos + 1)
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
            pos = buf.find(b'\x06', pos, max(pos, data_end - 9 - CHUNK_HEAD.size))
            if pos < 0:
                return None
            if self._looks_like_chunk(buf, pos, data_end):
                return pos
            pos += 1

    @staticmethod
    def _looks_like_chunk(buf, pos: int, data_end: int) -> bool:
        length = u64_at(buf, pos + 1)
        if length < CHUNK_HEAD.size + 8 or pos + 9 + length > data_end:
            return False
        start_ns, end_ns, size, _, clen = CHUNK_HEAD.unpack_from(buf, pos + 9)
        if start_ns > end_ns or end_ns - start_ns > MAX_CHUNK_SPAN_NS or size > MAX_CHUNK_BYTES \
                or clen > 16 or CHUNK_HEAD.size + clen + 8 > length:
            return False
        head_end = pos + 9 + CHUNK_HEAD.size + clen
        if bytes(buf[head_end - clen:head_end]).decode(errors='replace') not in COMPRESSIONS:
            return False
        records_length = u64_at(buf, head_end)
        return records_length == length - CHUNK_HEAD.size - clen - 8 and (
            clen or records_length == size)

"""The records of an MCAP file, as rosbag2 writes them: opcodes, fixed layouts, bounded field
reads, chunk decompression and the channel a message belongs to.

Pure Python (``struct``); the scan of a file is :mod:`fumsnake_runs.file_scan`.
"""

from __future__ import annotations

from dataclasses import dataclass
import struct

import yaml

from fumsnake_runs.bag_writer import TopicInfo

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, \
    0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0F
#: Opcodes a data section may hold (a damaged DataEnd lets the scan run into the summary).
DATA_OPS = frozenset(range(0x03, 0x10))
#: Footer record (opcode, length, summary start, summary offset start, summary CRC) + magic.
FOOTER_BYTES = 1 + 8 + 20 + len(MAGIC)
#: A chunk's fixed fields: start, end, uncompressed size, CRC, compression length.
CHUNK_HEAD = struct.Struct('<QQQII')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
MESSAGE_HEAD = struct.Struct('<HIQQ')   # channel, sequence, log time, publish time
COMPRESSIONS = ('', 'zstd', 'lz4')
#: Largest chunk a well-formed header may announce (bytes): beyond this it is damage.
MAX_CHUNK_BYTES = 1 << 32
#: A chunk covering more log time than this is taken as a damaged header (ns).
MAX_CHUNK_SPAN_NS = 3600 * 10**9


class BadRecord(Exception):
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


class RecordReader:
    """Bounded little-endian fields of one record's bytes."""

    __slots__ = ('buf', 'end', 'pos')

    def __init__(self, buf, pos: int, end: int):
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, n: int) -> int:
        start = self.pos
        if n < 0 or start + n > self.end:
            raise BadRecord(f'a field runs past the end of its record (byte {start})')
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
            raise BadRecord(f'a string is not UTF-8 ({exc.reason})') from exc

    def string_map(self) -> dict:
        n = self.u32()
        end = self.pos + n
        if end > self.end:
            raise BadRecord('a map runs past the end of its record')
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        if self.pos != end:
            raise BadRecord('a map does not end where its length says')
        return out


def decompress(compression: str, data: bytes) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        from backports import zstd  # what rosbags reads zstd chunks with
        try:
            return zstd.decompress(data)
        except zstd.ZstdError as exc:
            raise BadRecord(f'its zstd data does not decompress ({exc})') from exc
    import lz4.frame
    try:
        return lz4.frame.decompress(data)
    except RuntimeError as exc:
        raise BadRecord(f'its lz4 data does not decompress ({exc})') from exc


def u64_at(buf, pos: int) -> int:
    return _U64.unpack_from(buf, pos)[0]

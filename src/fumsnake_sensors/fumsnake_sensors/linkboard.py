"""The link-board wire protocol (docs/link_board_protocol.md): frames, CRC, streaming decoder.

Pure: no rclpy, no I/O. The node and the mock boards both use this module, so the format is
defined in exactly one place.

A DATA frame (board → host) is 41 bytes, little-endian::

    A5 5A | type=0x01 | address | seq u16 | status u8 | 8 × cell i16 | 8 × IR u16 | CRC u16

A POLL frame (host → boards) is 8 bytes: ``A5 5A | type=0x02 | address | seq u16 | CRC u16``;
address 0xFF polls every board (they answer in address order). A board copies the poll's
``seq`` into its reply, so the host knows which poll (and sampling instant) every frame answers
and a missing reply shows as a gap. The CRC is CRC-16/CCITT-FALSE (poly
0x1021, init 0xFFFF, no reflection, no final XOR) over every byte after the two sync bytes up to
the CRC, sent low byte first.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass, field
import struct
from typing import NamedTuple

SYNC = b'\xa5\x5a'
TYPE_DATA = 0x01
TYPE_POLL = 0x02
BROADCAST = 0xFF
MAX_ADDRESS = 0xFE
N_CELLS = 8
N_IR = 8
BAUD = 1_000_000
FRAME_RATE_HZ = 100.0

_DATA_BODY = struct.Struct('<BBHB8h8H')   # type, address, seq, status, cells, IR
_POLL_BODY = struct.Struct('<BBH')        # type, address, seq
_CRC = struct.Struct('<H')
DATA_LEN = len(SYNC) + _DATA_BODY.size + _CRC.size   # 41
POLL_LEN = len(SYNC) + _POLL_BODY.size + _CRC.size   # 8
_LENGTHS = {TYPE_DATA: DATA_LEN, TYPE_POLL: POLL_LEN}
SEQ_MODULO = 1 << 16
#: A sequence step of at least this much (i.e. the counter went backwards) is a board restart,
#: not 32768+ lost frames.
SEQ_RESTART_GAP = 1 << 15

STATUS_CELL_SATURATED = 0x01
STATUS_IR_FAULT = 0x02
STATUS_BROWN_OUT = 0x04
STATUS_POWER_UP = 0x08   # first frame since the board powered up
STATUS_RESERVED = 0xF0   # "others 0": a board that sets one does not speak this protocol version
#: The status bits by name (docs/link_board_protocol.md, DATA frame, offset 6), in bit order.
STATUS_BITS = {
    'cell_saturated': STATUS_CELL_SATURATED,
    'ir_fault': STATUS_IR_FAULT,
    'brown_out': STATUS_BROWN_OUT,
    'power_up': STATUS_POWER_UP,
}

#: Bit times per byte on the wire (8N1: start bit, 8 data bits, stop bit).
BITS_PER_BYTE = 10
#: Reply slot of one board: board *a* starts answering a broadcast poll (a - 1) x SLOT_S after
#: the poll's last stop bit (the board's own timer, whatever the baud rate).
SLOT_S = 500e-6


def wire_time_s(n_bytes: int, baud: int = BAUD) -> float:
    """Time ``n_bytes`` take on the line at ``baud`` (8N1), s."""
    return n_bytes * BITS_PER_BYTE / baud


def min_poll_interval_s(addresses, baud: int = BAUD) -> float:
    """Shortest time from one broadcast poll to the next that the boards at ``addresses`` need, s.

    The poll's own wire time plus every reply slot up to the end of the highest address's slot
    (board *a* answers in [(a - 1), a) x ``SLOT_S`` after the poll): eight boards 1..8 at
    1 Mbaud need 80 us + 8 x 500 us = 4.08 ms. A poll sent sooner lands on the replies of the
    one before (a collision on the shared pair) and makes every board sample again mid-reply.
    Address 0 (allowed by the frame format, undefined by the slot rule) is counted as slot 1.
    """
    addresses = list(addresses)
    if not addresses:
        raise ValueError('no board addresses')
    slots = max(1, max(int(a) for a in addresses))
    return wire_time_s(POLL_LEN, baud) + slots * SLOT_S


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b'123456789' is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


class DataFrame(NamedTuple):
    """One decoded DATA frame: raw readings as the board sent them."""

    address: int
    seq: int
    status: int
    cells: tuple[int, ...]   # 8 load-cell ADC counts, signed
    ir: tuple[int, ...]      # 8 IR ADC counts, unsigned


class PollFrame(NamedTuple):
    """One decoded POLL frame (host → boards)."""

    address: int
    seq: int = 0


def encode_data(address: int, seq: int, cells, ir, status: int = 0) -> bytes:
    """A DATA frame. ``cells`` are 8 ints in int16 range, ``ir`` 8 ints in uint16 range."""
    if not 0 <= address <= MAX_ADDRESS:
        raise ValueError(f'address must be 0..{MAX_ADDRESS}, got {address}')
    cells = tuple(int(c) for c in cells)
    ir = tuple(int(v) for v in ir)
    if len(cells) != N_CELLS or len(ir) != N_IR:
        raise ValueError(f'need {N_CELLS} cells and {N_IR} IR readings')
    try:
        body = _DATA_BODY.pack(TYPE_DATA, address, seq % SEQ_MODULO, status, *cells, *ir)
    except struct.error as exc:
        raise ValueError(f'reading out of range: {exc}') from exc
    return SYNC + body + _CRC.pack(crc16(body))


def encode_poll(address: int = BROADCAST, seq: int = 0) -> bytes:
    """A POLL frame for one board, or for all (``BROADCAST``); ``seq`` is echoed in replies."""
    if not 0 <= address <= BROADCAST:
        raise ValueError(f'address must be 0..255, got {address}')
    body = _POLL_BODY.pack(TYPE_POLL, address, seq % SEQ_MODULO)
    return SYNC + body + _CRC.pack(crc16(body))


@dataclass
class BoardCounters:
    """Per-address sequence bookkeeping."""

    frames: int = 0
    lost_frames: int = 0
    duplicates: int = 0
    restarts: int = 0
    crc_errors: int = 0      # attributed by the (unverified) address byte of the bad frame
    last_seq: int | None = None


@dataclass
class DecoderStats:
    """Counters of one decoder: every byte is either part of a good frame or counted here."""

    frames: int = 0
    polls: int = 0
    crc_errors: int = 0
    bytes_skipped: int = 0
    resyncs: int = 0
    boards: dict[int, BoardCounters] = field(default_factory=dict)

    def board(self, address: int) -> BoardCounters:
        counters = self.boards.get(address)
        if counters is None:
            counters = self.boards[address] = BoardCounters()
        return counters


class Decoder:
    """Streaming decoder: feed any bytes, get the good frames; never raises on input.

    After garbage it resynchronises on the next ``A5 5A`` followed by a known type. A frame whose
    CRC fails is counted and only its first sync byte is dropped, so a good frame that starts
    inside a corrupted one is still found. Sequence gaps per address are counted as lost frames;
    a repeated sequence number is a duplicate (dropped); a backwards jump is a board restart.
    """

    def __init__(self, max_buffer: int = 4096):
        self._buf = bytearray()
        self._max_buffer = max_buffer
        self._in_sync = True
        self.stats = DecoderStats()

    def feed(self, data: bytes | bytearray | memoryview) -> list[DataFrame | PollFrame]:
        """Add bytes; return every complete good frame (DATA and POLL) in stream order."""
        buf = self._buf
        buf += data
        out: list[DataFrame | PollFrame] = []
        stats = self.stats
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # keep a trailing first sync byte: it may be the start of the next frame
                keep_from = n - 1 if n > pos and buf[n - 1] == SYNC[0] else n
                self._skip(keep_from - pos)
                pos = keep_from
                break
            if start > pos:
                self._skip(start - pos)
                pos = start
            if n - start < 3:
                break
            length = _LENGTHS.get(buf[start + 2])
            if length is None:
                self._skip(1)
                pos = start + 1
                continue
            if n - start < length:
                break
            end = start + length
            body = memoryview(buf)[start + 2:end - 2]
            (crc,) = _CRC.unpack_from(buf, end - 2)
            if crc16(body) != crc:
                body.release()
                stats.crc_errors += 1
                if length == DATA_LEN:
                    stats.board(buf[start + 3]).crc_errors += 1
                self._skip(1)
                pos = start + 1
                continue
            if length == DATA_LEN:
                fields = _DATA_BODY.unpack(body)
                body.release()
                frame = DataFrame(fields[1], fields[2], fields[3], fields[4:12], fields[12:20])
                if self._sequence(frame):
                    out.append(frame)
            else:
                (_type, address, seq) = _POLL_BODY.unpack(body)
                body.release()
                stats.polls += 1
                self._in_sync = True
                out.append(PollFrame(address, seq))
            pos = end
        del buf[:pos]
        if len(buf) > self._max_buffer:   # cannot happen with fixed lengths; a guard all the same
            self._skip(len(buf))
            buf.clear()
        return out

    def _skip(self, count: int) -> None:
        if count > 0:
            if self._in_sync:
                self.stats.resyncs += 1   # one resync per run of skipped bytes
                self._in_sync = False
            self.stats.bytes_skipped += count

    def _sequence(self, frame: DataFrame) -> bool:
        self._in_sync = True
        stats = self.stats
        board = stats.board(frame.address)
        if board.last_seq is not None:
            gap = (frame.seq - board.last_seq) % SEQ_MODULO
            if gap == 0:
                board.duplicates += 1
                return False
            if gap >= SEQ_RESTART_GAP:
                board.restarts += 1
            else:
                board.lost_frames += gap - 1
        board.last_seq = frame.seq
        board.frames += 1
        stats.frames += 1
        return True

    def forget(self, address: int | None = None) -> None:
        """Forget the last sequence number (after a reconnect a gap is not a loss)."""
        for addr, board in self.stats.boards.items():
            if address is None or addr == address:
                board.last_seq = None
        if address is None:
            self._buf.clear()

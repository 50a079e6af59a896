"""Dynamixel Protocol 1.0 packets: encoding, checksum, and a resynchronising stream parser.

Instruction packet ``FF FF ID LEN INST P1..PN CHK``, status packet ``FF FF ID LEN ERR P1..PN CHK``,
``LEN = N + 2`` and ``CHK = ~(ID + LEN + INST/ERR + sum(P)) & 0xFF``. Pure: no I/O, no rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import enum

from fumsnake_driver.errors import ProtocolError

HEADER = b'\xff\xff'
BROADCAST_ID = 0xFE
MAX_ID = 0xFD
#: The RX-64's receive buffer: no instruction packet may be longer (UM110 p.37).
MAX_RX64_PACKET_BYTES = 143
#: A gap longer than this between two bytes of one packet makes the servo drop the partial packet.
BYTE_GAP_TIMEOUT_S = 0.1
#: Bytes on the wire per transmitted byte (8N1: start + 8 data + stop).
BITS_PER_BYTE = 10


class Instruction(enum.IntEnum):
    """The seven Protocol 1.0 instructions of the RX-64, plus the two it lacks (for tests)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    RESET = 0x06
    SYNC_WRITE = 0x83
    SYNC_READ = 0x82  # Protocol 2.0 only: an RX-64 answers it with the Instruction error
    BULK_READ = 0x92  # MX/X series only: an RX-64 answers it with the Instruction error


RX64_INSTRUCTIONS = frozenset({Instruction.PING, Instruction.READ, Instruction.WRITE,
                               Instruction.REG_WRITE, Instruction.ACTION, Instruction.RESET,
                               Instruction.SYNC_WRITE})


class ErrorBit(enum.IntFlag):
    """Bits of the status packet's error byte (bit 7 is always 0)."""

    INPUT_VOLTAGE = 0x01
    ANGLE_LIMIT = 0x02
    OVERHEATING = 0x04
    RANGE = 0x08
    CHECKSUM = 0x10
    OVERLOAD = 0x20
    INSTRUCTION = 0x40


#: Error bits that are conditions of the servo (present in every status while they last).
#: (Plain ints: the control loop tests every status packet, and IntFlag arithmetic costs
#: microseconds there.)
CONDITION_BITS = int(ErrorBit.INPUT_VOLTAGE | ErrorBit.OVERHEATING | ErrorBit.OVERLOAD)
#: Error bits that say the instruction just sent was refused, fully or in part.
INSTRUCTION_BITS = int(ErrorBit.ANGLE_LIMIT | ErrorBit.RANGE | ErrorBit.CHECKSUM
                       | ErrorBit.INSTRUCTION)


def error_names(error: int) -> list[str]:
    """Names of every set bit of an error byte, lowest bit first ('INPUT_VOLTAGE', ...)."""
    return [bit.name for bit in ErrorBit if error & bit.value]


def checksum(body: Iterable[int]) -> int:
    """Protocol 1.0 checksum of ID, LEN, INST/ERR and the parameters."""
    return ~sum(body) & 0xFF


def _packet(servo_id: int, code: int, params: bytes) -> bytes:
    if not 0 <= servo_id <= BROADCAST_ID:
        raise ProtocolError(f'ID {servo_id} outside 0..254')
    if not 0 <= code <= 0xFF:
        raise ProtocolError(f'instruction/error byte {code} outside 0..255')
    length = len(params) + 2
    if length > 0xFF:
        raise ProtocolError(f'{len(params)} parameters do not fit one packet')
    body = bytes((servo_id, length, code)) + bytes(params)
    return HEADER + body + bytes((checksum(body),))


def encode_instruction(servo_id: int, instruction: int, params: bytes = b'') -> bytes:
    """An instruction packet."""
    return _packet(servo_id, int(instruction), bytes(params))


def encode_status(servo_id: int, error: int, params: bytes = b'') -> bytes:
    """A status packet (what a servo sends back)."""
    if error & 0x80:
        raise ProtocolError('bit 7 of the error byte is always 0')
    return _packet(servo_id, int(error), bytes(params))


def encode_read(servo_id: int, address: int, length: int) -> bytes:
    return encode_instruction(servo_id, Instruction.READ, bytes((address, length)))


def encode_write(servo_id: int, address: int, data: bytes) -> bytes:
    return encode_instruction(servo_id, Instruction.WRITE, bytes((address,)) + bytes(data))


def encode_sync_write(address: int, data_length: int, items: Mapping[int, bytes]) -> bytes:
    """SYNC_WRITE to the broadcast ID: ``addr, L, (id, L bytes) x N``.

    Raises:
        ProtocolError: a slice is not ``data_length`` bytes long, or the packet is longer than
            the RX-64's 143-byte receive buffer.
    """
    params = bytearray((address, data_length))
    for servo_id, data in items.items():
        if len(data) != data_length:
            raise ProtocolError(f'SYNC_WRITE slice for ID {servo_id} is {len(data)} bytes, '
                                f'expected {data_length}')
        params.append(servo_id)
        params += data
    packet = encode_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, bytes(params))
    if len(packet) > MAX_RX64_PACKET_BYTES:
        raise ProtocolError(f'SYNC_WRITE of {len(packet)} bytes exceeds the RX-64 buffer '
                            f'({MAX_RX64_PACKET_BYTES})')
    return packet


def u16(value: int) -> bytes:
    """A 16-bit register value, little-endian."""
    if not 0 <= value <= 0xFFFF:
        raise ProtocolError(f'{value} does not fit 16 bits')
    return bytes((value & 0xFF, value >> 8))


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Time ``n_bytes`` take on an 8N1 line at ``baud``."""
    return n_bytes * BITS_PER_BYTE / baud


@dataclass(frozen=True)
class Packet:
    """One packet from the byte stream. ``code`` is the instruction or the error byte."""

    servo_id: int
    code: int
    params: bytes
    checksum_ok: bool

    @property
    def length(self) -> int:
        """Bytes on the wire, header to checksum."""
        return len(self.params) + 6


def decode_packet(data: bytes) -> Packet | None:
    """``data`` as exactly one whole packet, header to checksum; None if it is not exactly one.

    The receiver's fast path for a chunk that holds just the expected reply; anything else
    (garbage, a partial packet, several packets) is for :class:`PacketParser`, which agrees
    with this function on every input this accepts.
    """
    n = len(data)
    if (n < 6 or data[0] != 0xFF or data[1] != 0xFF or data[2] == 0xFF
            or data[3] + 4 != n):
        return None
    return Packet(servo_id=data[2], code=data[4], params=bytes(data[5:-1]),
                  checksum_ok=~sum(data[2:-1]) & 0xFF == data[-1])


class PacketParser:
    """Splits a byte stream into packets, as a servo's receiver does.

    Garbage before a header is skipped (and counted); ``FF FF FF`` resynchronises on the last two
    0xFF; a packet whose next byte comes more than :data:`BYTE_GAP_TIMEOUT_S` after the previous
    one is dropped. Packets with a wrong checksum are returned with ``checksum_ok=False`` (the
    receiver decides what to do); a LEN below 2 is skipped as garbage.
    """

    def __init__(self, *, gap_timeout_s: float = BYTE_GAP_TIMEOUT_S):
        self._buf = bytearray()
        self._last_byte_t: float | None = None
        self._gap_timeout_s = gap_timeout_s
        self.skipped_bytes = 0
        self.dropped_partial = 0

    def feed(self, data: bytes, now_s: float = 0.0) -> list[Packet]:
        if (self._buf and self._last_byte_t is not None
                and now_s - self._last_byte_t > self._gap_timeout_s):
            self.dropped_partial += 1
            self.skipped_bytes += len(self._buf)
            self._buf.clear()
        if data:
            self._last_byte_t = now_s
        self._buf += data
        packets = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf.endswith(b'\xff') else 0
                self.skipped_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                break
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 4:
                break
            if buf[2] == 0xFF:  # FF FF FF: the real header starts one byte later
                self.skipped_bytes += 1
                del buf[0]
                continue
            length = buf[3]
            if length < 2:
                self.skipped_bytes += 2
                del buf[:2]
                continue
            total = length + 4
            if len(buf) < total:
                break
            body = bytes(buf[2:total - 1])
            packets.append(Packet(servo_id=body[0], code=body[2], params=body[3:],
                                  checksum_ok=checksum(body) == buf[total - 1]))
            del buf[:total]
        return packets

    @property
    def pending(self) -> int:
        """Bytes held for an incomplete packet."""
        return len(self._buf)

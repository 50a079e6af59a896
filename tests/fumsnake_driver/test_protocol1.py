"""Protocol 1.0 codec against the worked examples of the reference sheet (bytes written out)."""

import random

import pytest

from fumsnake_driver.errors import ProtocolError
from fumsnake_driver.protocol1 import (
    ErrorBit,
    Instruction,
    Packet,
    PacketParser,
    checksum,
    decode_packet,
    encode_instruction,
    encode_read,
    encode_status,
    encode_sync_write,
    encode_write,
    error_names,
    wire_time_s,
)


def h(text: str) -> bytes:
    return bytes.fromhex(text)


@pytest.mark.parametrize('packet, expected', [
    (encode_instruction(1, Instruction.PING), 'FF FF 01 02 01 FB'),
    (encode_status(1, 0), 'FF FF 01 02 00 FC'),
    (encode_read(1, 43, 1), 'FF FF 01 04 02 2B 01 CC'),
    (encode_status(1, 0, b'\x20'), 'FF FF 01 03 00 20 DB'),
    (encode_write(1, 0x0C, b'\x64\xaa'), 'FF FF 01 05 03 0C 64 AA DC'),
    (encode_write(0xFE, 3, b'\x01'), 'FF FF FE 04 03 03 01 F6'),
    (encode_status(1, 0x24), 'FF FF 01 02 24 D8'),
    (encode_sync_write(30, 4, {0: h('1000 5001'), 1: h('2002 6003')}),
     'FF FF FE 0E 83 1E 04 00 10 00 50 01 01 20 02 60 03 67'),
])
def test_worked_examples(packet, expected):
    assert packet == h(expected)


def test_checksum_is_inverted_low_byte_of_sum():
    # 0x01 + 0x04 + 0x02 + 0x2B + 0x01 = 0x33 -> ~0x33 & 0xFF = 0xCC
    assert checksum([0x01, 0x04, 0x02, 0x2B, 0x01]) == 0xCC
    assert checksum([0xFF, 0xFF, 0x02]) == (~(0xFF + 0xFF + 0x02)) & 0xFF


def test_error_names_every_bit():
    assert error_names(0x7F) == ['INPUT_VOLTAGE', 'ANGLE_LIMIT', 'OVERHEATING', 'RANGE',
                                 'CHECKSUM', 'OVERLOAD', 'INSTRUCTION']
    assert error_names(ErrorBit.OVERLOAD | ErrorBit.OVERHEATING) == ['OVERHEATING', 'OVERLOAD']
    with pytest.raises(ProtocolError):
        encode_status(1, 0x80)


def test_sync_write_checks_slices_and_buffer():
    with pytest.raises(ProtocolError, match='expected 4'):
        encode_sync_write(30, 4, {1: b'\x00\x00\x00'})
    # 8 servos x (goal + speed) = 48 bytes: fits the 143-byte buffer
    assert len(encode_sync_write(30, 4, {i: bytes(4) for i in range(1, 9)})) == 48
    with pytest.raises(ProtocolError, match='143'):
        encode_sync_write(30, 4, {i: bytes(4) for i in range(1, 30)})


def test_parser_skips_garbage_and_resyncs():
    parser = PacketParser()
    stream = h('00 13 FF 42') + h('FF FF FF 01 02 00 FC') + h('FF FF 02 03 00 20 DA')
    packets = parser.feed(stream)
    assert [(p.servo_id, p.code, p.params, p.checksum_ok) for p in packets] == [
        (1, 0, b'', True), (2, 0, b'\x20', True)]
    assert parser.skipped_bytes == 5  # 00 13 FF 42 and the extra FF


def test_parser_byte_at_a_time_and_bad_checksum():
    parser = PacketParser()
    out = []
    for i, byte in enumerate(h('FF FF 01 04 02 2B 01 CD')):
        out += parser.feed(bytes((byte,)), now_s=i * 1e-5)
    assert len(out) == 1 and not out[0].checksum_ok and out[0].params == h('2B 01')


def test_parser_drops_partial_packet_after_gap():
    parser = PacketParser()
    assert parser.feed(h('FF FF 01 04 02'), now_s=0.0) == []
    # 150 ms later the servo has dropped the partial packet; a new one is parsed cleanly
    packets = parser.feed(h('FF FF 01 02 01 FB'), now_s=0.15)
    assert [(p.servo_id, p.code) for p in packets] == [(1, Instruction.PING)]
    assert parser.dropped_partial == 1


def test_parser_round_trip_random_packets():
    rng = random.Random(3)
    stream, sent = b'', []
    for _ in range(200):
        sid = rng.randrange(0, 254)
        params = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 20)))
        code = rng.randrange(0, 0x80)
        sent.append((sid, code, params))
        stream += encode_status(sid, code, params)
    parser = PacketParser()
    got = []
    i = 0
    while i < len(stream):
        n = rng.randrange(1, 30)
        got += parser.feed(stream[i:i + n])
        i += n
    assert [(p.servo_id, p.code, p.params) for p in got] == sent
    assert all(p.checksum_ok for p in got)


def test_wire_time():
    assert wire_time_s(48, 1_000_000) == pytest.approx(480e-6)
    assert wire_time_s(6, 57_600) == pytest.approx(60 / 57_600)


def test_decode_packet_agrees_with_the_parser():
    assert decode_packet(h('FF FF 01 03 00 20 DB')) == Packet(1, 0, b'\x20', True)
    assert decode_packet(h('FF FF 01 03 00 20 DC')).checksum_ok is False
    for not_one in ('FF FF 01 03 00 20', 'FF FF 01 03 00 20 DB FF', '00 FF FF 01 02 00 FC',
                    'FF FF FF 01 02 00 FC', 'FF FF 01 01 00 FD', ''):
        assert decode_packet(h(not_one)) is None, not_one
    rng = random.Random(5)
    for _ in range(3000):
        raw = bytearray(encode_status(rng.randrange(0, 254), rng.randrange(0, 0x80),
                                      bytes(rng.randrange(256) for _ in range(rng.randrange(9)))))
        for _ in range(rng.randrange(3)):  # damage some: flip, drop or add a byte
            k = rng.randrange(len(raw))
            choice = rng.randrange(3)
            if choice == 0:
                raw[k] ^= 1 << rng.randrange(8)
            elif choice == 1:
                del raw[k]
            else:
                raw.insert(k, rng.randrange(256))
        packet = decode_packet(bytes(raw))
        parser = PacketParser()
        packets = parser.feed(bytes(raw))
        exactly_one = len(packets) == 1 and not parser.skipped_bytes and not parser.pending
        # the fast path accepts exactly the inputs the parser reads as one whole packet
        assert (packet is not None) == exactly_one
        if packet is not None:
            assert packets == [packet] and packet.length == len(raw)

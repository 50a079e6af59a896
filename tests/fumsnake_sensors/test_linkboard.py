"""The link-board codec: CRC, frame layout, streaming decoder (resync, CRC, sequence gaps)."""

import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest

from fumsnake_sensors import linkboard as lb

SETTINGS = settings(derandomize=True, max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE written out bit by bit (independent of binascii)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def test_crc_catalogue_check_value():
    assert lb.crc16(b'123456789') == 0x29B1
    assert crc16_bitwise(b'123456789') == 0x29B1


@given(st.binary(max_size=64))
@SETTINGS
def test_crc_matches_bitwise(data):
    assert lb.crc16(data) == crc16_bitwise(data)


def test_data_frame_layout_is_the_documented_one():
    frame = lb.encode_data(3, 0x0102, [100, -200, 0, 0, 0, 0, 0, 32767],
                           [496, 620, 745, 931, 1117, 1613, 2854, 0], status=0x01)
    assert len(frame) == lb.DATA_LEN == 41
    assert frame[:2] == b'\xa5\x5a'
    assert frame[2] == lb.TYPE_DATA and frame[3] == 3
    assert frame[4:6] == b'\x02\x01'                     # seq little-endian
    assert frame[6] == 0x01                              # status
    assert struct.unpack('<8h', frame[7:23])[1] == -200
    assert struct.unpack('<8H', frame[23:39])[6] == 2854
    assert frame[39:41] == crc16_bitwise(frame[2:39]).to_bytes(2, 'little')


def test_worked_example_in_protocol_doc(repo_root):
    """docs/link_board_protocol.md shows this frame byte for byte."""
    frame = lb.encode_data(3, 258, [100, -200, 0, 0, 0, 0, 0, 32767],
                           [496, 620, 745, 931, 1117, 1613, 2854, 0])
    doc = (repo_root / 'docs' / 'link_board_protocol.md').read_text()
    assert frame.hex(' ').upper() in doc.upper().replace('\n', ' ')
    for poll in (lb.encode_poll(lb.BROADCAST, 258), lb.encode_poll(3, 258)):
        assert poll.hex(' ').upper() in doc.upper()


def test_poll_frame():
    poll = lb.encode_poll(lb.BROADCAST, 0x1234)
    assert len(poll) == lb.POLL_LEN == 8
    assert poll[:4] == b'\xa5\x5a\x02\xff' and poll[4:6] == b'\x34\x12'
    assert poll[6:] == crc16_bitwise(poll[2:6]).to_bytes(2, 'little')
    assert lb.Decoder().feed(poll) == [lb.PollFrame(0xFF, 0x1234)]


@pytest.mark.parametrize('kwargs', [
    dict(address=255, seq=0, cells=[0] * 8, ir=[0] * 8),
    dict(address=1, seq=0, cells=[40000] + [0] * 7, ir=[0] * 8),
    dict(address=1, seq=0, cells=[0] * 8, ir=[-1] + [0] * 7),
    dict(address=1, seq=0, cells=[0] * 7, ir=[0] * 8),
])
def test_encode_rejects_out_of_range(kwargs):
    with pytest.raises(ValueError):
        lb.encode_data(**kwargs)


frames_st = st.builds(
    lambda a, s, c, i, f: lb.encode_data(a, s, c, i, f),
    st.integers(0, lb.MAX_ADDRESS), st.integers(0, 0xFFFF),
    st.lists(st.integers(-32768, 32767), min_size=8, max_size=8),
    st.lists(st.integers(0, 65535), min_size=8, max_size=8), st.integers(0, 255))


def _feed_in_chunks(decoder, data, cuts):
    out = []
    pos = 0
    for cut in sorted(cuts):
        out += decoder.feed(data[pos:cut])
        pos = cut
    out += decoder.feed(data[pos:])
    return out


@given(st.binary(max_size=2000), st.lists(st.integers(0, 2000), max_size=20))
@SETTINGS
def test_random_bytes_never_raise_and_every_byte_is_accounted(data, cuts):
    decoder = lb.Decoder()
    frames = _feed_in_chunks(decoder, data, [c for c in cuts if c <= len(data)])
    s = decoder.stats
    assert s.frames + s.polls == len(frames)
    assert len(decoder._buf) < lb.DATA_LEN    # at most one partial frame is held back
    consumed = len(data) - len(decoder._buf)
    # every consumed byte is in a good frame (DATA, duplicates included, or POLL) or skipped
    good = sum(lb.DATA_LEN for f in frames if isinstance(f, lb.DataFrame)) + \
        lb.POLL_LEN * s.polls + lb.DATA_LEN * sum(b.duplicates for b in s.boards.values())
    assert s.bytes_skipped + good == consumed


garbage_st = st.binary(max_size=60).map(lambda b: b.replace(b'\xa5', b'\x00'))


@given(st.lists(st.tuples(garbage_st, st.lists(st.integers(-32768, 32767), min_size=8,
                                                   max_size=8)), min_size=1, max_size=30),
       st.lists(st.integers(0, 4000), max_size=10), st.data())
@SETTINGS
def test_valid_frames_in_garbage_are_all_recovered(items, cuts, data):
    stream = bytearray()
    sent = []
    for seq, (garbage, cells) in enumerate(items):
        ir = [(c + 40000) % 65536 for c in cells]
        stream += garbage + lb.encode_data(7, seq, cells, ir)
        sent.append(lb.DataFrame(7, seq, 0, tuple(cells), tuple(ir)))
    # garbage may also contain sync-looking bytes that are not followed by a valid frame
    stream = bytes(stream) + data.draw(st.binary(max_size=40))
    decoder = lb.Decoder()
    got = _feed_in_chunks(decoder, stream, [c for c in cuts if c <= len(stream)])
    assert [f for f in got if isinstance(f, lb.DataFrame)] == sent
    assert decoder.stats.board(7).lost_frames == 0


@given(st.lists(frames_st, min_size=2, max_size=20), st.data())
@SETTINGS
def test_frames_with_sync_lookalike_garbage_still_recovered(frames, data):
    """Garbage made of frame fragments (sync bytes, half frames) in front of each frame."""
    stream = bytearray()
    for frame in frames:
        junk = data.draw(st.sampled_from([b'', b'\xa5', b'\xa5\x5a', b'\xa5\x5a\x01',
                                          frame[:17], b'\xa5\x5a\x02\xff']))
        stream += junk + frame
    got = [f for f in lb.Decoder().feed(bytes(stream)) if isinstance(f, lb.DataFrame)]
    # every frame is found unless a fragment made it look like a duplicate of the one before
    expected = [lb.Decoder().feed(f)[0] for f in frames]
    keep = []
    last = {}
    for f in expected:
        if last.get(f.address) == f.seq:
            continue
        last[f.address] = f.seq
        keep.append(f)
    assert got == keep


@given(st.lists(st.tuples(st.booleans(), st.integers(7, 40)), min_size=1, max_size=40),
       st.integers(0, 7))
@SETTINGS
def test_corrupted_frames_are_rejected_and_counted(plan, bit):
    stream = bytearray()
    good = []
    corrupted = 0
    for seq, (corrupt, index) in enumerate(plan):
        frame = bytearray(lb.encode_data(2, seq, [seq] * 8, [seq] * 8))
        if corrupt:
            frame[index] ^= 1 << bit      # a flipped bit in the body or the CRC
            corrupted += 1
        else:
            good.append(seq)
        stream += frame
    decoder = lb.Decoder()
    got = decoder.feed(bytes(stream))
    assert [f.seq for f in got] == good
    assert decoder.stats.crc_errors == corrupted
    # every corrupted frame between two good ones shows up as a lost frame
    lost = sum(b - a - 1 for a, b in zip(good, good[1:], strict=False))
    assert decoder.stats.board(2).lost_frames == lost


@given(st.lists(st.integers(1, 500), min_size=1, max_size=30), st.integers(0, 0xFFFF))
@SETTINGS
def test_sequence_gaps_are_lost_frames_across_wraparound(steps, start):
    decoder = lb.Decoder()
    seq = start
    decoder.feed(lb.encode_data(4, seq, [0] * 8, [0] * 8))
    for step in steps:
        seq = (seq + step) % 65536
        assert len(decoder.feed(lb.encode_data(4, seq, [0] * 8, [0] * 8))) == 1
    board = decoder.stats.board(4)
    assert board.lost_frames == sum(s - 1 for s in steps)
    assert board.frames == len(steps) + 1
    assert board.restarts == 0


def test_duplicate_and_restart_and_per_address_tracking():
    d = lb.Decoder()
    d.feed(lb.encode_data(1, 10, [0] * 8, [0] * 8))
    d.feed(lb.encode_data(2, 500, [0] * 8, [0] * 8))
    assert d.feed(lb.encode_data(1, 10, [0] * 8, [0] * 8)) == []     # duplicate dropped
    d.feed(lb.encode_data(1, 3, [0] * 8, [0] * 8))                   # went backwards: restart
    d.feed(lb.encode_data(2, 501, [0] * 8, [0] * 8))
    one, two = d.stats.board(1), d.stats.board(2)
    assert (one.duplicates, one.restarts, one.lost_frames, one.frames) == (1, 1, 0, 2)
    assert (two.lost_frames, two.frames) == (0, 2)


def test_forget_after_reconnect_is_not_a_loss():
    d = lb.Decoder()
    d.feed(lb.encode_data(1, 10, [0] * 8, [0] * 8))
    d.forget()
    d.feed(lb.encode_data(1, 900, [0] * 8, [0] * 8))
    assert d.stats.board(1).lost_frames == 0


def test_crc_error_attributed_to_header_address():
    frame = bytearray(lb.encode_data(5, 1, [0] * 8, [0] * 8))
    frame[20] ^= 0xFF
    d = lb.Decoder()
    assert d.feed(bytes(frame)) == []
    assert d.stats.crc_errors == 1 and d.stats.board(5).crc_errors == 1

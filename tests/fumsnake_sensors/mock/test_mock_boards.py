"""The mock boards on a pty answer polls per the protocol; closing them pulls the plug; the
run-time fault switches act on the next poll; the readings come from a swappable source."""

import os
import select
import time

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors import linkboard as lb
from fumsnake_sensors.calibration import load_link_sensors_config
from fumsnake_sensors.mock.boards import BusFaults, PtyBoards, parse_status_events
from fumsnake_sensors.mock.scripted_scene import parse_scene


@pytest.fixture
def boards(tmp_path):
    config = load_link_sensors_config('', load_robot_config(''))
    scene = parse_scene({'scene': {'silent': [{'link': 'link2', 'start_s': 0.0}]}}, config)
    mock = PtyBoards(config, scene, tmp_path / 'bus')
    try:
        yield mock
    finally:
        mock.close()


def _read_frames(fd, decoder, count, timeout_s=2.0):
    frames = []
    deadline = time.monotonic() + timeout_s
    while len(frames) < count and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            frames += [f for f in decoder.feed(os.read(fd, 4096))
                       if isinstance(f, lb.DataFrame)]
    return frames


def test_broadcast_poll_answered_in_address_order_echoing_seq(boards, tmp_path):
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        decoder = lb.Decoder()
        for seq in (7, 8, 9):
            os.write(fd, lb.encode_poll(lb.BROADCAST, seq))
        frames = _read_frames(fd, decoder, 12)
        assert [f.address for f in frames] == [1, 3, 4, 5] * 3     # link2 is silent
        assert [f.seq for f in frames if f.address == 4] == [7, 8, 9]   # the poll's seq echoed
        assert [f.status & lb.STATUS_POWER_UP for f in frames] == [8] * 4 + [0] * 8
        os.write(fd, lb.encode_poll(4, 10))
        assert [(f.address, f.seq) for f in _read_frames(fd, decoder, 1)] == [(4, 10)]
        assert decoder.stats.crc_errors == 0 and decoder.stats.bytes_skipped == 0
    finally:
        os.close(fd)


def test_closing_the_mock_is_an_unplug(boards, tmp_path):
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        boards.close()
        assert not (tmp_path / 'bus').exists()
        with pytest.raises(OSError):
            ready, _, _ = select.select([fd], [], [], 1.0)
            assert ready
            if not os.read(fd, 100):
                raise OSError('EOF')
    finally:
        os.close(fd)


def test_scripted_corruption_and_line_noise(tmp_path):
    config = load_link_sensors_config('', load_robot_config(''))
    scene = parse_scene({'scene': {'corrupt': [{'link': 'link1', 'every_n': 3}],
                                   'line_noise_bytes': 5}}, config)
    mock = PtyBoards(config, scene, tmp_path / 'bus')
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        decoder = lb.Decoder()
        for seq in range(1, 10):
            os.write(fd, lb.encode_poll(lb.BROADCAST, seq))
        frames = _read_frames(fd, decoder, 9 * 5 - 3)
        assert [f.seq for f in frames if f.address == 1] == [1, 2, 4, 5, 7, 8]
        assert decoder.stats.crc_errors == 3 == decoder.stats.board(1).crc_errors
        assert decoder.stats.board(1).lost_frames == 2     # 3 and 6; 9 is not followed yet
        assert decoder.stats.bytes_skipped == 9 * 5 + 3 * lb.DATA_LEN   # noise + bad frames
        assert mock.frames_corrupted == 3
    finally:
        os.close(fd)
        mock.close()


@pytest.fixture
def quiet_boards(tmp_path):
    config = load_link_sensors_config('', load_robot_config(''))
    mock = PtyBoards(config, parse_scene(None, config), tmp_path / 'bus')
    try:
        yield mock
    finally:
        mock.close()


def _poll(fd, decoder, seqs, expect):
    for seq in seqs:
        os.write(fd, lb.encode_poll(lb.BROADCAST, seq))
    return _read_frames(fd, decoder, expect)


def test_runtime_silent_links_and_corruption(quiet_boards, tmp_path):
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        decoder = lb.Decoder()
        assert len(_poll(fd, decoder, [1], 5)) == 5
        quiet_boards.set_faults(BusFaults(silent_links=frozenset({'link2', 'link5'})))
        frames = _poll(fd, decoder, [2, 3], 6)
        assert [f.address for f in frames] == [1, 3, 4] * 2
        # every 2nd reply of every board: replies 2 and 4 of the boards that answer
        quiet_boards.set_faults(BusFaults(corrupt_every_n=2))
        frames = _poll(fd, decoder, [4, 5, 6], 5)
        assert _read_frames(fd, decoder, 1, timeout_s=0.3) == []   # poll 6: all corrupted
        by_board = {a: [f.seq for f in frames if f.address == a] for a in range(1, 6)}
        # link1/3/4 have answered 3 polls before (replies 4, 5, 6 corrupted at 4 and 6);
        # link2/5 answered only poll 1 (their replies 2 and 4 are polls 4 and 6)
        assert by_board == {1: [5], 2: [5], 3: [5], 4: [5], 5: [5]}
        assert decoder.stats.crc_errors == 10 == quiet_boards.frames_corrupted
        quiet_boards.set_faults(BusFaults())
        assert len(_poll(fd, decoder, [7, 8], 10)) == 10
        with pytest.raises(ValueError, match='link9'):
            quiet_boards.set_faults(BusFaults(silent_links=frozenset({'link9'})))
        with pytest.raises(ValueError, match='corrupt_every_n'):
            BusFaults(corrupt_every_n=-1)
    finally:
        os.close(fd)


def test_an_injected_status_event_is_in_exactly_one_frame(quiet_boards, tmp_path):
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        decoder = lb.Decoder()
        _poll(fd, decoder, [1], 5)                       # the power-up frames
        quiet_boards.inject_status('link3', lb.STATUS_BROWN_OUT)
        quiet_boards.inject_status('link3', lb.STATUS_POWER_UP)
        frames = _poll(fd, decoder, [2, 3, 4], 15)
        assert [(f.address, f.seq) for f in frames if f.status] == [(3, 2)]
        assert [f.status for f in frames if f.status] == [lb.STATUS_BROWN_OUT |
                                                          lb.STATUS_POWER_UP]
        assert quiet_boards.status_events_sent == 1
        with pytest.raises(ValueError, match='link7'):
            quiet_boards.inject_status('link7', lb.STATUS_BROWN_OUT)
    finally:
        os.close(fd)


def test_status_events_parse_and_refuse_with_the_reason():
    links = {'link1', 'link2'}
    assert parse_status_events(['link2.brown_out', 'link1.ir_fault', 'link2.power_up'],
                               links) == [('link2', 0x0C), ('link1', 0x02)]
    for bad in ('link2', 'link3.brown_out', 'link2.fire', '.brown_out'):
        with pytest.raises(ValueError, match='<link>.<bit>'):
            parse_status_events([bad], links)


def test_unplug_and_replug_at_run_time(quiet_boards, tmp_path):
    path = tmp_path / 'bus'
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        decoder = lb.Decoder()
        assert len(_poll(fd, decoder, [1], 5)) == 5
        quiet_boards.set_present(False)
        assert not path.exists() and not quiet_boards.present
        with pytest.raises(OSError):     # the very next write fails (no deferred hang-up)
            os.write(fd, lb.encode_poll(lb.BROADCAST, 2))
            ready, _, _ = select.select([fd], [], [], 1.0)
            if not ready or not os.read(fd, 100):
                raise OSError('EOF')
    finally:
        os.close(fd)
    quiet_boards.set_present(True)
    assert path.is_symlink() and quiet_boards.present and quiet_boards.unplugs == 1
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        frames = _poll(fd, lb.Decoder(), [3], 5)
        assert [f.address for f in frames] == [1, 2, 3, 4, 5]
        assert all(f.status == 0 for f in frames)        # the boards kept their power
    finally:
        os.close(fd)


def test_poll_arrivals_are_recorded(quiet_boards, tmp_path):
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        decoder = lb.Decoder()
        before = time.monotonic()
        for seq in (11, 12):
            _poll(fd, decoder, [seq], 5)
            time.sleep(0.02)
        log = list(quiet_boards.poll_log)
        assert [(a, s) for _, a, s in log] == [(lb.BROADCAST, 11), (lb.BROADCAST, 12)]
        assert before <= log[0][0] and log[1][0] - log[0][0] >= 0.02
    finally:
        os.close(fd)


class _ConstantSource:
    """A stand-in data source (as a physics plant would be): fixed counts, a status bit."""

    def __init__(self):
        self.calls = []

    def raw_readings(self, board, t):
        self.calls.append((board.link, t))
        return (board.address,) * 8, (100 + board.address,) * 8, lb.STATUS_IR_FAULT


def test_readings_come_from_a_swappable_source(tmp_path):
    config = load_link_sensors_config('', load_robot_config(''))
    scene = parse_scene({'scene': {'silent': [{'link': 'link4', 'start_s': 0.0}]}}, config)
    source = _ConstantSource()
    mock = PtyBoards(config, scene, tmp_path / 'bus', source=source)
    fd = os.open(tmp_path / 'bus', os.O_RDWR | os.O_NOCTTY)
    try:
        frames = _poll(fd, lb.Decoder(), [1], 4)
        assert [f.cells for f in frames] == [(a,) * 8 for a in (1, 2, 3, 5)]
        assert [f.ir[0] for f in frames] == [101, 102, 103, 105]
        # the source's bit, and the power-up bit of the first frame
        assert {f.status for f in frames} == {lb.STATUS_IR_FAULT | lb.STATUS_POWER_UP}
        assert [link for link, _ in source.calls] == ['link1', 'link2', 'link3', 'link5']
    finally:
        os.close(fd)
        mock.close()

"""The mock boards on a pty answer polls per the protocol; closing them pulls the plug."""

import os
import select
import time

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors import linkboard as lb
from fumsnake_sensors.calibration import load_link_sensors_config
from fumsnake_sensors.mock.boards import PtyBoards
from fumsnake_sensors.mock.scene import parse_scene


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

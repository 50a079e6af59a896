"""The mock camera: loopback only, frames in order carrying index and send time; its fault
switches (stall, switched off and on again, drop_every_n) act while it streams."""

import socket
import time

import pytest

from fumsnake_sensors.camera_url import StreamUrl
from fumsnake_sensors.errors import CameraError
from fumsnake_sensors.mjpeg import open_mjpeg
from fumsnake_sensors.mock.camera_server import (
    MockCameraServer,
    add_jpeg_comment,
    jpeg_comment,
    parse_frame_tag,
)


@pytest.fixture
def server():
    s = MockCameraServer(port=0, fps=50.0, width=64, height=48)
    try:
        yield s
    finally:
        s.close()


def test_listens_on_loopback_only(server):
    assert server._httpd.server_address[0] == '127.0.0.1'


def test_frames_carry_consecutive_indices_and_stamps(server):
    url = StreamUrl.parse(f'http://127.0.0.1:{server.port}/stream')
    sock, parser, rest = open_mjpeg(url, timeout_s=2.0)
    try:
        parts = parser.feed(rest)
        while len(parts) < 25:
            parts += parser.feed(sock.recv(65536))
    finally:
        sock.close()
    tags = [parse_frame_tag(jpeg_comment(p.data)) for p in parts]
    indices = [t[0] for t in tags]
    assert indices == list(range(indices[0], indices[0] + len(indices)))
    assert [int(p.headers['x-frame-index']) for p in parts] == indices
    now_ns = time.time_ns()
    assert all(0 < now_ns - t[1] < 5e9 for t in tags)
    assert all(p.data.startswith(b'\xff\xd8') and p.data.endswith(b'\xff\xd9') for p in parts)
    # frames follow the 50 fps clock
    stamps = [t[1] for t in tags]
    assert (stamps[-1] - stamps[0]) / 1e9 == pytest.approx((len(tags) - 1) / 50.0, abs=0.1)


def test_wrong_path_is_404(server):
    with pytest.raises(CameraError, match='404'):
        open_mjpeg(StreamUrl.parse(f'http://127.0.0.1:{server.port}/x'),
                          timeout_s=2.0)


def test_closed_server_refuses(server):
    port = server.port
    server.close()
    with pytest.raises(OSError):
        socket.create_connection(('127.0.0.1', port), timeout=1.0).close()


def _connect(server, timeout_s=3.0):
    url = StreamUrl.parse(f'http://127.0.0.1:{server.port}/stream')
    sock, parser, rest = open_mjpeg(url, timeout_s=2.0)
    sock.settimeout(timeout_s)
    return sock, parser, rest


def _indices(parts):
    return [parse_frame_tag(jpeg_comment(p.data))[0] for p in parts]


def test_stall_keeps_the_connection_but_sends_nothing_until_cleared(server):
    sock, parser, rest = _connect(server)
    try:
        parts = parser.feed(rest)
        while len(parts) < 3:
            parts += parser.feed(sock.recv(65536))
        server.stall = True
        time.sleep(0.1)                                 # a frame under way may still come
        sock.settimeout(0.05)
        try:
            while True:
                sock.recv(65536)
        except TimeoutError:
            pass
        sock.settimeout(0.5)
        with pytest.raises(TimeoutError):               # connected, silent
            sock.recv(65536)
        assert server.clients == 1 and server.frames_stalled > 0
        server.stall = False
        sock.settimeout(2.0)
        later = []
        while len(later) < 3:
            later += parser.feed(sock.recv(65536))
        # the frames due during the stall were never sent: the index jumped over them
        assert _indices(later)[0] - _indices(parts)[-1] > 0.5 * 50
    finally:
        sock.close()


def test_switched_off_refuses_and_boots_again_from_frame_0(server):
    port = server.port
    sock, parser, rest = _connect(server)
    try:
        parts = parser.feed(rest)
        while len(parts) < 2:
            parts += parser.feed(sock.recv(65536))
        time.sleep(1.0)
        server.set_present(False)
        assert not server.present
        data = b''
        try:
            while chunk := sock.recv(65536):            # the stream is cut, not left open
                data += chunk
        except OSError:
            pass
        with pytest.raises(OSError):
            socket.create_connection(('127.0.0.1', port), timeout=1.0).close()
    finally:
        sock.close()
    server.set_present(True)
    assert server.present and server.port == port and server.restarts == 1
    sock, parser, rest = _connect(server)
    try:
        parts = parser.feed(rest)
        while len(parts) < 2:
            parts += parser.feed(sock.recv(65536))
        assert _indices(parts)[0] <= 5                   # counting from 0 again
    finally:
        sock.close()


def test_drop_every_n_changes_while_streaming(server):
    sock, parser, rest = _connect(server)
    try:
        server.set_drop_every_n(4)
        time.sleep(0.1)
        parts = parser.feed(rest)
        while len(parts) < 20:
            parts += parser.feed(sock.recv(65536))
        got = _indices(parts)[-12:]
        assert all(i % 4 for i in got) and server.frames_dropped > 0
        with pytest.raises(ValueError, match='drop_every_n'):
            server.set_drop_every_n(-1)
    finally:
        sock.close()


def test_jpeg_comment_roundtrip():
    jpeg = b'\xff\xd8\xff\xdbrest\xff\xd9'
    tagged = add_jpeg_comment(jpeg, 'hello 12')
    assert jpeg_comment(tagged) == 'hello 12'
    assert tagged.endswith(jpeg[2:]) and tagged.startswith(b'\xff\xd8\xff\xfe')
    assert jpeg_comment(jpeg) is None
    with pytest.raises(ValueError):
        add_jpeg_comment(b'notjpeg', 'x')

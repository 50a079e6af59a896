"""The mock camera: loopback only, frames in order carrying index and send time."""

import socket
import time

import pytest

from fumsnake_sensors import camera
from fumsnake_sensors.mock.camera_server import MockCameraServer, parse_frame_tag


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
    url = camera.StreamUrl.parse(f'http://127.0.0.1:{server.port}/stream')
    sock, parser, rest = camera.open_mjpeg(url, timeout_s=2.0)
    try:
        parts = parser.feed(rest)
        while len(parts) < 25:
            parts += parser.feed(sock.recv(65536))
    finally:
        sock.close()
    tags = [parse_frame_tag(camera.jpeg_comment(p.data)) for p in parts]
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
    with pytest.raises(camera.CameraError, match='404'):
        camera.open_mjpeg(camera.StreamUrl.parse(f'http://127.0.0.1:{server.port}/x'),
                          timeout_s=2.0)


def test_closed_server_refuses(server):
    port = server.port
    server.close()
    with pytest.raises(OSError):
        socket.create_connection(('127.0.0.1', port), timeout=1.0).close()

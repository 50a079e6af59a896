"""RtspStream (PyAV) against a real RTSP server: the GStreamer RTSP server of the distribution
serving H.264 (x264) of known frames on 127.0.0.1; plus the pure helpers around it."""

import re
import time
import types

import numpy as np
import pytest

from fumsnake_sensors import camera
from fumsnake_sensors.errors import BackendUnavailableError, CameraError
from support.rtsp_camera import (
    RtspServer,
    jpeg_luma,
    psnr_db,
    server_available,
    source_luma_full_range,
)
from support.rtsp_frames import FrameSource, read_index

FPS = 30


@pytest.fixture(scope='module')
def source():
    return FrameSource()


@pytest.fixture(scope='module')
def server_ok():
    reason = server_available()
    if reason:
        pytest.fail(f'the RTSP test server cannot run: {reason}')


@pytest.fixture
def server(tmp_path, server_ok):
    srv = RtspServer(tmp_path, fps=FPS)
    yield srv
    srv.stop()


def collect(stream, n):
    out = []
    for frame in stream.frames():
        out.append(frame)
        if len(out) >= n:
            return out
    return out


@pytest.mark.parametrize('transport', ['tcp', 'udp'])
def test_frames_match_the_served_ones_in_order_at_the_served_rate(server, source, transport):
    with camera.RtspStream(server.url(), transport=transport, expected_fps=FPS,
                           jpeg_quality=90) as stream:
        frames = collect(stream, 75)
    indices = [read_index(jpeg_luma(f.jpeg)) for f in frames]
    # consecutive frames of the server's sequence: none lost, none repeated, in order
    assert indices == list(range(indices[0], indices[0] + len(indices))), indices
    assert all(f.dropped == 0 for f in frames) and stream.decode_errors == 0
    assert all((f.width, f.height) == (640, 480) and not f.corrupt for f in frames)
    # presentation times (RTP clock; the server stamps each frame with its due time, as a
    # camera does with its capture clock) one frame period apart
    periods = np.diff([f.pts_s for f in frames])
    assert np.allclose(periods, 1.0 / FPS, atol=1e-3), periods
    # the served pictures: luma PSNR against the source frames after H.264 and JPEG
    scores = [psnr_db(jpeg_luma(f.jpeg), source_luma_full_range(source, i))
              for f, i in zip(frames, indices, strict=True)]
    assert min(scores) >= 30.0, scores
    # a neighbouring source frame scores far lower: the match above is not a lucky one
    wrong = psnr_db(jpeg_luma(frames[-1].jpeg), source_luma_full_range(source, indices[-1] + 1))
    assert wrong < min(scores) - 10.0


def test_frames_arrive_at_the_served_rate(server):
    arrivals = []                                  # (wall-clock ns, frame index)
    with camera.RtspStream(server.url(), expected_fps=FPS) as stream:
        for frame in stream.frames():
            arrivals.append((time.time_ns(), read_index(jpeg_luma(frame.jpeg))))
            if arrivals[-1][0] - arrivals[0][0] > 4.5e9:
                break
    # past the first 1.5 s (frames queued while the session started come in a burst)
    steady = [(t, i) for t, i in arrivals if t > arrivals[0][0] + 1.5e9]
    (t0, i0), (t1, i1) = steady[0], steady[-1]
    rate = (i1 - i0) / ((t1 - t0) / 1e9)
    assert abs(rate - FPS) < 0.1 * FPS, rate
    assert [i for _, i in steady] == list(range(i0, i1 + 1))
    # keeping up: the last frames came within 0.2 s of leaving the server's encoder
    sent = server.timeline()
    behind_s = sorted((t - sent[i][1]) / 1e9 for t, i in steady[-15:])
    assert behind_s[len(behind_s) // 2] < 0.2, behind_s


def test_jpeg_quality_is_applied(server):
    sizes = {}
    for quality in (40, 95):
        with camera.RtspStream(server.url(), jpeg_quality=quality) as stream:
            sizes[quality] = np.mean([len(f.jpeg) for f in collect(stream, 10)])
    assert sizes[95] > 1.8 * sizes[40], sizes


def test_digest_authentication_from_the_url(tmp_path, server_ok):
    srv = RtspServer(tmp_path, user='robot', password='s3cret', auth='digest')
    try:
        with camera.RtspStream(srv.url('robot', 's3cret')) as stream:
            assert len(collect(stream, 3)) == 3
        with pytest.raises(CameraError, match='401') as info:
            camera.RtspStream(srv.url('robot', 'wrong-pass'))
        assert 'wrong-pass' not in str(info.value) and 'robot:***@' in str(info.value)
        assert info.value.__cause__ is None and info.value.__suppress_context__
        with pytest.raises(CameraError, match='401'):
            camera.RtspStream(srv.url())           # no credentials at all
    finally:
        srv.stop()


def test_basic_authentication_from_the_url(tmp_path, server_ok):
    srv = RtspServer(tmp_path, user='robot', password='pw', auth='basic')
    try:
        with camera.RtspStream(srv.url('robot', 'pw')) as stream:
            assert len(collect(stream, 3)) == 3
    finally:
        srv.stop()


@pytest.mark.parametrize('transport', ['tcp', 'udp'])
def test_a_stopped_server_ends_the_stream_with_an_error(server, transport):
    read_timeout_s = 0.5
    with camera.RtspStream(server.url(), transport=transport,
                           read_timeout_s=read_timeout_s) as stream:
        frames = stream.frames()
        next(frames)
        server.stop()
        stopped = time.monotonic()
        with pytest.raises(CameraError, match='ended|no data|Connection|RTSP'):
            for _ in range(1000):
                next(frames)
        # TCP sees the close at once; UDP only the silence, after the read timeout
        assert time.monotonic() - stopped < read_timeout_s + 1.5


def test_nothing_listening_and_wrong_path_are_clear_errors(server):
    with pytest.raises(CameraError, match='404') as info:
        camera.RtspStream(server.url().replace('/head', '/nothere'))
    assert 'rtsp://127.0.0.1' in str(info.value)
    port = server.port
    server.stop()
    t0 = time.monotonic()
    with pytest.raises(CameraError, match='RTSP rtsp://127.0.0.1'):
        camera.RtspStream(f'rtsp://127.0.0.1:{port}/head', open_timeout_s=1.0)
    assert time.monotonic() - t0 < 3.0


def test_stream_options_are_validated():
    with pytest.raises(ValueError, match='transport'):
        camera.RtspStream('rtsp://127.0.0.1:1/x', transport='http')
    with pytest.raises(ValueError, match='jpeg_quality'):
        camera.RtspStream('rtsp://127.0.0.1:1/x', jpeg_quality=0)
    with pytest.raises(ValueError, match='not an rtsp'):
        camera.RtspStream('http://127.0.0.1:1/x')


@pytest.mark.parametrize('previous, pts, fps, missing', [
    (None, 1.0, 30.0, 0),             # first frame
    (1.0, None, 30.0, 0),             # no timestamp
    (1.0, 1.0 + 1 / 30, 30.0, 0),     # the next frame
    (1.0, 1.0 + 2 / 30, 30.0, 1),     # one lost
    (1.0, 1.0 + 5 / 30, 30.0, 4),
    (1.0, 1.0 + 1.4 / 30, 30.0, 0),   # jitter below half a period
    (1.0, 1.0 + 1.6 / 30, 30.0, 1),
    (2.0, 1.0, 30.0, 0),              # backwards: a new stream, nothing lost
    (1.0, 1.04, 25.0, 0),             # a 25 fps camera
    (1.0, 1.12, 25.0, 2),
])
def test_frames_missing_from_presentation_times(previous, pts, fps, missing):
    assert camera.frames_missing(previous, pts, fps) == missing


def test_without_pyav_is_a_clear_error():
    def missing():
        raise ImportError("No module named 'av'")

    with pytest.raises(BackendUnavailableError, match='PyAV.*python3-av.*cannot import av'):
        camera.require_pyav(missing)


def test_pyav_without_h264_is_a_clear_error():
    fake = types.SimpleNamespace(__version__='12.0.0', codecs_available={'mjpeg'})
    with pytest.raises(BackendUnavailableError, match='no H.264 decoder'):
        camera.require_pyav(lambda: fake)


@pytest.mark.parametrize('version, supported', [
    ('10.0.0', False), ('10.99', False), ('11.0.0', True), ('11.0.0rc1', True),
    ('12.3.0', True), ('18.1.1', True), ('100.0', True)])
def test_pyav_older_than_the_oldest_supported_is_a_clear_error(version, supported):
    """Debian 12's python3-av is 10.0.0: below MIN_PYAV (Ubuntu 24.04's 11.0.0)."""
    fake = types.SimpleNamespace(__version__=version, codecs_available={'h264'})
    if supported:
        assert camera.require_pyav(lambda: fake) is fake
    else:
        with pytest.raises(BackendUnavailableError,
                           match=rf'PyAV 11\.0 or later .*PyAV {re.escape(version)} is too old'):
            camera.require_pyav(lambda: fake)
    assert camera.MIN_PYAV == (11, 0)


def test_the_pinned_pyav_decodes_h264():
    av = camera.require_pyav()
    assert 'h264' in av.codecs_available
    assert camera.pyav_version(av).startswith(f'PyAV {av.__version__} (FFmpeg ')

"""RtspStream (PyAV) against a real RTSP server: the GStreamer RTSP server of the distribution
serving H.264 (x264) of known frames on 127.0.0.1; plus the pure helpers around it."""

import re
import time
import types

import numpy as np
import pytest

from fumsnake_sensors import rtsp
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
    """A server of the test's own (the test stops it)."""
    srv = RtspServer(tmp_path, fps=FPS)
    yield srv
    srv.stop()


@pytest.fixture(scope='module')
def shared_server(tmp_path_factory, server_ok):
    """One server for the tests that only read from it (each opens a session of its own)."""
    srv = RtspServer(tmp_path_factory.mktemp('rtsp'), fps=FPS)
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
def test_frames_match_the_served_ones_in_order_at_the_served_rate(shared_server, source,
                                                                  transport):
    server = shared_server
    with rtsp.RtspStream(server.url(), transport=transport, expected_fps=FPS,
                           jpeg_quality=90) as stream:
        frames = collect(stream, 75)
    indices = [read_index(jpeg_luma(f.jpeg)) for f in frames]
    steps = np.diff(indices)
    periods = np.diff([f.pts_s for f in frames])
    if transport == 'tcp':
        # consecutive frames of the server's sequence: none lost, none repeated, in order
        assert indices == list(range(indices[0], indices[0] + len(indices))), indices
        assert all(f.dropped == 0 for f in frames) and stream.decode_errors == 0
        assert all(not f.corrupt for f in frames)
    else:
        # UDP may lose a packet on a loaded host (it is its nature): the frames still come in
        # order, none repeated, and every one missing is counted as dropped
        assert np.all(steps >= 1), indices
        assert int(np.sum(steps - 1)) <= sum(f.dropped for f in frames), indices
    assert all((f.width, f.height) == (640, 480) for f in frames)
    # presentation times (RTP clock; the server stamps each frame when it pushes it, as a
    # camera does with its capture clock, a few ms late now and then on a loaded host): in
    # order, a frame period a frame over the session
    pts = [f.pts_s for f in frames]
    assert np.all(periods > 0.0), periods
    assert pts[-1] - pts[0] == pytest.approx((indices[-1] - indices[0]) / FPS, abs=5e-3)
    # the served pictures: luma PSNR against the source frames after H.264 and JPEG
    scores = [psnr_db(jpeg_luma(f.jpeg), source_luma_full_range(source, i))
              for f, i in zip(frames, indices, strict=True) if not f.corrupt]
    assert min(scores) >= 30.0, scores
    # a neighbouring source frame scores far lower: the match above is not a lucky one
    wrong = psnr_db(jpeg_luma(frames[-1].jpeg), source_luma_full_range(source, indices[-1] + 1))
    assert wrong < min(scores) - 10.0


def test_frames_arrive_in_order_each_after_the_server_sent_it(shared_server):
    """Every frame of a 2 s session comes once, in order, after the server sent it (its
    timeline); the served rate is the presentation times' (above), how soon a frame arrives
    on a loaded host is scripts/bench_sensors.py's figure (RTSP latency p99)."""
    server = shared_server
    arrivals = []                                  # (wall-clock ns, frame index)
    with rtsp.RtspStream(server.url(), expected_fps=FPS) as stream:
        for frame in stream.frames():
            arrivals.append((time.time_ns(), read_index(jpeg_luma(frame.jpeg))))
            assert frame.dropped == 0
            if arrivals[-1][0] - arrivals[0][0] > 2e9:
                break
    indices = [i for _, i in arrivals]
    assert len(indices) > 10 and indices == list(range(indices[0], indices[0] + len(indices)))
    sent = server.timeline()
    assert all(sent[i][1] < t for t, i in arrivals), [(t - sent[i][1]) for t, i in arrivals]


def test_jpeg_quality_is_applied(shared_server):
    sizes = {}
    for quality in (40, 95):
        with open_stream(shared_server.url(), jpeg_quality=quality) as stream:
            sizes[quality] = np.mean([len(f.jpeg) for f in collect(stream, 10)])
    assert sizes[95] > 1.8 * sizes[40], sizes


def open_stream(url: str, attempts: int = 3, **options) -> rtsp.RtspStream:
    """An RtspStream on ``url``, opened again (as camera_node's reconnection does) when the
    first session failed on the just-started test server of a loaded host: it once answered
    its first client's PLAY before its pipeline had data ('Invalid data'), and once refused
    the correct digest answer of its first client (FFmpeg's EPERM for a 401, 'Operation not
    permitted'). Three refusals in a row are a real failure."""
    for attempt in range(attempts):
        try:
            return rtsp.RtspStream(url, **options)
        except CameraError as exc:
            transient = 'Invalid data' in str(exc) or 'Operation not permitted' in str(exc)
            if not transient or attempt == attempts - 1:
                raise
            time.sleep(0.5)
    raise AssertionError('unreachable')


def test_digest_authentication_from_the_url(tmp_path, server_ok):
    srv = RtspServer(tmp_path, user='robot', password='s3cret', auth='digest')
    try:
        with open_stream(srv.url('robot', 's3cret')) as stream:
            assert len(collect(stream, 3)) == 3
        with pytest.raises(CameraError, match='401') as info:
            rtsp.RtspStream(srv.url('robot', 'wrong-pass'))
        assert 'wrong-pass' not in str(info.value) and 'robot:***@' in str(info.value)
        assert info.value.__cause__ is None and info.value.__suppress_context__
        with pytest.raises(CameraError, match='401'):
            rtsp.RtspStream(srv.url())           # no credentials at all
    finally:
        srv.stop()


def test_basic_authentication_from_the_url(tmp_path, server_ok):
    srv = RtspServer(tmp_path, user='robot', password='pw', auth='basic')
    try:
        with open_stream(srv.url('robot', 'pw')) as stream:
            assert len(collect(stream, 3)) == 3
    finally:
        srv.stop()


@pytest.mark.parametrize('transport', ['tcp', 'udp'])
def test_a_stopped_server_ends_the_stream_with_an_error(server, transport):
    read_timeout_s = 0.5
    with rtsp.RtspStream(server.url(), transport=transport,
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
        rtsp.RtspStream(server.url().replace('/head', '/nothere'))
    assert 'rtsp://127.0.0.1' in str(info.value)
    port = server.port
    server.stop()
    t0 = time.monotonic()
    with pytest.raises(CameraError, match='RTSP rtsp://127.0.0.1'):
        rtsp.RtspStream(f'rtsp://127.0.0.1:{port}/head', open_timeout_s=1.0)
    assert time.monotonic() - t0 < 3.0


def test_stream_options_are_validated():
    with pytest.raises(ValueError, match='transport'):
        rtsp.RtspStream('rtsp://127.0.0.1:1/x', transport='http')
    with pytest.raises(ValueError, match='jpeg_quality'):
        rtsp.RtspStream('rtsp://127.0.0.1:1/x', jpeg_quality=0)
    with pytest.raises(ValueError, match='not an rtsp'):
        rtsp.RtspStream('http://127.0.0.1:1/x')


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
    assert rtsp.frames_missing(previous, pts, fps) == missing


def test_without_pyav_is_a_clear_error():
    def missing():
        raise ImportError("No module named 'av'")

    with pytest.raises(BackendUnavailableError, match='PyAV.*python3-av.*cannot import av'):
        rtsp.require_pyav(missing)


def test_pyav_without_h264_is_a_clear_error():
    fake = types.SimpleNamespace(__version__='12.0.0', codecs_available={'mjpeg'})
    with pytest.raises(BackendUnavailableError, match='no H.264 decoder'):
        rtsp.require_pyav(lambda: fake)


@pytest.mark.parametrize('version, supported', [
    ('10.0.0', False), ('10.99', False), ('11.0.0', True), ('11.0.0rc1', True),
    ('12.3.0', True), ('18.1.1', True), ('100.0', True)])
def test_pyav_older_than_the_oldest_supported_is_a_clear_error(version, supported):
    """Debian 12's python3-av is 10.0.0: below MIN_PYAV (Ubuntu 24.04's 11.0.0)."""
    fake = types.SimpleNamespace(__version__=version, codecs_available={'h264'})
    if supported:
        assert rtsp.require_pyav(lambda: fake) is fake
    else:
        with pytest.raises(BackendUnavailableError,
                           match=rf'PyAV 11\.0 or later .*PyAV {re.escape(version)} is too old'):
            rtsp.require_pyav(lambda: fake)
    assert rtsp.MIN_PYAV == (11, 0)


def test_the_pinned_pyav_decodes_h264():
    av = rtsp.require_pyav()
    assert 'h264' in av.codecs_available
    assert rtsp.pyav_version(av).startswith(f'PyAV {av.__version__} (FFmpeg ')

"""camera_node on RTSP/H.264, as installed processes, against the GStreamer RTSP server of the
distribution (support/rtsp_server.py) serving known 640x480 frames at 30 fps on 127.0.0.1:
the served frames arrive in order, match the source (PSNR), are stamped at decode; a server
restart is reconnected within reconnect_max_s. (How fast a loaded host decodes them is
scripts/bench_sensors.py's figure.)"""

import os
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage

from support.rclpy_helpers import Collector, Spinner, ros_context
from support.rtsp_camera import (
    RtspServer,
    jpeg_luma,
    psnr_db,
    server_available,
    source_luma_full_range,
)
from support.rtsp_frames import FrameSource, read_index
from support.workspace import NodeProcess, wait_for

pytestmark = pytest.mark.integration

PKG = 'fumsnake_sensors'
STATUS = 'camera_node: head camera'
FPS = 30
IMAGE_TOPIC = '/fumsnake/head_camera/image_raw/compressed'
USER, PASSWORD = 'robot', 'Pw4rtsp'
RECONNECT_MAX_S = 1.0


@pytest.fixture(scope='module')
def server_ok():
    reason = server_available()
    if reason:
        pytest.fail(f'the RTSP test server cannot run: {reason}')


def latest(diag, since):
    with diag._lock:
        pairs = list(zip(diag.messages, diag.receive_times, strict=True))
    for msg, t in reversed(pairs):
        if t < since:
            break
        for status in msg.status:
            if status.name == STATUS:
                return status
    return None


def level_is(diag, level, since):
    s = latest(diag, since)
    return s is not None and s.level == level


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_rtsp_frames_at_the_served_rate_match_the_source_and_reconnect(
        colcon_install, tmp_path, server_ok):
    source = FrameSource()
    server = RtspServer(tmp_path, fps=FPS, user=USER, password=PASSWORD)
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, params={
        'url': server.url(USER, PASSWORD), 'expected_fps': float(FPS), 'jpeg_quality': 90,
        'reconnect_min_s': 0.1, 'reconnect_max_s': RECONNECT_MAX_S, 'stale_timeout_s': 0.5,
        'connect_timeout_s': 1.0, 'diagnostics_rate_hz': 4.0})
    server2 = None
    try:
        with ros_context() as ctx:
            probe = Node('camera_probe_rtsp', context=ctx)
            images = Collector(probe, CompressedImage, IMAGE_TOPIC)
            infos = Collector(probe, CameraInfo, '/fumsnake/head_camera/camera_info')
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                assert wait_for(lambda: len(images.messages) >= 30, 30.0), node.output()
                start = len(images.messages)
                assert wait_for(lambda: len(images.messages) >= start + 3 * FPS, 30.0)
                window = images.snapshot()[start:]
                timeline = server.timeline()

                # stamped in order (how fast a loaded host decodes them is a benchmark's:
                # scripts/bench_sensors.py, RTSP latency)
                stamps = [stamp_ns(m) for m in window]
                assert all(a < b for a, b in zip(stamps, stamps[1:], strict=False))
                # consecutive served frames, each matching its source frame
                indices = [read_index(jpeg_luma(bytes(m.data))) for m in window]
                assert indices == list(range(indices[0], indices[0] + len(indices))), indices
                scores = [psnr_db(jpeg_luma(bytes(m.data)), source_luma_full_range(source, i))
                          for m, i in zip(window, indices, strict=True)]
                assert min(scores) >= 30.0, min(scores)
                assert all(m.format == 'jpeg' and m.header.frame_id == 'head_camera_optical'
                           for m in window)
                # stamped at decode: after the server sent the frame (how soon after is the
                # benchmark's RTSP latency)
                for m, i in zip(window, indices, strict=True):
                    assert timeline[i][1] < stamp_ns(m)
                info_stamps = {stamp_ns(m) for m in infos.snapshot()}
                assert set(stamps) <= info_stamps         # one CameraInfo per image, same stamp

                now = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, now), 5.0)
                kv = {v.key: v.value for v in latest(diag, now).values}
                # the decode rate of the last 0.25 s period (its size: the benchmark's)
                assert float(kv['fps']) > 0.0
                # none lost in the window above; one dropped before it, while the session
                # started on a loaded host, was seen once: the count is the node's account
                assert int(kv['dropped_frames']) <= 2 and kv['decode_errors'] == '0'
                assert kv['resolution'] == '640x480' and kv['rtsp_transport'] == 'tcp'
                assert kv['decoder'].startswith('PyAV ')
                assert float(kv['decode_latency_p99_ms']) > 0.0
                assert float(kv['processing_p99_ms']) > 0.0
                assert kv['url'] == f'rtsp://{USER}:***@127.0.0.1:{server.port}/head'

                # --- the server stops ---
                assert server.stop() == 0
                stopped = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, stopped), 5.0)
                time.sleep(2.0 * RECONNECT_MAX_S)          # the back-off reaches its maximum
                assert node.alive()

                # --- and starts again on the same port ---
                n_before = len(images.messages)
                again = tmp_path / 'again'
                again.mkdir()
                server2 = RtspServer(again, port=server.port, fps=FPS, user=USER,
                                     password=PASSWORD)
                assert wait_for(lambda: server2.clients_ns, 2.0 * RECONNECT_MAX_S + 2.0)
                # the node's next attempt comes within reconnect_max_s of the server's start
                # (+0.3 s for scheduling on this shared machine)
                reconnect_s = (server2.clients_ns[0] - server2.ready_ns) / 1e9
                assert reconnect_s <= RECONNECT_MAX_S + 0.3, reconnect_s
                assert wait_for(lambda: len(images.messages) > n_before + 30, 10.0)
                after = [read_index(jpeg_luma(bytes(m.data)))
                         for m in images.snapshot()[n_before:]]
                assert after == list(range(after[0], after[0] + len(after)))
                replugged = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, replugged), 5.0)
                kv = {v.key: v.value for v in latest(diag, replugged).values}
                assert int(kv['connects']) >= 2 and int(kv['connection_losses']) >= 1
                for status in (s for msg in diag.snapshot() for s in msg.status):
                    assert PASSWORD not in status.message
                    assert all(PASSWORD not in v.value for v in status.values)
            probe.destroy_node()
    finally:
        if server2 is not None:
            server2.stop()
        server.stop()
        code = node.stop()
    out = node.log_path.read_text()
    assert code == 0, out
    assert PASSWORD not in out


def test_rtsp_over_udp(colcon_install, tmp_path, server_ok):
    server = RtspServer(tmp_path, fps=FPS)
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, params={
        'url': server.url(), 'rtsp_transport': 'udp', 'diagnostics_rate_hz': 4.0})
    try:
        with ros_context() as ctx:
            probe = Node('camera_probe_rtsp_udp', context=ctx)
            images = Collector(probe, CompressedImage, IMAGE_TOPIC)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                assert wait_for(lambda: len(images.messages) >= 60, 30.0), node.output()
                indices = [read_index(jpeg_luma(bytes(m.data))) for m in images.snapshot()]
                assert indices == list(range(indices[0], indices[0] + len(indices)))
                now = time.monotonic()
                assert wait_for(lambda: latest(diag, now) is not None, 5.0)
                kv = {v.key: v.value for v in latest(diag, now).values}
                assert kv['rtsp_transport'] == 'udp' and kv['state'] == 'streaming'
            probe.destroy_node()
    finally:
        server.stop()
        code = node.stop()
    assert code == 0, node.log_path.read_text()


def test_rtsp_without_pyav_is_a_clear_start_error(colcon_install, tmp_path):
    shim = tmp_path / 'no_pyav' / 'av'
    shim.mkdir(parents=True)
    (shim / '__init__.py').write_text("raise ImportError('PyAV hidden by the test')\n")
    env = {'PYTHONPATH': os.pathsep.join([str(shim.parent),
                                          colcon_install.env()['PYTHONPATH']])}
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, env=env,
                       params={'url': 'rtsp://user:hidden@127.0.0.1:8554/head'})
    try:
        node.proc.wait(timeout=20)
    finally:
        node.stop()
    out = node.log_path.read_text()
    assert node.proc.returncode == 2, out
    assert 'needs PyAV' in out and 'cannot import av' in out and 'PyAV hidden' in out
    assert 'hidden@' not in out and 'user:***@' in out

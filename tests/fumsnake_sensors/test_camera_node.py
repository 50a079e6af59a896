"""camera_node with the mock camera, as installed processes: frames pass through byte for byte,
in order with none lost; a stopped camera is ERROR on /diagnostics; the node reconnects."""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage

from fumsnake_sensors.camera import add_jpeg_comment, jpeg_comment
from fumsnake_sensors.mock.camera_server import frame_tag, make_frames, parse_frame_tag
from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import NodeProcess, free_port, wait_for

pytestmark = pytest.mark.integration

PKG = 'fumsnake_sensors'
STATUS = 'camera_node: head camera'
FPS = 30.0
IMAGE_TOPIC = '/fumsnake/head_camera/image_raw/compressed'


def latest(diag, name, since):
    with diag._lock:
        pairs = list(zip(diag.messages, diag.receive_times, strict=True))
    for msg, t in reversed(pairs):
        if t < since:
            break
        for status in msg.status:
            if status.name == name:
                return status
    return None


def level_is(diag, level, since):
    s = latest(diag, STATUS, since)
    return s is not None and s.level == level


def indices(collector, start=0):
    return [parse_frame_tag(jpeg_comment(bytes(m.data)))[0]
            for m in collector.snapshot()[start:]]


def test_pass_through_in_order_unplug_and_recovery(colcon_install, tmp_path):
    port = free_port()
    mock_params = {'port': port, 'fps': FPS, 'width': 640, 'height': 480, 'jpeg_quality': 80}
    mock = NodeProcess(colcon_install, PKG, 'mock_camera', params=mock_params, log_dir=tmp_path)
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, params={
        'url': f'http://127.0.0.1:{port}/stream', 'expected_fps': FPS,
        'reconnect_min_s': 0.1, 'reconnect_max_s': 0.4, 'stale_timeout_s': 0.5,
        'diagnostics_rate_hz': 4.0})
    mock2 = None
    try:
        with ros_context() as ctx:
            probe = Node('camera_probe', context=ctx)
            images = Collector(probe, CompressedImage, IMAGE_TOPIC)
            infos = Collector(probe, CameraInfo, '/fumsnake/head_camera/camera_info')
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                assert wait_for(lambda: len(images.messages) >= 5, 20.0), node.output()
                start = len(images.messages)
                time.sleep(3.0)
                got = indices(images, start)
                # in order, no duplicates, none lost at the configured rate
                assert got == list(range(got[0], got[0] + len(got))), got
                assert len(got) >= 3.0 * FPS * 0.9
                # byte-for-byte pass-through: the mock's JPEG with its tag, not re-encoded
                frames = make_frames(640, 480, int(FPS), 80)
                msg = images.snapshot()[-1]
                index, stamp_ns = parse_frame_tag(jpeg_comment(bytes(msg.data)))
                assert bytes(msg.data) == add_jpeg_comment(frames[index % len(frames)],
                                                           frame_tag(index, stamp_ns))
                assert msg.format == 'jpeg' and msg.header.frame_id == 'head_camera_optical'
                info = infos.snapshot()[-1]
                assert (info.width, info.height) == (640, 480)
                assert info.header.frame_id == 'head_camera_optical'
                stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in images.snapshot()}
                assert (info.header.stamp.sec, info.header.stamp.nanosec) in stamps
                now = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, now), 5.0)
                kv = {v.key: v.value for v in latest(diag, STATUS, now).values}
                assert abs(float(kv['fps']) - FPS) < 3.0
                assert kv['dropped_frames'] == '0' and kv['duplicate_frames'] == '0'
                assert float(kv['latency_p99_ms']) < 100.0

                # --- pull the plug ---
                assert mock.stop() == 0
                unplugged = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, unplugged), 5.0)
                assert node.alive()
                time.sleep(1.0)   # a few refused reconnects

                # --- plug back in ---
                again = tmp_path / 'again'
                again.mkdir()
                n_before = len(images.messages)
                mock2 = NodeProcess(colcon_install, PKG, 'mock_camera', params=mock_params,
                                    log_dir=again)
                assert wait_for(lambda: len(images.messages) > n_before + 30, 20.0), \
                    node.output()
                replugged = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, replugged), 5.0)
                after = indices(images, n_before + 2)
                assert after == list(range(after[0], after[0] + len(after)))
                kv = {v.key: v.value for v in latest(diag, STATUS, replugged).values}
                assert int(kv['connects']) >= 2 and int(kv['connection_losses']) >= 1
                assert node.alive()
            probe.destroy_node()
    finally:
        if mock2 is not None:
            mock2.stop()
        mock.stop()
        code = node.stop()
    assert code == 0, node.log_path.read_text()


def test_withheld_frames_are_counted_as_dropped(colcon_install, tmp_path):
    port = free_port()
    mock = NodeProcess(colcon_install, PKG, 'mock_camera', log_dir=tmp_path,
                       params={'port': port, 'fps': FPS, 'width': 160, 'height': 120,
                               'drop_every_n': 10})
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, params={
        'url': f'http://127.0.0.1:{port}/stream', 'diagnostics_rate_hz': 2.0})
    try:
        with ros_context() as ctx:
            probe = Node('camera_probe_drops', context=ctx)
            images = Collector(probe, CompressedImage, IMAGE_TOPIC)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                assert wait_for(lambda: len(images.messages) >= 60, 20.0), node.output()
                got = indices(images)
                assert all(i % 10 for i in got)                     # the withheld ones
                expect = [i for i in range(got[0], got[-1] + 1) if i % 10]
                assert got == expect                                # and nothing else
                now = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.WARN, now), 5.0)
                kv = {v.key: v.value for v in latest(diag, STATUS, now).values}
                assert int(kv['dropped_frames']) >= len(got) // 10 - 1
            probe.destroy_node()
    finally:
        mock.stop()
        code = node.stop()
    assert code == 0, node.log_path.read_text()


def test_comes_up_without_camera_and_reports_error(colcon_install, tmp_path):
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, params={
        'url': f'http://127.0.0.1:{free_port()}/stream', 'diagnostics_rate_hz': 5.0})
    try:
        with ros_context() as ctx:
            probe = Node('camera_probe_nohw', context=ctx)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, 0.0), 15.0)
                assert 'cannot connect' in latest(diag, STATUS, 0.0).message
                assert node.alive()
            probe.destroy_node()
    finally:
        code = node.stop()
    assert code == 0, node.log_path.read_text()

"""camera_node with the mock camera, as installed processes: frames pass through byte for byte,
in order with none lost; a stopped camera is ERROR on /diagnostics; the node reconnects."""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage

from fumsnake_sensors.mock.camera_server import (
    add_jpeg_comment,
    frame_tag,
    jpeg_comment,
    make_frames,
    parse_frame_tag,
)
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
                assert wait_for(lambda: len(images.messages) >= start + 3 * FPS, 30.0)
                got = indices(images, start)
                # in order, no duplicates; a frame missing only where the mock skipped one
                # (a camera that falls behind does: the node counts those as dropped, below)
                steps = np.diff(got)
                assert np.all(steps >= 1), got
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
                # the rate and the latency as measured (their sizes on a loaded host:
                # scripts/bench_sensors.py's figures)
                assert float(kv['fps']) > 0.0 and float(kv['latency_p99_ms']) > 0.0
                assert int(np.sum(steps - 1)) <= int(kv['dropped_frames'])
                assert kv['duplicate_frames'] == '0'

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
                # in order again, and a frame skipped by a camera that fell behind is counted
                # as dropped, as before the unplug (one skipped after the replug once, at
                # load ~5)
                dropped_before = int(kv['dropped_frames'])
                after = np.array(indices(images, n_before + 2))
                kv = {v.key: v.value for v in latest(diag, STATUS, replugged).values}
                assert np.all(np.diff(after) >= 1), after
                assert int(np.sum(np.diff(after) - 1)) <= \
                    int(kv['dropped_frames']) - dropped_before, (after, kv['dropped_frames'])
                assert len(after) > 25 and kv['duplicate_frames'] == '0'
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


def test_comes_up_without_camera_and_reports_error():
    """Built in-process (its exit status: tests/test_packaging.py): no camera is WARN
    "connecting" with for how long, then ERROR after startup_timeout_s, and the node keeps
    running (still reporting: it keeps trying)."""
    from rclpy.parameter import Parameter as RclpyParameter

    from fumsnake_sensors.camera_node import CameraNode

    with ros_context() as ctx:
        node = CameraNode(context=ctx, parameter_overrides=[
            RclpyParameter('url', value=f'http://127.0.0.1:{free_port()}/stream'),
            RclpyParameter('diagnostics_rate_hz', value=5.0),
            RclpyParameter('startup_timeout_s', value=3.0)])
        probe = Node('camera_probe_nohw', context=ctx)
        diag = Collector(probe, DiagnosticArray, '/diagnostics')
        try:
            with Spinner(ctx, node, probe):
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.WARN, 0.0), 15.0)
                first = latest(diag, STATUS, 0.0)
                assert first.message.startswith('connecting to the camera at http://')
                assert {v.key: v.value for v in first.values}['connecting'] == 'True'
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, 0.0), 15.0)
                message = latest(diag, STATUS, 0.0).message
                assert 'not connected after' in message and 'cannot connect' in message
                reports = len(diag.snapshot())
                assert wait_for(lambda: len(diag.snapshot()) > reports + 2, 10.0)
        finally:
            probe.destroy_node()
            node.destroy_node()


def _set(probe, node, *params):
    """SetParameters one by one (each verdict), as `ros2 param set` does."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter as RclpyParameter

    client = probe.create_client(SetParameters, f'{node}/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    results = []
    for name, value in params:
        request = SetParameters.Request(
            parameters=[RclpyParameter(name, value=value).to_parameter_msg()])
        future = client.call_async(request)
        assert wait_for(future.done, 10.0)
        results += future.result().results
    return results


def test_runtime_camera_faults_are_seen_and_recovered_from(colcon_install, tmp_path):
    """mock_camera's switches set at run time (drop, stall, restart; then stall and drop
    overlapping a restart): camera_node shows each on /diagnostics and is OK again by itself
    once it is cleared; invalid sets are refused with the reason."""
    port = free_port()
    mock = NodeProcess(colcon_install, PKG, 'mock_camera', log_dir=tmp_path,
                       params={'port': port, 'fps': FPS, 'width': 160, 'height': 120})
    node = NodeProcess(colcon_install, PKG, 'camera_node', log_dir=tmp_path, params={
        'url': f'http://127.0.0.1:{port}/stream', 'expected_fps': FPS,
        'reconnect_min_s': 0.1, 'reconnect_max_s': 0.4, 'stale_timeout_s': 0.5,
        'diagnostics_rate_hz': 4.0})

    def kv(since):
        return {v.key: v.value for v in latest(diag, STATUS, since).values}

    try:
        with ros_context() as ctx:
            probe = Node('camera_switch_probe', context=ctx)
            images = Collector(probe, CompressedImage, IMAGE_TOPIC)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')

            def mock_status(since):
                return latest(diag, 'mock_camera: server', since)

            with Spinner(ctx, probe):
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, t), 20.0), \
                    node.output()

                # --- drop every 5th frame, then stop dropping ---
                t = time.monotonic()
                assert all(r.successful for r in _set(probe, '/mock_camera',
                                                      ('drop_every_n', 5)))
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.WARN, t), 3.0)
                assert 'dropped' in latest(diag, STATUS, t).message
                n = len(images.messages)
                time.sleep(1.0)
                assert all(i % 5 for i in indices(images, n))
                assert int(kv(t)['dropped_frames']) > 0
                assert all(r.successful for r in _set(probe, '/mock_camera',
                                                      ('drop_every_n', 0)))
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, t), 5.0)

                # --- stall: connected, no frames ---
                t = time.monotonic()
                assert all(r.successful for r in _set(probe, '/mock_camera', ('stall', True)))
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, t), 3.0)
                assert wait_for(lambda: (s := mock_status(t)) is not None and
                                s.level == DiagnosticStatus.WARN and 'stall' in s.message, 3.0)
                n = len(images.messages)
                time.sleep(1.0)
                assert len(images.messages) == n                 # nothing came through
                assert all(r.successful for r in _set(probe, '/mock_camera', ('stall', False)))
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, t), 5.0), \
                    node.output()
                assert len(images.messages) > n

                # --- restart: off (refused), then on again with its index from 0 ---
                connects = int(kv(0.0)['connects'])
                t = time.monotonic()
                assert all(r.successful for r in _set(probe, '/mock_camera',
                                                      ('camera_present', False)))
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, t), 3.0)
                assert 'disconnected' in latest(diag, STATUS, t).message
                time.sleep(0.8)
                n = len(images.messages)
                assert all(r.successful for r in _set(probe, '/mock_camera',
                                                      ('camera_present', True)))
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, t), 5.0), \
                    node.output()
                assert int(kv(t)['connects']) > connects
                after = indices(images, n)
                assert after[0] < 2 * FPS      # a rebooted camera counts from 0 again
                assert after == list(range(after[0], after[0] + len(after)))

                # --- overlapping: stall and drop, restarted meanwhile, then all cleared ---
                _set(probe, '/mock_camera', ('stall', True), ('drop_every_n', 3))
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.ERROR, t), 3.0)
                _set(probe, '/mock_camera', ('camera_present', False), ('camera_present', True))
                _set(probe, '/mock_camera', ('stall', False))
                t = time.monotonic()
                assert wait_for(lambda: len(images.messages) > n + 60, 10.0)
                n = len(images.messages)
                time.sleep(0.5)
                assert all(i % 3 for i in indices(images, n))   # the drop outlived the restart
                _set(probe, '/mock_camera', ('drop_every_n', 0))
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, DiagnosticStatus.OK, t), 5.0)

                # --- refused with the reason ---
                bad = _set(probe, '/mock_camera', ('drop_every_n', -1), ('stall', 'yes'),
                           ('port', 9999), ('fps', 10.0))
                assert [r.successful for r in bad] == [False] * 4, [r.reason for r in bad]
                assert all(r.reason for r in bad)
                assert node.alive() and mock.alive()
            probe.destroy_node()
    finally:
        mock.stop()
        code = node.stop()
    assert code == 0, node.log_path.read_text()

"""link_sensors_node with the mock boards, as installed processes: the scene comes out right,
a silent board and a pulled plug are ERROR on /diagnostics, and the node recovers by itself."""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, Range

from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import NodeProcess, wait_for

pytestmark = pytest.mark.integration

PKG = 'fumsnake_sensors'
F_LINK2 = np.array([0.0, -12.0, 4.0])
X_LINK2 = 0.02
SCENE = f"""
scene:
  contacts:
    - {{link: link2, force_n: [{F_LINK2[0]}, {F_LINK2[1]}, {F_LINK2[2]}], x_m: {X_LINK2}}}
  obstacles:
    - {{link: link5, sensor: ir3, start_m: 0.7, end_m: 0.15, start_s: 4.0, duration_s: 2.0}}
  silent:
    - {{link: link3, start_s: 0.0}}
  corrupt:
    - {{link: link4, every_n: 10}}
  line_noise_bytes: 3
"""


RECORDED = {
    '/fumsnake/link2/contact_wrench': (WrenchStamped, 'geometry_msgs/msg/WrenchStamped'),
    '/fumsnake/link2/cell_forces': (PointCloud2, 'sensor_msgs/msg/PointCloud2'),
    '/fumsnake/link5/ir3': (Range, 'sensor_msgs/msg/Range'),
}


def check_bag_round_trip(path, raw):
    """What ros2 bag record would store: the serialized bytes, read back with rosbags' own CDR
    decoder (independent of rclpy and of the node's pre-serialized templates)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, (_type, name) in RECORDED.items():
            conn = writer.add_connection(topic, name, typestore=store)
            for i, data in enumerate(raw[topic][-20:]):
                writer.write(conn, i + 1, data)
    seen = {}
    with Reader(path) as reader:
        for conn, _t, data in reader.messages():
            seen.setdefault(conn.topic, []).append(store.deserialize_cdr(data, conn.msgtype))
    w = seen['/fumsnake/link2/contact_wrench'][-1]
    assert w.header.frame_id == 'link2'
    np.testing.assert_allclose([w.wrench.force.x, w.wrench.force.y, w.wrench.force.z],
                               F_LINK2, atol=0.02)
    cloud = seen['/fumsnake/link2/cell_forces'][-1]
    pts = np.frombuffer(bytes(cloud.data), dtype=np.float32).reshape(8, 7)
    np.testing.assert_allclose(pts[:, 6], [3.6, 0, 0, 1.2, 8.4, 0, 0, 2.8], atol=0.01)
    r = seen['/fumsnake/link5/ir3'][-1]
    assert r.header.frame_id == 'link5_ir3' and r.radiation_type == Range.INFRARED
    assert len(seen['/fumsnake/link5/ir3']) == min(20, len(raw['/fumsnake/link5/ir3']))


def latest(diag: Collector, name: str, since: float = 0.0) -> DiagnosticStatus | None:
    with diag._lock:
        pairs = list(zip(diag.messages, diag.receive_times, strict=True))
    for msg, t in reversed(pairs):
        if t < since:
            break
        for status in msg.status:
            if status.name == name:
                return status
    return None


def level_is(diag, name, level, since):
    s = latest(diag, name, since)
    return s is not None and s.level == level


def values(status: DiagnosticStatus) -> dict:
    return {kv.key: kv.value for kv in status.values}


def test_scene_diagnostics_unplug_and_recovery(colcon_install, tmp_path):
    scene = tmp_path / 'scene.yaml'
    scene.write_text(SCENE)
    link = tmp_path / 'linkbus'
    mock_params = {'scene': str(scene), 'port_link': str(link)}
    mock = NodeProcess(colcon_install, PKG, 'mock_link_boards', params=mock_params,
                       log_dir=tmp_path)
    node = NodeProcess(colcon_install, PKG, 'link_sensors_node', log_dir=tmp_path,
                       params={'port': str(link), 'reconnect_min_s': 0.1,
                               'reconnect_max_s': 0.4, 'silent_timeout_s': 0.3,
                               'diagnostics_rate_hz': 5.0})
    mock2 = None
    try:
        with ros_context() as ctx:
            probe = Node('sensors_probe', context=ctx)
            w1 = Collector(probe, WrenchStamped, '/fumsnake/link1/contact_wrench')
            w2 = Collector(probe, WrenchStamped, '/fumsnake/link2/contact_wrench')
            cells2 = Collector(probe, PointCloud2, '/fumsnake/link2/cell_forces')
            ir3 = Collector(probe, Range, '/fumsnake/link5/ir3')
            ir1 = Collector(probe, Range, '/fumsnake/link5/ir1')
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            raw = {t: [] for t in RECORDED}
            for topic, (msg_type, _name) in RECORDED.items():
                probe.create_subscription(msg_type, topic,
                                          lambda data, t=topic: raw[t].append(data), 10, raw=True)
            with Spinner(ctx, probe):
                # --- the scene comes out as scripted ---
                assert wait_for(lambda: len(w2.messages) > 50, 20.0), node.output()
                assert wait_for(lambda: ir3.messages and
                                abs(ir3.messages[-1].range - 0.15) < 0.003, 20.0), \
                    [m.range for m in ir3.snapshot()[-5:]]
                msg = w2.snapshot()[-1]
                assert msg.header.frame_id == 'link2'
                f = msg.wrench.force
                t = msg.wrench.torque
                np.testing.assert_allclose([f.x, f.y, f.z], F_LINK2, atol=0.02)
                np.testing.assert_allclose([t.x, t.y, t.z], np.cross([X_LINK2, 0, 0], F_LINK2),
                                           atol=0.002)
                quiet = w1.snapshot()[-1].wrench
                assert max(abs(quiet.force.x), abs(quiet.force.y), abs(quiet.force.z)) < 0.01
                # lever rule: 30 % on the ring at x=-0.05, 70 % at x=+0.05; a cell takes
                # max(0, F·d): cells 1/5 face -y (12 N), cells 4/8 face +z (4 N)
                cloud = cells2.snapshot()[-1]
                assert cloud.width == 8 and cloud.header.frame_id == 'link2'
                assert [fl.name for fl in cloud.fields][-1] == 'force'
                pts = np.frombuffer(bytes(cloud.data), dtype=np.float32).reshape(8, 7)
                np.testing.assert_allclose(pts[:, 6], [3.6, 0, 0, 1.2, 8.4, 0, 0, 2.8],
                                           atol=0.01)
                # the obstacle approached: finite ranges never grow by more than noise
                approach = [m.range for m in ir3.snapshot() if math.isfinite(m.range)]
                assert approach[0] > 0.5 and any(0.2 < r < 0.5 for r in approach)
                assert all(b <= a + 1e-3 for a, b in zip(approach, approach[1:], strict=False))
                r = ir3.snapshot()[-1]
                assert r.header.frame_id == 'link5_ir3' and r.radiation_type == Range.INFRARED
                assert (r.min_range, r.max_range) == pytest.approx((0.10, 0.80))
                assert ir1.snapshot()[-1].range == math.inf      # nothing in front of ir1
                check_bag_round_trip(tmp_path / 'bag', raw)
                # rate: 100 Hz per board
                n0, i0 = len(w1.messages), len(ir1.messages)
                time.sleep(2.0)
                rate = (len(w1.messages) - n0) / 2.0
                assert 85.0 < rate < 110.0, rate
                ir_rate = (len(ir1.messages) - i0) / 2.0     # ir_rate_hz 25: every 4th frame
                assert 21.0 < ir_rate < 28.0, ir_rate
                stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                          for m in w1.snapshot()]
                assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))

                # --- diagnostics: link1 OK at ~100 Hz, silent link3 ERROR ---
                now = time.monotonic()
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: link1 board',
                                                 DiagnosticStatus.OK, now), 5.0)
                s1 = latest(diag, 'link_sensors_node: link1 board')
                assert 85.0 < float(values(s1)['frame_rate_hz']) < 110.0
                assert values(s1)['crc_errors'] == '0' and values(s1)['lost_frames'] == '0'
                s3 = latest(diag, 'link_sensors_node: link3 board')
                assert s3.level == DiagnosticStatus.ERROR and 'silent' in s3.message
                # every 10th link4 reply corrupted: WARN, CRC errors = lost frames ~ 10 %
                s4 = latest(diag, 'link_sensors_node: link4 board')
                v4 = values(s4)
                assert s4.level == DiagnosticStatus.WARN, s4.message
                crc, lost, good = (int(v4[k]) for k in ('crc_errors', 'lost_frames', 'frames'))
                assert crc > 0 and abs(crc - lost) <= 1
                assert 0.07 < crc / (crc + good) < 0.13
                # line noise between bursts: skipped and resynchronised, nothing lost elsewhere
                bus = values(latest(diag, 'link_sensors_node: bus'))
                assert int(bus['bytes_skipped']) > 0 and int(bus['resyncs']) > 0
                assert int(bus['crc_errors']) == crc

                # --- pull the plug ---
                assert mock.stop() == 0
                unplugged = time.monotonic()
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: bus',
                                                 DiagnosticStatus.ERROR, unplugged), 5.0)
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: link1 board',
                                                 DiagnosticStatus.ERROR, unplugged), 5.0)
                assert node.alive()
                time.sleep(1.0)   # a few reopen attempts against a missing port

                # --- plug back in: the same node recovers ---
                n_before = len(w1.messages)
                again = tmp_path / 'again'
                again.mkdir()
                mock2 = NodeProcess(colcon_install, PKG, 'mock_link_boards',
                                    params=mock_params, log_dir=again)
                replugged = time.monotonic()
                assert wait_for(lambda: len(w1.messages) > n_before + 50, 20.0), node.output()
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: link1 board',
                                                 DiagnosticStatus.OK, replugged), 5.0)
                bus = latest(diag, 'link_sensors_node: bus')
                assert bus.level == DiagnosticStatus.OK
                assert int(values(bus)['port_losses']) >= 1
                assert int(values(bus)['port_opens']) >= 2
                assert node.alive()
            probe.destroy_node()
    finally:
        if mock2 is not None:
            mock2.stop()
        mock.stop()
        code = node.stop()
    assert code == 0, node.log_path.read_text()


def set_parameters(probe, params):
    client = probe.create_client(SetParameters, '/link_sensors_node/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    results = []
    for param in params:   # one by one: a set is atomic, we want each verdict
        future = client.call_async(SetParameters.Request(parameters=[param]))
        assert wait_for(future.done, 10.0)
        results += future.result().results
    return results


def test_comes_up_without_hardware_and_reports_error(colcon_install, tmp_path):
    node = NodeProcess(colcon_install, PKG, 'link_sensors_node', log_dir=tmp_path,
                       params={'port': str(tmp_path / 'no_such_port'),
                               'diagnostics_rate_hz': 5.0})
    try:
        with ros_context() as ctx:
            probe = Node('sensors_probe_nohw', context=ctx)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: bus',
                                                 DiagnosticStatus.ERROR, 0.0), 15.0), \
                    node.output()
                assert 'cannot open' in latest(diag, 'link_sensors_node: bus').message
                assert node.alive()
                # the executor answers parameter services while the port keeps failing
                results = set_parameters(probe, [
                    Parameter(name='silent_timeout_s', value=ParameterValue(
                        type=ParameterType.PARAMETER_DOUBLE, double_value=2.0)),
                    Parameter(name='silent_timeout_s', value=ParameterValue(
                        type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0)),
                    Parameter(name='rate_hz', value=ParameterValue(
                        type=ParameterType.PARAMETER_DOUBLE, double_value=50.0)),
                ])
                assert [r.successful for r in results] == [True, False, False]
                assert 'read-only' in results[2].reason or 'read only' in results[2].reason
            probe.destroy_node()
    finally:
        code = node.stop()
    assert code == 0, node.log_path.read_text()


@pytest.mark.parametrize('params, match', [
    ({'rate_hz': 0.0}, 'rate_hz'),
    ({'rate_hz': 20.0, 'ir_rate_hz': 25.0}, 'ir_rate_hz'),
    ({'topic_prefix': '/bad prefix'}, 'topic_prefix'),
    ({'sensors_config': 'no_such_calibration.yaml'}, 'no_such_calibration.yaml'),
])
def test_bad_parameter_is_a_clear_start_error(colcon_install, tmp_path, params, match):
    node = NodeProcess(colcon_install, PKG, 'link_sensors_node', log_dir=tmp_path,
                       params=params)
    try:
        node.proc.wait(timeout=20)
    finally:
        node.stop()
    out = node.log_path.read_text()
    assert node.proc.returncode == 2, out
    fatal = [line for line in out.splitlines() if line.startswith('[FATAL]')]
    assert len(fatal) == 1 and match in fatal[0], out
    assert 'Traceback' not in out

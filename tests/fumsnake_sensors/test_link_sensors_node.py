"""link_sensors_node with the mock boards, as installed processes: the scene comes out right,
a silent board and a pulled plug are ERROR on /diagnostics, and the node recovers by itself;
every run-time fault switch of the mock is seen and recovered from; polls keep their spacing."""

import math
import os
import re
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, Range
import yaml

from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import REPO, NodeProcess, wait_for

pytestmark = pytest.mark.integration

#: The scene test's start-up timeout (s): short, so its never-heard board is ERROR soon.
STARTUP_TIMEOUT_S = 3.0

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
                               'diagnostics_rate_hz': 5.0,
                               # link3 never answers: connecting (WARN) for this long, then
                               # silent (ERROR)
                               'startup_timeout_s': STARTUP_TIMEOUT_S})
    mock2 = None
    try:
        with ros_context() as ctx:
            probe = Node('sensors_probe', context=ctx)
            w1 = Collector(probe, WrenchStamped, '/fumsnake/link1/contact_wrench')
            w2 = Collector(probe, WrenchStamped, '/fumsnake/link2/contact_wrench')
            w5 = Collector(probe, WrenchStamped, '/fumsnake/link5/contact_wrench')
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
                # rates: every poll a wrench, every 4th an IR range (rate_hz 100, ir_rate_hz
                # 25; how many polls a second a loaded host allows is bench_sensors.py's),
                # from the stamps: the median step between link5's ranges is four of the
                # median steps between link5's own frames (medians: a message the probe lost
                # under load, or a late poll, does not move them; counting messages taken at
                # two moments, or over 200 of another board's frames, once gave 53 and 52)
                def stamp_s(m):
                    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec

                n5, r5 = len(w5.messages), len(ir1.messages)
                assert wait_for(lambda: len(w5.messages) >= n5 + 200
                                and len(ir1.messages) >= r5 + 50, 30.0)
                frame_step = np.median(np.diff([stamp_s(m) for m in w5.snapshot()[n5:]]))
                range_step = np.median(np.diff([stamp_s(m) for m in ir1.snapshot()[r5:]]))
                assert range_step / frame_step == pytest.approx(4.0, abs=0.25), \
                    (range_step, frame_step)
                n0 = len(w1.messages)
                assert wait_for(lambda: len(w1.messages) >= n0 + 201, 30.0)
                stamps = [stamp_s(m) for m in w1.snapshot()]
                assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
                stamped_hz = (len(stamps) - n0 - 1) / (stamps[-1] - stamps[n0])

                # --- diagnostics: link1 OK at ~100 Hz, silent link3 ERROR ---
                now = time.monotonic()
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: link1 board',
                                                 DiagnosticStatus.OK, now), 5.0)
                s1 = latest(diag, 'link_sensors_node: link1 board')
                # the rate it reports is its frames' (the stamps above)
                assert float(values(s1)['frame_rate_hz']) == pytest.approx(stamped_hz, rel=0.2)
                assert values(s1)['crc_errors'] == '0' and values(s1)['lost_frames'] == '0'
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: link3 board',
                                                 DiagnosticStatus.ERROR, now),
                                STARTUP_TIMEOUT_S + 5.0)
                s3 = latest(diag, 'link_sensors_node: link3 board')
                assert 'not connected after' in s3.message and 'no frame' in s3.message, \
                    s3.message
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


def set_parameters(probe, params, node='/link_sensors_node'):
    client = probe.create_client(SetParameters, f'{node}/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    results = []
    for param in params:   # one by one: a set is atomic, we want each verdict
        future = client.call_async(SetParameters.Request(parameters=[param]))
        assert wait_for(future.done, 10.0)
        results += future.result().results
    return results


def test_comes_up_without_hardware_and_reports_error(tmp_path):
    """Built in-process (its exit status: tests/test_packaging.py): a missing port is WARN
    "connecting" (the bus and each board, for how long) until startup_timeout_s, then ERROR on
    /diagnostics, and the executor still answers parameter services."""
    from rclpy.parameter import Parameter as RclpyParameter

    from fumsnake_sensors.link_sensors_node import LinkSensorsNode

    with ros_context() as ctx:
        node = LinkSensorsNode(context=ctx, parameter_overrides=[
            RclpyParameter('port', value=str(tmp_path / 'no_such_port')),
            RclpyParameter('diagnostics_rate_hz', value=5.0),
            RclpyParameter('startup_timeout_s', value=3.0)])
        probe = Node('sensors_probe_nohw', context=ctx)
        diag = Collector(probe, DiagnosticArray, '/diagnostics')
        try:
            with Spinner(ctx, node, probe):
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: bus',
                                                 DiagnosticStatus.WARN, 0.0), 15.0)
                assert latest(diag, 'link_sensors_node: bus').message.startswith(
                    'connecting to the link-board bus on ')
                board = latest(diag, 'link_sensors_node: link1 board')
                assert board.level == DiagnosticStatus.WARN and 'connecting' in board.message
                assert wait_for(lambda: level_is(diag, 'link_sensors_node: bus',
                                                 DiagnosticStatus.ERROR, 0.0), 15.0)
                message = latest(diag, 'link_sensors_node: bus').message
                assert 'not connected after' in message and 'cannot open' in message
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
        finally:
            probe.destroy_node()
            node.destroy_node()


BAD_PARAMETERS = [
    ({'rate_hz': 0.0}, 'rate_hz'),
    ({'rate_hz': 20.0, 'ir_rate_hz': 25.0}, 'ir_rate_hz'),
    # five boards need 80 us + 5 x 500 us = 2.58 ms between polls: at most 387.6 Hz
    ({'rate_hz': 400.0}, 'reply slots of the configured boards allow (2.58 ms, at most 387.6 Hz)'),
    ({'topic_prefix': '/bad prefix'}, 'topic_prefix'),
    ({'sensors_config': 'no_such_calibration.yaml'}, 'no_such_calibration.yaml'),
]


@pytest.mark.parametrize('params, match', BAD_PARAMETERS)
def test_bad_parameter_is_a_clear_start_error(params, match):
    """Built in-process as ``main`` builds it: the construction raises the one error that
    ``main`` prints as its FATAL line (the exit-status test below runs the executable)."""
    from rclpy.parameter import Parameter as RclpyParameter

    from fumsnake_description.errors import ConfigError
    from fumsnake_sensors.link_sensors_node import LinkSensorsNode

    with ros_context() as ctx:
        with pytest.raises((ConfigError, ValueError), match=re.escape(match)):
            node = LinkSensorsNode(context=ctx, parameter_overrides=[
                RclpyParameter(name, value=value) for name, value in params.items()])
            node.destroy_node()


def test_a_bad_parameter_exits_2_with_one_fatal_line(colcon_install, tmp_path):
    params, match = BAD_PARAMETERS[0]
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


# --- run-time fault switches of the mock, end to end ------------------------------------------

BOARDS = [f'link_sensors_node: link{i} board' for i in range(1, 6)]
BUS = 'link_sensors_node: bus'


def _param(name, value, kind=None):
    """A parameter message as `ros2 param set` sends it (kind: force an array type)."""
    from rclpy.parameter import Parameter as RclpyParameter
    if kind is None:
        return RclpyParameter(name, value=value).to_parameter_msg()
    return RclpyParameter(name, kind, value).to_parameter_msg()


def set_mock(probe, *params):
    results = set_parameters(probe, list(params), node='/mock_link_boards')
    assert all(r.successful for r in results), [r.reason for r in results]


def all_ok(diag, since):
    return all(level_is(diag, name, DiagnosticStatus.OK, since) for name in [BUS, *BOARDS])


def test_runtime_fault_switches_are_seen_on_diagnostics_and_recovered_from(colcon_install,
                                                                            tmp_path):
    """Every switch of mock_link_boards, set with the parameter service as `ros2 param set`
    does, alone and overlapping: link_sensors_node shows it on /diagnostics and is back to OK,
    by itself, once it is cleared. A one-frame brown-out is WARN for status_hold_s."""
    from rclpy.parameter import Parameter as RclpyParameter

    link = tmp_path / 'linkbus'
    # a start value on the command line (-p status_events:=[link1.brown_out]): in the first frame
    mock = NodeProcess(colcon_install, PKG, 'mock_link_boards', log_dir=tmp_path,
                       params={'port_link': str(link), 'status_events': ['link1.brown_out']})
    node = NodeProcess(colcon_install, PKG, 'link_sensors_node', log_dir=tmp_path,
                       params={'port': str(link), 'reconnect_min_s': 0.1,
                               'reconnect_max_s': 0.4, 'silent_timeout_s': 0.3,
                               'diagnostics_rate_hz': 5.0, 'status_hold_s': 1.5})
    try:
        with ros_context() as ctx:
            probe = Node('sensors_switch_probe', context=ctx)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                start = time.monotonic()
                assert wait_for(lambda: all_ok(diag, start), 30.0), node.output()
                assert values(latest(diag, BOARDS[0]))['brown_out_count'] == '1'

                # --- a one-frame brown-out on link2 ---
                t = time.monotonic()
                set_mock(probe, _param('status_events', ['link2.brown_out']))
                assert wait_for(lambda: level_is(diag, BOARDS[1], DiagnosticStatus.WARN, t),
                                3.0)
                s2 = latest(diag, BOARDS[1])
                v2 = values(s2)
                assert v2['brown_out_count'] == '1' and 'brown_out' in s2.message, s2.message
                assert v2['brown_out_last_s'] != 'never'
                # one frame: the next frames' flags are clear while the WARN is held (the first
                # WARN report may still carry the event's own frame, flags 4)
                assert wait_for(lambda: latest(diag, BOARDS[1]).level == DiagnosticStatus.WARN
                                and values(latest(diag, BOARDS[1]))['status_flags'] == '0', 1.0)
                assert level_is(diag, BOARDS[0], DiagnosticStatus.OK, t)
                # held up: still WARN a second later (five 5 Hz reports), OK after 1.5 s
                time.sleep(1.0)
                assert latest(diag, BOARDS[1]).level == DiagnosticStatus.WARN
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, BOARDS[1], DiagnosticStatus.OK, t), 3.0)
                assert values(latest(diag, BOARDS[1]))['brown_out_count'] == '1'

                # --- a board reset on link4 while listening: power-up + IR fault, one frame ---
                t = time.monotonic()
                set_mock(probe, _param('status_events', ['link4.power_up', 'link4.ir_fault']))
                assert wait_for(lambda: level_is(diag, BOARDS[3], DiagnosticStatus.WARN, t),
                                3.0)
                v4 = values(latest(diag, BOARDS[3]))
                # 2: the boards' power-up in the node's first frame was counted (not an event)
                assert (v4['power_up_count'], v4['ir_fault_count']) == ('2', '1')

                # --- a silent board ---
                t = time.monotonic()
                set_mock(probe, _param('silent_links', ['link3']))
                assert wait_for(lambda: level_is(diag, BOARDS[2], DiagnosticStatus.ERROR, t),
                                3.0)
                assert 'silent' in latest(diag, BOARDS[2]).message
                assert level_is(diag, BOARDS[0], DiagnosticStatus.OK, t)
                t = time.monotonic()
                # cleared the way the CLI clears it (`"[]"` arrives as an empty bool array)
                set_mock(probe, _param('silent_links', [], RclpyParameter.Type.BOOL_ARRAY))
                assert wait_for(lambda: all_ok(diag, t), 5.0)

                # --- corrupted frames on every board ---
                crc0 = int(values(latest(diag, BUS))['crc_errors'])
                t = time.monotonic()
                set_mock(probe, _param('corrupt_every_n', 5))
                assert wait_for(lambda: all(level_is(diag, name, DiagnosticStatus.WARN, t)
                                            for name in BOARDS), 3.0)
                assert 'CRC errors' in latest(diag, BOARDS[0]).message
                set_mock(probe, _param('corrupt_every_n', 0))
                crc1 = int(values(latest(diag, BUS))['crc_errors'])
                assert crc1 > crc0
                t = time.monotonic()
                assert wait_for(lambda: all_ok(diag, t), 5.0)

                # --- unplug and replug the adapter ---
                opens = int(values(latest(diag, BUS))['port_opens'])
                t = time.monotonic()
                set_mock(probe, _param('port_present', False))
                assert not link.exists()
                assert wait_for(lambda: level_is(diag, BUS, DiagnosticStatus.ERROR, t), 3.0)
                assert wait_for(lambda: level_is(diag, BOARDS[0], DiagnosticStatus.ERROR, t),
                                3.0)
                time.sleep(0.8)   # a few refused reopens
                t = time.monotonic()
                set_mock(probe, _param('port_present', True))
                assert wait_for(lambda: all_ok(diag, t), 10.0), node.output()
                bus = values(latest(diag, BUS))
                assert int(bus['port_opens']) == opens + 1 and int(bus['port_losses']) >= 1

                # --- all at once: silent + corrupt + a brown-out, unplugged meanwhile ---
                t = time.monotonic()
                set_mock(probe, _param('silent_links', ['link1']),
                         _param('corrupt_every_n', 7),
                         _param('status_events', ['link5.brown_out']))
                assert wait_for(lambda: level_is(diag, BOARDS[0], DiagnosticStatus.ERROR, t)
                                and level_is(diag, BOARDS[1], DiagnosticStatus.WARN, t), 3.0)
                set_mock(probe, _param('port_present', False))
                t = time.monotonic()
                assert wait_for(lambda: level_is(diag, BUS, DiagnosticStatus.ERROR, t), 3.0)
                set_mock(probe, _param('port_present', True))
                set_mock(probe, _param('silent_links', [], RclpyParameter.Type.STRING_ARRAY),
                         _param('corrupt_every_n', 0))
                t = time.monotonic()
                assert wait_for(lambda: all_ok(diag, t), 10.0), node.output()
                assert int(values(latest(diag, BOARDS[4]))['brown_out_count']) <= 1

                # --- refused, with the reason, and nothing changed ---
                results = set_parameters(probe, [
                    _param('silent_links', ['link9']),
                    _param('status_events', ['link2.fire']),
                    _param('silent_links', 3),
                    _param('corrupt_every_n', -1),
                    _param('port_present', 'yes'),
                    _param('scene', '/tmp/other.yaml'),
                ], node='/mock_link_boards')
                assert [r.successful for r in results] == [False] * 6
                assert 'link9' in results[0].reason and '<link>.<bit>' in results[1].reason
                assert 'list of strings' in results[2].reason
                assert 'read-only' in results[5].reason or 'read only' in results[5].reason
                t = time.monotonic()
                assert wait_for(lambda: all_ok(diag, t), 3.0)
                assert node.alive() and mock.alive()
            probe.destroy_node()
    finally:
        mock.stop()
        code = node.stop()
    assert code == 0, node.log_path.read_text()


# --- poll spacing against a mock that records when each poll arrives ---------------------------

def eight_link_robot(tmp_path):
    """config/fumsnake5.yaml with eight links (boards 1..8: 4.08 ms of reply slots)."""
    data = yaml.safe_load((REPO / 'config' / 'fumsnake5.yaml').read_text())
    robot = data['robot']
    robot['name'] = 'fumsnake8_polls'
    robot['links']['count'] = 8
    robot['servos'] = [{'id': 2 * (i - 1) + k + 1, 'joint': f'joint{i}_{axis}', 'sign': 1,
                        'zero_offset_deg': 0.0}
                       for i in range(1, 8) for k, axis in enumerate('hv')]
    path = tmp_path / 'fumsnake8_polls.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_late_poll_is_not_followed_closer_than_the_reply_slots_need(colcon_install, tmp_path):
    """The node is made late on purpose: right after a poll, its process group is stopped
    (SIGSTOP) past the next grid point by 6..8.5 ms, so that poll goes out 6..8.5 ms late and
    the 10 ms grid point after it is only 1.5..4 ms away (issue 17: seen 4.01 ms after a late
    poll). The mock in this process records when each poll arrives.

    The late poll cannot have been written before the node was let go (SIGCONT), and the poll
    after it arrives no sooner than it was written, so the second arrival after SIGCONT minus
    the time of SIGCONT is a lower bound of the true gap, whatever the mock's wake-up delays
    (right after SIGCONT the node's threads all wake at once and the mock may read a poll a
    millisecond late, which makes plain arrival gaps useless near the limit): it must be at
    least the eight boards' 4.08 ms. On the old 10 ms grid it is 10 ms - lateness."""
    from fumsnake_description.robot_config import load_robot_config
    from fumsnake_sensors.calibration import load_link_sensors_config
    from fumsnake_sensors.linkboard import min_poll_interval_s
    from fumsnake_sensors.mock.boards import PtyBoards
    from fumsnake_sensors.mock.scripted_scene import Scene

    robot_path = eight_link_robot(tmp_path)
    config = load_link_sensors_config('', load_robot_config(str(robot_path)))
    need_s = min_poll_interval_s(b.address for b in config.boards)
    assert need_s == pytest.approx(4.08e-3)
    link = tmp_path / 'linkbus'
    boards = PtyBoards(config, Scene(), link)
    node = NodeProcess(colcon_install, PKG, 'link_sensors_node', log_dir=tmp_path,
                       params={'port': str(link), 'robot_config': str(robot_path),
                               'diagnostics_rate_hz': 5.0})
    rng = np.random.default_rng(17)
    stops = []   # (arrival of the poll before the stop, time of SIGCONT)

    def make_late():
        n = len(boards.poll_log)
        assert wait_for(lambda: len(boards.poll_log) > n, 1.0, period_s=0.0002)
        arrived = boards.poll_log[-1][0]
        hold = arrived + 0.010 + rng.uniform(0.006, 0.0085) - time.monotonic()
        os.killpg(node.proc.pid, signal.SIGSTOP)
        try:
            time.sleep(max(0.0, hold))
        finally:
            resumed = time.monotonic()
            os.killpg(node.proc.pid, signal.SIGCONT)
        stops.append((arrived, resumed))
        time.sleep(0.05)

    def account(since):
        assert wait_for(lambda: latest(diag, BUS, since) is not None, 10.0), node.output()
        return values(latest(diag, BUS, since))

    try:
        assert wait_for(lambda: len(boards.poll_log) > 200, 30.0), node.output()
        first = len(boards.poll_log)
        with ros_context() as ctx:
            probe = Node('sensors_poll_probe', context=ctx)
            diag = Collector(probe, DiagnosticArray, '/diagnostics')
            with Spinner(ctx, probe):
                # A late poll is held back only if it went out less than a period late; where the
                # test's own sleep or the node's wake-up ran long on a loaded host the poll was a
                # period late and the grid restarted instead (3 held back in 30 once). So the node
                # is made late in rounds of ten until it has held back five (at most 150 stops).
                while True:
                    for _ in range(10):
                        make_late()
                    bus = account(time.monotonic())
                    if int(bus['polls_held_back']) >= 5 or len(stops) >= 150:
                        break
            probe.destroy_node()
        log = list(boards.poll_log)[first - 1:]
    finally:
        code = node.stop()
        boards.close()
    assert code == 0, node.log_path.read_text()
    seqs = [seq for _, _, seq in log]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))   # every poll seen, in order
    arrivals = np.array([t for t, _, _ in log])
    bounds, late = [], 0
    for before, resumed in stops:
        after = arrivals[arrivals > resumed]
        assert len(after) >= 2
        bounds.append(after[1] - resumed)
        late += resumed - before > 0.0155      # the grid point had passed by 5.5 ms or more
    assert late >= 0.8 * len(stops), stops     # the late polls did happen
    assert min(bounds) >= need_s, np.round(np.sort(bounds)[:10] * 1e3, 3)
    # the node's own account
    assert float(bus['min_poll_interval_ms']) == pytest.approx(4.08)
    assert float(bus['shortest_poll_gap_ms']) >= 4.08
    # it held polls back (not after every late one: where a loaded host delayed the node on
    # its own, the next grid point was far enough already, or a whole period had passed)
    assert int(bus['polls_held_back']) >= 5, (len(stops), bus)

#!/usr/bin/env python3
"""Benchmark of fumsnake_sensors, printed as a table: figure | measured | target | pass/fail.

1. CPU share of link_sensors_node decoding and publishing eight link boards at 100 Hz (an
   eight-link robot derived from config/fumsnake5.yaml, fed by mock_link_boards on a pty, every
   topic subscribed by this script). Target: <= 15 % of one core.
2. Camera pass-through: mock_camera serving 640x480 MJPEG at 30 fps → camera_node → this script.
   Targets: achieved fps >= 29.5, added latency p99 <= 10 ms (from the mock's send stamp in each
   JPEG to the subscriber callback: TCP, parsing, publishing and DDS delivery).
3. Camera RTSP: the test RTSP server (GStreamer from the distribution's packages, driven by
   /usr/bin/python3: tests/support/rtsp_server.py) serving 640x480 H.264 at 30 fps over RTSP/TCP
   → camera_node (PyAV decode, JPEG re-encode at jpeg_quality 90) → this script. Targets: CPU
   share of camera_node <= 25 % of one core, added latency p99 <= 50 ms from the moment the
   server's encoder hands the frame to its RTP payloader (the packets are on the socket about
   0.5 ms later) to the subscriber callback: TCP, FFmpeg's demuxer, decoding, JPEG encoding,
   publishing and DDS delivery. Frames are matched by the index coded in their picture.

Usage: .venv/bin/python scripts/bench_sensors.py [--seconds 10]
Runs the nodes from the source tree as processes (python -m), on 127.0.0.1 and its own
ROS_DOMAIN_ID with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
SRC_PATHS = [str(ROOT / 'src' / p) for p in ('fumsnake_sensors', 'fumsnake_nodekit',
                                                  'fumsnake_description')]
TESTS = str(ROOT / 'tests')        # support/rtsp_camera.py, support/rtsp_frames.py
sys.path[:0] = SRC_PATHS + [str(ROOT / 'scripts' / 'lib'), TESTS]
import ros_env  # noqa: E402

ros_env.apply()

import yaml  # noqa: E402

from bench_table import Row, exit_code, report  # noqa: E402
from fumsnake_description import topics  # noqa: E402
from workspace import free_port  # noqa: E402

CLK_TCK = os.sysconf('SC_CLK_TCK')


def start(module: str, params: dict, log: Path) -> subprocess.Popen:
    argv = [sys.executable, '-m', f'fumsnake_sensors.{module}', '--ros-args']
    for key, value in params.items():
        argv += ['-p', f'{key}:={value}']
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(SRC_PATHS), PYTHONUNBUFFERED='1')
    env.pop('AMENT_PREFIX_PATH', None)   # config files from the source tree's config/
    return subprocess.Popen(argv, stdout=open(log, 'w'), stderr=subprocess.STDOUT, env=env,
                            start_new_session=True)


def stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode


def session_cpu_s(sid: int) -> float:
    """utime + stime of every process in session ``sid`` (the node and anything it spawned)."""
    total = 0
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f'/proc/{entry}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid:       # fields after the command: state ppid pgrp session ...
            total += int(fields[11]) + int(fields[12])
    return total / CLK_TCK


def eight_link_robot(tmp: Path) -> Path:
    data = yaml.safe_load((ROOT / 'config' / 'fumsnake5.yaml').read_text())
    robot = data['robot']
    robot['name'] = 'fumsnake8_bench'
    robot['links']['count'] = 8
    robot['servos'] = [{'id': 2 * (i - 1) + k + 1, 'joint': f'joint{i}_{axis}', 'sign': 1,
                        'zero_offset_deg': 0.0}
                       for i in range(1, 8) for k, axis in enumerate('hv')]
    path = tmp / 'fumsnake8_bench.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


SCENE = """
scene:
  noise_counts: 2.0
  seed: 3
  contacts:
    - {link: link2, force_n: [0.0, -12.0, 4.0], x_m: 0.02}
    - {link: link7, force_n: [0.0, 5.0, -20.0], x_m: -0.03}
  obstacles:
    - {link: link5, sensor: ir3, start_m: 0.7, end_m: 0.15, start_s: 1.0, duration_s: 5.0}
"""


def wait_until(pred, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def bench_link_boards(seconds: float, tmp: Path, node, ir_rate_hz: float):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import PointCloud2, Range

    robot = eight_link_robot(tmp)
    scene = tmp / 'scene.yaml'
    scene.write_text(SCENE)
    bus = tmp / 'linkbus'
    counts = {'wrench': 0, 'cloud': 0, 'range': 0}
    lock = threading.Lock()

    def counter(key):
        def cb(_msg):
            with lock:
                counts[key] += 1
        return cb

    subs = []
    for i in range(1, 9):
        base = f'{topics.NAMESPACE}/link{i}'
        subs.append(node.create_subscription(WrenchStamped, f'{base}/contact_wrench',
                                             counter('wrench'), 10))
        subs.append(node.create_subscription(PointCloud2, f'{base}/cell_forces',
                                             counter('cloud'), 10))
        subs += [node.create_subscription(Range, f'{base}/ir{k}', counter('range'), 10)
                 for k in range(1, 9)]
    mock = start('mock_link_boards', {'robot_config': robot, 'scene': scene, 'port_link': bus},
                 tmp / 'mock_link_boards.log')
    sensors = start('link_sensors_node', {'robot_config': robot, 'port': bus,
                                          'ir_rate_hz': ir_rate_hz},
                    tmp / 'link_sensors_node.log')
    try:
        if not wait_until(lambda: counts['wrench'] > 400, 30.0):
            raise RuntimeError('no link-board data; see ' + str(tmp))
        time.sleep(1.0)
        with lock:
            c0 = dict(counts)
        cpu0, t0 = session_cpu_s(sensors.pid), time.monotonic()
        mock_cpu0 = session_cpu_s(mock.pid)
        time.sleep(seconds)
        cpu1, t1 = session_cpu_s(sensors.pid), time.monotonic()
        mock_cpu1 = session_cpu_s(mock.pid)
        with lock:
            c1 = dict(counts)
    finally:
        code_sensors = stop(sensors)
        stop(mock)
        for s in subs:
            node.destroy_subscription(s)
    dt = t1 - t0
    return {
        'cpu_share': (cpu1 - cpu0) / dt,
        'mock_cpu_share': (mock_cpu1 - mock_cpu0) / dt,
        'wrench_hz': (c1['wrench'] - c0['wrench']) / dt,
        'range_hz': (c1['range'] - c0['range']) / dt,
        'msgs_per_s': sum(c1[k] - c0[k] for k in c1) / dt,
        'exit': code_sensors,
    }


def bench_camera(seconds: float, tmp: Path, node):
    from sensor_msgs.msg import CompressedImage

    from fumsnake_sensors.mock.camera_server import jpeg_comment, parse_frame_tag

    port = free_port()
    received: list[tuple[int, int, int]] = []   # index, sent ns, received ns
    lock = threading.Lock()
    recording = threading.Event()

    def on_image(msg):
        now = time.time_ns()
        tag = parse_frame_tag(jpeg_comment(bytes(msg.data[:64])))
        if recording.is_set() and tag:
            with lock:
                received.append((tag[0], tag[1], now))

    sub = node.create_subscription(CompressedImage, topics.compressed(topics.HEAD_CAMERA_IMAGE),
                                   on_image, 10)
    mock = start('mock_camera', {'port': port, 'fps': 30.0, 'width': 640, 'height': 480},
                 tmp / 'mock_camera.log')
    cam = start('camera_node', {'url': f'http://127.0.0.1:{port}/stream'},
                tmp / 'camera_node.log')
    first = []
    probe = node.create_subscription(CompressedImage,
                                     topics.compressed(topics.HEAD_CAMERA_IMAGE),
                                     lambda m: first.append(1), 10)
    try:
        if not wait_until(lambda: len(first) > 30, 30.0):
            raise RuntimeError('no camera frames; see ' + str(tmp))
        node.destroy_subscription(probe)
        cpu0 = session_cpu_s(cam.pid)
        recording.set()
        time.sleep(seconds)
        recording.clear()
        cpu1 = session_cpu_s(cam.pid)
    finally:
        code = stop(cam)
        stop(mock)
        node.destroy_subscription(sub)
    with lock:
        frames = list(received)
    indices = [f[0] for f in frames]
    span_s = (frames[-1][2] - frames[0][2]) / 1e9
    latencies = sorted((r - s) / 1e6 for _, s, r in frames)
    missing = (indices[-1] - indices[0] + 1) - len(set(indices))
    return {
        'fps': (len(frames) - 1) / span_s,
        'p50_ms': latencies[len(latencies) // 2],
        'p99_ms': latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))],
        'max_ms': latencies[-1],
        'missing': missing,
        'in_order': indices == sorted(indices) and len(set(indices)) == len(indices),
        'cpu_share': (cpu1 - cpu0) / seconds,
        'frames': len(frames),
        'exit': code,
    }


def percentile(ordered: list[float], q: float) -> float:
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def bench_rtsp(seconds: float, tmp: Path, node):
    """camera_node on the test RTSP server; None (and the reason) when the server cannot run."""
    from sensor_msgs.msg import CompressedImage

    from support.rtsp_camera import (
        RtspServer,
        jpeg_luma,
        psnr_db,
        server_available,
        source_luma_full_range,
    )
    from support.rtsp_frames import FrameSource, read_index

    reason = server_available()
    if reason:
        return {'unavailable': reason}
    received: list[tuple[bytes, int, int]] = []   # JPEG, received ns, header stamp ns
    lock = threading.Lock()
    recording = threading.Event()
    first = []

    def on_image(msg):
        now = time.time_ns()
        first.append(1)
        if recording.is_set():
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            with lock:
                received.append((bytes(msg.data), now, stamp))

    sub = node.create_subscription(CompressedImage, topics.compressed(topics.HEAD_CAMERA_IMAGE),
                                   on_image, 10)
    server = RtspServer(tmp, fps=30)
    cam = start('camera_node', {'url': server.url(), 'expected_fps': 30.0, 'jpeg_quality': 90},
                tmp / 'camera_node_rtsp.log')
    try:
        if not wait_until(lambda: len(first) > 60, 30.0):
            raise RuntimeError('no RTSP camera frames; see ' + str(tmp))
        cpu0 = session_cpu_s(cam.pid)
        server_cpu0 = session_cpu_s(server.proc.pid)
        recording.set()
        time.sleep(seconds)
        recording.clear()
        cpu1 = session_cpu_s(cam.pid)
        server_cpu1 = session_cpu_s(server.proc.pid)
        timeline = server.timeline()
    finally:
        code = stop(cam)
        server.stop()
        node.destroy_subscription(sub)
    with lock:
        frames = list(received)
    indices = [read_index(jpeg_luma(jpeg)) for jpeg, _, _ in frames]
    sent = [timeline[i][1] for i in indices]
    latencies = sorted((r - s) / 1e6 for (_, r, _), s in zip(frames, sent, strict=True))
    to_stamp = sorted((st - s) / 1e6 for (_, _, st), s in zip(frames, sent, strict=True))
    source = FrameSource()
    scores = [psnr_db(jpeg_luma(frames[k][0]), source_luma_full_range(source, indices[k]))
              for k in range(0, len(frames), 10)]
    span_s = (frames[-1][1] - frames[0][1]) / 1e9
    unwrapped = [indices[0]]
    for i in indices[1:]:
        unwrapped.append(unwrapped[-1] + (i - unwrapped[-1]) % 65536)
    return {
        'fps': (len(frames) - 1) / span_s,
        'p50_ms': latencies[len(latencies) // 2],
        'p99_ms': percentile(latencies, 0.99),
        'max_ms': latencies[-1],
        'stamp_p50_ms': to_stamp[len(to_stamp) // 2],
        'missing': (unwrapped[-1] - unwrapped[0] + 1) - len(set(unwrapped)),
        'in_order': unwrapped == sorted(set(unwrapped)),
        'psnr_min_db': min(scores),
        'cpu_share': (cpu1 - cpu0) / seconds,
        'server_cpu_share': (server_cpu1 - server_cpu0) / seconds,
        'exit': code,
    }


@contextlib.contextmanager
def spinning_node(name: str):
    """A node in a private rclpy Context, spun by a background thread."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop_spin = threading.Event()

    def spin():
        while not stop_spin.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        yield node
    finally:
        stop_spin.set()
        spinner.join(timeout=2)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measuring window per part')
    parser.add_argument('--ir-rate-hz', type=float, default=25.0,
                        help='link_sensors_node ir_rate_hz (default 25 = the node default; 100 '
                             'publishes every Range with every frame)')
    args = parser.parse_args()

    rows = []
    with tempfile.TemporaryDirectory(prefix='bench_sensors_') as tmp:
        # each part with a DDS participant of its own, so one part's endpoints going away do
        # not disturb the next part's timing
        with spinning_node('bench_sensors_link') as node:
            link = bench_link_boards(args.seconds, Path(tmp), node, args.ir_rate_hz)
        time.sleep(1.0)
        with spinning_node('bench_sensors_camera') as node:
            cam = bench_camera(args.seconds, Path(tmp), node)
        time.sleep(1.0)
        with spinning_node('bench_sensors_rtsp') as node:
            rtsp = bench_rtsp(args.seconds, Path(tmp), node)

    def row(name, value, target, ok):
        rows.append(Row.check(name, value, target, ok))

    row('link_sensors_node CPU, 8 boards @ 100 Hz (% of one core)',
        f'{100 * link["cpu_share"]:.1f} %', '<= 15 %', link['cpu_share'] <= 0.15)
    row('  wrench messages received per board', f'{link["wrench_hz"] / 8:.1f} Hz', '100 Hz',
        link['wrench_hz'] / 8 >= 95.0)
    row('  Range messages received per IR sensor', f'{link["range_hz"] / 64:.1f} Hz',
        f'{args.ir_rate_hz:g} Hz (ir_rate_hz)', link['range_hz'] / 64 >= 0.92 * args.ir_rate_hz)
    row('  messages received (all topics)', f'{link["msgs_per_s"]:.0f} /s', '(info)', None)
    row('  mock_link_boards CPU (not part of the figure)',
        f'{100 * link["mock_cpu_share"]:.1f} %', '(info)', None)
    row('camera pass-through 640x480 MJPEG @ 30 fps: achieved fps', f'{cam["fps"]:.2f}',
        '>= 29.5', cam['fps'] >= 29.5)
    row('camera added latency p99 (mock send → subscriber)', f'{cam["p99_ms"]:.2f} ms',
        '<= 10 ms', cam['p99_ms'] <= 10.0)
    row('  latency p50 / max', f'{cam["p50_ms"]:.2f} / {cam["max_ms"]:.2f} ms', '(info)', None)
    row('  frames missing / in order', f'{cam["missing"]} / {cam["in_order"]}', '0 / True',
        cam['missing'] == 0 and cam['in_order'])
    row('  camera_node CPU (% of one core)', f'{100 * cam["cpu_share"]:.1f} %', '(info)', None)
    if 'unavailable' in rtsp:
        row('camera RTSP 640x480 H.264 @ 30 fps', f'not run: {rtsp["unavailable"]}', '-', False)
    else:
        row('camera RTSP 640x480 H.264 @ 30 fps: camera_node CPU (% of one core)',
            f'{100 * rtsp["cpu_share"]:.1f} %', '<= 25 %', rtsp['cpu_share'] <= 0.25)
        row('camera RTSP added latency p99 (server encoder out → subscriber)',
            f'{rtsp["p99_ms"]:.1f} ms', '<= 50 ms', rtsp['p99_ms'] <= 50.0)
        row('  latency p50 / max', f'{rtsp["p50_ms"]:.1f} / {rtsp["max_ms"]:.1f} ms', '(info)',
            None)
        row('  of which to the decode stamp, p50', f'{rtsp["stamp_p50_ms"]:.1f} ms', '(info)',
            None)
        row('  achieved fps', f'{rtsp["fps"]:.2f}', '>= 29.5', rtsp['fps'] >= 29.5)
        row('  frames missing / in order', f'{rtsp["missing"]} / {rtsp["in_order"]}',
            '0 / True', rtsp['missing'] == 0 and rtsp['in_order'])
        row('  luma PSNR vs the served frames, min', f'{rtsp["psnr_min_db"]:.1f} dB', '>= 30 dB',
            rtsp['psnr_min_db'] >= 30.0)
        row('  RTSP server CPU, encoding (not part of the figure)',
            f'{100 * rtsp["server_cpu_share"]:.1f} %', '(info)', None)
    row('nodes exit 0 on SIGINT', f'{link["exit"]}, {cam["exit"]}, {rtsp.get("exit", 0)}',
        '0, 0, 0', link['exit'] == 0 and cam['exit'] == 0 and rtsp.get('exit', 0) == 0)

    return exit_code(report(rows))


if __name__ == '__main__':
    raise SystemExit(main())

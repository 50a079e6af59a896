"""camera_node: the head IP camera as sensor_msgs/CompressedImage + CameraInfo.

MJPEG over HTTP is passed through byte for byte (no decoding, no re-encoding) on
``<image_topic>/compressed`` (image_transport naming); RTSP/H.264 goes through OpenCV with FFmpeg
when that is importable and is a clear start-up error otherwise. A reader thread owns the
connection and reconnects with back-off; the executor runs only diagnostics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import logging
import math
import socket
import threading
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage

from fumsnake_description.node_support import (
    ERROR,
    OK,
    STREAM_QOS,
    WARN,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_sensors.camera import (
    BackendUnavailableError,
    Backoff,
    CameraError,
    CameraInfoData,
    StreamUrl,
    camera_info_topic,
    load_camera_info,
    open_mjpeg,
    require_opencv_ffmpeg,
)
from fumsnake_sensors.ros_params import ParamSpec, declare, print_help, wants_help

NAME = 'camera_node'
_LOG = logging.getLogger(NAME)

PARAMS = (
    ParamSpec('url', 'http://127.0.0.1:8080/stream', 'camera stream: http:// (MJPEG, passed '
              'through) or rtsp:// (needs OpenCV with FFmpeg)'),
    ParamSpec('image_topic', '/fumsnake/head_camera/image_raw', 'image_transport base topic; '
              'images go to <image_topic>/compressed, CameraInfo to <namespace>/camera_info'),
    ParamSpec('frame_id', 'head_camera_optical', 'optical frame of the camera (REP-103: z '
              'forward, x right, y down)'),
    ParamSpec('camera_info', '', "camera_info YAML: path or name ('' = head_camera.yaml)"),
    ParamSpec('expected_fps', 30.0, 'frame rate the camera is set to (diagnostics, drop '
              'estimate)', 'Hz', 0.1, 240.0, read_only=False),
    ParamSpec('connect_timeout_s', 2.0, 'TCP connect and HTTP response timeout', 's', 0.05,
              60.0),
    ParamSpec('stale_timeout_s', 1.0, 'no frame for this long: ERROR and reconnect', 's', 0.05,
              60.0),
    ParamSpec('reconnect_min_s', 0.5, 'first reconnect delay', 's', 0.01, 60.0),
    ParamSpec('reconnect_max_s', 5.0, 'reconnect delay doubles up to this', 's', 0.01, 600.0),
    ParamSpec('jpeg_quality', 90, 'JPEG quality when RTSP frames must be encoded', '', 1, 100),
    ParamSpec('diagnostics_rate_hz', 1.0, '/diagnostics publish rate', 'Hz', 0.1, 50.0),
)


@dataclass(frozen=True)
class CameraParams:
    url: str
    image_topic: str
    frame_id: str
    camera_info: str
    expected_fps: float
    connect_timeout_s: float
    stale_timeout_s: float
    reconnect_min_s: float
    reconnect_max_s: float
    jpeg_quality: int
    diagnostics_rate_hz: float

    def __post_init__(self):
        for spec in PARAMS:
            value = getattr(self, spec.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f'{spec.name} must be finite, got {value}')
            if spec.low is not None and not spec.low <= value <= spec.high:
                raise ValueError(f'{spec.name} must be in [{spec.low}, {spec.high}], got {value}')
        StreamUrl.parse(self.url)   # raises ValueError naming the url
        if not self.image_topic or self.image_topic.endswith('/'):
            raise ValueError(f'image_topic must name a topic, got {self.image_topic!r}')
        if not self.frame_id:
            raise ValueError('frame_id must not be empty')
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError('reconnect_max_s must be >= reconnect_min_s')

    @classmethod
    def from_values(cls, values: Mapping[str, object]) -> CameraParams:
        return cls(**{spec.name: values[spec.name] for spec in PARAMS})


def camera_info_msg(info: CameraInfoData, frame_id: str) -> CameraInfo:
    msg = CameraInfo()
    msg.header.frame_id = frame_id
    msg.width = info.image_width
    msg.height = info.image_height
    msg.distortion_model = info.distortion_model
    msg.d = list(info.distortion_coefficients)
    msg.k = list(info.camera_matrix)
    msg.r = list(info.rectification_matrix)
    msg.p = list(info.projection_matrix)
    return msg


class _Window:
    """Frame statistics between two diagnostics ticks."""

    def __init__(self):
        self.frames = 0
        self.latencies_s: list[float] = []
        self.dropped = 0


class CameraNode(Node):
    def __init__(self):
        super().__init__(NAME)
        self.params = p = CameraParams.from_values(declare(self, PARAMS))
        self._url = StreamUrl.parse(p.url)
        self._cv2 = None
        if self._url.scheme == 'rtsp':
            try:
                self._cv2 = require_opencv_ffmpeg()
            except BackendUnavailableError as exc:
                raise ValueError(f'url {self._url.redacted()}: {exc}') from exc
        info = load_camera_info(p.camera_info)
        self._info_msg = camera_info_msg(info, p.frame_id)
        self.image_topic = f'{p.image_topic}/compressed'
        self.info_topic = camera_info_topic(p.image_topic)
        try:
            self._image_pub = self.create_publisher(CompressedImage, self.image_topic,
                                                    STREAM_QOS)
            self._info_pub = self.create_publisher(CameraInfo, self.info_topic, STREAM_QOS)
        except NameValidationException as exc:
            raise ValueError(f'image_topic {p.image_topic!r}: {exc}') from exc
        self._lock = threading.Lock()
        self._window = _Window()
        self._connected = False
        self._state = 'not connected yet'
        self._connects = 0
        self._losses = 0
        self._frames = 0
        self._dropped = 0
        self._duplicates = 0
        self._last_index: int | None = None
        self._last_frame_monotonic: float | None = None
        self._tick = time.monotonic()
        self._diag = DiagnosticsPublisher(self)
        self.add_on_set_parameters_callback(self._on_set)
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self._thread = threading.Thread(target=self._reader_main, name='camera', daemon=True)
        self._thread.start()
        self.create_timer(1.0 / p.diagnostics_rate_hz, self._publish_diagnostics)
        self.get_logger().info(f'{self._url.redacted()} → {self.image_topic}, {self.info_topic}')

    def _on_set(self, params) -> SetParametersResult:
        values = {spec.name: getattr(self.params, spec.name) for spec in PARAMS}
        for param in params:
            values[param.name] = param.value
        try:
            self.params = CameraParams.from_values(values)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # --- reader thread ---
    def _reader_main(self):
        try:
            backoff = Backoff(self.params.reconnect_min_s, self.params.reconnect_max_s)
            while not self._stop.is_set():
                try:
                    if self._cv2 is not None:
                        self._run_rtsp(backoff)
                    else:
                        self._run_mjpeg(backoff)
                except CameraError as exc:
                    if self._stop.is_set():
                        return
                    with self._lock:
                        if self._connected:
                            self._losses += 1
                            self.get_logger().warning(f'camera stream lost: {exc}')
                        elif backoff.failures == 0:   # once per outage, not once per retry
                            self.get_logger().error(
                                f'camera {self._url.redacted()}: {exc}; retrying with back-off '
                                f'up to {self.params.reconnect_max_s:g} s')
                        self._connected = False
                        self._state = str(exc)
                    self._stop.wait(backoff.fail())
        except Exception:   # thread top level
            if self._stop.is_set() or not self.context.ok():
                return   # shutting down: publishers may already be invalid
            _LOG.exception('camera reader thread died')
            self.get_logger().error('camera reader thread died (see log)')
            with self._lock:
                self._connected = False
                self._state = 'reader thread died'

    def _run_mjpeg(self, backoff: Backoff):
        p = self.params
        sock, parser, rest = open_mjpeg(self._url, timeout_s=p.connect_timeout_s)
        self._sock = sock
        try:
            sock.settimeout(p.stale_timeout_s)
            self._mark_connected(backoff)
            data = rest
            while not self._stop.is_set():
                for part in parser.feed(data):
                    self._publish(part.data, part.headers)
                try:
                    data = sock.recv(262144)
                except TimeoutError as exc:
                    raise CameraError(f'no data for {p.stale_timeout_s} s') from exc
                except OSError as exc:
                    raise CameraError(f'receive failed: {exc}') from exc
                if not data:
                    raise CameraError('camera closed the connection')
        finally:
            self._sock = None
            sock.close()

    def _run_rtsp(self, backoff: Backoff):
        cv2 = self._cv2
        cap = cv2.VideoCapture(self.params.url, cv2.CAP_FFMPEG)
        try:
            if not cap.isOpened():
                raise CameraError(f'OpenCV/FFmpeg cannot open {self._url.redacted()}')
            self._mark_connected(backoff)
            params = [cv2.IMWRITE_JPEG_QUALITY, self.params.jpeg_quality]
            while not self._stop.is_set():
                ok, image = cap.read()
                if not ok:
                    raise CameraError('RTSP stream ended or stalled')
                ok, jpeg = cv2.imencode('.jpg', image, params)
                if not ok:
                    raise CameraError('JPEG encoding failed')
                self._publish(jpeg.tobytes(), {})
        finally:
            cap.release()

    def _mark_connected(self, backoff: Backoff):
        backoff.succeed()
        with self._lock:
            self._connects += 1
            self._connected = True
            self._state = 'streaming'
            self._last_index = None   # frames missed while away are not "dropped by us"
        if self._connects > 1:
            self.get_logger().info('camera stream reconnected')

    def _publish(self, jpeg: bytes, headers: Mapping[str, str]):
        now = self.get_clock().now()
        stamp = now.to_msg()
        msg = CompressedImage()
        msg.header.stamp = stamp
        msg.header.frame_id = self.params.frame_id
        msg.format = 'jpeg'
        msg.data = jpeg
        self._image_pub.publish(msg)
        self._info_msg.header.stamp = stamp
        self._info_pub.publish(self._info_msg)
        mono = time.monotonic()
        latency = None
        sent = headers.get('x-timestamp')
        if sent is not None:
            try:
                latency = time.time() - float(sent)
            except ValueError:
                latency = None
        index = headers.get('x-frame-index')
        with self._lock:
            w = self._window
            w.frames += 1
            self._frames += 1
            if latency is not None:
                w.latencies_s.append(latency)
            dropped = 0
            if index is not None and index.isdigit():
                i = int(index)
                if self._last_index is not None:
                    if i <= self._last_index:
                        self._duplicates += 1
                    else:
                        dropped = i - self._last_index - 1
                self._last_index = i
            elif self._last_frame_monotonic is not None:
                interval = mono - self._last_frame_monotonic
                dropped = max(0, round(interval * self.params.expected_fps) - 1)
            w.dropped += dropped
            self._dropped += dropped
            self._last_frame_monotonic = mono

    # --- diagnostics ---
    def _publish_diagnostics(self):
        now = time.monotonic()
        dt = max(1e-6, now - self._tick)
        self._tick = now
        p = self.params
        with self._lock:
            w, self._window = self._window, _Window()
            connected, state = self._connected, self._state
            last = self._last_frame_monotonic
            totals = {'frames': self._frames, 'dropped_frames': self._dropped,
                      'duplicate_frames': self._duplicates, 'connects': self._connects,
                      'connection_losses': self._losses}
        fps = w.frames / dt
        lat = sorted(w.latencies_s)
        url = self._url.redacted()
        values = {'url': url, 'state': state, 'fps': fps, 'expected_fps': p.expected_fps,
                  'dropped_in_period': w.dropped, **totals}
        if lat:
            values['latency_p50_ms'] = 1e3 * lat[len(lat) // 2]
            values['latency_p99_ms'] = 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]
            values['latency_max_ms'] = 1e3 * lat[-1]
        age = None if last is None else now - last
        if not connected:
            level, message = ERROR, f'disconnected: {state}'
        elif age is None or age > p.stale_timeout_s:
            level, message = ERROR, 'no frames'
        elif fps < 0.9 * p.expected_fps or w.dropped:
            level, message = WARN, f'{fps:.1f} fps, {w.dropped} dropped'
        else:
            level, message = OK, f'{fps:.1f} fps'
        self._diag.publish([make_status(f'{NAME}: head camera', hardware_id=url, level=level,
                                        message=message, values=values)])

    def destroy_node(self):
        self._stop.set()
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(timeout=3.0)
        super().destroy_node()


SUMMARY = ('Publishes the head camera as sensor_msgs/CompressedImage (MJPEG passed through) '
           'and CameraInfo, reconnecting with back-off.')


def main(args=None):
    if wants_help(args):
        print_help(NAME, SUMMARY, PARAMS)
        return 0
    return run_node(CameraNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

"""camera_node: the head IP camera as sensor_msgs/CompressedImage + CameraInfo.

MJPEG over HTTP is passed through byte for byte (no decoding, no re-encoding) on
``<image_topic>/compressed`` (image_transport naming); RTSP/H.264 is decoded with PyAV (FFmpeg)
and re-encoded as JPEG at ``jpeg_quality``, stamped when the decoder returns the picture; without
PyAV an ``rtsp://`` URL is a clear start-up error. A reader thread owns the connection and
reconnects with back-off; the executor runs only diagnostics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import logging
import socket
import threading
import time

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
from fumsnake_description.param_schema import print_help_if_asked
from fumsnake_description.ros_schema import NodeParameters
from fumsnake_sensors.camera import (
    BackendUnavailableError,
    Backoff,
    CameraError,
    CameraInfoData,
    RtspFrame,
    RtspStream,
    StreamUrl,
    camera_info_topic,
    load_camera_info,
    open_mjpeg,
    pyav_version,
    require_pyav,
)
from fumsnake_sensors.parameters import CAMERA_NODE

NAME = 'camera_node'
_LOG = logging.getLogger(NAME)

@dataclass(frozen=True)
class CameraParams:
    url: str
    image_topic: str
    frame_id: str
    camera_info: str
    expected_fps: float
    connect_timeout_s: float
    stale_timeout_s: float
    rtsp_transport: str
    reconnect_min_s: float
    reconnect_max_s: float
    jpeg_quality: int
    diagnostics_rate_hz: float

    @classmethod
    def from_values(cls, values: Mapping[str, object]) -> CameraParams:
        """From the values :data:`CAMERA_NODE` validated."""
        return cls(**{spec.name: values[spec.name] for spec in CAMERA_NODE})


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
        self.decode_latencies_s: list[float] = []
        self.processing_s: list[float] = []
        self.decode_errors = 0


def _percentiles_ms(prefix: str, samples: list[float]) -> dict[str, float]:
    if not samples:
        return {}
    ordered = sorted(samples)
    return {f'{prefix}_p50_ms': 1e3 * ordered[len(ordered) // 2],
            f'{prefix}_p99_ms': 1e3 * ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
            f'{prefix}_max_ms': 1e3 * ordered[-1]}


class CameraNode(Node):
    def __init__(self):
        super().__init__(NAME)
        self._schema_params = NodeParameters(self, CAMERA_NODE)
        self.params = p = CameraParams.from_values(self._schema_params.declare())
        self._url = StreamUrl.parse(p.url)
        self._av = None
        if self._url.scheme == 'rtsp':
            try:
                self._av = require_pyav()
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
        self._decode_errors = 0
        self._resolution = ''
        self._last_index: int | None = None
        self._last_frame_monotonic: float | None = None
        self._tick = time.monotonic()
        self._diag = DiagnosticsPublisher(self)
        self._schema_params.guard(apply=self._on_set)
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self._thread = threading.Thread(target=self._reader_main, name='camera', daemon=True)
        self._thread.start()
        self.create_timer(1.0 / p.diagnostics_rate_hz, self._publish_diagnostics)
        self.get_logger().info(f'{self._url.redacted()} → {self.image_topic}, {self.info_topic}')

    def _on_set(self, changes: dict, values: dict) -> None:
        self.params = CameraParams.from_values(values)

    # --- reader thread ---
    def _reader_main(self):
        try:
            backoff = Backoff(self.params.reconnect_min_s, self.params.reconnect_max_s)
            while not self._stop.is_set():
                try:
                    if self._av is not None:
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
        p = self.params
        clock = self.get_clock()
        stream = RtspStream(p.url, transport=p.rtsp_transport, open_timeout_s=p.connect_timeout_s,
                            read_timeout_s=p.stale_timeout_s, jpeg_quality=p.jpeg_quality,
                            expected_fps=p.expected_fps, clock=clock.now, av=self._av)
        errors_before = 0
        try:
            self._mark_connected(backoff)
            for frame in stream.frames():
                self._publish_rtsp(frame, stream.decode_errors - errors_before)
                errors_before = stream.decode_errors
                if self._stop.is_set():
                    return
        finally:
            with self._lock:
                self._decode_errors += stream.decode_errors - errors_before
            stream.close()

    def _publish_rtsp(self, frame: RtspFrame, new_decode_errors: int):
        published = self._publish(frame.jpeg, {}, stamp=frame.stamp, dropped=frame.dropped)
        with self._lock:
            w = self._window
            w.decode_latencies_s.append(frame.decode_latency_s)
            w.processing_s.append(published - frame.decoded_monotonic)
            self._decode_errors += new_decode_errors
            w.decode_errors += new_decode_errors
            self._resolution = f'{frame.width}x{frame.height}'

    def _mark_connected(self, backoff: Backoff):
        backoff.succeed()
        with self._lock:
            self._connects += 1
            self._connected = True
            self._state = 'streaming'
            self._last_index = None   # frames missed while away are not "dropped by us"
        if self._connects > 1:
            self.get_logger().info('camera stream reconnected')

    def _publish(self, jpeg: bytes, headers: Mapping[str, str], *, stamp=None,
                 dropped: int | None = None) -> float:
        """Publish one JPEG (+ CameraInfo, same stamp); returns time.monotonic() after it.

        ``stamp`` (an rclpy Time) defaults to now; ``dropped`` (frames lost before this one,
        known to the caller) replaces the estimate from part headers or arrival times."""
        stamp = (stamp if stamp is not None else self.get_clock().now()).to_msg()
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
            if dropped is None:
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
        return mono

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
            if self._av is not None:
                totals.update(decode_errors=self._decode_errors, resolution=self._resolution)
        fps = w.frames / dt
        lat = sorted(w.latencies_s)
        url = self._url.redacted()
        values = {'url': url, 'state': state, 'fps': fps, 'expected_fps': p.expected_fps,
                  'dropped_in_period': w.dropped, **totals}
        if lat:
            values['latency_p50_ms'] = 1e3 * lat[len(lat) // 2]
            values['latency_p99_ms'] = 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]
            values['latency_max_ms'] = 1e3 * lat[-1]
        if self._av is not None:
            values.update(decoder=pyav_version(self._av), rtsp_transport=p.rtsp_transport,
                          decode_errors_in_period=w.decode_errors)
            values.update(_percentiles_ms('decode_latency', w.decode_latencies_s))
            values.update(_percentiles_ms('processing', w.processing_s))
        age = None if last is None else now - last
        if not connected:
            level, message = ERROR, f'disconnected: {state}'
        elif age is None or age > p.stale_timeout_s:
            level, message = ERROR, 'no frames'
        elif fps < 0.9 * p.expected_fps or w.dropped or w.decode_errors:
            level, message = WARN, f'{fps:.1f} fps, {w.dropped} dropped'
            if w.decode_errors:
                message += f', {w.decode_errors} decode errors'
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


def main(args=None):
    if print_help_if_asked(CAMERA_NODE, args):
        return 0
    return run_node(CameraNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

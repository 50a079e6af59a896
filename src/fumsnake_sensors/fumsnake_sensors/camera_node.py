"""camera_node: the head IP camera as sensor_msgs/CompressedImage + CameraInfo.

MJPEG over HTTP is passed through byte for byte (no decoding, no re-encoding) on
``<image_topic>/compressed`` (image_transport naming); RTSP/H.264 is decoded with PyAV (FFmpeg)
and re-encoded as JPEG at ``jpeg_quality``, stamped when the decoder returns the picture; without
PyAV an ``rtsp://`` URL is a clear start-up error. A reader thread owns the connection and
reconnects with back-off (``reader_node``, ``reconnecting_reader``); the executor runs only
diagnostics. What the node counts per frame is ``frame_accounting``, the level ``health``: this
module is the ROS adapter around them.
"""

from __future__ import annotations

from collections.abc import Mapping
import socket
import threading
import time

from rclpy.exceptions import NameValidationException
from sensor_msgs.msg import CameraInfo, CompressedImage

from fumsnake_description import topics
from fumsnake_nodekit.ros_node import STREAM_QOS, destroyed_if_init_fails, make_status
from fumsnake_sensors.camera_info import CameraInfoData, load_camera_info
from fumsnake_sensors.camera_url import StreamUrl
from fumsnake_sensors.errors import BackendUnavailableError, CameraError
from fumsnake_sensors.frame_accounting import FrameAccounting, percentiles_ms
from fumsnake_sensors.health import Grade, grade_camera
from fumsnake_sensors.mjpeg import open_mjpeg
from fumsnake_sensors.parameters import CAMERA_NODE
from fumsnake_sensors.reader_node import ReaderNode, node_main
from fumsnake_sensors.reconnecting_reader import ReaderStatus, ReconnectingReader
from fumsnake_sensors.rtsp import RtspFrame, RtspStream, pyav_version, require_pyav

NAME = 'camera_node'


#: The node's parameters as one typed value (fields: the schema's).
CameraNodeSettings = CAMERA_NODE.settings_type('CameraNodeSettings')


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


class CameraNode(ReaderNode):
    READER_JOIN_S = 3.0

    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NAME, CameraNodeSettings, **node_kwargs)
        p = self.params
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
        self.info_topic = topics.camera_info(p.image_topic)
        try:
            self._image_pub = self.create_publisher(CompressedImage, self.image_topic,
                                                    STREAM_QOS)
            self._info_pub = self.create_publisher(CameraInfo, self.info_topic, STREAM_QOS)
        except NameValidationException as exc:
            raise ValueError(f'image_topic {p.image_topic!r}: {exc}') from exc
        self._lock = threading.Lock()   # the accounting
        self._frames = FrameAccounting()
        self._sock: socket.socket | None = None
        self.start_reader(self._run_rtsp if self._av is not None else self._run_mjpeg,
                          errors=(CameraError,), label='camera stream',
                          hardware=self._url.redacted(), thread_name='camera')
        self.get_logger().info(f'{self._url.redacted()} → {self.image_topic}, {self.info_topic}')

    # --- reader thread: one session per connection ---
    def _run_mjpeg(self, reader: ReconnectingReader):
        p = self.params
        sock, parser, rest = open_mjpeg(self._url, timeout_s=p.connect_timeout_s)
        self._sock = sock
        try:
            sock.settimeout(p.stale_timeout_s)
            self._connected(reader)
            data = rest
            while not reader.stop.is_set():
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

    def _run_rtsp(self, reader: ReconnectingReader):
        p = self.params
        stream = RtspStream(p.url, transport=p.rtsp_transport, open_timeout_s=p.connect_timeout_s,
                            read_timeout_s=p.stale_timeout_s, jpeg_quality=p.jpeg_quality,
                            expected_fps=p.expected_fps, clock=self.get_clock().now, av=self._av)
        errors_before = 0
        try:
            self._connected(reader)
            for frame in stream.frames():
                self._publish_rtsp(frame, stream.decode_errors - errors_before)
                errors_before = stream.decode_errors
                if reader.stop.is_set():
                    return
        finally:
            with self._lock:
                self._frames.decode_errors_seen(stream.decode_errors - errors_before,
                                                in_window=False)
            stream.close()

    def _connected(self, reader: ReconnectingReader):
        with self._lock:
            self._frames.reconnected()   # frames missed while away are not "dropped by us"
        reader.connected('streaming')

    def _publish_rtsp(self, frame: RtspFrame, new_decode_errors: int):
        published = self._publish(frame.jpeg, {}, stamp=frame.stamp, dropped=frame.dropped)
        with self._lock:
            self._frames.decoded(decode_latency_s=frame.decode_latency_s,
                                 processing_s=published - frame.decoded_monotonic,
                                 width=frame.width, height=frame.height)
            self._frames.decode_errors_seen(new_decode_errors)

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
        wall = time.time()
        with self._lock:
            self._frames.published(now_s=mono, wall_s=wall, headers=headers,
                                   expected_fps=self.params.expected_fps, dropped=dropped)
        return mono

    # --- diagnostics ---
    def statuses(self, now: float, dt: float, link: ReaderStatus) -> list:
        p = self.params
        with self._lock:
            w = self._frames.take_window()
            last = self._frames.last_frame_s
            totals = {**self._frames.totals(), 'connects': link.connects,
                      'connection_losses': link.losses}
            if self._av is not None:
                totals.update(decode_errors=self._frames.decode_errors,
                              resolution=self._frames.resolution)
        fps = w.frames / dt
        url = self._url.redacted()
        values = {'url': url, 'state': link.state, 'fps': fps, 'expected_fps': p.expected_fps,
                  'dropped_in_period': w.dropped, **totals,
                  **percentiles_ms('latency', w.latencies_s)}
        if self._av is not None:
            values.update(decoder=pyav_version(self._av), rtsp_transport=p.rtsp_transport,
                          decode_errors_in_period=w.decode_errors)
            values.update(percentiles_ms('decode_latency', w.decode_latencies_s))
            values.update(percentiles_ms('processing', w.processing_s))
        if last is not None:
            self.startup.up(last)
        values.update(self.startup.values(now))
        grade = grade_camera(
            connected=link.connected, state=link.state,
            silent_s=None if last is None else now - last, stale_timeout_s=p.stale_timeout_s,
            fps=fps, expected_fps=p.expected_fps, dropped=w.dropped,
            decode_errors=w.decode_errors)
        if self.startup.connecting:   # no frame yet since the start: WARN until the timeout
            grade = Grade(*self.startup.grade(
                now, f'the camera at {url}', link.state))
        return [make_status(f'{NAME}: head camera', hardware_id=url,
                            level=grade.level, message=grade.message, values=values)]

    def wake_reader(self):
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


def main(args=None):
    return node_main(CameraNode, CAMERA_NODE, args)


if __name__ == '__main__':
    raise SystemExit(main())

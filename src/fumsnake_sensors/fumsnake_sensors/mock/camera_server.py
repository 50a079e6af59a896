"""Mock IP camera: an MJPEG-over-HTTP server on 127.0.0.1 whose frames carry their index.

No rclpy. Frames follow one clock for the whole server: frame ``n`` is due at ``t0 + n / fps``,
so a client that reconnects sees the frames it missed as a jump in the index. Each JPEG carries a
COM segment ``fumsnake-frame index=<n> stamp_ns=<unix ns when sent>`` and the part headers
``X-Frame-Index`` and ``X-Timestamp`` (seconds, as mjpg-streamer sends it), so tests can check
order, drops, duplicates and latency from the published bytes alone. ``drop_every_n`` withholds
every n-th frame (fault injection: the receiver must count them as dropped).
"""

from __future__ import annotations

from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
import io
import logging
import threading
import time

import numpy as np

from fumsnake_sensors.camera import add_jpeg_comment

LOOPBACK = '127.0.0.1'
BOUNDARY = 'fumsnakeframe'
STREAM_PATH = '/stream'
_LOG = logging.getLogger('fumsnake_sensors.mock.camera')


def frame_tag(index: int, stamp_ns: int) -> str:
    return f'fumsnake-frame index={index} stamp_ns={stamp_ns}'


def parse_frame_tag(text: str | None) -> tuple[int, int] | None:
    """(index, stamp_ns) from a :func:`frame_tag` comment, or None."""
    if not text or not text.startswith('fumsnake-frame '):
        return None
    fields = dict(kv.split('=', 1) for kv in text.split()[1:] if '=' in kv)
    try:
        return int(fields['index']), int(fields['stamp_ns'])
    except (KeyError, ValueError):
        return None


def make_frames(width: int, height: int, count: int, quality: int, seed: int = 7) -> list[bytes]:
    """``count`` JPEG images (a textured gradient with a bar sweeping across), via Pillow."""
    from PIL import Image  # the mock camera's only use of Pillow

    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width]
    base = np.stack([x * 255 // max(1, width - 1), y * 255 // max(1, height - 1),
                     np.full_like(x, 96)], axis=-1).astype(np.int16)
    base += rng.integers(-24, 25, size=base.shape, dtype=np.int16)
    frames = []
    for k in range(count):
        img = base.copy()
        x0 = (k * width) // count
        img[:, x0:x0 + max(4, width // 32)] = 255
        buf = io.BytesIO()
        Image.fromarray(np.clip(img, 0, 255).astype(np.uint8), 'RGB').save(
            buf, format='JPEG', quality=quality)
        frames.append(buf.getvalue())
    return frames


class MockCameraServer:
    """Serves ``multipart/x-mixed-replace`` MJPEG on ``http://127.0.0.1:<port>/stream``."""

    def __init__(self, *, port: int, fps: float, width: int, height: int, quality: int = 80,
                 drop_every_n: int = 0):
        if fps <= 0:
            raise ValueError(f'fps must be > 0, got {fps}')
        if drop_every_n < 0:
            raise ValueError(f'drop_every_n must be >= 0, got {drop_every_n}')
        self.fps = fps
        self.drop_every_n = drop_every_n
        self.frames_dropped = 0
        self.frames = make_frames(width, height, max(1, int(round(fps))), quality)
        self.t0 = time.monotonic()
        self.frames_sent = 0
        self.frames_skipped = 0
        self.clients = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = 'HTTP/1.1'

            def log_message(self, fmt, *args):   # quiet: the node logs what matters
                _LOG.debug(fmt, *args)

            def do_GET(self):
                if self.path.split('?')[0] != STREAM_PATH:
                    self.send_error(404, f'the stream is at {STREAM_PATH}')
                    return
                self.send_response(200)
                self.send_header('Content-Type',
                                 f'multipart/x-mixed-replace; boundary={BOUNDARY}')
                self.send_header('Cache-Control', 'no-cache')
                self.end_headers()
                server._stream(self.wfile)

        self._httpd = ThreadingHTTPServer((LOOPBACK, port), Handler)
        self._httpd.daemon_threads = True
        self.port = self._httpd.server_address[1]
        self._thread = threading.Thread(target=self._httpd.serve_forever, name='mock-camera',
                                        daemon=True)
        self._thread.start()

    def frame_index(self, now: float | None = None) -> int:
        return int(((time.monotonic() if now is None else now) - self.t0) * self.fps)

    def _stream(self, wfile):
        with self._lock:
            self.clients += 1
        try:
            index = self.frame_index() + 1
            while not self._stop.is_set():
                due = self.t0 + index / self.fps
                delay = due - time.monotonic()
                if delay < -2.0 / self.fps:   # the client is too slow: skip, as a camera does
                    skipped = self.frame_index() - index
                    with self._lock:
                        self.frames_skipped += skipped
                    index += skipped
                    continue
                if delay > 0:
                    if self._stop.wait(delay):
                        break
                if self.drop_every_n and index % self.drop_every_n == 0:
                    with self._lock:
                        self.frames_dropped += 1   # fault injection: this frame never leaves
                    index += 1
                    continue
                stamp_ns = time.time_ns()
                jpeg = add_jpeg_comment(self.frames[index % len(self.frames)],
                                        frame_tag(index, stamp_ns))
                head = (f'--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n'
                        f'Content-Length: {len(jpeg)}\r\nX-Frame-Index: {index}\r\n'
                        f'X-Timestamp: {stamp_ns / 1e9:.6f}\r\n\r\n').encode('ascii')
                wfile.write(head + jpeg + b'\r\n')
                wfile.flush()
                with self._lock:
                    self.frames_sent += 1
                index += 1
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass   # the client went away
        finally:
            with self._lock:
                self.clients -= 1

    def close(self):
        self._stop.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=2.0)

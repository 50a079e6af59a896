"""Mock IP camera: an MJPEG-over-HTTP server on 127.0.0.1 whose frames carry their index.

No rclpy. Frames follow one clock for the whole server: frame ``n`` is due at ``t0 + n / fps``,
so a client that reconnects sees the frames it missed as a jump in the index. Each JPEG carries a
COM segment ``fumsnake-frame index=<n> stamp_ns=<unix ns when sent>`` and the part headers
``X-Frame-Index`` and ``X-Timestamp`` (seconds, as mjpg-streamer sends it), so tests can check
order, drops, duplicates and latency from the published bytes alone.

Fault switches, each settable while the server runs: ``drop_every_n`` withholds every n-th
frame (the receiver must count them as dropped); ``stall`` keeps every connection open (and
accepts new ones, headers and all) but sends no frame, as a hung encoder does, until it is
cleared (the frames due meanwhile are never sent: the index jumps); :meth:`set_present` False
switches the camera off (listening socket closed, every stream cut: connections are refused),
True boots it again on the same port with its frame index starting over from 0, as a restarted
camera's does.
"""

from __future__ import annotations

from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
import io
import logging
import socket
import threading
import time

import numpy as np

LOOPBACK = '127.0.0.1'
BOUNDARY = 'fumsnakeframe'
STREAM_PATH = '/stream'
_LOG = logging.getLogger('fumsnake_sensors.mock.camera')
#: JPEG markers: start of image, comment
SOI = b'\xff\xd8'
COM = b'\xff\xfe'


# --- JPEG comment tags (the mock camera marks frames; tests and bench_sensors read them) -------

def add_jpeg_comment(jpeg: bytes, text: str) -> bytes:
    """Insert a COM segment right after SOI (a valid JPEG stays valid, pixels unchanged)."""
    if not jpeg.startswith(SOI):
        raise ValueError('not a JPEG (no SOI marker)')
    payload = text.encode('ascii')
    if len(payload) > 65533:
        raise ValueError('comment too long')
    return SOI + COM + (len(payload) + 2).to_bytes(2, 'big') + payload + jpeg[2:]


def jpeg_comment(jpeg: bytes) -> str | None:
    """The first COM segment directly after SOI, or None."""
    if len(jpeg) < 6 or not jpeg.startswith(SOI + COM):
        return None
    length = int.from_bytes(jpeg[4:6], 'big')
    return jpeg[6:4 + length].decode('ascii', errors='replace')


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
        self.fps = fps
        self.drop_every_n = 0
        self.set_drop_every_n(drop_every_n)
        self.stall = False
        self.frames_dropped = 0
        self.frames_stalled = 0
        self.frames = make_frames(width, height, max(1, int(round(fps))), quality)
        self.t0 = time.monotonic()
        self.frames_sent = 0
        self.frames_skipped = 0
        self.clients = 0
        self.restarts = 0
        self._lock = threading.Lock()
        self._connections: set[socket.socket] = set()
        self._stop = threading.Event()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self._port = port
        self._start()
        self.port = self._port

    def set_drop_every_n(self, n: int) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f'drop_every_n must be an integer >= 0, got {n!r}')
        self.drop_every_n = n

    @property
    def present(self) -> bool:
        return self._httpd is not None

    def set_present(self, present: bool) -> None:
        """False: the camera goes off (streams cut, connections refused). True: it boots
        again on the same port, frame index from 0. Raises OSError when the port is taken."""
        if present and self._httpd is None:
            self._stop = threading.Event()
            self.t0 = time.monotonic()
            self._start()
            self.restarts += 1
        elif not present and self._httpd is not None:
            self._shutdown()

    def _start(self) -> None:
        server = self
        stop = self._stop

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
                server._stream(self.wfile, self.connection, stop)

        httpd = ThreadingHTTPServer((LOOPBACK, self._port), Handler)
        httpd.daemon_threads = True
        self._port = httpd.server_address[1]   # port 0: the one it got, kept for restarts
        self._httpd = httpd
        self._thread = threading.Thread(target=httpd.serve_forever, kwargs={'poll_interval': 0.05},
                                        name='mock-camera', daemon=True)
        self._thread.start()

    def _shutdown(self) -> None:
        httpd, thread = self._httpd, self._thread
        self._httpd = self._thread = None
        self._stop.set()
        with self._lock:
            connections = list(self._connections)
        for conn in connections:   # cut the streams now, not at their next frame
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=2.0)

    def frame_index(self, now: float | None = None) -> int:
        return int(((time.monotonic() if now is None else now) - self.t0) * self.fps)

    def _stream(self, wfile, connection, stop: threading.Event):
        with self._lock:
            self.clients += 1
            self._connections.add(connection)
        try:
            index = self.frame_index() + 1
            while not stop.is_set():
                if self.stall:   # a hung encoder: the connection stays, no frame comes
                    if stop.wait(min(0.02, 1.0 / self.fps)):
                        break
                    now_index = self.frame_index() + 1
                    if now_index > index:
                        with self._lock:
                            self.frames_stalled += now_index - index
                        index = now_index
                    continue
                due = self.t0 + index / self.fps
                delay = due - time.monotonic()
                if delay < -2.0 / self.fps:   # the client is too slow: skip, as a camera does
                    skipped = self.frame_index() - index
                    with self._lock:
                        self.frames_skipped += skipped
                    index += skipped
                    continue
                if delay > 0:
                    if stop.wait(delay):
                        break
                    if self.stall:
                        continue
                drop = self.drop_every_n
                if drop and index % drop == 0:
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
                self._connections.discard(connection)

    def close(self):
        if self._httpd is not None:
            self._shutdown()

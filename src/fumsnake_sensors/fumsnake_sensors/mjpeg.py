"""Head camera: MJPEG-over-HTTP stream parsing, RTSP/H.264 decoding, camera_info loading
(the reconnect back-off: ``reconnect_backoff``).

Pure-ish: no rclpy. The parser is push-style (feed it bytes, get JPEG parts), so it works on a
socket, a file or test data alike. :func:`open_mjpeg` does the HTTP request on a socket.
:class:`RtspStream` is an RTSP session through PyAV (FFmpeg), imported only when an ``rtsp://``
URL is used.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
import importlib
import io
from pathlib import Path
import re
import socket
import time
from typing import Any, NamedTuple
from urllib.parse import unquote, urlsplit

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.robot_config import read_yaml, resolve_config_path
from fumsnake_sensors.errors import (
    BackendUnavailableError,
    CameraError,
    CameraStreamError,
    SensorsConfigError,
)

DEFAULT_CAMERA_INFO = 'head_camera.yaml'
MAX_PART_BYTES = 8 * 1024 * 1024
MAX_HEADER_BYTES = 16 * 1024
SOI = b'\xff\xd8'
COM = b'\xff\xfe'


class JpegPart(NamedTuple):
    """One part of a multipart MJPEG stream: the JPEG bytes untouched and the part headers."""

    data: bytes
    headers: dict[str, str]


# --- multipart parser -----------------------------------------------------------------------

class MjpegParser:
    """Splits a ``multipart/x-mixed-replace`` body into parts.

    Uses ``Content-Length`` when a part has one, otherwise scans for the next boundary. Lenient
    the way IP cameras need: a boundary declared with or without a leading ``--`` is accepted,
    and anything before the first boundary is skipped. Raises :class:`CameraStreamError` when a
    part exceeds ``max_part_bytes`` or its headers are malformed; the caller reconnects.
    """

    def __init__(self, boundary: str, *, max_part_bytes: int = MAX_PART_BYTES):
        token = boundary.strip().strip('"')
        while token.startswith('--'):
            token = token[2:]
        if not token:
            raise CameraStreamError('empty multipart boundary')
        self._delim = b'--' + token.encode('latin-1')
        self._buf = bytearray()
        self._max = max_part_bytes
        self._state = 'boundary'
        self._headers: dict[str, str] = {}
        self._length: int | None = None
        self.parts = 0
        self.bytes_skipped = 0

    def feed(self, data: bytes) -> list[JpegPart]:
        self._buf += data
        out = []
        while True:
            if self._state == 'boundary':
                idx = self._buf.find(self._delim)
                if idx < 0:
                    drop = max(0, len(self._buf) - len(self._delim))
                    self.bytes_skipped += drop
                    del self._buf[:drop]
                    return out
                eol = self._buf.find(b'\n', idx)
                if eol < 0:
                    return out
                self.bytes_skipped += idx
                del self._buf[:eol + 1]
                self._state = 'headers'
            elif self._state == 'headers':
                end = self._header_end()
                if end is None:
                    if len(self._buf) > MAX_HEADER_BYTES:
                        raise CameraStreamError('part headers longer than 16 KiB')
                    return out
                head, cut = end
                self._headers = _parse_headers(bytes(self._buf[:head]))
                del self._buf[:cut]
                length = self._headers.get('content-length')
                if length is not None:
                    try:
                        self._length = int(length)
                    except ValueError as exc:
                        raise CameraStreamError(f'bad Content-Length {length!r}') from exc
                    if not 0 <= self._length <= self._max:
                        raise CameraStreamError(f'part of {self._length} bytes exceeds the limit')
                else:
                    self._length = None
                self._state = 'body'
            else:
                if self._length is not None:
                    if len(self._buf) < self._length:
                        return out
                    body = bytes(self._buf[:self._length])
                    del self._buf[:self._length]
                else:
                    idx = self._buf.find(self._delim)
                    if idx < 0:
                        if len(self._buf) > self._max:
                            raise CameraStreamError('part without Content-Length exceeds limit')
                        return out
                    body = bytes(self._buf[:idx]).rstrip(b'\r\n')
                    del self._buf[:idx]
                self.parts += 1
                out.append(JpegPart(body, self._headers))
                self._state = 'boundary'

    def _header_end(self):
        idx = self._buf.find(b'\r\n\r\n')
        idx_lf = self._buf.find(b'\n\n')
        if idx >= 0 and (idx_lf < 0 or idx <= idx_lf):
            return idx, idx + 4
        if idx_lf >= 0:
            return idx_lf, idx_lf + 2
        # a part with no headers at all starts directly with the blank line
        if self._buf.startswith(b'\r\n'):
            return 0, 2
        return None


def _parse_headers(block: bytes) -> dict[str, str]:
    headers = {}
    for line in block.decode('latin-1').splitlines():
        if not line.strip():
            continue
        if ':' not in line:
            raise CameraStreamError(f'malformed header line {line[:80]!r}')
        key, value = line.split(':', 1)
        headers[key.strip().lower()] = value.strip()
    return headers


def boundary_from_content_type(content_type: str) -> str:
    """The ``boundary`` of a ``multipart/x-mixed-replace`` Content-Type."""
    if not content_type.lower().startswith('multipart/'):
        raise CameraStreamError(f'not a multipart stream: Content-Type {content_type!r}')
    match = re.search(r'boundary\s*=\s*("([^"]+)"|[^;\s]+)', content_type, re.IGNORECASE)
    if not match:
        raise CameraStreamError(f'no boundary in Content-Type {content_type!r}')
    return match.group(2) or match.group(1)


# --- HTTP -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class StreamUrl:
    """A camera URL; ``user:password@`` (HTTP Basic auth) is kept out of :meth:`redacted`."""

    scheme: str
    host: str
    port: int
    path: str
    username: str = ''
    password: str = ''

    def redacted(self) -> str:
        """The URL for logs and diagnostics: the password replaced by ``***``."""
        auth = f'{self.username}:***@' if self.username else ''
        return f'{self.scheme}://{auth}{self.host}:{self.port}{self.path}'

    def authorization(self) -> str:
        """An ``Authorization: Basic`` header line, or '' without credentials."""
        if not self.username:
            return ''
        token = base64.b64encode(f'{self.username}:{self.password}'.encode()).decode('ascii')
        return f'Authorization: Basic {token}\r\n'

    @classmethod
    def parse(cls, url: str) -> StreamUrl:
        parts = urlsplit(url)
        scheme = parts.scheme.lower()
        if scheme not in ('http', 'rtsp'):
            raise ValueError(f'camera url must be http:// or rtsp://, got {url!r}')
        if not parts.hostname:
            raise ValueError(f'camera url has no host: {url!r}')
        try:
            port = parts.port or (80 if scheme == 'http' else 554)
        except ValueError as exc:
            raise ValueError(f'camera url has a bad port: {url!r}') from exc
        path = parts.path or '/'
        if parts.query:
            path += '?' + parts.query
        return cls(scheme, parts.hostname, port, path, unquote(parts.username or ''),
                   unquote(parts.password or ''))


def open_mjpeg(url: StreamUrl, *, timeout_s: float) -> tuple[socket.socket, MjpegParser, bytes]:
    """Connect, send the GET, check the response; returns (socket, parser, first body bytes)."""
    try:
        sock = socket.create_connection((url.host, url.port), timeout=timeout_s)
    except OSError as exc:
        raise CameraError(f'cannot connect to {url.host}:{url.port}: {exc}') from exc
    try:
        # HTTP/1.0: the answer is the raw multipart body, never chunked
        sock.sendall(f'GET {url.path} HTTP/1.0\r\nHost: {url.host}:{url.port}\r\n'
                     f'{url.authorization()}'
                     'Accept: multipart/x-mixed-replace, image/jpeg\r\n\r\n'.encode('latin-1'))
        data = b''
        while b'\r\n\r\n' not in data:
            chunk = sock.recv(4096)
            if not chunk:
                raise CameraError('connection closed before the HTTP response header')
            data += chunk
            if len(data) > MAX_HEADER_BYTES:
                raise CameraStreamError('HTTP response header longer than 16 KiB')
        head, rest = data.split(b'\r\n\r\n', 1)
        lines = head.decode('latin-1').split('\r\n')
        status = lines[0].split()
        if len(status) < 2 or not status[0].startswith('HTTP/') or status[1] != '200':
            raise CameraError(f'camera answered {lines[0]!r}')
        headers = _parse_headers('\n'.join(lines[1:]).encode('latin-1'))
        if 'chunked' in headers.get('transfer-encoding', '').lower():
            raise CameraStreamError('chunked transfer encoding is not supported')
        parser = MjpegParser(boundary_from_content_type(headers.get('content-type', '')))
        return sock, parser, rest
    except (OSError, CameraError) as exc:
        sock.close()
        if isinstance(exc, CameraError):
            raise
        raise CameraError(f'HTTP request to {url.host}:{url.port} failed: {exc}') from exc


# --- RTSP/H.264 (PyAV: FFmpeg's RTSP client and H.264 decoder) -----------------------------

RTSP_TRANSPORTS = ('tcp', 'udp')
#: The oldest PyAV the RTSP path supports: Ubuntu 24.04's python3-av 11.0.0, the robot's
#: (docs/sensors.md, "PyAV versions"; scripts/test_pyav_oldest runs the camera's tests on it).
MIN_PYAV = (11, 0)
_PYAV_HINT = (f'RTSP/H.264 needs PyAV {MIN_PYAV[0]}.{MIN_PYAV[1]} or later (pip: av, pinned in '
              'requirements.txt; robot: apt install python3-av, see docs/sensors.md); MJPEG over '
              'http:// needs nothing extra')


def pyav_release(version: str) -> tuple[int, ...]:
    """The numeric release of a PyAV ``__version__`` (``'11.0.0'`` -> ``(11, 0, 0)``; a
    pre-release suffix is dropped)."""
    match = re.match(r'\d+(?:\.\d+)*', version.strip())
    if match is None:
        raise ValueError(f'not a version: {version!r}')
    return tuple(int(part) for part in match.group(0).split('.'))


def require_pyav(importer=None):
    """Return the ``av`` module if it is importable, at least :data:`MIN_PYAV` and has an
    H.264 decoder.

    Raises:
        BackendUnavailableError: with the reason and what to install.
    """
    try:
        av = importer() if importer is not None else importlib.import_module('av')
    except ImportError as exc:
        raise BackendUnavailableError(f'{_PYAV_HINT}: cannot import av ({exc})') from exc
    try:
        too_old = pyav_release(av.__version__) < MIN_PYAV
    except ValueError:
        too_old = False  # an unusual version string: let the decoder check decide
    if too_old:
        raise BackendUnavailableError(f'{_PYAV_HINT}: PyAV {av.__version__} is too old')
    if 'h264' not in av.codecs_available:
        raise BackendUnavailableError(
            f'{_PYAV_HINT}: PyAV {av.__version__} has no H.264 decoder')
    return av


def frames_missing(previous_pts_s: float | None, pts_s: float | None, fps: float) -> int:
    """Frames lost between two decoded frames, from their presentation times (RTP clock).

    A camera streams at a constant rate, so a gap of ``k`` frame periods means ``k - 1``
    frames that never reached the decoder (lost packets, a decoder that skipped a broken
    frame, a server that fell behind). Unknown timestamps, a timestamp going backwards (a new
    stream) or less than a period apart count nothing.
    """
    if previous_pts_s is None or pts_s is None or pts_s <= previous_pts_s:
        return 0
    return max(0, round((pts_s - previous_pts_s) * fps) - 1)


class RtspFrame(NamedTuple):
    """One decoded RTSP frame, JPEG-encoded."""

    jpeg: bytes
    stamp: Any                  # the caller's clock() when the decoder returned the picture
    pts_s: float | None         # presentation time on the stream's clock (RTP timestamps)
    width: int
    height: int
    dropped: int                # frames missing before this one (:func:`frames_missing`)
    decode_latency_s: float     # packet out of the demuxer -> picture out of the decoder
    encode_s: float             # picture -> JPEG bytes
    corrupt: bool               # the decoder concealed errors in this picture
    decoded_monotonic: float    # the monotonic clock when the decoder returned the picture


def _ffmpeg_reason(exc: BaseException) -> str:
    """An FFmpeg error without the file name (PyAV appends the URL, password included)."""
    reason = getattr(exc, 'strerror', None) or type(exc).__name__
    return f'{reason} ({type(exc).__name__})'


class RtspStream:
    """An RTSP session (PyAV/FFmpeg), H.264 decoded and re-encoded as JPEG at ``jpeg_quality``.

    ``url`` may carry ``user:password@`` (FFmpeg answers Basic and Digest challenges); error
    messages and :attr:`name` never show the password. RTP goes over ``transport``:
    ``'tcp'`` (interleaved in the RTSP connection: no loss, no reordering wait) or ``'udp'``.
    Opening waits at most ``open_timeout_s``; a read that gets nothing for ``read_timeout_s``
    raises. The decoder runs in one thread (frame threading would hold every picture back by
    one frame per extra thread). Every method raises :class:`CameraError` (with the FFmpeg
    reason) for a stream that cannot be opened, stalls or ends; a packet the decoder rejects
    is skipped and counted in :attr:`decode_errors`.
    """

    def __init__(self, url: str, *, transport: str = 'tcp', open_timeout_s: float = 2.0,
                 read_timeout_s: float = 1.0, jpeg_quality: int = 90, expected_fps: float = 30.0,
                 clock=None, av=None, monotonic=time.monotonic):
        if transport not in RTSP_TRANSPORTS:
            raise ValueError(f'transport must be one of {RTSP_TRANSPORTS}, got {transport!r}')
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f'jpeg_quality must be in [1, 100], got {jpeg_quality}')
        self._av = av if av is not None else require_pyav()
        self._pil_image = importlib.import_module('PIL.Image')
        parsed = StreamUrl.parse(url)
        if parsed.scheme != 'rtsp':
            raise ValueError(f'not an rtsp:// url: {parsed.redacted()}')
        self.name = parsed.redacted()
        self.transport = transport
        self.read_timeout_s = read_timeout_s
        self.jpeg_quality = jpeg_quality
        self.expected_fps = expected_fps
        self._clock = clock if clock is not None else time.time_ns
        self._monotonic = monotonic
        self.decode_errors = 0
        self._previous_pts_s: float | None = None
        options = {
            'rtsp_transport': transport,
            'fflags': 'nobuffer',          # hand each packet on as it is complete
            'probesize': '32768',          # stream info from the SDP and the first frames
            'analyzeduration': '200000',   # 0.2 s at most (not the default 5 s) before frames
            'buffer_size': '1048576',      # UDP receive buffer (bursts of an I-frame's packets)
        }
        try:
            self._container = self._av.open(url, options=options,
                                            timeout=(open_timeout_s, read_timeout_s))
        except self._av.error.ExitError:
            raise CameraError(
                f'RTSP {self.name}: no answer within {open_timeout_s:g} s') from None
        except (self._av.error.FFmpegError, OSError) as exc:
            # from None: PyAV's own message carries the URL with the password
            raise CameraError(f'RTSP {self.name}: {_ffmpeg_reason(exc)}') from None
        try:
            videos = self._container.streams.video
            if not videos:
                raise CameraError(f'RTSP {self.name}: the stream has no video')
            self._stream = videos[0]
            codec = self._stream.codec_context.name
            if codec != 'h264':
                raise CameraError(f'RTSP {self.name}: video is {codec}, not H.264')
            self._stream.codec_context.thread_type = 'SLICE'
            self._stream.codec_context.thread_count = 1
        except BaseException:
            self._container.close()
            raise

    def frames(self):
        """Yields :class:`RtspFrame` as the decoder returns pictures; raises CameraError at the
        end of the stream, on a stall and on a network error (the caller reconnects)."""
        av = self._av
        demux = self._container.demux(self._stream)
        while True:
            try:
                packet = next(demux)
            except StopIteration:
                raise CameraError(f'RTSP {self.name}: the stream ended') from None
            except av.error.ExitError:
                raise CameraError(
                    f'RTSP {self.name}: no data for {self.read_timeout_s:g} s') from None
            except av.error.EOFError:
                raise CameraError(f'RTSP {self.name}: the stream ended') from None
            except (av.error.FFmpegError, OSError) as exc:
                raise CameraError(f'RTSP {self.name}: {_ffmpeg_reason(exc)}') from None
            if packet.size == 0:           # the demuxer's flush packet: end of stream
                raise CameraError(f'RTSP {self.name}: the stream ended')
            arrived = self._monotonic()
            try:
                pictures = packet.decode()
            except av.error.FFmpegError:
                self.decode_errors += 1    # a broken packet: skipped, counted
                continue
            for picture in pictures:
                yield self._finish(picture, arrived)

    def _finish(self, picture, arrived: float) -> RtspFrame:
        stamp = self._clock()
        decoded = self._monotonic()
        pts_s = (float(picture.pts * picture.time_base)
                 if picture.pts is not None and picture.time_base is not None else None)
        dropped = frames_missing(self._previous_pts_s, pts_s, self.expected_fps)
        if pts_s is not None:
            self._previous_pts_s = pts_s
        corrupt = bool(getattr(picture, 'is_corrupt', False))
        if corrupt:
            self.decode_errors += 1
        out = io.BytesIO()
        # via a numpy array: the same bytes as VideoFrame.to_image() in about 40 % of its time
        rgb = self._pil_image.fromarray(picture.to_ndarray(format='rgb24'))
        rgb.save(out, format='JPEG', quality=self.jpeg_quality)
        return RtspFrame(out.getvalue(), stamp, pts_s, picture.width, picture.height, dropped,
                         decoded - arrived, self._monotonic() - decoded, corrupt, decoded)

    def close(self) -> None:
        self._container.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def pyav_version(av) -> str:
    """``PyAV <v> (FFmpeg <v>)`` for diagnostics."""
    ffmpeg = getattr(av, 'ffmpeg_version_info', None)
    if ffmpeg is None:
        libavcodec = av.library_versions.get('libavcodec')
        ffmpeg = 'libavcodec ' + '.'.join(map(str, libavcodec)) if libavcodec else '?'
    return f'PyAV {av.__version__} (FFmpeg {ffmpeg})'


# --- JPEG comment tags (the mock camera marks frames; the node reads them when present) -------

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


# --- camera_info ------------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraInfoData:
    """The fields of the standard camera_info YAML (camera_calibration_parsers format)."""

    image_width: int
    image_height: int
    camera_name: str
    camera_matrix: tuple[float, ...]          # K, 9
    distortion_model: str
    distortion_coefficients: tuple[float, ...]
    rectification_matrix: tuple[float, ...]   # R, 9
    projection_matrix: tuple[float, ...]      # P, 12


def parse_camera_info(data: Any, *, source: str = '<memory>') -> CameraInfoData:
    """Validate a parsed camera_info YAML (the keys camera_calibration writes, no others).

    Raises:
        SensorsConfigError: naming the key and the reason (an unknown key is one).
    """
    top = ConfigReader(data, '', source, error=SensorsConfigError)

    def matrix(name: str, rows: int, cols: int | None) -> tuple[float, ...]:
        m = top.child(name)
        got = (m.int('rows'), m.int('cols', low=1))
        if got[0] != rows or cols is not None and got[1] != cols:
            m.fail(f'must be {rows}x{cols}, got {got[0]}x{got[1]}')
        values = m.vector('data', rows * got[1])
        m.done()
        return values

    info = CameraInfoData(
        image_width=top.int('image_width', low=1), image_height=top.int('image_height', low=1),
        camera_name=top.str('camera_name', default=''),
        camera_matrix=matrix('camera_matrix', 3, 3),
        distortion_model=top.str('distortion_model'),
        distortion_coefficients=matrix('distortion_coefficients', 1, None),
        rectification_matrix=matrix('rectification_matrix', 3, 3),
        projection_matrix=matrix('projection_matrix', 3, 4))
    top.done()
    return info


def load_camera_info(path: str | Path | None) -> CameraInfoData:
    """Load a camera_info YAML (path or bare name looked up in the config folders)."""
    resolved = resolve_config_path(path or DEFAULT_CAMERA_INFO)
    data = read_yaml(resolved, SensorsConfigError)
    return parse_camera_info(data, source=str(resolved))

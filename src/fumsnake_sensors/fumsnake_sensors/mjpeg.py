"""The head camera's MJPEG over HTTP: the ``multipart/x-mixed-replace`` parser and the GET that
opens a stream (pure: no rclpy). The parser is push-style (feed it bytes, get JPEG parts), so it
works on a socket, a file or test data alike; :func:`open_mjpeg` does the HTTP request on a
socket. The URL (with its credentials) is :mod:`fumsnake_sensors.camera_url`, RTSP/H.264
:mod:`fumsnake_sensors.rtsp`, camera_info :mod:`fumsnake_sensors.camera_info`.
"""

from __future__ import annotations

import re
import socket
from typing import NamedTuple

from fumsnake_sensors.camera_url import StreamUrl
from fumsnake_sensors.errors import CameraError, CameraStreamError

MAX_PART_BYTES = 8 * 1024 * 1024
MAX_HEADER_BYTES = 16 * 1024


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

"""A camera's stream URL, ``http://`` or ``rtsp://``: its parts, and its ``user:password@``
(HTTP Basic auth) kept out of what is logged (pure). Read by the camera node's parameters and
both transports (:mod:`fumsnake_sensors.mjpeg`, :mod:`fumsnake_sensors.rtsp`)."""

from __future__ import annotations

import base64
from dataclasses import dataclass
from urllib.parse import unquote, urlsplit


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

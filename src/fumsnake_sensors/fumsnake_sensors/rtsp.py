"""The head camera over RTSP/H.264: an RTSP session through PyAV (FFmpeg's RTSP client and H.264
decoder), each picture re-encoded as JPEG, and the frames lost between two pictures from their
presentation times. PyAV is imported only when an ``rtsp://`` URL is used (:func:`require_pyav`;
docs/sensors.md "PyAV versions"). Pure: no rclpy.
"""

from __future__ import annotations

import importlib
import io
import re
import time
from typing import Any, NamedTuple

from fumsnake_sensors.camera_url import StreamUrl
from fumsnake_sensors.errors import BackendUnavailableError, CameraError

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

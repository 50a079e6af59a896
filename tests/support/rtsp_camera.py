"""Starts and reads the test RTSP camera (``rtsp_server.py`` under the distribution's Python).

Used by the RTSP tests and scripts/bench_sensors.py. The server needs Debian's
gir1.2-gst-rtsp-server-1.0, gstreamer1.0-plugins-{base,good,ugly} and python3-gi, which
``scripts/test`` installs when missing; :func:`server_available` says what is missing.
"""

from __future__ import annotations

from pathlib import Path
import socket
import subprocess
import threading

SERVER = Path(__file__).resolve().parent / 'rtsp_server.py'
SYSTEM_PYTHON = '/usr/bin/python3'
PACKAGES = ('python3-gi', 'gir1.2-gst-rtsp-server-1.0', 'gstreamer1.0-plugins-base',
            'gstreamer1.0-plugins-good', 'gstreamer1.0-plugins-ugly')
_CHECK = ("import gi; gi.require_version('Gst', '1.0'); gi.require_version('GstRtspServer', "
          "'1.0'); from gi.repository import Gst, GstRtspServer; Gst.init(None); "
          "missing = [e for e in ('appsrc', 'x264enc', 'rtph264pay') "
          "if Gst.ElementFactory.find(e) is None]; print(' '.join(missing))")


def server_available() -> str:
    """'' when the server can run here, else the reason (naming the packages to install)."""
    hint = f'apt-get install {" ".join(PACKAGES)} (scripts/test does it as root)'
    if not Path(SYSTEM_PYTHON).is_file():
        return f'no {SYSTEM_PYTHON}; {hint}'
    try:
        out = subprocess.run([SYSTEM_PYTHON, '-c', _CHECK], capture_output=True, text=True,
                             timeout=30)
    except subprocess.TimeoutExpired:
        return 'the GStreamer check timed out'
    if out.returncode != 0:
        return f'GStreamer RTSP server not importable ({out.stderr.strip()[-200:]}); {hint}'
    if out.stdout.strip():
        return f'GStreamer elements missing: {out.stdout.strip()}; {hint}'
    return ''


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class RtspServer:
    """One run of the test RTSP server on 127.0.0.1:``port``; ``stop()`` ends it."""

    def __init__(self, tmp: Path, *, port: int | None = None, fps: int = 30,
                 user: str = '', password: str = '', auth: str = 'digest',
                 bitrate_kbps: int = 3000, timeout_s: float = 20.0):
        self.port = port or free_port()
        self.fps = fps
        self.timeline_path = tmp / f'rtsp_timeline_{self.port}.txt'
        self.log_path = tmp / f'rtsp_server_{self.port}.log'
        argv = [SYSTEM_PYTHON, str(SERVER), '--port', str(self.port), '--fps', str(fps),
                '--bitrate-kbps', str(bitrate_kbps), '--timeline', str(self.timeline_path)]
        if user:
            argv += ['--user', user, '--password', password, '--auth', auth]
        self._log = open(self.log_path, 'a')  # closed in stop()
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                     start_new_session=True)
        self.ready_ns: int | None = None
        self.clients_ns: list[int] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._reader.start()
        if not self._ready.wait(timeout_s):
            self.stop()
            raise RuntimeError(f'RTSP server not ready in {timeout_s} s: {self.output()}')

    def _read_stdout(self):
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            word, *rest = line.split()
            if word == 'READY':
                self.ready_ns = int(rest[1])
                self._ready.set()
            elif word == 'CLIENT':
                self.clients_ns.append(int(rest[0]))

    def url(self, user: str = '', password: str = '') -> str:
        auth = f'{user}:{password}@' if user else ''
        return f'rtsp://{auth}127.0.0.1:{self.port}/head'

    def timeline(self) -> dict[int, tuple[int, int]]:
        """frame index mod 2**16 -> (pushed ns, sent ns): the latest frame with that code."""
        out = {}
        if self.timeline_path.exists():
            for line in self.timeline_path.read_text().splitlines():
                parts = line.split()
                if len(parts) == 3:
                    out[int(parts[0]) % 65536] = (int(parts[1]), int(parts[2]))
        return out

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text()[-3000:]

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=2)
        self._log.close()
        return self.proc.returncode


def psnr_db(a, b) -> float:
    """PSNR of two equally shaped 8-bit arrays (numpy), in dB; inf when identical."""
    import numpy as np

    mse = float(np.mean((np.asarray(a, dtype=float) - np.asarray(b, dtype=float)) ** 2))
    return float('inf') if mse == 0.0 else 10.0 * np.log10(255.0 ** 2 / mse)


def jpeg_luma(jpeg: bytes):
    """The JPEG's own luma plane (full range, as stored: no colour conversion), numpy uint8."""
    import io

    import numpy as np
    from PIL import Image

    image = Image.open(io.BytesIO(jpeg))
    image.draft('YCbCr', image.size)       # decode to YCbCr, skipping the RGB conversion
    if image.mode != 'YCbCr':
        image = image.convert('YCbCr')
    return np.asarray(image)[:, :, 0]


def source_luma_full_range(source, index: int):
    """The served frame's luma in full range (a JFIF JPEG's), float: (Y - 16) * 255 / 219."""
    import numpy as np

    y = np.frombuffer(source.luma(index), np.uint8).reshape(source.height, source.width)
    return (y.astype(float) - 16.0) * 255.0 / 219.0

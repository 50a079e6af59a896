"""The source frames of the test RTSP camera: a deterministic I420 picture per frame index.

Standard library only: the RTSP server (``rtsp_server.py``) runs it under the distribution's
``/usr/bin/python3`` (with GStreamer), the tests and the benchmark under the project's venv, and
both must produce the same bytes for the same index.

Frame ``n`` (640x480 by default, BT.601 limited range like a camera's H.264):
- luma: a horizontal sine wave (period 400 px) scaled by a vertical profile, a finer 2-D ripple
  (25 px by 23 px) and +-6 of fixed noise, the whole moving 6 px per frame; chroma: a second
  wave (period 200 chroma px) moving the other way; all inside the RGB gamut (no clipping in
  a YUV -> RGB conversion). Texture like a camera's, so the encoder
  has to spend bits, and a neighbouring frame (shifted 6 px) scores far below the PSNR bar.
- the index ``n mod 2**16`` as 16 blocks of 32x32 px on one row (LSB first), white for 1 and
  black for 0 on grey chroma: readable after H.264 and JPEG (:func:`read_index`).
"""

from __future__ import annotations

import math

WIDTH = 640
HEIGHT = 480
CODE_BITS = 16
CODE_BLOCK = 32
CODE_X0 = 64
CODE_Y0 = 16
Y_BLACK = 16
Y_WHITE = 235
_LUMA_PERIOD = 400
_CHROMA_PERIOD = 200
_LUMA_STEP = 6
_CHROMA_STEP = 3
# inside the RGB gamut: luma 50..200 with chroma within +-18 of grey converts to RGB without
# clipping (BT.601), so a decoder's RGB output keeps the luma the source had
_Y_LOW = 50
_Y_HIGH = 200
_CHROMA_AMP = 18.0


def _clip(v: float, low: int = 16, high: int = 240) -> int:
    return max(low, min(high, round(v)))


class _Lcg:
    """A fixed pseudo-random sequence (the same on every Python: no ``random`` module)."""

    def __init__(self, seed: int):
        self.state = seed & 0xFFFFFFFF

    def uniform(self, low: float, high: float) -> float:
        self.state = (1664525 * self.state + 1013904223) & 0xFFFFFFFF
        return low + (high - low) * self.state / 2**32


class FrameSource:
    """Builds frame ``n`` as I420 bytes (Y plane, then U, then V) in about a millisecond.

    A "world" wider than the frame by one period is drawn once (about 0.5 s); frame ``n`` is
    its window at an offset moving with ``n``, so a frame costs only slicing.
    """

    def __init__(self, width: int = WIDTH, height: int = HEIGHT):
        if width % 16 or height % 16 or width < CODE_X0 + CODE_BITS * CODE_BLOCK + 16:
            raise ValueError(f'unsupported frame size {width}x{height}')
        self.width, self.height = width, height
        cw, ch = width // 2, height // 2
        rng = _Lcg(20240614)
        # luma: a wave of period _LUMA_PERIOD under a vertical profile, a finer 2-D ripple and
        # a little fixed noise (periodic in x like the wave, so any window is seamless)
        noise = [[rng.uniform(-6.0, 6.0) for _ in range(_LUMA_PERIOD)] for _ in range(height)]
        span = width + _LUMA_PERIOD
        self._y_rows = []
        for y in range(height):
            gain = 0.45 + 0.35 * (0.5 + 0.5 * math.cos(math.pi * y / height))
            base = _Y_LOW + 0.15 * (_Y_HIGH - _Y_LOW) * y / height
            ripple_y = math.sin(2 * math.pi * y / 23.0)
            row = bytearray(span)
            for x in range(span):
                xp = x % _LUMA_PERIOD
                wave = 0.5 + 0.5 * math.sin(2 * math.pi * xp / _LUMA_PERIOD)
                ripple = 14.0 * math.sin(2 * math.pi * 16 * xp / _LUMA_PERIOD) * ripple_y
                row[x] = _clip(base + 0.85 * (_Y_HIGH - _Y_LOW) * gain * wave + ripple
                               + noise[y][xp], _Y_LOW, _Y_HIGH)
            self._y_rows.append(bytes(row))
        cspan = cw + _CHROMA_PERIOD
        self._u_rows, self._v_rows = [], []
        for y in range(ch):
            amp_u = 0.5 * _CHROMA_AMP + 0.5 * _CHROMA_AMP * y / ch
            amp_v = _CHROMA_AMP - 0.5 * _CHROMA_AMP * y / ch
            u_row, v_row = bytearray(cspan), bytearray(cspan)
            for x in range(cspan):
                s = math.sin(2 * math.pi * (x % _CHROMA_PERIOD) / _CHROMA_PERIOD)
                u_row[x] = _clip(128 + amp_u * s)
                v_row[x] = _clip(128 - amp_v * s)
            self._u_rows.append(bytes(u_row))
            self._v_rows.append(bytes(v_row))
        self._white = bytes([Y_WHITE]) * CODE_BLOCK
        self._black = bytes([Y_BLACK]) * CODE_BLOCK
        self._grey = bytes([128]) * (CODE_BLOCK // 2)

    def frame(self, n: int) -> bytes:
        """Frame ``n`` as I420: ``width*height`` luma bytes, then U and V (quarter size each)."""
        w = self.width
        cw = w // 2
        off = (_LUMA_STEP * n) % _LUMA_PERIOD
        y_plane = bytearray(b''.join(r[off:off + w] for r in self._y_rows))
        coff = (-_CHROMA_STEP * n) % _CHROMA_PERIOD
        u_plane = bytearray(b''.join(r[coff:coff + cw] for r in self._u_rows))
        v_plane = bytearray(b''.join(r[coff:coff + cw] for r in self._v_rows))
        code = n % (1 << CODE_BITS)
        for bit in range(CODE_BITS):
            block = self._white if code >> bit & 1 else self._black
            x0 = CODE_X0 + bit * CODE_BLOCK
            for y in range(CODE_Y0, CODE_Y0 + CODE_BLOCK):
                y_plane[y * w + x0:y * w + x0 + CODE_BLOCK] = block
            cx0 = x0 // 2
            for y in range(CODE_Y0 // 2, (CODE_Y0 + CODE_BLOCK) // 2):
                u_plane[y * cw + cx0:y * cw + cx0 + CODE_BLOCK // 2] = self._grey
                v_plane[y * cw + cx0:y * cw + cx0 + CODE_BLOCK // 2] = self._grey
        return bytes(y_plane + u_plane + v_plane)

    def luma(self, n: int) -> bytes:
        """The Y plane of frame ``n`` (limited range, 16..235)."""
        return self.frame(n)[:self.width * self.height]


def read_index(luma_rows, *, full_range: bool = True) -> int:
    """The 16-bit index coded in a decoded picture's luma (``luma_rows[y][x]``, any sequence).

    Each block's inner 16x16 pixels are averaged; a block is 1 when brighter than mid-grey
    (128 in full range as JPEG carries it, 125.5 in limited range).
    """
    threshold = 128.0 if full_range else (Y_BLACK + Y_WHITE) / 2
    code = 0
    q = CODE_BLOCK // 4
    for bit in range(CODE_BITS):
        x0 = CODE_X0 + bit * CODE_BLOCK + q
        total = 0
        for y in range(CODE_Y0 + q, CODE_Y0 + CODE_BLOCK - q):
            total += sum(map(int, luma_rows[y][x0:x0 + 2 * q]))
        if total / (4 * q * q) > threshold:
            code |= 1 << bit
    return code

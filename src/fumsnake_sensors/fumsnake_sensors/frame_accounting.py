"""camera_node's frame accounting: frames, drops, duplicates, latencies, decode errors.

Pure: no rclpy, no I/O; times are seconds passed in by the caller (``now_s`` monotonic,
``wall_s`` the wall clock the mock camera's ``X-Timestamp`` part header is on). The node calls
:meth:`FrameAccounting.published` for every frame it published, :meth:`~FrameAccounting.decoded`
for RTSP frames, and :meth:`~FrameAccounting.take_window` once per diagnostics tick; it holds its
lock around every call (the reader thread writes, the executor reads).

Dropped frames: the caller's own count when it has one (RTSP: from presentation times,
``rtsp.frames_missing``), else the gap in the ``X-Frame-Index`` part header (an index not above
the previous one is a duplicate), else the gap in arrival times at ``expected_fps``. Frames missed
while the stream was down are not dropped by the node: :meth:`~FrameAccounting.reconnected`
forgets the last index.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass
class FrameWindow:
    """Frame statistics between two diagnostics ticks."""

    frames: int = 0
    dropped: int = 0
    decode_errors: int = 0
    latencies_s: list[float] = field(default_factory=list)
    decode_latencies_s: list[float] = field(default_factory=list)
    processing_s: list[float] = field(default_factory=list)


def percentiles_ms(prefix: str, samples: list[float]) -> dict[str, float]:
    """``<prefix>_p50_ms``, ``_p99_ms`` and ``_max_ms`` of ``samples`` (s); empty when none.

    The p-quantile is the sorted sample at index ``int(p * n)`` (the median: ``n // 2``)."""
    if not samples:
        return {}
    ordered = sorted(samples)
    n = len(ordered)
    return {f'{prefix}_p50_ms': 1e3 * ordered[n // 2],
            f'{prefix}_p99_ms': 1e3 * ordered[min(n - 1, int(0.99 * n))],
            f'{prefix}_max_ms': 1e3 * ordered[-1]}


def header_latency_s(headers: Mapping[str, str], wall_s: float) -> float | None:
    """``wall_s`` minus the part's ``X-Timestamp`` (wall-clock s when the camera sent it);
    None when the header is absent or not a number."""
    sent = headers.get('x-timestamp')
    if sent is None:
        return None
    try:
        return wall_s - float(sent)
    except ValueError:
        return None


class FrameAccounting:
    """The totals since start and the :class:`FrameWindow` of the current period."""

    def __init__(self):
        self.frames = 0
        self.dropped = 0
        self.duplicates = 0
        self.decode_errors = 0
        self.resolution = ''
        self.last_frame_s: float | None = None
        self._last_index: int | None = None
        self.window = FrameWindow()

    def reconnected(self) -> None:
        """A new connection: the next frame index starts a new count."""
        self._last_index = None

    def published(self, *, now_s: float, wall_s: float, headers: Mapping[str, str],
                  expected_fps: float, dropped: int | None = None) -> None:
        """One frame published at ``now_s``; ``dropped``: frames lost before it when the
        caller knows (else estimated from ``headers`` or the arrival time)."""
        w = self.window
        w.frames += 1
        self.frames += 1
        latency = header_latency_s(headers, wall_s)
        if latency is not None:
            w.latencies_s.append(latency)
        if dropped is None:
            dropped = self._estimate_dropped(headers.get('x-frame-index'), now_s, expected_fps)
        w.dropped += dropped
        self.dropped += dropped
        self.last_frame_s = now_s

    def _estimate_dropped(self, index: str | None, now_s: float, expected_fps: float) -> int:
        if index is not None and index.isdigit():
            i, last = int(index), self._last_index
            self._last_index = i
            if last is None:
                return 0
            if i <= last:
                self.duplicates += 1
                return 0
            return i - last - 1
        if self.last_frame_s is None:
            return 0
        return max(0, round((now_s - self.last_frame_s) * expected_fps) - 1)

    def decoded(self, *, decode_latency_s: float, processing_s: float, width: int,
                height: int) -> None:
        """The RTSP frame just published: decoder latency, decode-to-published time, size."""
        self.window.decode_latencies_s.append(decode_latency_s)
        self.window.processing_s.append(processing_s)
        self.resolution = f'{width}x{height}'

    def decode_errors_seen(self, count: int, *, in_window: bool = True) -> None:
        """``count`` more packets the decoder rejected (``in_window=False``: counted in the
        totals only, e.g. those of a stream being closed)."""
        self.decode_errors += count
        if in_window:
            self.window.decode_errors += count

    def take_window(self) -> FrameWindow:
        """The period's statistics; a new period starts."""
        w, self.window = self.window, FrameWindow()
        return w

    def totals(self) -> dict[str, int]:
        """The counters since start, with their ``/diagnostics`` keys."""
        return {'frames': self.frames, 'dropped_frames': self.dropped,
                'duplicate_frames': self.duplicates}

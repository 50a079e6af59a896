"""What link_sensors_node counts per link board between two diagnostics ticks.

Pure: no rclpy, no I/O; times are monotonic seconds passed in by the caller. The reader thread
calls :meth:`BoardTally.frame` for every frame of the board, the diagnostics timer
:meth:`BoardTally.tick` once per period (plain counters: one writer each, read under the GIL).
"""

from __future__ import annotations

from typing import NamedTuple

from fumsnake_sensors.status_latch import StatusLatch


class BoardPeriod(NamedTuple):
    """One board over one diagnostics period."""

    rate_hz: float              # frames per second
    silent_s: float | None      # since the last frame; None: never heard
    new_crc_errors: int
    new_lost_frames: int


class BoardTally:
    """Frames, last frame, latched status bits and the counters at the last tick of one board."""

    def __init__(self):
        self.frames = 0
        self.last_frame_s: float | None = None
        self.last_status = 0
        self.latch = StatusLatch()
        self._frames_at_tick = 0
        self._errors_at_tick = (0, 0)

    def frame(self, status: int, *, now_s: float, stamp_s: float) -> None:
        """A frame with ``status`` arrived at monotonic ``now_s``, stamped ``stamp_s``."""
        self.frames += 1
        self.last_frame_s = now_s
        self.last_status = status
        self.latch.record(status, now_s=now_s, stamp_s=stamp_s)

    def tick(self, *, now_s: float, dt_s: float, crc_errors: int,
             lost_frames: int) -> BoardPeriod:
        """The period of ``dt_s`` ending at ``now_s``; ``crc_errors`` and ``lost_frames`` are the
        decoder's totals for this board (the period's share is the rise since the last tick)."""
        frames = self.frames
        rate_hz = (frames - self._frames_at_tick) / dt_s
        self._frames_at_tick = frames
        prev_crc, prev_lost = self._errors_at_tick
        self._errors_at_tick = (crc_errors, lost_frames)
        silent_s = None if self.last_frame_s is None else now_s - self.last_frame_s
        return BoardPeriod(rate_hz, silent_s, crc_errors - prev_crc, lost_frames - prev_lost)

    def events_text(self, now_s: float, hold_s: float) -> str:
        """The status bits that raised the level within ``hold_s`` (most recent first), e.g.
        ``brown_out 0.4 s ago (3 in total)``; empty when none."""
        bits = self.latch.snapshot()
        return ', '.join(f'{name} {age:.1f} s ago ({bits[name].count} in total)'
                         for name, age in self.latch.recent(now_s, hold_s))

    def status_values(self) -> dict[str, object]:
        """``<bit>_count`` and ``<bit>_last_s`` (the last such frame's stamp, or ``never``) of
        every status bit, in :data:`~fumsnake_sensors.status_latch.EVENT_NAMES` order."""
        values: dict[str, object] = {}
        for name, rec in self.latch.snapshot().items():
            values[f'{name}_count'] = rec.count
            values[f'{name}_last_s'] = ('never' if rec.last_stamp_s is None
                                        else f'{rec.last_stamp_s:.3f}')
        return values

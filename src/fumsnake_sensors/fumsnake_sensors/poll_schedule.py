"""When link_sensors_node sends its next broadcast poll: a fixed grid, never too close.

Pure: no rclpy, no I/O; times are monotonic seconds passed in by the caller.

Polls sit on a grid of ``period_s`` (the rate the node is set to). A poll may be sent late (the
host was busy); the grid point after it can then come sooner than the boards' reply slots need
(``linkboard.min_poll_interval_s``: 4.08 ms for eight boards), and a poll sent there would land
on the late poll's replies and make every board sample again mid-reply. So the poll after a late
one is held back to ``last + min_interval_s``; the grid is kept, and since ``min_interval_s`` is
shorter than the period the lateness shrinks by ``period_s - min_interval_s`` per poll until the
polls are back on their grid points. No poll is skipped and the grid is not shifted, so the
average rate stays ``1 / period_s``. A poll more than a whole period late (a stall: those cycles
are gone anyway) restarts the grid at itself.

:class:`PollStamps` remembers when each poll went out: the boards sample when the broadcast
poll arrives and echo its 16-bit sequence number, so a reply is stamped with its poll's time.
"""

from __future__ import annotations

from typing import Any

from fumsnake_nodekit.checks import require_positive

#: Polls whose stamps are remembered (replies to older polls get their receive time).
STAMP_RING = 64


class PollSchedule:
    """The poll grid with its minimum spacing."""

    def __init__(self, period_s: float, min_interval_s: float, start_s: float):
        """``period_s``: 1 / rate; ``min_interval_s``: the reply slots' need; ``start_s``: the
        first poll's grid point.

        Raises:
            ValueError: the period is shorter than the boards' reply slots need (names both).
        """
        require_positive('min_interval_s', min_interval_s)
        if period_s < min_interval_s:
            raise ValueError(
                f'a poll every {1e3 * period_s:.3g} ms ({1.0 / period_s:.4g} Hz) is closer than '
                f'the reply slots of the configured boards allow ({1e3 * min_interval_s:.3g} ms'
                f', at most {1.0 / min_interval_s:.4g} Hz)')
        self.period_s = period_s
        self.min_interval_s = min_interval_s
        self._grid_s = start_s          # grid point of the next poll
        self._last_s: float | None = None
        self.held_back = 0              # polls delayed past their grid point by the spacing
        self.restarts = 0               # grid restarts after a poll more than a period late
        self.shortest_gap_s: float | None = None

    def due(self) -> float:
        """The earliest time the next poll may be sent."""
        if self._last_s is None:
            return self._grid_s
        return max(self._grid_s, self._last_s + self.min_interval_s)

    def sent(self, t_s: float) -> None:
        """The next poll went out at ``t_s`` (at or after :meth:`due`)."""
        if self._last_s is not None:
            gap = t_s - self._last_s
            if self.shortest_gap_s is None or gap < self.shortest_gap_s:
                self.shortest_gap_s = gap
        grid = self._grid_s
        if t_s - grid >= self.period_s:
            self._grid_s = t_s + self.period_s    # a stall: restart the grid here
            self.restarts += 1
        else:
            self._grid_s = grid + self.period_s
        self._last_s = t_s
        if self._last_s + self.min_interval_s > self._grid_s:
            self.held_back += 1


class PollStamps:
    """The stamps of the last ``size`` polls by sequence number (16 bits, wrapping)."""

    def __init__(self, size: int = STAMP_RING):
        if 0x10000 % size:
            raise ValueError(f'size must divide 65536, got {size}')
        self._ring: list[tuple[int | None, Any]] = [(None, None)] * size
        self._seq = 0
        self.unmatched = 0   # replies whose poll is not remembered

    def next(self, stamp: Any) -> int:
        """The sequence number of the next poll, sent at ``stamp``."""
        seq = self._seq = (self._seq + 1) & 0xFFFF
        self._ring[seq % len(self._ring)] = (seq, stamp)
        return seq

    def stamp_of(self, seq: int) -> Any | None:
        """The stamp of poll ``seq``; None (and counted) when it is not one of the last polls."""
        known_seq, stamp = self._ring[seq % len(self._ring)]
        if known_seq != seq:
            self.unmatched += 1
            return None
        return stamp

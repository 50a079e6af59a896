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
"""

from __future__ import annotations


class PollSchedule:
    """The poll grid with its minimum spacing."""

    def __init__(self, period_s: float, min_interval_s: float, start_s: float):
        """``period_s``: 1 / rate; ``min_interval_s``: the reply slots' need; ``start_s``: the
        first poll's grid point.

        Raises:
            ValueError: the period is shorter than the boards' reply slots need (names both).
        """
        if not min_interval_s > 0.0:
            raise ValueError(f'min_interval_s must be > 0, got {min_interval_s}')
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

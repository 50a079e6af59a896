"""The reconnect delay of the sensor nodes' reader threads (no rclpy, no I/O).

A lost link-board port or camera stream is reopened after ``min_s``; every further failure in a
row doubles the delay up to ``max_s``; a successful open starts again from ``min_s``.
"""

from __future__ import annotations

from fumsnake_nodekit.checks import require_positive


class ReconnectBackoff:
    """Exponential reconnect delay: ``min_s``, doubling up to ``max_s``; reset on success."""

    def __init__(self, min_s: float, max_s: float):
        """Raises ValueError unless ``0 < min_s <= max_s``, both finite."""
        require_positive('min_s', min_s)
        require_positive('max_s', max_s)
        if min_s > max_s:
            raise ValueError(f'need min_s <= max_s, got {min_s}, {max_s}')
        self.min_s = min_s
        self.max_s = max_s
        self._next = min_s
        self.failures = 0   # failures since the last success

    def fail(self) -> float:
        """Record a failure; returns the delay to wait before the next attempt, s."""
        delay = self._next
        self._next = min(self.max_s, self._next * 2.0)
        self.failures += 1
        return delay

    def succeed(self) -> None:
        """The connection is up: the next failure waits ``min_s`` again."""
        self._next = self.min_s
        self.failures = 0

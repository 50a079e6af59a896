"""A node's start: connecting to its hardware is not a failure until the node's own timeout
(pure: no rclpy).

At start the bus, the camera or a link board has not answered yet; a status that said ERROR
there taught an operator to ignore ERROR. While a node is connecting (since it started, and
until its hardware first answered) its status is WARN (or STALE, for values not read yet) with
"connecting" and for how long, and key/values :data:`CONNECTING_KEY` = true and
``connecting_s``; ERROR only once the node's ``startup_timeout_s`` has passed. Once the
hardware has answered, a loss is a fault at once (ERROR: disconnected), as before. The run
summary leaves the connecting reports out of a status's worst level and says how long it took
(fumsnake_runs.figures).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from fumsnake_nodekit.levels import Level

#: The key/value a status carries while its node is still connecting (true/false).
CONNECTING_KEY = 'connecting'
#: The default of every node's ``startup_timeout_s``, s: a node started on a loaded 2-core host
#: behind seven others took up to 14 s before its first cycle; the hardware answers within a
#: second of the port opening.
STARTUP_TIMEOUT_S = 20.0


@dataclass
class Startup:
    """When a node started, and when its hardware first answered (monotonic seconds)."""

    started_s: float
    timeout_s: float = STARTUP_TIMEOUT_S
    up_s: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f'startup_timeout_s must be > 0, got {self.timeout_s}')

    def up(self, now_s: float) -> None:
        """The hardware answered (the first time counts)."""
        if self.up_s is None:
            self.up_s = now_s

    @property
    def connecting(self) -> bool:
        """Not yet answered once."""
        return self.up_s is None

    def elapsed_s(self, now_s: float) -> float:
        return max(0.0, now_s - self.started_s)

    def timed_out(self, now_s: float) -> bool:
        return self.connecting and self.elapsed_s(now_s) >= self.timeout_s

    def grade(self, now_s: float, what: str, why: str = '') -> tuple[Level, str]:
        """(level, message) of a status whose hardware has not answered yet: WARN
        ``connecting to <what> for 2.3 s`` until the timeout, then ERROR ``<what>: not
        connected after 20.1 s (startup_timeout_s 20): <why>``."""
        elapsed = self.elapsed_s(now_s)
        if elapsed < self.timeout_s:
            return Level.WARN, f'connecting to {what} for {elapsed:.1f} s'
        reason = f': {why}' if why else ''
        return (Level.ERROR, f'{what}: not connected after {elapsed:.1f} s '
                             f'(startup_timeout_s {self.timeout_s:g}){reason}')

    def values(self, now_s: float, connecting: bool | None = None) -> dict:
        """The key/values a status carries about the start: whether it is connecting (default:
        the node's hardware has not answered yet) and since when, or how long it took."""
        if connecting is None:
            connecting = self.connecting
        took = self.elapsed_s(now_s) if connecting or self.up_s is None \
            else max(0.0, self.up_s - self.started_s)
        return {CONNECTING_KEY: connecting, 'connecting_s': took}

"""Publishing a derived stream at a lower rate than its source, on the source's own time.

Pure logic (no rclpy), shared by the dynamics node and the driver's bus loop (here, in the
package every node depends on, so the driver needs nothing of the dynamics package). The
dynamics node steps once per command (~100 Hz, stamps jittered by
the gait node's timer) and publishes odometry and markers at lower rates. Gating on "at least
one period since the last one" loses a sample whenever jitter puts the candidate a little early:
a 50 Hz gate on 100 Hz stamps jittered by ±1 ms then passes every third command about half the
time (39 Hz measured). A :class:`RateGate` keeps a schedule instead.
"""

from __future__ import annotations

import math

from fumsnake_nodekit.checks import require_positive

#: A sample up to this fraction of a period before its slot is taken (absorbs jitter).
SLACK_FRACTION = 0.25


class RateGate:
    """Lets through at most one time per slot of a ``rate_hz`` schedule.

    ``due(t_s)`` is True for the first time that reaches the next slot (less
    :data:`SLACK_FRACTION` of a period); the slot then advances by exactly one period. So the
    long-run rate is ``rate_hz`` whenever the source is faster, jitter never costs a sample,
    and two passes are at least ``1 - SLACK_FRACTION`` periods minus one source interval apart
    (a pass may fall up to one source interval after its slot). After a pause longer than a
    period (or a time jump backwards, e.g. a restarted source) the schedule restarts at
    ``t_s``: no burst to catch up.
    """

    def __init__(self, rate_hz: float):
        self.period_s = 1.0 / require_positive('rate_hz', rate_hz)
        self._next_s = -math.inf
        self._last_s = -math.inf

    def due(self, t_s: float) -> bool:
        period = self.period_s
        if t_s < self._last_s or t_s - self._next_s > period:
            self._next_s = t_s               # first sample, after a pause, or time went back
        elif t_s < self._next_s - SLACK_FRACTION * period:
            return False
        self._last_s = t_s
        self._next_s += period
        return True

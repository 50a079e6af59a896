"""Latched status bits of one link board: every bit of every frame counted, none missed.

Pure: no rclpy, no I/O. A board sets a status bit (docs/link_board_protocol.md, DATA offset 6)
in one frame only for an event such as a brown-out or its first frame after power-up; at 100
frames/s that frame is gone long before anyone looks at the 1 Hz ``/diagnostics``. So
link_sensors_node feeds every frame's status to a :class:`StatusLatch`, which keeps per bit how
often it was seen and when last, and says which bits were seen recently enough to hold the
board's diagnostic level up (WARN for ``hold_s`` after the event).

The ``power_up`` bit in the first frame a board sends after the port was (re)opened is counted
and time-stamped like any other, but does not raise the level: that is the robot being switched
on together with the node. A board that restarts while the node is listening does raise it.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading

from fumsnake_sensors.linkboard import STATUS_BITS, STATUS_POWER_UP, STATUS_RESERVED

#: Every name a latch reports, in bit order; ``reserved`` is any of bits 4..7 ("others 0").
EVENT_NAMES = (*STATUS_BITS, 'reserved')
_MASKS = (*STATUS_BITS.values(), STATUS_RESERVED)


@dataclass
class BitRecord:
    """What is known about one status bit of one board."""

    count: int = 0                      # frames that carried it
    last_seen_s: float | None = None    # monotonic time of the last such frame
    last_stamp_s: float | None = None   # that frame's stamp (ROS time of its poll), s
    last_raised_s: float | None = None  # monotonic time of the last one that raises the level


class StatusLatch:
    """Counts, last-seen times and recent events of one board's status bits.

    :meth:`record` runs on the reader thread for every frame, the queries on the executor; a
    lock inside keeps them consistent. A frame whose status is 0 costs one comparison.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._bits = {name: BitRecord() for name in EVENT_NAMES}
        self._session_start = True

    def new_session(self) -> None:
        """The port was (re)opened: the next frame is the board's first one heard since."""
        self._session_start = True

    def record(self, status: int, *, now_s: float, stamp_s: float) -> None:
        """One frame with ``status`` arrived at monotonic ``now_s``, stamped ``stamp_s``."""
        first, self._session_start = self._session_start, False
        if not status:
            return
        with self._lock:
            for name, mask in zip(EVENT_NAMES, _MASKS, strict=True):
                if status & mask:
                    rec = self._bits[name]
                    rec.count += 1
                    rec.last_seen_s = now_s
                    rec.last_stamp_s = stamp_s
                    if not (first and mask == STATUS_POWER_UP):
                        rec.last_raised_s = now_s

    def snapshot(self) -> dict[str, BitRecord]:
        """A copy of every bit's record, by name (:data:`EVENT_NAMES` order)."""
        with self._lock:
            return {name: BitRecord(r.count, r.last_seen_s, r.last_stamp_s, r.last_raised_s)
                    for name, r in self._bits.items()}

    def recent(self, now_s: float, hold_s: float) -> list[tuple[str, float]]:
        """(name, age s) of every bit that raised the level within ``hold_s`` before ``now_s``,
        most recent first."""
        with self._lock:
            out = [(name, now_s - r.last_raised_s) for name, r in self._bits.items()
                   if r.last_raised_s is not None and now_s - r.last_raised_s <= hold_s]
        return sorted(out, key=lambda pair: pair[1])

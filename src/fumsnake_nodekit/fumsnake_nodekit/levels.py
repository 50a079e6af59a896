"""Diagnostic levels, one vocabulary for every package (pure: no rclpy).

:class:`Level` has the values of ``diagnostic_msgs/DiagnosticStatus`` (OK=0, WARN=1, ERROR=2,
STALE=3), as ints, so levels compare and combine with ``max``. The message's ``level`` field is
a byte; the conversion happens only at the ROS edge
(:func:`fumsnake_nodekit.ros_node.make_status`).
"""

from __future__ import annotations

import enum


class Level(enum.IntEnum):
    """A DiagnosticStatus level."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


def as_level(value: int | bytes) -> Level:
    """A :class:`Level` from an int or the message's one byte (``b'\\x01'``).

    Raises:
        ValueError: not a level.
    """
    if isinstance(value, (bytes, bytearray)):
        if len(value) != 1:
            raise ValueError(f'a diagnostic level is one byte, got {value!r}')
        value = value[0]
    return Level(value)


def level_name(value: int) -> str:
    """The name of a level (``'WARN'``), or the number as text when it is none (a bag may hold
    any byte)."""
    try:
        return Level(value).name
    except ValueError:
        return str(value)

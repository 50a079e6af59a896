"""Value checks every package repeats (pure: no rclpy)."""

from __future__ import annotations

import math


def require_positive(name: str, value: float, *, error: type[Exception] = ValueError) -> float:
    """``value`` if it is a finite number > 0.

    Raises:
        error: (default ValueError) ``'<name> must be a finite number > 0, got <value>'``.
    """
    if not (math.isfinite(value) and value > 0):
        raise error(f'{name} must be a finite number > 0, got {value}')
    return value

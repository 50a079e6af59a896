"""Argument checks shared by the pure modules (no rclpy)."""

from __future__ import annotations

import math


def require_positive(name: str, value: float) -> float:
    """``value`` when it is a finite number > 0.

    Raises:
        ValueError: NaN, infinite, zero or negative (names ``name`` and the value).
    """
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be finite and > 0, got {value}')
    return value

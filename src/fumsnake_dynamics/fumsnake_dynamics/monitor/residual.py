"""Measured against predicted effort: residuals and the unexpected-load condition.

``residual = measured - predicted`` (N·m) per joint. A joint is flagged with unexpected load
(an obstacle, a stuck joint) when ``|residual|`` has stayed above ``threshold_nm`` for at least
``hold_s``; the flag clears as soon as the residual falls back below the threshold. A report
window (:meth:`UnexpectedLoadDetector.flagged_in_window`, :meth:`~UnexpectedLoadDetector
.reset_window`) keeps every flag raised since the last report, so a report at 1 Hz misses no
flag that lasted less than a second. Time is an argument (seconds on any monotonic clock).
"""

from __future__ import annotations

from collections import deque
import math

import numpy as np

from fumsnake_nodekit.checks import require_positive


class UnexpectedLoadDetector:
    """Per-joint residual with a persistence (``hold_s``) rule."""

    def __init__(self, joint_names, *, threshold_nm: float, hold_s: float):
        require_positive('threshold_nm', threshold_nm)
        if not (math.isfinite(hold_s) and hold_s >= 0.0):
            raise ValueError(f'hold_s must be a finite number >= 0, got {hold_s}')
        self.joint_names = tuple(joint_names)
        self.threshold_nm = threshold_nm
        self.hold_s = hold_s
        n = len(self.joint_names)
        self.residual_nm = np.zeros(n)
        self._above_since = np.full(n, np.nan)
        self._now_s = -math.inf
        self._window = np.zeros(n, dtype=bool)

    def update(self, t_s: float, measured_nm, predicted_nm) -> np.ndarray:
        """Feed one measurement; returns the residuals (N·m)."""
        measured = np.asarray(measured_nm, dtype=float)
        predicted = np.asarray(predicted_nm, dtype=float)
        if measured.shape != self.residual_nm.shape or predicted.shape != measured.shape:
            raise ValueError(f'expected {len(self.joint_names)} values each')
        residual = measured - predicted
        valid = np.isfinite(residual)
        above = valid & (np.abs(residual) > self.threshold_nm)
        self._above_since = np.where(above, np.where(np.isnan(self._above_since), t_s,
                                                     self._above_since), np.nan)
        self.residual_nm = np.where(valid, residual, np.nan)
        self._now_s = t_s
        self._window |= self.flagged()
        return self.residual_nm.copy()

    def flagged(self) -> np.ndarray:
        """Boolean per joint: unexpected load held for at least ``hold_s``."""
        held = self._now_s - self._above_since
        return np.where(np.isnan(held), False, held >= self.hold_s)

    def flagged_in_window(self) -> np.ndarray:
        """Boolean per joint: flagged at any update since :meth:`reset_window`."""
        return self._window | self.flagged()

    def reset_window(self) -> None:
        """Start a new report window (call after publishing a report)."""
        self._window = self.flagged()

    def flagged_joints(self) -> list[str]:
        return [name for name, flag in zip(self.joint_names, self.flagged(), strict=True) if flag]


class PredictionHistory:
    """The latest predicted torques ``(t_s, tau)``, looked up at a measurement's time."""

    def __init__(self, maxlen: int = 200):
        self._items: deque[tuple[float, np.ndarray]] = deque(maxlen=maxlen)

    def __bool__(self) -> bool:
        return bool(self._items)

    def add(self, t_s: float, tau_nm: np.ndarray) -> None:
        self._items.append((t_s, tau_nm))

    def at(self, t_s: float) -> np.ndarray:
        """The latest prediction at or before ``t_s`` (the oldest kept if all are later)."""
        for t_p, tau in reversed(self._items):
            if t_p <= t_s:
                return tau
        return self._items[0][1]

    @property
    def latest_t_s(self) -> float:
        """The newest prediction's time (-inf with none)."""
        return self._items[-1][0] if self._items else -math.inf


class PendingMeasurements:
    """Measured efforts judged against the prediction for their own time: one that arrives
    before the model has stepped to its time (the executor took the joint states first, the
    commands come later, the predictions are stamped later by the servos' delay) waits until a
    prediction at or after it exists, so the residual never compares a measurement with an
    older stroke's torque. At most ``maxlen`` wait; older ones are dropped and counted."""

    def __init__(self, predictions: PredictionHistory, maxlen: int = 200):
        self.predictions = predictions
        self._waiting: deque[tuple[float, np.ndarray, object]] = deque()
        self.maxlen = maxlen
        self.dropped = 0

    def add(self, t_s: float, measured_nm: np.ndarray, stamp=None) -> None:
        if len(self._waiting) == self.maxlen:
            self._waiting.popleft()
            self.dropped += 1
        self._waiting.append((t_s, measured_nm, stamp))

    def ready(self) -> list[tuple[float, np.ndarray, np.ndarray, object]]:
        """``(t_s, measured, predicted, stamp)`` of every waiting measurement the predictions
        now cover, oldest first (and no longer waiting)."""
        out = []
        latest = self.predictions.latest_t_s
        while self._waiting and self._waiting[0][0] <= latest + 1e-9:
            t_s, measured, stamp = self._waiting.popleft()
            out.append((t_s, measured, self.predictions.at(t_s), stamp))
        return out


def in_joint_order(joint_names, names, values) -> np.ndarray:
    """``values`` (in the order of ``names``, a message's) in the order of ``joint_names``;
    NaN where a joint has no finite value. Names of other joints are ignored."""
    out = np.full(len(joint_names), np.nan)
    index = {n: i for i, n in enumerate(joint_names)}
    for name, value in zip(names, values, strict=True):
        if name in index and math.isfinite(value):
            out[index[name]] = value
    return out

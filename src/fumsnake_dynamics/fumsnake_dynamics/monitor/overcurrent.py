"""Over-current risk per servo from predicted joint torques.

The RX-64 has no current sensor; motor current is proportional to torque, so the risk is judged
on torque against what the servo can give at its supply voltage
(``available = stall_torque * supply_voltage / rated_voltage``):

- torque: the largest ``|tau|`` since the last report (:meth:`OverCurrentMonitor.reset_window`,
  so no crossing between two reports is missed) above ``continuous_torque_fraction *
  available`` is WARN (ROBOTIS: design for at most a fifth of stall torque under continuous
  load), above ``peak_torque_fraction * available`` ERROR;
- heating (I²t): a first-order thermal state ``x`` driven by ``(tau / tau_continuous)^2`` with time
  constant ``T``: ``dx/dt = ((tau / tau_c)^2 - x) / T``. ``x = 1`` is the steady heat of running
  exactly at the continuous rating; WARN at ``x >= thermal_warn``, ERROR at
  ``x >= thermal_error``. Integrated exactly for piecewise-constant torque:
  ``x <- x e^(-dt/T) + (tau/tau_c)^2 (1 - e^(-dt/T))``;
- look-ahead: the peak torque per joint over the next gait period (from the model, computed when
  the gait changes) judged against the same two thresholds, so the warning comes before the
  motion does.

A joint's level is the worst of the three, a :class:`fumsnake_nodekit.levels.Level` (the
values of diagnostic_msgs/DiagnosticStatus, as ints).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

from fumsnake_nodekit.checks import require_positive
from fumsnake_nodekit.levels import Level


@dataclass(frozen=True)
class RiskThresholds:
    """Torque thresholds (N·m) and the thermal model of one servo model."""

    available_torque_nm: float
    continuous_torque_nm: float
    peak_torque_nm: float
    thermal_time_constant_s: float
    thermal_warn: float = 1.0
    thermal_error: float = 2.0

    def __post_init__(self):
        for name in ('available_torque_nm', 'continuous_torque_nm', 'peak_torque_nm',
                     'thermal_time_constant_s', 'thermal_warn', 'thermal_error'):
            require_positive(name, getattr(self, name))
        if not self.continuous_torque_nm <= self.peak_torque_nm <= self.available_torque_nm:
            raise ValueError('need continuous_torque_nm <= peak_torque_nm <= available_torque_nm')
        if self.thermal_error < self.thermal_warn:
            raise ValueError('thermal_error must be >= thermal_warn')

    @classmethod
    def from_servo_model(cls, servo_model, *, thermal_time_constant_s: float,
                         thermal_warn: float = 1.0, thermal_error: float = 2.0) -> RiskThresholds:
        """Thresholds from a robot config's ``servo_model``."""
        available = servo_model.available_stall_torque_nm
        return cls(available_torque_nm=available,
                   continuous_torque_nm=servo_model.continuous_torque_fraction * available,
                   peak_torque_nm=servo_model.peak_torque_fraction * available,
                   thermal_time_constant_s=thermal_time_constant_s,
                   thermal_warn=thermal_warn, thermal_error=thermal_error)


class JointRisk(NamedTuple):
    """The over-current assessment of one joint."""

    joint: str
    level: Level
    torque_nm: float
    torque_fraction: float        # |tau| / available torque
    peak_torque_nm: float         # largest |tau| seen since the last reset of the window
    thermal_load: float           # x of the I²t model; 1 = continuous rating
    lookahead_peak_nm: float      # NaN until a look-ahead was computed
    reasons: tuple[str, ...]


class OverCurrentMonitor:
    """Tracks predicted torques of every joint and grades their over-current risk."""

    def __init__(self, joint_names, thresholds: RiskThresholds):
        self.joint_names = tuple(joint_names)
        self.thresholds = thresholds
        n = len(self.joint_names)
        self.torque_nm = np.zeros(n)
        self.thermal = np.zeros(n)
        self.window_peak_nm = np.zeros(n)
        self.lookahead_peak_nm = np.full(n, np.nan)

    def update(self, torques_nm, dt_s: float, *, peak_nm=None) -> None:
        """Feed the torques that act over the next ``dt_s`` seconds (N·m, s).

        ``peak_nm``: the largest ``|tau|`` per joint on the way (e.g. over the integrator's
        substeps); default ``|torques_nm|``.
        """
        tau = np.asarray(torques_nm, dtype=float)
        if tau.shape != self.torque_nm.shape or not np.all(np.isfinite(tau)):
            raise ValueError(f'expected {len(self.joint_names)} finite torques, got {tau!r}')
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f'dt_s must be finite and >= 0, got {dt_s}')
        decay = math.exp(-dt_s / self.thresholds.thermal_time_constant_s)
        drive = (tau / self.thresholds.continuous_torque_nm) ** 2
        self.thermal = self.thermal * decay + drive * (1.0 - decay)
        self.torque_nm = tau
        peak = np.abs(tau) if peak_nm is None else np.abs(np.asarray(peak_nm, dtype=float))
        if peak.shape != tau.shape or not np.all(np.isfinite(peak)):
            raise ValueError(f'expected {len(self.joint_names)} finite peak torques')
        self.window_peak_nm = np.maximum(self.window_peak_nm, peak)

    def set_lookahead(self, peaks_nm) -> None:
        """Peak |torque| per joint over the coming gait period (N·m), from the model."""
        peaks = np.abs(np.asarray(peaks_nm, dtype=float))
        if peaks.shape != self.torque_nm.shape:
            raise ValueError(f'expected {len(self.joint_names)} look-ahead peaks')
        self.lookahead_peak_nm = peaks

    def reset_window(self) -> None:
        """Start a new report window (call after publishing an assessment)."""
        self.window_peak_nm = np.abs(self.torque_nm)

    def clear_lookahead(self) -> None:
        self.lookahead_peak_nm = np.full(len(self.joint_names), np.nan)

    def assess(self) -> list[JointRisk]:
        """The risk of every joint now."""
        th = self.thresholds
        out = []
        for i, joint in enumerate(self.joint_names):
            tau = abs(float(self.torque_nm[i]))
            peak = float(self.window_peak_nm[i])
            heat = float(self.thermal[i])
            ahead = float(self.lookahead_peak_nm[i])
            checks = [(peak, th.continuous_torque_nm, th.peak_torque_nm, 'torque'),
                      (heat, th.thermal_warn, th.thermal_error, 'heating (I²t)')]
            if math.isfinite(ahead):
                checks.append((ahead, th.continuous_torque_nm, th.peak_torque_nm,
                               'look-ahead peak torque'))
            level, reasons = Level.OK, []
            for value, warn_at, error_at, what in checks:
                if value > error_at:
                    level = Level.ERROR
                    reasons.append(f'{what} above the error threshold')
                elif value > warn_at:
                    level = max(level, Level.WARN)
                    reasons.append(f'{what} above the warning threshold')
            out.append(JointRisk(joint, level, tau, tau / th.available_torque_nm,
                                 float(self.window_peak_nm[i]), heat, ahead, tuple(reasons)))
        return out

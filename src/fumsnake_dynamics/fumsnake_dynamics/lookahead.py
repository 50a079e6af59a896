"""What the gait node will command next, for the look-ahead (pure: no rclpy).

The dynamics node sees the gait only as commands and as the gait node's parameters. When those
parameters change, the gait node blends from the wave it runs to the new one over ``blend_s``
(``fumsnake_gait.gait.generator``: ``q = (1 - w) A + w B``, quintic smoothstep ``w``, the new wave
continuing the old wave's phase). This module rebuilds that future:

- :func:`gait_values_after` applies a parameter change as the gait node does (a new ``gait``
  preset loads every wave parameter not set in the same change);
- :func:`fit_phases` recovers the running wave's phases ``(theta_h, theta_v)`` from one command
  (least squares over every joint's position and velocity);
- :class:`BlendedWaves` is the joint source ``A -> B`` (vectorised over time), optionally
  corrected so that it starts exactly at the model's joints (:meth:`BlendedWaves.starting_at`).

Assumptions (docs/dynamics.md, "The dynamics node"): the gait was walking steadily with the old
parameters when they changed; an axis with zero amplitude shows no phase, so it is taken equal to
the other axis's (true for a gait started by the gait node's ramp with equal frequencies, as in
every preset).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_gait.gait import PARAMETER_NAMES, GaitParams, preset_degrees

#: Gait node parameters the look-ahead follows (wave parameters, preset, blend and rate).
WATCHED = (*PARAMETER_NAMES, 'gait', 'blend_s', 'rate_hz')
#: Horizon after the blend when the new gait does not move (no period), s.
STILL_HORIZON_S = 1.0
#: How long a start-point correction takes to fade out (see :meth:`BlendedWaves.starting_at`).
CORRECTION_S = 0.2


def gait_values_after(values: dict, changes: dict) -> dict:
    """The gait node's parameter values after ``changes`` (both: name -> value, degrees).

    Raises:
        fumsnake_gait.gait.UnknownPreset: ``changes`` names an unknown preset.
    """
    out = dict(values)
    if 'gait' in changes and changes['gait'] != values.get('gait'):
        out.update(preset_degrees(changes['gait']))
    out.update(changes)
    return out


def params_from_values(values: dict) -> GaitParams:
    """:class:`GaitParams` from the gait node's parameter values (degrees).

    Raises:
        KeyError: a wave parameter is missing. ValueError: a value is not a finite number.
    """
    numbers = {}
    for name in PARAMETER_NAMES:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ValueError(f'{name} must be a finite number, got {value!r}')
        numbers[name] = float(value)
    return GaitParams.from_degrees(**numbers)


def _axis_phase(q: np.ndarray, qd: np.ndarray, amplitude: float, omega: float, beta: float,
                offset: float, extra: float) -> float | None:
    """Least-squares phase of ``q_i = A sin(theta + extra + i beta) + offset`` (None if A = 0)."""
    if amplitude <= 0.0:
        return None
    i = np.arange(len(q), dtype=float)
    c, s = np.cos(extra + i * beta), np.sin(extra + i * beta)
    rows = [np.column_stack((amplitude * c, amplitude * s))]   # (sin theta, cos theta)
    rhs = [q - offset]
    if omega != 0.0:
        rows.append(np.column_stack((-amplitude * s, amplitude * c)))  # qd / omega
        rhs.append(qd / omega)
    sol, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return math.atan2(sol[0], sol[1])


def fit_phases(params: GaitParams, q_joints, qd_joints) -> tuple[float, float]:
    """The running wave's phases ``(theta_h, theta_v)`` (rad) at one command of Eq. 20.

    ``q_joints``/``qd_joints`` in DH order ``[h1, v1, h2, v2, ...]``. An axis without amplitude
    gets the other axis's phase (0 if neither moves).
    """
    q = np.asarray(q_joints, dtype=float)
    qd = np.asarray(qd_joints, dtype=float)
    p = params
    th = _axis_phase(q[0::2], qd[0::2], p.amplitude_h_rad, p.omega_h_rad_s, p.phase_h_rad,
                     p.offset_h_rad, 0.0)
    tv = _axis_phase(q[1::2], qd[1::2], p.amplitude_v_rad, p.omega_v_rad_s, p.phase_v_rad,
                     p.offset_v_rad, p.phase_hv_rad)
    if th is None:
        th = 0.0 if tv is None else tv
    if tv is None:
        tv = th
    return th, tv


def smoothstep5(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gait generator's quintic smoothstep, vectorised (clipped to 0..1)."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    w = u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)
    dw = 30.0 * u * u * (1.0 - u) ** 2
    ddw = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return w, dw, ddw


@dataclass(frozen=True)
class BlendedWaves:
    """Joint source: wave ``old`` blended into ``new`` over ``[t_change, t_change + blend_s]``.

    ``correction``: ``(t0, dq, dqd)``: a start-point error added to the blend and faded out with
    the smoothstep over :data:`CORRECTION_S` (see :meth:`starting_at`).
    """

    old: Eq20Trajectory | BlendedWaves
    new: Eq20Trajectory
    t_change_s: float
    blend_s: float
    correction: tuple[float, np.ndarray, np.ndarray] | None = None

    @classmethod
    def change(cls, old_params: GaitParams, new_params: GaitParams, n_universal_joints: int, *,
               t_fit_s: float, q_fit, qd_fit, t_change_s: float,
               blend_s: float) -> BlendedWaves:
        """The blend the gait node runs when ``old_params`` change to ``new_params`` at
        ``t_change_s``, the old wave's phase fitted to the command ``(q_fit, qd_fit)`` of
        ``t_fit_s``."""
        th, tv = fit_phases(old_params, q_fit, qd_fit)
        old = Eq20Trajectory(old_params, n_universal_joints, t0_s=t_fit_s, theta_h0_rad=th,
                             theta_v0_rad=tv)
        dt = t_change_s - t_fit_s
        new = Eq20Trajectory(new_params, n_universal_joints, t0_s=t_change_s,
                             theta_h0_rad=th + old_params.omega_h_rad_s * dt,
                             theta_v0_rad=tv + old_params.omega_v_rad_s * dt)
        return cls(old, new, t_change_s, blend_s)

    def then(self, new_params: GaitParams, *, t_change_s: float,
             blend_s: float) -> BlendedWaves:
        """The next change, as the gait generator makes it: from whatever runs at
        ``t_change_s`` (this blend, or its target once finished) to ``new_params``, continuing
        the target wave's phase, over ``max(blend_s, the rest of this blend)``."""
        end = self.t_change_s + self.blend_s
        running = BlendedWaves(self.old, self.new, self.t_change_s, self.blend_s) \
            if t_change_s < end else self.new
        target = self.new
        dt = t_change_s - target.t0_s
        new = Eq20Trajectory(
            new_params, target.n_universal_joints, t0_s=t_change_s,
            theta_h0_rad=target.theta_h0_rad + target.params.omega_h_rad_s * dt,
            theta_v0_rad=target.theta_v0_rad + target.params.omega_v_rad_s * dt)
        return BlendedWaves(running, new, t_change_s, max(blend_s, end - t_change_s))

    def mismatch_rad(self, t_s: float, q_joints) -> float:
        """Largest joint position difference from a command ``q_joints`` at ``t_s``."""
        q, _, _ = self._blend(np.array([t_s]))
        return float(np.max(np.abs(q[0] - np.asarray(q_joints, dtype=float))))

    @property
    def n_joints(self) -> int:
        return self.new.n_joints

    @property
    def period_s(self) -> float:
        return self.new.period_s

    def horizon_s(self, t_start_s: float, periods: float) -> float:
        """From ``t_start_s`` to ``periods`` gait periods of the new wave after the blend."""
        period = self.new.period_s
        after = periods * period if math.isfinite(period) else STILL_HORIZON_S
        return max(self.t_change_s + self.blend_s - t_start_s, 0.0) + after

    def starting_at(self, t_s: float, q_joints, qd_joints) -> BlendedWaves:
        """The same source, corrected to pass exactly through ``(q, qd)`` at ``t_s``.

        A steady gait needs no correction (the fit is exact); a command during a ramp or an
        earlier blend leaves a small error that fades out over :data:`CORRECTION_S`.
        """
        q, qd, _ = self._blend(np.array([t_s]))
        return BlendedWaves(self.old, self.new, self.t_change_s, self.blend_s,
                            (t_s, np.asarray(q_joints, dtype=float) - q[0],
                             np.asarray(qd_joints, dtype=float) - qd[0]))

    def _blend(self, times):
        t = np.asarray(times, dtype=float)
        qa, qda, qdda = self.old.sample(t)
        qb, qdb, qddb = self.new.sample(t)
        w, dw, ddw = smoothstep5((t - self.t_change_s) / self.blend_s)
        w, dw, ddw = w[:, None], dw[:, None] / self.blend_s, ddw[:, None] / self.blend_s ** 2
        q = qa + w * (qb - qa)
        qd = qda + w * (qdb - qda) + dw * (qb - qa)
        qdd = qdda + w * (qddb - qdda) + 2.0 * dw * (qdb - qda) + ddw * (qb - qa)
        return q, qd, qdd

    def sample(self, times):
        q, qd, qdd = self._blend(times)
        if self.correction is None:
            return q, qd, qdd
        t0, dq, dqd = self.correction
        tau = np.asarray(times, dtype=float)[:, None] - t0
        w, dw, ddw = smoothstep5(tau[:, 0] / CORRECTION_S)
        keep = (1.0 - w)[:, None]
        dw, ddw = dw[:, None] / CORRECTION_S, ddw[:, None] / CORRECTION_S ** 2
        e, ed = dq + dqd * tau, dqd                      # the error carried forward
        return (q + keep * e, qd + keep * ed - dw * e,
                qdd - 2.0 * dw * ed - ddw * e)

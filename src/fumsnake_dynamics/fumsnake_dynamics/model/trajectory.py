"""Joint trajectories the mixed dynamics follows: Eq. 20 waves, a gait generator, Hermite.

A source is any object with ``sample(times) -> (q, qd, qdd)``, each ``(len(times), n_joints)``
in the DH order ``[h1, v1, h2, v2, ...]`` (rad, rad/s, rad/s^2), and ``n_joints`` (a
look-ahead without a duration also needs ``period_s``). The model knows no gait package: Eq.
20's parameters are any object with the fields of the gait core's ``GaitParams`` (SI units:
``amplitude_h_rad``, ``omega_h_rad_s``, ``phase_h_rad``, ``offset_h_rad``, the same for ``v``,
and ``phase_hv_rad``), a generator any object with ``command(t).sample``
(:class:`GeneratorTrajectory`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import math

import numpy as np


def half_step_times(t0_s: float, dt_s: float, n_steps: int) -> np.ndarray:
    """The RK4 grid ``t0 + i dt / 2``, ``i = 0 .. 2 n_steps``."""
    return t0_s + 0.5 * dt_s * np.arange(2 * n_steps + 1)


@dataclass(frozen=True)
class Eq20Trajectory:
    """Eq. 20 (as the gait core's ``eq20``), vectorised over time."""

    params: object      # Eq. 20's parameters, the fields of the gait core's GaitParams
    n_universal_joints: int
    t0_s: float = 0.0
    theta_h0_rad: float = 0.0
    theta_v0_rad: float = 0.0

    @property
    def n_joints(self) -> int:
        return 2 * self.n_universal_joints

    @property
    def period_s(self) -> float:
        """One gait period: ``2 pi / omega`` of the waves that move (inf if none moves).

        With different horizontal and vertical frequencies the longer period is returned (the
        joint torques repeat exactly only at a common multiple, if any).
        """
        p = self.params
        omegas = [abs(w) for w, a in ((p.omega_h_rad_s, p.amplitude_h_rad),
                                      (p.omega_v_rad_s, p.amplitude_v_rad)) if a > 0.0 and w]
        return 2.0 * math.pi / min(omegas) if omegas else math.inf

    def sample(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.params
        t = np.asarray(times, dtype=float)[:, None] - self.t0_s
        i = np.arange(self.n_universal_joints, dtype=float)[None, :]
        arg_h = self.theta_h0_rad + p.omega_h_rad_s * t + i * p.phase_h_rad
        arg_v = self.theta_v0_rad + p.omega_v_rad_s * t + i * p.phase_v_rad + p.phase_hv_rad
        n = t.shape[0]
        q = np.empty((n, self.n_joints))
        qd = np.empty((n, self.n_joints))
        qdd = np.empty((n, self.n_joints))
        sh, ch = np.sin(arg_h), np.cos(arg_h)
        sv, cv = np.sin(arg_v), np.cos(arg_v)
        a_h, w_h, a_v, w_v = p.amplitude_h_rad, p.omega_h_rad_s, p.amplitude_v_rad, p.omega_v_rad_s
        q[:, 0::2] = a_h * sh + p.offset_h_rad
        q[:, 1::2] = a_v * sv + p.offset_v_rad
        qd[:, 0::2] = a_h * w_h * ch
        qd[:, 1::2] = a_v * w_v * cv
        qdd[:, 0::2] = -a_h * w_h * w_h * sh
        qdd[:, 1::2] = -a_v * w_v * w_v * sv
        return q, qd, qdd


class GeneratorTrajectory:
    """A private copy of a gait generator sampled point by point (ramps and blends).

    ``generator``: any object with ``command(t_s).sample`` (``q``, ``qd``, ``qdd``), ``n_joints``,
    ``params`` (Eq. 20's) and ``settings.n_universal_joints``, as the gait core's
    ``GaitGenerator``. The copy is taken at construction, so sampling never changes the live
    generator.
    """

    def __init__(self, generator):
        self._generator = copy.deepcopy(generator)
        self.n_joints = generator.n_joints

    @property
    def period_s(self) -> float:
        return Eq20Trajectory(self._generator.params,
                              self._generator.settings.n_universal_joints).period_s

    def sample(self, times):
        times = np.asarray(times, dtype=float)
        out = np.empty((3, len(times), self.n_joints))
        for k, t in enumerate(times):
            s = self._generator.command(float(t)).sample
            out[0, k], out[1, k], out[2, k] = s.q, s.qd, s.qdd
        return out[0], out[1], out[2]


@dataclass(frozen=True)
class HeldPose:
    """Joints held still at ``q``."""

    q: np.ndarray

    @property
    def n_joints(self) -> int:
        return len(self.q)

    def sample(self, times):
        n = len(np.asarray(times))
        q = np.tile(np.asarray(self.q, dtype=float), (n, 1))
        return q, np.zeros_like(q), np.zeros_like(q)


@dataclass(frozen=True)
class QuinticSegment:
    """The quintic matching position, velocity and acceleration at both ends of ``[t0, t1]``.

    Joint commands arrive as samples (q, q', q'') at discrete times; between two samples the
    joints follow this polynomial, exact for any trajectory of degree <= 5 and C2 across samples.
    """

    t0_s: float
    t1_s: float
    start: tuple[np.ndarray, np.ndarray, np.ndarray]
    end: tuple[np.ndarray, np.ndarray, np.ndarray]

    @property
    def n_joints(self) -> int:
        return len(self.start[0])

    def sample(self, times):
        h = self.t1_s - self.t0_s
        q0, v0, a0 = (np.asarray(x, dtype=float) for x in self.start)
        q1, v1, a1 = (np.asarray(x, dtype=float) for x in self.end)
        c0, c1, c2 = q0, v0 * h, 0.5 * a0 * h * h
        dq = q1 - q0 - v0 * h - 0.5 * a0 * h * h
        dv = (v1 - v0 - a0 * h) * h
        da = (a1 - a0) * h * h
        c3 = 10.0 * dq - 4.0 * dv + 0.5 * da
        c4 = -15.0 * dq + 7.0 * dv - da
        c5 = 6.0 * dq - 3.0 * dv + 0.5 * da
        s = ((np.asarray(times, dtype=float) - self.t0_s) / h)[:, None]
        q = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        qd = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
        qdd = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (h * h)
        return q, qd, qdd


def joint_source(source, n_joints: int):
    """``source`` if it is a joint source (``sample`` and ``n_joints``) for ``n_joints`` joints.

    Raises:
        ValueError: a source for another number of joints.
        TypeError: anything else (a preset name or wave parameters: build the source, e.g.
            :class:`Eq20Trajectory`).
    """
    if not (hasattr(source, 'sample') and hasattr(source, 'n_joints')):
        raise TypeError(f'not a joint source (sample(times) and n_joints): {source!r}')
    if source.n_joints != n_joints:
        raise ValueError(f'the gait drives {source.n_joints} joints, the robot has {n_joints}')
    return source

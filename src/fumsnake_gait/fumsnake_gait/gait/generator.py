"""The gait generator: Eq. 20 waves composed with smooth start, stop and parameter blends.

Every transition is a blend ``q = (1 - w) A + w B`` between the trajectory being followed (``A``,
itself possibly a blend) and the new one (``B``), with the quintic smoothstep
``w(u) = 10u^3 - 15u^4 + 6u^5``, ``u = (t - t_start) / duration``. ``w``, ``w'`` and ``w''`` are
0 at the start and ``w = 1``, ``w' = w'' = 0`` at the end, so the commanded position, velocity and
acceleration are continuous at both ends of every transition, however transitions overlap:

- start: straight pose -> wave over ``ramp_s`` (the amplitude, and the offset, grow from zero);
- stop: whatever is running -> straight pose over ``ramp_s``;
- new parameters: whatever is running -> new wave over ``blend_s``; the new wave continues the
  old wave's phase, so an unchanged frequency keeps the body's rhythm.

A convex combination of trajectories within the joint limit stays within it, so accepted
parameters (``amplitude + |offset| <= limit``) never reach the limit. Each output is still clamped
to ``+/- joint_limit_rad`` as a last line of defence, and clamps are counted.

Time is an argument everywhere (seconds on any monotonic clock): no clocks are read here.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math

import numpy as np

from fumsnake_gait.gait.errors import InvalidGaitParameters
from fumsnake_gait.gait.wave import GaitParams, Sample, eq20, validate_params
from fumsnake_nodekit.checks import require_positive


def smoothstep5(u):
    """Quintic smoothstep and its first two derivatives with respect to ``u`` (clipped to 0..1).

    ``u`` a float (floats back) or an array (arrays of its shape back, vectorised).
    """
    if np.ndim(u):
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        w = u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)
        dw = 30.0 * u * u * (1.0 - u) ** 2
        ddw = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
        return w, dw, ddw
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    w = u2 * u * (10.0 - 15.0 * u + 6.0 * u2)
    dw = 30.0 * u2 * (1.0 - u) * (1.0 - u)
    ddw = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return w, dw, ddw


def blend(a, b, elapsed_s, duration_s: float):
    """The gait's transition ``q = (1 - w) A + w B`` with ``w = smoothstep5(elapsed /
    duration)``, and its first two time derivatives.

    ``a``, ``b``: ``(q, qd, qdd)`` of the two trajectories (rad, rad/s, rad/s^2), each of shape
    ``(n_joints,)`` for one time ``elapsed_s`` (s since the transition began), or
    ``(len(elapsed_s), n_joints)`` for an array of times. Returns ``(q, qd, qdd)`` alike.
    """
    w, dw, ddw = smoothstep5(np.divide(elapsed_s, duration_s) if np.ndim(elapsed_s)
                             else elapsed_s / duration_s)
    if np.ndim(w):
        w, dw, ddw = w[:, None], dw[:, None], ddw[:, None]
    dw = dw / duration_s
    ddw = ddw / (duration_s * duration_s)
    (qa, qda, qdda), (qb, qdb, qddb) = a, b
    q = qa + w * (qb - qa)
    qd = qda + w * (qdb - qda) + dw * (qb - qa)
    qdd = qdda + w * (qddb - qdda) + 2.0 * dw * (qdb - qda) + ddw * (qb - qa)
    return q, qd, qdd


class _Straight:
    """The straight pose: every joint at zero."""

    def __init__(self, n_joints: int):
        self._zero = np.zeros(n_joints)

    def sample(self, t_s: float) -> Sample:
        return Sample(self._zero.copy(), self._zero.copy(), self._zero.copy())

    def done(self, t_s: float) -> bool:
        return True


class _Wave:
    """Eq. 20 with a phase origin ``(t0, theta_h0, theta_v0)``."""

    def __init__(self, params: GaitParams, n_universal_joints: int, t0_s: float,
                 theta_h0_rad: float, theta_v0_rad: float):
        self.params = params
        self.n = n_universal_joints
        self.t0_s = t0_s
        self.theta_h0_rad = theta_h0_rad
        self.theta_v0_rad = theta_v0_rad

    def phases(self, t_s: float) -> tuple[float, float]:
        dt = t_s - self.t0_s
        return (self.theta_h0_rad + self.params.omega_h_rad_s * dt,
                self.theta_v0_rad + self.params.omega_v_rad_s * dt)

    def sample(self, t_s: float) -> Sample:
        return eq20(self.params, self.n, t_s, theta_h0_rad=self.theta_h0_rad,
                    theta_v0_rad=self.theta_v0_rad, t0_s=self.t0_s)

    def done(self, t_s: float) -> bool:
        return True


class _Blend:
    """``(1 - w) A + w B`` over ``[t_start, t_start + duration]``."""

    def __init__(self, source, target, t_start_s: float, duration_s: float):
        self.source = source
        self.target = target
        self.t_start_s = t_start_s
        self.duration_s = duration_s

    def sample(self, t_s: float) -> Sample:
        elapsed_s = t_s - self.t_start_s
        b = self.target.sample(t_s)
        if elapsed_s >= self.duration_s:
            return b
        return Sample(*blend(self.source.sample(t_s), b, elapsed_s, self.duration_s))

    def done(self, t_s: float) -> bool:
        return t_s >= self.t_start_s + self.duration_s

    def collapse(self, t_s: float):
        """Drop what no longer contributes: a finished blend is its target."""
        if isinstance(self.source, _Blend):
            self.source = self.source.collapse(t_s)
        if isinstance(self.target, _Blend):
            self.target = self.target.collapse(t_s)
        return self.target if self.done(t_s) else self


class GaitState(enum.Enum):
    IDLE = 'idle'          # straight pose, holding
    STARTING = 'starting'  # ramping the wave in
    WALKING = 'walking'    # the wave (possibly blending to new parameters)
    STOPPING = 'stopping'  # ramping down to the straight pose


@dataclass(frozen=True)
class GeneratorSettings:
    """Fixed settings of a :class:`GaitGenerator`."""

    n_universal_joints: int
    joint_limit_rad: float
    max_speed_rad_s: float
    ramp_s: float = 2.0
    blend_s: float = 1.0

    def __post_init__(self):
        if self.n_universal_joints < 1:
            raise ValueError(f'n_universal_joints must be >= 1, got {self.n_universal_joints}')
        for name in ('joint_limit_rad', 'max_speed_rad_s', 'ramp_s', 'blend_s'):
            require_positive(name, getattr(self, name))


@dataclass(frozen=True)
class Command:
    """One clamped command: the sample and how many joint positions the clamp changed."""

    sample: Sample
    clamped_joints: int


class GaitGenerator:
    """Stateful gait source: ``start``, ``stop``, ``set_params`` and ``command(t)``."""

    def __init__(self, settings: GeneratorSettings, params: GaitParams):
        self.settings = settings
        self._n_joints = 2 * settings.n_universal_joints
        self.validate(params)
        self._params = params
        self._straight = _Straight(self._n_joints)
        self._trajectory = self._straight
        self._state = GaitState.IDLE
        self._transition_end_s = -math.inf
        self.clamp_count = 0

    @property
    def params(self) -> GaitParams:
        return self._params

    @property
    def n_joints(self) -> int:
        return self._n_joints

    def state(self, t_s: float) -> GaitState:
        if t_s >= self._transition_end_s:
            if self._state is GaitState.STARTING:
                self._state = GaitState.WALKING
            elif self._state is GaitState.STOPPING:
                self._state = GaitState.IDLE
        return self._state

    def validate(self, params: GaitParams) -> None:
        """Raise :class:`InvalidGaitParameters` if ``params`` may not run on this robot."""
        validate_params(params, joint_limit_rad=self.settings.joint_limit_rad,
                        max_speed_rad_s=self.settings.max_speed_rad_s)

    def with_settings(self, *, ramp_s: float | None = None,
                      blend_s: float | None = None) -> None:
        """Change the ramp and blend durations; they apply to the next transition."""
        self.settings = GeneratorSettings(
            n_universal_joints=self.settings.n_universal_joints,
            joint_limit_rad=self.settings.joint_limit_rad,
            max_speed_rad_s=self.settings.max_speed_rad_s,
            ramp_s=self.settings.ramp_s if ramp_s is None else ramp_s,
            blend_s=self.settings.blend_s if blend_s is None else blend_s)

    def start(self, t_s: float) -> bool:
        """Ramp the wave in from wherever the body is. False if already starting or walking."""
        if self.state(t_s) in (GaitState.STARTING, GaitState.WALKING):
            return False
        wave = _Wave(self._params, self.settings.n_universal_joints, t_s, 0.0, 0.0)
        self._transition(wave, t_s, self.settings.ramp_s, GaitState.STARTING)
        return True

    def stop(self, t_s: float) -> bool:
        """Ramp down to the straight pose. False if already stopping or idle."""
        if self.state(t_s) in (GaitState.STOPPING, GaitState.IDLE):
            return False
        self._transition(self._straight, t_s, self.settings.ramp_s, GaitState.STOPPING)
        return True

    def set_params(self, params: GaitParams, t_s: float) -> None:
        """Switch to new parameters, blending over ``blend_s`` if the gait is running.

        Raises:
            InvalidGaitParameters: the set is rejected and nothing changes.
        """
        self.validate(params)
        if params == self._params:
            return
        self._params = params
        state = self.state(t_s)
        if state in (GaitState.STARTING, GaitState.WALKING):
            theta_h, theta_v = self._running_phase(t_s)
            wave = _Wave(params, self.settings.n_universal_joints, t_s, theta_h, theta_v)
            duration = max(self.settings.blend_s, self._transition_end_s - t_s)
            self._transition(wave, t_s, duration, state)

    def command(self, t_s: float) -> Command:
        """The command at ``t_s``, clamped to the joint limit (clamped joints get zero rates)."""
        if isinstance(self._trajectory, _Blend):
            self._trajectory = self._trajectory.collapse(t_s)
        sample = self._trajectory.sample(t_s)
        limit = self.settings.joint_limit_rad
        over = np.abs(sample.q) > limit
        clamped = int(np.count_nonzero(over))
        if clamped:
            self.clamp_count += clamped
            q = np.clip(sample.q, -limit, limit)
            qd = np.where(over, 0.0, sample.qd)
            qdd = np.where(over, 0.0, sample.qdd)
            sample = Sample(q, qd, qdd)
        return Command(sample, clamped)

    def _running_phase(self, t_s: float) -> tuple[float, float]:
        """Phase of the wave the gait is heading to (for a phase-continuous change)."""
        target = self._trajectory
        while isinstance(target, _Blend):
            target = target.target
        if isinstance(target, _Wave):
            return target.phases(t_s)
        return 0.0, 0.0

    def _transition(self, target, t_s: float, duration_s: float, state: GaitState) -> None:
        self._trajectory = _Blend(self._trajectory, target, t_s, duration_s)
        self._state = state
        self._transition_end_s = t_s + duration_s


__all__ = ['Command', 'GaitGenerator', 'GaitState', 'GeneratorSettings',
           'InvalidGaitParameters', 'blend', 'smoothstep5']

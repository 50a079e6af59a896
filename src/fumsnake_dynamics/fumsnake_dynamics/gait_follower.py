"""What the gait node will command next, for the look-ahead (pure: no rclpy).

The dynamics node sees the gait only as commands and as the gait node's parameters. When those
parameters change, the gait node blends from the wave it runs to the new one over ``blend_s``
(``fumsnake_gait.gait.generator``: ``q = (1 - w) A + w B``, quintic smoothstep ``w``, the new wave
continuing the old wave's phase). This module rebuilds that future:

- :class:`GaitFollower` follows the gait node's parameters (what a change means is the gait
  core's: :func:`fumsnake_gait.gait.apply_changes`), keeps :class:`BlendedWaves` in step with the
  commands and plans each look-ahead (:class:`LookAheadRequest`);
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

from collections.abc import Mapping
from dataclasses import dataclass, field
import math
import time
from typing import NamedTuple

import numpy as np

from fumsnake_dynamics.model import DynamicsError
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_gait.gait import (
    FOLLOWED,
    GaitParams,
    apply_changes,
    blend,
    params_from_values,
    smoothstep5,
)
from fumsnake_gait.parameters import GAIT_NODE

#: Horizon after the blend when the new gait does not move (no period), s.
STILL_HORIZON_S = 1.0
#: How long a start-point correction takes to fade out (see :meth:`BlendedWaves.starting_at`).
CORRECTION_S = 0.2
#: The rebuilt gait must match the commands to this (rad), else its phase is fitted again.
MIRROR_TOL_RAD = 1e-3
#: A mirror that stopped matching the commands with no change pending is fitted again at most
#: this often (s): one fit needs the gait past its start ramp or its stop.
RESYNC_S = 1.0
#: gait_node's blend and rate (its schema's defaults), taken until it reports numbers.
GAIT_DEFAULTS = {name: GAIT_NODE[name].default for name in ('blend_s', 'rate_hz')}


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
        return blend(self.old.sample(t), self.new.sample(t), t - self.t_change_s, self.blend_s)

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


class GaitChange(NamedTuple):
    """A change of what the gait node runs: ``old`` to ``new`` from ``t_change_s`` over
    ``blend_s`` (s on the node's clock)."""

    old: GaitParams
    new: GaitParams
    t_change_s: float
    blend_s: float


@dataclass(frozen=True)
class LookAheadRequest:
    """One look-ahead to run: from the model ``state`` along ``source`` for ``duration_s``;
    ``seq`` tells a superseded request (:meth:`GaitFollower.superseded`)."""

    state: object
    source: BlendedWaves
    duration_s: float
    t_change_s: float
    seq: int


@dataclass
class GaitFollower:
    """What the gait node runs, followed through its parameters, and the look-ahead's plan.

    Not thread-safe but for :meth:`superseded` (a read of one int): one owner (the node's
    executor) calls the rest. ``periods``: how far the look-ahead sees past the blend, in gait
    periods. ``defaults``: values taken for followed parameters the gait node did not report
    as numbers.
    """

    n_universal_joints: int
    periods: float
    defaults: Mapping[str, float] = field(default_factory=lambda: dict(GAIT_DEFAULTS))
    values: dict | None = None          # the gait node's values (FOLLOWED), once known
    mirror: BlendedWaves | None = None  # what the gait node runs, rebuilt
    refits: int = 0
    superseded_count: int = 0
    count: int = 0
    failures: int = 0
    result: object = None               # the last LookAhead (t, tau, peaks), for inspection
    last: dict = field(default_factory=dict)
    waiting: GaitChange | None = None   # seen before the model had a state
    deferred: LookAheadRequest | None = None   # held while the governor judges the change
    _seq: int = 0
    resyncs: int = 0                    # mirrors fitted again with no change pending
    unsteady: int = 0                   # plans skipped: the commands were no steady wave
    _resync_s: float = -math.inf

    def take_values(self, values: dict, t_s: float) -> GaitChange | None:
        """The gait node's values, first read (``FOLLOWED`` -> value): the change to look
        ahead at (the running gait from ``t_s``), or None if known already (an event came
        first).

        Raises:
            KeyError, ValueError: the wave parameters are not a gait.
        """
        params = params_from_values(values)
        values = dict(values)
        for name, default in self.defaults.items():
            if not isinstance(values.get(name), (int, float)):
                values[name] = default
        if self.values is not None:
            return None
        self.values = values
        return GaitChange(params, params, t_s, float(values['blend_s']))

    def take_changes(self, changes: dict, t_s: float) -> tuple[dict, GaitChange | None]:
        """A parameter event's changes (any names) at ``t_s``: ``(followed changes, the change
        of wave to look ahead at or None)``; ``({}, None)`` while the values are not known.

        Raises:
            KeyError, ValueError: (UnknownPreset is one) the values after it are not a gait.
        """
        changes = {name: value for name, value in changes.items() if name in FOLLOWED}
        if not changes or self.values is None:
            return {}, None
        old = params_from_values(self.values)
        values = apply_changes(self.values, changes)
        new = params_from_values(values)
        self.values = values
        if new == old:
            return changes, None
        return changes, GaitChange(old, new, t_s, float(values['blend_s']))

    def plan(self, change: GaitChange, history, *, hold: bool = False) -> LookAheadRequest | None:
        """The look-ahead of ``change``, from the model state before it (``history``: a
        :class:`~fumsnake_dynamics.tracking.CommandTracker`). None: nothing to run now (no
        state yet: kept in :attr:`waiting`; the gait cannot be rebuilt: counted in
        :attr:`failures`; the commands are no steady wave of its parameters, e.g. the gait
        node's start ramp: counted in :attr:`unsteady`, fitted again by :meth:`resync`).
        ``hold``: kept in :attr:`deferred` too, until :meth:`release`."""
        picked = history.state_before(change.t_change_s)
        if picked is None or history.state is None:
            self.waiting = change
            return None
        state, command = picked
        try:
            mirror = None
            if self.mirror is not None:
                mirror = self.mirror.then(change.new, t_change_s=change.t_change_s,
                                          blend_s=change.blend_s)
                if mirror.mismatch_rad(command.t_s, command.q) > MIRROR_TOL_RAD:
                    mirror = None  # the gait did something else (stop, start): fit again
            if mirror is None:
                self.refits += 1
                mirror = BlendedWaves.change(change.old, change.new, self.n_universal_joints,
                                             t_fit_s=command.t_s, q_fit=command.q,
                                             qd_fit=command.qd, t_change_s=change.t_change_s,
                                             blend_s=change.blend_s)
            self.mirror = mirror
            if mirror.mismatch_rad(command.t_s, command.q) > MIRROR_TOL_RAD:
                # the commands are no steady wave of these parameters (the gait node's start
                # ramp, a stop): a look-ahead from them would predict a gait that does not run
                # (4.7 N m on joint2_v from a fit in the start ramp, where the servo feels 2).
                # Nothing is predicted until resync() fits a wave the commands show
                self.unsteady += 1
                self.last = {'skipped': 'the commands are not a steady wave of the gait '
                                        "node's parameters (a start ramp or a stop)"}
                return None
            joints = state.joints
            source = mirror.starting_at(state.t_s, joints[0], joints[1])
            duration = source.horizon_s(state.t_s, self.periods)
        except (DynamicsError, ValueError) as exc:
            self.failed(str(exc))
            return None
        self._seq += 1
        request = LookAheadRequest(state, source, duration, change.t_change_s, self._seq)
        self.deferred = request if hold else None
        return request

    def resync(self, t_s: float, history) -> LookAheadRequest | None:
        """The running gait, unchanged, fitted again to the commands before ``t_s``: the mirror
        stopped matching them with no change pending (its first fit fell in the gait node's
        start ramp, when this node was up before the gait began; or the gait stopped and
        started). The look-ahead to run, or None (values unknown, fitted less than
        :data:`RESYNC_S` ago, or no state yet)."""
        if (self.values is None or self.waiting is not None or self.deferred is not None
                or t_s - self._resync_s < RESYNC_S):
            return None   # unknown, a change pending (waiting or held), or fitted just now
        self._resync_s = t_s
        self.resyncs += 1
        params = params_from_values(self.values)
        self.mirror = None   # from the commands, not from the mirror that went wrong
        return self.plan(GaitChange(params, params, t_s, float(self.values['blend_s'])), history)

    def retry_waiting(self, history) -> LookAheadRequest | None:
        """The look-ahead of a change kept while the model had no state (None: none kept)."""
        if self.waiting is None:
            return None
        change, self.waiting = self.waiting, None
        return self.plan(change, history)

    def release(self) -> LookAheadRequest | None:
        """The look-ahead held back while the governor judged a change (None: none held)."""
        request, self.deferred = self.deferred, None
        return request

    def superseded(self, request: LookAheadRequest) -> bool:
        """Whether a newer look-ahead was planned since ``request`` (safe from any thread)."""
        return request.seq != self._seq

    def finished(self, result, joint_names):
        """Take :func:`run_lookahead`'s result: its LookAhead, or None if it was superseded."""
        if result is None:
            self.superseded_count += 1
            return None
        _, ahead, compute_s = result
        self.count += 1
        self.result = ahead
        worst = int(np.argmax(ahead.peak_abs_nm))
        self.last = {
            'computed_in_s': compute_s, 'horizon_s': float(ahead.t[-1] - ahead.t[0]),
            'from_t_s': float(ahead.t[0]), 'worst_joint': joint_names[worst],
            'peak_times_s': ahead.peak_time_s}
        return ahead

    def failed(self, error: str) -> None:
        self.failures += 1
        self.last = {'error': error}


def run_lookahead(dyn, follower: GaitFollower, request: LookAheadRequest):
    """Run ``request`` (on the worker: ``dyn`` its Dynamics): ``(request, LookAhead, compute
    time in s)``, or None when ``follower`` planned a newer one (predict that one only)."""
    if follower.superseded(request):
        return None
    began = time.perf_counter()
    ahead = sim.look_ahead(dyn, request.state, request.source, duration_s=request.duration_s)
    return request, ahead, time.perf_counter() - began

"""Runs of the model: a settled start, gait simulation, look-ahead and lock-step stepping.

The model state is the VSOP's six coordinates and rates (integrated) plus the joints' position,
velocity and acceleration (prescribed by the gait). :class:`ModelState` holds both.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fumsnake_dynamics.model import fast
from fumsnake_dynamics.model.chart import paper_angles
from fumsnake_dynamics.model.dynamics import Dynamics, IntegratedRun
from fumsnake_dynamics.model.errors import DynamicsError, TrajectoryMismatch
from fumsnake_dynamics.model.kinematics import forward_kinematics
from fumsnake_dynamics.model.robot import N_VSOP
from fumsnake_dynamics.model.trajectory import (
    HeldPose,
    QuinticSegment,
    half_step_times,
    joint_source,
)

#: Default integrator step (s): RK4 at 1 ms (see the convergence study in docs/dynamics.md).
DEFAULT_DT_S = 1e-3
#: Default settling time with the joints held (s).
DEFAULT_SETTLE_S = 3.0
#: A settled body: every VSOP rate below this (m/s, rad/s).
SETTLED_RATE = 1e-3
#: Joint positions of a state and of a trajectory's start must agree to this (rad).
JOINT_MATCH_TOL_RAD = 1e-6


@dataclass(frozen=True)
class ModelState:
    """The whole model's state at ``t_s``.

    ``q`` / ``qd`` hold all coordinates (VSOP first, then joints in DH order); ``qdd_joints``
    is the joints' acceleration at ``t_s`` (the stepping API's interpolation needs it); ``base``
    is the VSOP chart of ``q`` / ``qd`` (None = the paper's, see :mod:`.chart`).
    """

    t_s: float
    q: np.ndarray
    qd: np.ndarray
    qdd_joints: np.ndarray
    base: np.ndarray | None = None

    @property
    def paper_vsop(self) -> np.ndarray:
        """The VSOP coordinates in the paper's chart."""
        out = self.q[:N_VSOP].copy()
        if self.base is not None:
            out[3:6] = paper_angles(self.base, out[3:6])
        return out

    @property
    def vsop(self) -> np.ndarray:
        return self.q[:N_VSOP]

    @property
    def vsop_rate(self) -> np.ndarray:
        return self.qd[:N_VSOP]

    @property
    def joints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.q[N_VSOP:], self.qd[N_VSOP:], self.qdd_joints

    @property
    def y(self) -> np.ndarray:
        return np.concatenate((self.q[:N_VSOP], self.qd[:N_VSOP]))


@dataclass(frozen=True)
class SettleResult:
    state: ModelState
    duration_s: float
    residual_rate: float     # largest |VSOP rate| at the end (m/s or rad/s)


def resting_on_ground(dyn: Dynamics, q_joints: np.ndarray) -> np.ndarray:
    """VSOP pose that puts the body, joints at ``q_joints``, with its lowest CG at z = 0.

    Tail at the world origin (x, y), tail link level (VSOP angles 0).
    """
    model = dyn.model
    q = np.concatenate((np.zeros(N_VSOP), np.asarray(q_joints, dtype=float)))
    world = forward_kinematics(model, q)
    cg_local = np.array([0.5 * model.length_m, 0.0, 0.0, 1.0])
    z = min((world[f] @ cg_local)[2] for f in model.link_frames)
    vsop = np.zeros(N_VSOP)
    vsop[0] = -z
    return vsop


def settle(dyn: Dynamics, q_joints: np.ndarray, *, duration_s: float = DEFAULT_SETTLE_S,
           dt_s: float = DEFAULT_DT_S, t_end_s: float = 0.0) -> SettleResult:
    """Let the body come to rest on the ground with the joints held at ``q_joints``.

    Starts with the lowest CG touching the ground and everything still, integrates for
    ``duration_s`` with the joints held (the same RK4 as the run), and returns the state at
    ``t_end_s`` (the settle phase is placed just before it).
    """
    q_joints = np.asarray(q_joints, dtype=float)
    n_steps = max(1, int(round(duration_s / dt_s)))
    times = half_step_times(t_end_s - n_steps * dt_s, dt_s, n_steps)
    qa, qda, qdda = HeldPose(q_joints).sample(times)
    y0 = np.concatenate((resting_on_ground(dyn, q_joints), np.zeros(N_VSOP)))
    run = dyn.integrate(times[0], y0, qa, qda, qdda, dt_s)
    state = ModelState(
        t_s=t_end_s,
        q=np.concatenate((run.vsop[-1], q_joints)),
        qd=np.concatenate((run.vsop_rate[-1], np.zeros_like(q_joints))),
        qdd_joints=np.zeros_like(q_joints), base=_final_chart(run))
    return SettleResult(state, n_steps * dt_s, float(np.max(np.abs(run.vsop_rate[-1]))))


def impulsive_joint_velocity(dyn: Dynamics, state: ModelState,
                             qd_joints: np.ndarray) -> ModelState:
    """The state just after the joints' velocity jumps to ``qd_joints`` (an impulsive start).

    The ground and gravity forces are finite, so they give no impulse: the VSOP rows of the
    momentum ``M q'`` are conserved, ``M_uu dq'_vsop + M_ua dq'_joints = 0``.
    """
    qd_joints = np.asarray(qd_joints, dtype=float)
    t = dyn.terms(state.q, state.qd, state.base)
    jump = qd_joints - state.qd[N_VSOP:]
    dv = -np.linalg.solve(t.M[:N_VSOP, :N_VSOP], t.M[:N_VSOP, N_VSOP:] @ jump)
    qd = np.concatenate((state.qd[:N_VSOP] + dv, qd_joints))
    return ModelState(state.t_s, state.q.copy(), qd, state.qdd_joints.copy(), state.base)


def _final_chart(trajectory: IntegratedRun):
    chart = trajectory.charts[trajectory.chart[-1]]
    return None if np.array_equal(chart, np.eye(3)) else chart


def _grid(duration_s: float, dt_s: float) -> int:
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise DynamicsError(f'duration must be finite and > 0, got {duration_s} s')
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise DynamicsError(f'dt must be finite and > 0, got {dt_s} s')
    return max(1, int(round(duration_s / dt_s)))


def run(dyn: Dynamics, state: ModelState, source, *, duration_s: float,
        dt_s: float = DEFAULT_DT_S, progress=None, impulsive: bool = True) -> IntegratedRun:
    """Follow ``source`` from ``state`` for ``duration_s``: RK4 of the VSOP, Eq. 19 torques.

    The source's joint positions at ``state.t_s`` must equal the state's (else
    :class:`TrajectoryMismatch`). A different joint velocity is a commanded jump: with
    ``impulsive`` the VSOP takes the momentum-conserving velocity
    (:func:`impulsive_joint_velocity`), otherwise a mismatch is an error too.
    """
    n_steps = _grid(duration_s, dt_s)
    times = half_step_times(state.t_s, dt_s, n_steps)
    qa, qda, qdda = source.sample(times)
    gap = np.max(np.abs(qa[0] - state.q[N_VSOP:]))
    if gap > JOINT_MATCH_TOL_RAD:
        raise TrajectoryMismatch(
            f'the trajectory starts {gap:.3g} rad away from the joints of the state (a position '
            f'jump is not physical; blend to it with the gait generator)')
    if np.max(np.abs(qda[0] - state.qd[N_VSOP:])) > JOINT_MATCH_TOL_RAD:
        if not impulsive:
            raise TrajectoryMismatch('the trajectory starts with a different joint velocity')
        state = impulsive_joint_velocity(dyn, state, qda[0])
    return dyn.integrate(state.t_s, state.y, qa, qda, qdda, dt_s, base=state.base,
                         progress=progress)


def state_at(trajectory: IntegratedRun, source, index: int = -1) -> ModelState:
    """The :class:`ModelState` at one row of a run (joints re-sampled from its source)."""
    t = float(trajectory.t[index])
    q_j, qd_j, qdd_j = (x[0] for x in source.sample(np.array([t])))
    chart = trajectory.charts[trajectory.chart[index]]
    return ModelState(t, np.concatenate((trajectory.vsop[index], q_j)),
                      np.concatenate((trajectory.vsop_rate[index], qd_j)), qdd_j,
                      None if np.array_equal(chart, np.eye(3)) else chart)


@dataclass(frozen=True)
class LookAhead:
    """Predicted joint torques over a horizon (normally one gait period)."""

    t: np.ndarray                # (K+1,) s
    tau: np.ndarray              # (K+1, n_joints) N m
    peak_abs_nm: np.ndarray      # (n_joints,) max |tau| over the horizon
    peak_time_s: np.ndarray      # (n_joints,) when each peak occurs
    vsop: np.ndarray             # (K+1, 6) in the paper's chart


def look_ahead(dyn: Dynamics, state: ModelState, source, *, duration_s: float | None = None,
               dt_s: float = DEFAULT_DT_S) -> LookAhead:
    """Torque time series and per-joint peak over one gait period from ``state``.

    ``source``: any joint source (:mod:`~fumsnake_dynamics.model.trajectory`: e.g.
    :class:`~.trajectory.Eq20Trajectory`, or :class:`~.trajectory.GeneratorTrajectory`, a copy
    of a gait generator, so blends and ramps are predicted as they will run). The horizon
    defaults to one gait period (the source's ``period_s``).

    Raises:
        TypeError, ValueError: not a joint source of this model's joints.
    """
    source = joint_source(source, dyn.model.n_joints)
    if duration_s is None:
        duration_s = float(source.period_s)
        if not math.isfinite(duration_s):
            raise DynamicsError('the gait does not move (no period): give duration_s')
    trajectory = run(dyn, state, source, duration_s=duration_s, dt_s=dt_s)
    magnitude = np.abs(trajectory.tau)
    at = np.argmax(magnitude, axis=0)
    return LookAhead(t=trajectory.t, tau=trajectory.tau,
                     peak_abs_nm=magnitude[at, np.arange(magnitude.shape[1])],
                     peak_time_s=trajectory.t[at], vsop=trajectory.paper_vsop())


@dataclass(frozen=True)
class Step:
    """One lock-step advance: the new state, the torques at its time, the peak on the way."""

    state: ModelState
    tau: np.ndarray          # (n_joints,) N m at the new state's time
    peak_abs_nm: np.ndarray  # (n_joints,) max |tau| over the substeps


def step(dyn: Dynamics, state: ModelState, q_joints, qd_joints, qdd_joints, dt_s: float, *,
         max_substep_s: float = DEFAULT_DT_S) -> Step:
    """Advance the model by ``dt_s`` to a new joint sample (a command received at t + dt).

    Between the state's joint sample and the new one the joints follow the quintic that matches
    both (:class:`QuinticSegment`), integrated by RK4 in substeps of at most ``max_substep_s``.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise DynamicsError(f'dt must be finite and > 0, got {dt_s} s')
    end = tuple(np.asarray(x, dtype=float) for x in (q_joints, qd_joints, qdd_joints))
    for name, x in zip(('q_joints', 'qd_joints', 'qdd_joints'), end, strict=True):
        if x.shape != (dyn.model.n_joints,):
            raise ValueError(f'{name} must have shape ({dyn.model.n_joints},), got {x.shape}')
    n_sub = max(1, math.ceil(dt_s / max_substep_s - 1e-9))
    h = dt_s / n_sub
    segment = QuinticSegment(state.t_s, state.t_s + dt_s, state.joints, end)
    times = half_step_times(state.t_s, h, n_sub)
    qa, qda, qdda = segment.sample(times)
    trajectory = dyn.integrate(state.t_s, state.y, qa, qda, qdda, h, base=state.base)
    new = ModelState(state.t_s + dt_s, np.concatenate((trajectory.vsop[-1], end[0])),
                     np.concatenate((trajectory.vsop_rate[-1], end[1])), end[2].copy(),
                     _final_chart(trajectory))
    return Step(new, trajectory.tau[-1].copy(), np.max(np.abs(trajectory.tau), axis=0))


class LockStepper:
    """:func:`step` for a command stream, cheaply: the quintic is sampled and the RK4 run in
    compiled code into arrays kept between calls (the dynamics node's 100 Hz path).

    The results equal :func:`step`'s to the last bit (the same arithmetic, tested); a step the
    fast path does not cover (a chart change on the way, a failing VSOP block, a non-finite
    state, the numpy backend) is handed to :func:`step` itself, which raises or re-charts.
    One instance per :class:`Dynamics` (and thread).
    """

    def __init__(self, dyn: Dynamics, *, max_substep_s: float = DEFAULT_DT_S):
        self.dyn = dyn
        self.max_substep_s = max_substep_s
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}
        self.fallbacks = 0   # steps handed to step()

    def _arrays(self, n_sub: int) -> tuple[np.ndarray, ...]:
        arrays = self._buffers.get(n_sub)
        if arrays is None:
            n, nl = self.dyn.model.n_joints, self.dyn.model.n_links
            rows = 2 * n_sub + 1
            arrays = (np.empty((rows, n)), np.empty((rows, n)), np.empty((rows, n)),
                      np.empty((n_sub + 1, 12)), np.empty((n_sub + 1, n)),
                      np.empty((n_sub + 1, nl, 3)), np.empty((n_sub + 1, n)), np.empty(12))
            self._buffers[n_sub] = arrays
        return arrays

    def step(self, state: ModelState, q_joints: np.ndarray, qd_joints: np.ndarray,
             qdd_joints: np.ndarray, dt_s: float) -> Step:
        """:func:`step` (same arguments, same result, same errors); the joint arrays are
        float arrays of the model's joint count (e.g. a validated command's)."""
        n = self.dyn.model.n_joints
        if (self.dyn.backend != 'compiled' or not (math.isfinite(dt_s) and dt_s > 0.0)
                or any(not isinstance(x, np.ndarray) or x.shape != (n,) or x.dtype != float
                       for x in (q_joints, qd_joints, qdd_joints))):
            return self._fallback(state, q_joints, qd_joints, qdd_joints, dt_s)
        n_sub = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        qa, qda, qdda, out_y, out_tau, out_contact, magnitude, y0 = self._arrays(n_sub)
        q0, v0, a0 = state.joints
        fast.quintic_samples(state.t_s, dt_s, n_sub, q0, v0, a0, q_joints, qd_joints,
                             qdd_joints, qa, qda, qdda)
        y0[:N_VSOP] = state.q[:N_VSOP]
        y0[N_VSOP:] = state.qd[:N_VSOP]
        kind, _, _ = self.dyn.rk4_into(y0, qa, qda, qdda, dt_s / n_sub, state.base, out_y,
                                       out_tau, out_contact)
        if kind != 0:
            return self._fallback(state, q_joints, qd_joints, qdd_joints, dt_s)
        np.abs(out_tau, out=magnitude)
        new = ModelState(state.t_s + dt_s, np.concatenate((out_y[-1, :N_VSOP], q_joints)),
                         np.concatenate((out_y[-1, N_VSOP:], qd_joints)), qdd_joints.copy(),
                         state.base)
        return Step(new, out_tau[-1].copy(), magnitude.max(axis=0))

    def _fallback(self, state, q_joints, qd_joints, qdd_joints, dt_s) -> Step:
        self.fallbacks += 1
        return step(self.dyn, state, q_joints, qd_joints, qdd_joints, dt_s,
                    max_substep_s=self.max_substep_s)

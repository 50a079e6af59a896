"""The model re-running a recorded command stream: torques, ground forces, body motion.

The model's joints follow the recorded commands exactly (a quintic through consecutive samples,
as the dynamics node steps them: :class:`~fumsnake_dynamics.model.trajectory.QuinticSegment`),
its body moves as the ground forces push it (the VSOP is integrated by RK4), from a body settled
on the first command's pose. The result is sampled on the integrator's grid; the residuals
interpolate it at the measurement times.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit
import numpy as np

from fumsnake_dynamics.identification.errors import NotEnoughData, ReplayFailed
from fumsnake_dynamics.identification.recording import Recording
from fumsnake_dynamics.model import Dynamics, DynamicsError, SnakeModel, fast
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.kinematics import forward_kinematics
from fumsnake_dynamics.model.trajectory import half_step_times

#: Settling time of the replay's start (the body at rest on the first command's pose), s.
DEFAULT_SETTLE_S = 2.0


class CommandSource:
    """A joint source through recorded samples ``(t, q, q', q'')``: on each interval the
    quintic matching both ends (vectorised :class:`~.trajectory.QuinticSegment`), held at the
    ends outside them."""

    def __init__(self, t_s, q, qd, qdd):
        self.t = np.asarray(t_s, dtype=float)
        self.q, self.qd, self.qdd = (np.asarray(x, dtype=float) for x in (q, qd, qdd))
        if len(self.t) < 2 or np.any(np.diff(self.t) <= 0.0):
            raise NotEnoughData('the commands need at least two samples at increasing times')
        self.n_joints = self.q.shape[1]
        self.period_s = float('inf')

    def sample(self, times):
        times = np.clip(np.asarray(times, dtype=float), self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, times, side='right') - 1, 0, len(self.t) - 2)
        h = (self.t[i + 1] - self.t[i])[:, None]
        q0, v0, a0 = self.q[i], self.qd[i], self.qdd[i]
        q1, v1, a1 = self.q[i + 1], self.qd[i + 1], self.qdd[i + 1]
        c1, c2 = v0 * h, 0.5 * a0 * h * h
        dq = q1 - q0 - c1 - c2
        dv = (v1 - v0 - a0 * h) * h
        da = (a1 - a0) * h * h
        c3 = 10.0 * dq - 4.0 * dv + 0.5 * da
        c4 = -15.0 * dq + 7.0 * dv - da
        c5 = 6.0 * dq - 3.0 * dv + 0.5 * da
        s = (times - self.t[i])[:, None] / h
        q = q0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        qd = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
        qdd = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (h * h)
        return q, qd, qdd


@dataclass(frozen=True)
class Replay:
    """The model's run on the recorded commands, on its integrator grid."""

    t: np.ndarray            # (K+1,) s
    tau: np.ndarray          # (K+1, J) joint torques, N m
    normal: np.ndarray       # (K+1, L) vertical ground force on each link's CG, N
    tail_xy: np.ndarray      # (K+1, 2) tail link origin, model world, m
    tail_yaw: np.ndarray     # (K+1,) rad (the paper's chart)
    #: (K+1, L, 3): world z axis expressed in each link's sensor frame (x along the link,
    #: z up when flat): a link-frame force f has vertical component ``up . f``.
    up_in_link: np.ndarray

    def at(self, times, values: np.ndarray) -> np.ndarray:
        """``values`` (rows on :attr:`t`) linearly interpolated at ``times``."""
        dt = self.t[1] - self.t[0]
        x = np.clip((np.asarray(times, dtype=float) - self.t[0]) / dt, 0.0, len(self.t) - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), len(self.t) - 2)
        frac = (x - i0).reshape((-1,) + (1,) * (values.ndim - 1))
        return values[i0] * (1.0 - frac) + values[i0 + 1] * frac


@dataclass(frozen=True)
class JointGrid:
    """The recorded commands sampled on the integrator's half-step grid (the same for every
    replay of one recording at one step: :func:`joint_grid` once, then :func:`replay`)."""

    t0_s: float
    dt_s: float
    n_steps: int
    qa: np.ndarray
    qda: np.ndarray
    qdda: np.ndarray


def joint_grid(recording: Recording, dt_s: float) -> JointGrid:
    source = CommandSource(recording.t_command_s, recording.q_command_rad,
                           recording.qd_command_rad_s, recording.qdd_command_rad_s2)
    t0 = recording.start_s
    n_steps = max(1, int(round((recording.end_s - t0) / dt_s)))
    qa, qda, qdda = source.sample(half_step_times(t0, dt_s, n_steps))
    for x in (qa, qda, qdda):
        x.setflags(write=False)
    return JointGrid(t0, dt_s, n_steps, qa, qda, qdda)


def replay(model: SnakeModel, recording: Recording, *, dt_s: float = sim.DEFAULT_DT_S,
           settle_s: float = DEFAULT_SETTLE_S, grid: JointGrid | None = None) -> Replay:
    """Run ``model`` on the recording's commands (see the module docstring); ``grid``: the
    commands already sampled at ``dt_s`` (:func:`joint_grid`).

    Raises:
        ReplayFailed: the model's integration failed (a singular VSOP block, a non-finite
            state: ground constants far outside what the body can stand on).
    """
    if grid is None or grid.dt_s != dt_s:
        grid = joint_grid(recording, dt_s)
    dyn = Dynamics(model)
    t0, n_steps = grid.t0_s, grid.n_steps
    qa, qda, qdda = grid.qa, grid.qda, grid.qdda
    try:
        q0, qd0, qdd0 = qa[0].copy(), qda[0].copy(), qdda[0].copy()
        state = sim.settle(dyn, q0, duration_s=settle_s, dt_s=dt_s, t_end_s=t0).state
        state = sim.ModelState(t0, state.q, state.qd, qdd0, state.base)
        if np.any(qd0 != 0.0):
            state = sim.impulsive_joint_velocity(dyn, state, qd0)
        run = dyn.integrate(t0, state.y, qa, qda, qdda, dt_s, base=state.base)
    except DynamicsError as exc:
        raise ReplayFailed(f'the model cannot follow the commands with {model.ground}: {exc}'
                           ) from exc
    vsop = run.paper_vsop()
    joints = qa[::2]
    up = np.empty((n_steps + 1, model.n_links, 3))
    r0 = forward_kinematics(model, np.zeros(model.n_dof))[model.link_frames, :3, :3]
    for index, chart in enumerate(run.charts):
        rows = np.flatnonzero(run.chart == index)
        if rows.size:
            _up_in_links(np.ascontiguousarray(model.dh), np.ascontiguousarray(model.prismatic),
                         np.ascontiguousarray(model.link_frames), np.ascontiguousarray(chart),
                         np.ascontiguousarray(r0), np.ascontiguousarray(run.vsop[rows]),
                         np.ascontiguousarray(joints[rows]), up, rows)
    return Replay(t=run.t, tau=run.tau, normal=run.contact[:, :, 2].copy(),
                  tail_xy=vsop[:, [2, 1]].copy(), tail_yaw=vsop[:, 3].copy(), up_in_link=up)


@njit(cache=True)
def _up_in_links(dh, prism, link_frames, base, r0, vsop, joints, out, rows):
    """For each row: world z in each link's sensor frame, ``(R_k R0_k^T)^T e_z``."""
    nd = prism.shape[0]
    q = np.empty(nd)
    rot = np.empty((dh.shape[0], 3, 3))
    pos = np.empty((dh.shape[0], 3))
    for r in range(rows.shape[0]):
        for i in range(6):
            q[i] = vsop[r, i]
        for i in range(joints.shape[1]):
            q[6 + i] = joints[r, i]
        fast.frames(dh, prism, q, rot, pos, base)
        for k in range(link_frames.shape[0]):
            f = link_frames[k]
            # sensor frame S = R R0^T; S^T e_z = R0 R^T e_z = R0 (row 2 of R)
            for a in range(3):
                out[rows[r], k, a] = (r0[k, a, 0] * rot[f, 2, 0] + r0[k, a, 1] * rot[f, 2, 1]
                                      + r0[k, a, 2] * rot[f, 2, 2])

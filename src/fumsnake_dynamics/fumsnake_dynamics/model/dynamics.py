"""The model as one object: terms of Eq. 15, the mixed inverse dynamics, the RK4 integrator.

:class:`Dynamics` owns the preallocated work arrays of the compiled path; one instance is not
thread-safe (give each thread its own). ``backend='numpy'`` evaluates the same equations with
the readable reference (:mod:`.reference`) instead, for cross-checks.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fumsnake_dynamics.model import fast, reference
from fumsnake_dynamics.model.chart import DEFAULT_RECHART_ROLL_RAD, paper_angles, rechart
from fumsnake_dynamics.model.errors import NonFiniteState, SingularVSOPBlock
from fumsnake_dynamics.model.reference import Terms
from fumsnake_dynamics.model.robot import N_VSOP, SnakeModel

#: Smallest accepted pivot of the Jacobi-scaled Cholesky factorisation of the 6x6 VSOP block
#: (unit diagonal after scaling; a pivot p means a condition number of at least ~1/p).
PIVOT_TOL = 1e-9


class Mixed(NamedTuple):
    """Result of the mixed inverse dynamics (Eqs. 18-19) at one state."""

    qdd_vsop: np.ndarray     # (6,) VSOP accelerations
    tau: np.ndarray          # (n_joints,) joint torques, N m
    pivot: float             # smallest scaled Cholesky pivot of the VSOP block


class IntegratedRun(NamedTuple):
    """An integrated run: state, joint torques and ground forces at every step.

    ``vsop`` / ``vsop_rate`` are in each row's VSOP chart ``charts[chart[k]]`` (see
    :mod:`.chart`; a single identity chart unless the roll passed the re-chart threshold);
    :meth:`paper_vsop` gives the coordinates in the paper's chart.
    """

    t: np.ndarray            # (K+1,) s
    vsop: np.ndarray         # (K+1, 6) VSOP coordinates (row's chart)
    vsop_rate: np.ndarray    # (K+1, 6)
    tau: np.ndarray          # (K+1, n_joints) N m
    contact: np.ndarray      # (K+1, n_links, 3) N, world frame
    min_pivot: float
    chart: np.ndarray        # (K+1,) index into charts
    charts: tuple            # 3x3 chart rotations

    def paper_vsop(self) -> np.ndarray:
        """VSOP coordinates in the paper's chart (positions unchanged, angles converted)."""
        out = self.vsop.copy()
        for index, chart in enumerate(self.charts):
            if np.array_equal(chart, np.eye(3)):
                continue
            for k in np.flatnonzero(self.chart == index):
                out[k, 3:6] = paper_angles(chart, self.vsop[k, 3:6])
        return out


def _check_finite(name: str, value: np.ndarray) -> None:
    if not np.all(np.isfinite(value)):
        raise NonFiniteState(f'{name} holds NaN or infinity: {value}')


class Dynamics:
    """Equations of motion of a :class:`SnakeModel`."""

    def __init__(self, model: SnakeModel, *, backend: str = 'compiled',
                 pivot_tol: float = PIVOT_TOL):
        if backend not in ('compiled', 'numpy'):
            raise ValueError(f"backend must be 'compiled' or 'numpy', got {backend!r}")
        self.model = model
        self.backend = backend
        self.pivot_tol = pivot_tol
        nd, nl = model.n_dof, model.n_links
        self._identity = np.eye(3)
        self._dh = np.ascontiguousarray(model.dh)
        self._prism = np.ascontiguousarray(model.prismatic)
        self._lf = np.ascontiguousarray(model.link_frames)
        self._par = fast.pack_parameters(model)
        self._mass = np.zeros((nd, nd))
        self._h = np.zeros(nd)
        self._g = np.zeros(nd)
        self._f = np.zeros(nd)
        self._contact = np.zeros((nl, 3))
        self._rot = np.zeros((nd + 1, 3, 3))
        self._pos = np.zeros((nd + 1, 3))
        self._axes = np.zeros((nd, 6))
        self._vel = np.zeros((nd, 6))
        self._acc = np.zeros((nd, 6))
        self._fvec = np.zeros((nd, 6))
        self._chol = np.zeros((6, 6))
        self._q = np.zeros(nd)
        self._qd = np.zeros(nd)
        self._qdd_vsop = np.zeros(6)
        self._tau = np.zeros(model.n_joints)

    # -- one state -------------------------------------------------------------------------

    def terms(self, q, qd, base=None) -> Terms:
        """M, H, G, F of Eq. 15 and the ground force on each CG (copies).

        ``base``: the VSOP chart (None = the paper's, see :mod:`.chart`).
        """
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        self._check_shapes(q, qd)
        if self.backend == 'numpy':
            return reference.terms(self.model, q, qd, base)
        self.evaluate_into(q, qd, base)
        return Terms(M=self._mass.copy(), H=self._h.copy(), G=self._g.copy(),
                     F=self._f.copy(), contact=self._contact.copy())

    def evaluate_into(self, q: np.ndarray, qd: np.ndarray, base=None) -> None:
        """Compiled evaluation into the internal buffers (no checks, no copies: benchmarks)."""
        chart = self._identity if base is None else np.ascontiguousarray(base, dtype=float)
        fast.evaluate(self._dh, self._prism, self._lf, self._par, chart, q, qd, self._mass,
                      self._h, self._g, self._f, self._contact, self._rot, self._pos,
                      self._axes, self._vel, self._acc, self._fvec)

    def rk4_into(self, y0: np.ndarray, qa: np.ndarray, qda: np.ndarray, qdda: np.ndarray,
                 dt_s: float, base, out_y: np.ndarray, out_tau: np.ndarray,
                 out_contact: np.ndarray, rechart_roll_rad: float = DEFAULT_RECHART_ROLL_RAD
                 ) -> tuple[int, int, float]:
        """One compiled RK4 run into the given arrays (no checks, no copies, no chart change:
        :class:`~.simulation.LockStepper`); ``(kind, k, pivot)`` of :func:`fast.rk4_run`.
        :meth:`integrate` is the checked API."""
        chart = self._identity if base is None else base
        return fast.rk4_run(
            self._dh, self._prism, self._lf, self._par, chart, y0, qa, qda, qdda, dt_s,
            self.pivot_tol, rechart_roll_rad, out_y, out_tau, out_contact, self._q, self._qd,
            self._mass, self._h, self._g, self._f, self._contact, self._rot, self._pos,
            self._axes, self._vel, self._acc, self._fvec, self._chol)

    def mixed(self, q, qd, qdd_joints, base=None) -> Mixed:
        """Eqs. 16-19 at one state: VSOP accelerations and joint torques.

        Raises:
            SingularVSOPBlock: the 6x6 block is singular or ill-conditioned at ``q``.
            NonFiniteState: an input holds NaN or infinity.
        """
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        qdd_joints = np.ascontiguousarray(qdd_joints, dtype=float)
        self._check_shapes(q, qd)
        _check_finite('q', q)
        _check_finite('qd', qd)
        _check_finite('qdd_joints', qdd_joints)
        if qdd_joints.shape != (self.model.n_joints,):
            raise ValueError(f'qdd_joints must have shape ({self.model.n_joints},), '
                             f'got {qdd_joints.shape}')
        t = self.terms(q, qd, base)
        if self.backend == 'numpy':
            return solve_mixed_numpy(t, qdd_joints, q, self.pivot_tol)
        pivot = fast.solve_mixed(t.M, t.H, t.G, t.F, qdd_joints, self._qdd_vsop, self._tau,
                                 self._chol)
        if not pivot >= self.pivot_tol:
            raise singular_error(t.M, q, pivot, self.pivot_tol)
        return Mixed(self._qdd_vsop.copy(), self._tau.copy(), float(pivot))

    # -- integration -----------------------------------------------------------------------

    def integrate(self, t0_s: float, y0: np.ndarray, qa: np.ndarray, qda: np.ndarray,
                  qdda: np.ndarray, dt_s: float, *, base=None,
                  rechart_roll_rad: float | None = DEFAULT_RECHART_ROLL_RAD, progress=None,
                  chunk_steps: int = 1000) -> IntegratedRun:
        """RK4 over ``K`` steps of ``dt_s``; joints given on the half-step grid (2K+1 rows).

        Args:
            y0: VSOP state ``(q_vsop, q'_vsop)`` at ``t0_s`` in chart ``base``, shape (12,).
            qa, qda, qdda: joint positions, velocities, accelerations at ``t0 + i dt / 2``.
            base: the VSOP chart of ``y0`` (None = the paper's).
            rechart_roll_rad: change chart when |roll| exceeds this (None: never; the run then
                stops with :class:`SingularVSOPBlock` near roll = +/-90 deg).
            progress: optional callable ``progress(n_steps_done)`` called between chunks.

        Raises:
            SingularVSOPBlock: the VSOP block failed at some step (the message says when).
        """
        y0 = np.ascontiguousarray(y0, dtype=float)
        qa = np.ascontiguousarray(qa, dtype=float)
        qda = np.ascontiguousarray(qda, dtype=float)
        qdda = np.ascontiguousarray(qdda, dtype=float)
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f'dt_s must be finite and > 0, got {dt_s}')
        rows = qa.shape[0]
        if rows < 3 or rows % 2 == 0 or qa.shape != qda.shape or qa.shape != qdda.shape:
            raise ValueError('joint arrays must share a shape (2K+1, n_joints), K >= 1')
        if qa.shape[1] != self.model.n_joints or y0.shape != (12,):
            raise ValueError('shape mismatch between the model and y0 / joint arrays')
        for name, arr in (('y0', y0), ('qa', qa), ('qda', qda), ('qdda', qdda)):
            _check_finite(name, arr)
        n_steps = (rows - 1) // 2
        out_y = np.empty((n_steps + 1, 12))
        out_tau = np.empty((n_steps + 1, self.model.n_joints))
        out_contact = np.empty((n_steps + 1, self.model.n_links, 3))
        chart = self._identity if base is None else np.ascontiguousarray(base, dtype=float)
        if self.backend == 'numpy':
            return self._integrate_numpy(t0_s, y0, qa, qda, qdda, dt_s, chart)
        limit = math.inf if rechart_roll_rad is None else float(rechart_roll_rad)
        charts = [chart]
        chart_of_row = np.zeros(n_steps + 1, dtype=np.int64)
        worst = math.inf
        start = 0
        y = y0
        while start < n_steps:
            stop = min(n_steps, start + chunk_steps)
            r0, r1 = 2 * start, 2 * stop + 1
            oy = out_y[start:stop + 1]
            ot = out_tau[start:stop + 1]
            oc = out_contact[start:stop + 1]
            kind, k, pivot = fast.rk4_run(
                self._dh, self._prism, self._lf, self._par, chart, y, qa[r0:r1], qda[r0:r1],
                qdda[r0:r1], dt_s, self.pivot_tol, limit, oy, ot, oc, self._q, self._qd,
                self._mass, self._h, self._g, self._f, self._contact, self._rot, self._pos,
                self._axes, self._vel, self._acc, self._fvec, self._chol)
            if kind == 1:
                step = start + k
                q = np.concatenate((out_y[max(step - 1, 0), :6], qa[min(2 * step, rows - 1)]))
                raise singular_error(self._mass, q, pivot, self.pivot_tol,
                                     when=f' at t = {t0_s + step * dt_s:.6g} s')
            worst = min(worst, pivot)
            if kind == 2:  # row start + k is written; continue from it in a new chart
                step = start + k
                chart, y = rechart(chart, out_y[step])
                charts.append(chart)
                chart_of_row[step:] = len(charts) - 1
                start = step
                continue
            y = out_y[stop].copy()
            start = stop
            if progress is not None:
                progress(stop)
        t = t0_s + dt_s * np.arange(n_steps + 1)
        return IntegratedRun(t=t, vsop=out_y[:, :6], vsop_rate=out_y[:, 6:], tau=out_tau,
                          contact=out_contact, min_pivot=float(worst), chart=chart_of_row,
                          charts=tuple(charts))

    def _integrate_numpy(self, t0_s, y0, qa, qda, qdda, dt_s, chart) -> IntegratedRun:
        n_steps = (qa.shape[0] - 1) // 2
        out_y = np.empty((n_steps + 1, 12))
        out_tau = np.empty((n_steps + 1, self.model.n_joints))
        out_contact = np.empty((n_steps + 1, self.model.n_links, 3))
        worst = math.inf

        def rate(y, row):
            q = np.concatenate((y[:6], qa[row]))
            qd = np.concatenate((y[6:], qda[row]))
            res = self.mixed(q, qd, qdda[row], chart)
            return np.concatenate((y[6:], res.qdd_vsop)), res

        y = y0.copy()
        for k in range(n_steps + 1):
            k1, res = rate(y, 2 * k)
            worst = min(worst, res.pivot)
            out_y[k] = y
            out_tau[k] = res.tau
            out_contact[k] = reference.terms(self.model, np.concatenate((y[:6], qa[2 * k])),
                                             np.concatenate((y[6:], qda[2 * k])),
                                             chart).contact
            if k == n_steps:
                break
            k2, _ = rate(y + 0.5 * dt_s * k1, 2 * k + 1)
            k3, _ = rate(y + 0.5 * dt_s * k2, 2 * k + 1)
            k4, _ = rate(y + dt_s * k3, 2 * k + 2)
            y = y + dt_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = t0_s + dt_s * np.arange(n_steps + 1)
        return IntegratedRun(t=t, vsop=out_y[:, :6], vsop_rate=out_y[:, 6:], tau=out_tau,
                          contact=out_contact, min_pivot=float(worst),
                          chart=np.zeros(n_steps + 1, dtype=np.int64), charts=(chart,))

    def _check_shapes(self, q, qd):
        nd = self.model.n_dof
        if q.shape != (nd,) or qd.shape != (nd,):
            raise ValueError(f'q and qd must have shape ({nd},), got {q.shape}, {qd.shape}')


def solve_mixed_numpy(t: Terms, qdd_joints: np.ndarray, q: np.ndarray,
                      pivot_tol: float = PIVOT_TOL) -> Mixed:
    """Eqs. 18-19 with numpy (reference for the compiled :func:`fast.solve_mixed`)."""
    b = t.H + t.G + t.F
    mu = t.M[:N_VSOP, :N_VSOP]
    scale = 1.0 / np.sqrt(np.diag(mu))
    scaled = mu * np.outer(scale, scale)
    try:
        chol = np.linalg.cholesky(scaled)
    except np.linalg.LinAlgError as exc:
        raise singular_error(t.M, q, -1.0, pivot_tol) from exc
    pivot = float(np.min(np.diag(chol)) ** 2)
    if not pivot >= pivot_tol:
        raise singular_error(t.M, q, pivot, pivot_tol)
    rhs = -(t.M[:N_VSOP, N_VSOP:] @ qdd_joints + b[:N_VSOP])
    y = np.linalg.solve(chol, rhs * scale)
    qdd_vsop = np.linalg.solve(chol.T, y) * scale
    tau = t.M[N_VSOP:, :N_VSOP] @ qdd_vsop + t.M[N_VSOP:, N_VSOP:] @ qdd_joints + b[N_VSOP:]
    return Mixed(qdd_vsop, tau, pivot)


def singular_error(mass: np.ndarray, q: np.ndarray, pivot: float, tol: float,
                   when: str = '') -> SingularVSOPBlock:
    """A :class:`SingularVSOPBlock` naming the condition number and the VSOP angles."""
    block = np.asarray(mass)[:N_VSOP, :N_VSOP]
    with np.errstate(all='ignore'):
        try:
            cond = float(np.linalg.cond(block))
        except np.linalg.LinAlgError:
            cond = math.inf
    angles = np.degrees(np.asarray(q)[3:6])
    return SingularVSOPBlock(
        f'VSOP block of M is singular or ill-conditioned{when}: scaled Cholesky pivot '
        f'{pivot:.3g} < {tol:.3g}, condition number {cond:.3g}; VSOP angles (yaw, roll, pitch) '
        f'= ({angles[0]:.2f}, {angles[1]:.2f}, {angles[2]:.2f}) deg (the block loses rank at '
        f'roll = +/-90 deg: gimbal lock of the Euler sequence)')

"""Robust weighted least squares of the ground constants on a replayed recording.

Residuals (each divided by its sensor's sigma, :class:`~.recording.SensorNoise`), over the
valid span only (after the start transient, outside fault windows):

- joint torque: model ``tau_j(t)`` minus the measured effort, every effort sample and joint;
- normal force: the model's vertical ground force on link ``k`` minus the measured one (the
  link's load-cell force turned to the vertical with the model's link orientation);
- body motion: the tail's mean planar velocity over consecutive windows, model minus measured
  (the measured one turned into the model's frame by the yaw difference at the first window).

Parameters are fitted as logarithms (always positive, steps relative) by Levenberg-Marquardt
with a forward-difference Jacobian (scipy is not a dependency of this stack; Broyden rank-one
updates between fresh Jacobians, and convergence only declared on a fresh one), robustified by
iteratively reweighted least squares with the soft-L1 loss ``rho(z) = 2 (sqrt(1 + z) - 1)`` on
``z = (r / f)^2`` (``f`` = :data:`DEFAULT_LOSS_SCALE` sigmas): a residual of many sigmas (a
torque spike at a touch-down, a load-cell glitch) pulls linearly, not quadratically. The
covariance of the log-parameters is ``s^2 (J^T W J)^-1`` at the optimum with ``s^2`` the
robust weighted residual sum of squares over ``m - p`` (the scale of the misfit, which for a
model of the wrong form is far above 1 and widens the intervals accordingly).

Balancing the blocks (``balance_blocks``, default on): the sensors' sigmas weigh samples
*within* a block, but between blocks a model of the wrong form (point contacts at the CGs
against shells, no gear friction) misfits by far more than any sensor's noise, and a block
whose misfit is 40 sigmas (the load cells: 0.08 N of noise, 3 N of misfit) would decide the
fit alone. Each block is therefore divided once more by ``max(1, its RMS at the start)``:
its effective sigma is the larger of the sensor's noise and the model's misfit with the
starting constants. On data the model can explain (the synthetic tests) this changes the
weights but not the optimum.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
import math
import os
import time

import numpy as np

from fumsnake_dynamics.identification.errors import NotEnoughData, ReplayFailed
from fumsnake_dynamics.identification.recording import (
    DEFAULT_MOTION_WINDOW_S,
    DEFAULT_TRANSIENT_S,
    Recording,
    SensorNoise,
)
from fumsnake_dynamics.identification.replay import (
    DEFAULT_SETTLE_S,
    Replay,
    joint_grid,
    replay,
)
from fumsnake_dynamics.model import SnakeModel

#: Fitted ground fields for each friction law (the GroundParams field names).
PARAMETERS = {
    'viscous': ('stiffness_n_m', 'damping_n_s_m', 'friction_tangential_s_m',
                'friction_normal_s_m'),
    'coulomb': ('stiffness_n_m', 'damping_n_s_m', 'coulomb_tangential', 'coulomb_normal'),
    'both': ('stiffness_n_m', 'damping_n_s_m', 'friction_tangential_s_m',
             'friction_normal_s_m', 'coulomb_tangential', 'coulomb_normal'),
}
#: Short names for reports.
SYMBOLS = {'stiffness_n_m': 'k', 'damping_n_s_m': 'd', 'friction_tangential_s_m': 'C_t',
           'friction_normal_s_m': 'C_n', 'coulomb_tangential': 'mu_t',
           'coulomb_normal': 'mu_n'}
UNITS = {'stiffness_n_m': 'N/m', 'damping_n_s_m': 'N s/m', 'friction_tangential_s_m': 's/m',
         'friction_normal_s_m': 's/m', 'coulomb_tangential': '', 'coulomb_normal': ''}
#: Starting Coulomb coefficients when the config has none (a typical dry floor).
DEFAULT_START_MU = (0.3, 0.5)
DEFAULT_LOSS_SCALE = 3.0
DEFAULT_MAX_ITERATIONS = 20
#: The fit's integrator step, s: RK4 at 2 ms is stable (the ground's stiffest mode, sqrt(k / m)
#: ~ 100 rad/s, needs < 28 ms), within 0.3 % (RMS torque) of 1 ms on the gaits, twice as fast.
DEFAULT_FIT_DT_S = 2e-3
#: Forward-difference step of the Jacobian, in log-parameter (a 0.1 % change).
DEFAULT_JACOBIAN_STEP = 1e-3
#: Stop when the relative decrease of the robust cost falls below this.
DEFAULT_COST_TOL = 1e-4
#: Stop when the largest log-parameter step falls below this.
DEFAULT_STEP_TOL = 1e-4
#: A finite-difference Jacobian every this many accepted steps; Broyden's rank-one updates
#: in between (each finite-difference Jacobian costs one replay per parameter).
DEFAULT_REFRESH_EVERY = 3
#: Bounds of every log-parameter step (a factor of e^1 at most per iteration).
MAX_LOG_STEP = 1.0


@dataclass(frozen=True)
class FitSettings:
    """How the fit runs (defaults documented in the module and in docs/dynamics.md)."""

    friction: str = 'viscous'
    transient_s: float = DEFAULT_TRANSIENT_S
    motion_window_s: float = DEFAULT_MOTION_WINDOW_S
    dt_s: float = DEFAULT_FIT_DT_S
    settle_s: float = DEFAULT_SETTLE_S
    loss_scale: float = DEFAULT_LOSS_SCALE
    max_iterations: int = DEFAULT_MAX_ITERATIONS
    jacobian_step: float = DEFAULT_JACOBIAN_STEP
    cost_tol: float = DEFAULT_COST_TOL
    step_tol: float = DEFAULT_STEP_TOL
    use_torque: bool = True
    use_normal: bool = True
    use_motion: bool = True
    balance_blocks: bool = True
    refresh_every: int = DEFAULT_REFRESH_EVERY
    threads: int = 0              # 0: one per CPU (the Jacobian's replays run in parallel)

    def __post_init__(self):
        if self.friction not in PARAMETERS:
            raise ValueError(f'friction must be one of {tuple(PARAMETERS)}, '
                             f'got {self.friction!r}')


@dataclass
class Residuals:
    """Weighted residual blocks of one replay (each ``(model - measured) / sigma``)."""

    torque: np.ndarray            # (E', J) at the valid effort samples
    normal: list                  # per link: (W'_k,)
    motion: np.ndarray            # (n_windows, 2)
    raw_torque_nm: np.ndarray     # (E', J) model - measured, N m

    def block_rms(self) -> dict:
        """RMS (in sigmas) of each block: ``torque``, ``normal``, ``motion``."""
        normal = np.concatenate(self.normal) if self.normal else np.zeros(0)
        return {name: float(np.sqrt(np.mean(b * b))) if b.size else 0.0
                for name, b in (('torque', self.torque), ('normal', normal),
                                ('motion', self.motion))}

    def vector(self, settings: FitSettings, scales: dict | None = None) -> np.ndarray:
        scales = scales or {}
        parts = []
        if settings.use_torque:
            parts.append(self.torque.ravel() / scales.get('torque', 1.0))
        if settings.use_normal:
            parts.extend(b / scales.get('normal', 1.0) for b in self.normal)
        if settings.use_motion:
            parts.append(self.motion.ravel() / scales.get('motion', 1.0))
        return np.concatenate(parts) if parts else np.zeros(0)


@dataclass
class Motion:
    """Body motion over the valid span: model and measured displacement (model frame)."""

    model_m: np.ndarray           # (2,)
    measured_m: np.ndarray        # (2,)
    duration_s: float

    @property
    def angle_error_deg(self) -> float:
        a, b = self.model_m, self.measured_m
        return math.degrees(math.atan2(a[0] * b[1] - a[1] * b[0], a @ b))

    @property
    def model_speed_m_s(self) -> float:
        return float(np.linalg.norm(self.model_m) / self.duration_s)

    @property
    def measured_speed_m_s(self) -> float:
        return float(np.linalg.norm(self.measured_m) / self.duration_s)

    @property
    def speed_error(self) -> float:
        """Relative: model / measured - 1."""
        return self.model_speed_m_s / self.measured_speed_m_s - 1.0


@dataclass
class FitResult:
    friction: str
    names: tuple                  # fitted ground fields
    start: dict                   # ground field -> starting value
    values: dict                  # ground field -> fitted value
    ci95: dict                    # ground field -> (low, high)
    rel_sigma: dict               # ground field -> standard error of log(value) (~ relative)
    ground: dict                  # the whole fitted ground (GroundParams fields) for configs
    cost_start: float
    cost: float
    iterations: int
    evaluations: int
    elapsed_s: float
    s2: float
    n_residuals: int
    block_scales: dict            # the blocks' balancing divisors (1 = the sensor's sigma)
    rms_config_nm: np.ndarray     # (J,) torque residual RMS of the input model as it is
    motion_config: Motion | None
    rms_start_nm: np.ndarray      # (J,) torque residual RMS with the starting constants
    rms_nm: np.ndarray            # (J,) ... with the fitted ones
    motion_start: Motion | None
    motion: Motion | None
    replay_config: Replay = field(repr=False)
    replay_start: Replay = field(repr=False)
    replay: Replay = field(repr=False)
    history: list = field(default_factory=list, repr=False)


def residuals(rep: Replay, recording: Recording, noise: SensorNoise,
              settings: FitSettings) -> tuple[Residuals, Motion | None]:
    """The weighted residual blocks of a replay against the recording."""
    valid_e = recording.valid(recording.t_effort_s, transient_s=settings.transient_s)
    t_e = recording.t_effort_s[valid_e]
    measured = recording.effort_nm[valid_e]
    raw = rep.at(t_e, rep.tau) - measured
    raw = np.where(np.isfinite(raw), raw, 0.0)
    torque = raw / noise.effort_sigma_nm
    normal = []
    for k, (t_w, forces) in enumerate(recording.link_forces):
        if len(t_w) == 0:
            normal.append(np.zeros(0))
            continue
        ok = recording.valid(t_w, transient_s=settings.transient_s) & np.all(
            np.isfinite(forces), axis=1)
        up = rep.at(t_w[ok], rep.up_in_link[:, k, :])
        meas = np.einsum('ij,ij->i', up, forces[ok])
        model = rep.at(t_w[ok], rep.normal[:, k])
        normal.append((model - meas) / noise.normal_sigma_n(np.maximum(meas, 0.0)))
    motion_res, motion = _motion(rep, recording, noise, settings)
    return Residuals(torque, normal, motion_res, raw), motion


def _motion(rep: Replay, recording: Recording, noise: SensorNoise, settings: FitSettings):
    if recording.t_pose_s is None or len(recording.t_pose_s) < 2:
        return np.zeros((0, 2)), None
    start = recording.start_s + settings.transient_s
    end = min(recording.end_s, float(recording.t_pose_s[-1]))
    n = int((end - start) // settings.motion_window_s)
    if n < 1:
        return np.zeros((0, 2)), None
    edges = start + settings.motion_window_s * np.arange(n + 1)
    meas_xy = np.column_stack([np.interp(edges, recording.t_pose_s, recording.pose_xy_m[:, i])
                               for i in range(2)])
    yaw_meas = np.interp(edges[0], recording.t_pose_s, np.unwrap(recording.pose_yaw_rad))
    model_xy = rep.at(edges, rep.tail_xy)
    yaw_model = float(rep.at(np.array([edges[0]]), np.unwrap(rep.tail_yaw))[0])
    turn = yaw_model - yaw_meas
    c, s = math.cos(turn), math.sin(turn)
    rot = np.array([[c, -s], [s, c]])
    meas_in_model = (meas_xy - meas_xy[0]) @ rot.T
    model_rel = model_xy - model_xy[0]
    v_model = np.diff(model_rel, axis=0) / settings.motion_window_s
    v_meas = np.diff(meas_in_model, axis=0) / settings.motion_window_s
    bad = np.zeros(n, dtype=bool)
    for a, b in recording.excluded_s:
        bad |= (edges[1:] >= a) & (edges[:-1] <= b)
    res = (v_model - v_meas)[~bad] / noise.motion_sigma_m_s
    return res, Motion(model_rel[-1], meas_in_model[-1], float(edges[-1] - edges[0]))


def rms_per_joint(res: Residuals) -> np.ndarray:
    return np.sqrt(np.mean(res.raw_torque_nm ** 2, axis=0))


def _robust(r: np.ndarray, scale: float) -> tuple[float, np.ndarray]:
    """Soft-L1 cost ``sum f^2 rho((r/f)^2)`` and the IRLS weights ``rho'``."""
    z = (r / scale) ** 2
    root = np.sqrt(1.0 + z)
    return float(np.sum(2.0 * scale * scale * (root - 1.0))), 1.0 / root


def start_ground(model: SnakeModel, friction: str) -> dict:
    """The model's ground as the fit's start: its constants, the chosen law, and
    :data:`DEFAULT_START_MU` for Coulomb coefficients it does not have."""
    g = model.ground
    out = {name: getattr(g, name) for name in g.__dataclass_fields__}
    out['friction'] = friction
    for name, default in zip(('coulomb_tangential', 'coulomb_normal'), DEFAULT_START_MU,
                             strict=True):
        if friction != 'viscous' and out[name] <= 0.0:
            out[name] = default
    return out


def fit(model: SnakeModel, recording: Recording, noise: SensorNoise,
        settings: FitSettings = FitSettings(), *, progress=None) -> FitResult:
    """Fit the ground constants of ``settings.friction``'s law to ``recording``.

    ``model``'s ground is the start (its missing Coulomb coefficients from
    :data:`DEFAULT_START_MU`). ``progress(iteration, cost, values)`` is called per iteration.

    Raises:
        NotEnoughData: no residual left in the valid span.
        ReplayFailed: the starting constants cannot replay the commands.
    """
    began = time.perf_counter()
    names = PARAMETERS[settings.friction]
    ground0 = start_ground(model, settings.friction)
    x = np.log(np.array([ground0[n] for n in names]))
    evaluations = 0
    grid = joint_grid(recording, settings.dt_s)

    def evaluate(xv):
        nonlocal evaluations
        evaluations += 1
        g = dict(ground0)
        g.update({n: float(v) for n, v in zip(names, np.exp(xv), strict=True)})
        rep = replay(model.with_ground(**g), recording, dt_s=settings.dt_s,
                     settle_s=settings.settle_s, grid=grid)
        res, motion = residuals(rep, recording, noise, settings)
        return rep, res, motion

    scales: dict = {}
    threads = settings.threads or os.cpu_count() or 1
    pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
    try:
        rep0, res0, motion0 = evaluate(x)
        if settings.balance_blocks:
            scales.update({k: max(1.0, v) for k, v in res0.block_rms().items()})
        r = res0.vector(settings, scales)
        if r.size < len(names):
            raise NotEnoughData(f'{r.size} residuals in the valid span for {len(names)} '
                                f'parameters (is the recording longer than the '
                                f'{settings.transient_s:g} s start transient?)')
        cost, w = _robust(r, settings.loss_scale)
        cost_start = cost
        as_configured = {n: getattr(model.ground, n) for n in model.ground.__dataclass_fields__}
        if as_configured == {n: ground0[n] for n in as_configured}:
            rep_config, res_config, motion_config = rep0, res0, motion0
        else:  # the input model's own law and constants (e.g. the paper's viscous ground)
            rep_config = replay(model, recording, dt_s=settings.dt_s,
                                settle_s=settings.settle_s, grid=grid)
            res_config, motion_config = residuals(rep_config, recording, noise, settings)
        lam = 1e-3
        history = [(0, cost, np.exp(x))]
        rep, res, motion = rep0, res0, motion0
        iteration = 0
        jac = None
        exact = False        # jac is a finite-difference Jacobian at x (not Broyden's)
        updates = 0          # Broyden updates since the last finite-difference Jacobian
        for iteration in range(1, settings.max_iterations + 1):
            if jac is None or updates >= settings.refresh_every:
                jac = _jacobian(evaluate, x, r, settings, pool, scales)
                exact, updates = True, 0
            sw = np.sqrt(w)
            jw = jac * sw[:, None]
            rw = r * sw
            jtj = jw.T @ jw
            g = jw.T @ rw
            improved, decrease, step = False, 0.0, np.zeros_like(x)
            for _ in range(8 if exact else 3):
                a = jtj + lam * np.diag(np.maximum(np.diag(jtj), 1e-12))
                try:
                    step = np.clip(-np.linalg.solve(a, g), -MAX_LOG_STEP, MAX_LOG_STEP)
                    trial = evaluate(x + step)
                except (np.linalg.LinAlgError, ReplayFailed):
                    lam *= 10.0
                    continue
                r_new = trial[1].vector(settings, scales)
                cost_new, w_new = _robust(r_new, settings.loss_scale)
                if cost_new < cost:
                    improved = True
                    decrease = (cost - cost_new) / max(cost, 1e-300)
                    # Broyden's rank-one update: the next iterations reuse the Jacobian
                    jac = jac + np.outer(r_new - r - jac @ step, step) / (step @ step)
                    updates += 1
                    x = x + step
                    rep, res, motion = trial
                    r, cost, w = r_new, cost_new, w_new
                    lam = max(lam / 3.0, 1e-9)
                    break
                lam *= 10.0
            history.append((iteration, cost, np.exp(x)))
            if progress is not None:
                progress(iteration, cost, dict(zip(names, np.exp(x), strict=True)))
            small = improved and (decrease < settings.cost_tol
                                  or np.max(np.abs(step)) < settings.step_tol)
            if exact and (small or not improved):
                break        # converged (or stuck) with an exact Jacobian
            if small or not improved:
                updates = settings.refresh_every   # check with an exact Jacobian first
            exact = False
        jac = _jacobian(evaluate, x, r, settings, pool, scales)
    finally:
        if pool is not None:
            pool.shutdown()
    sw = np.sqrt(w)
    jw = jac * sw[:, None]
    m, p = r.size, len(names)
    s2 = 2.0 * cost / max(m - p, 1)
    try:
        cov = s2 * np.linalg.inv(jw.T @ jw)
        sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sigma = np.full(p, np.inf)
    values = dict(zip(names, np.exp(x), strict=True))
    ground = dict(ground0)
    ground.update({n: float(v) for n, v in values.items()})
    return FitResult(
        friction=settings.friction, names=names,
        start={n: ground0[n] for n in names}, values={n: float(v) for n, v in values.items()},
        ci95={n: (_exp(xi - 1.96 * si), _exp(xi + 1.96 * si))
              for n, xi, si in zip(names, x, sigma, strict=True)},
        rel_sigma={n: float(si) for n, si in zip(names, sigma, strict=True)},
        ground=ground, block_scales=dict(scales), cost_start=cost_start, cost=cost,
        iterations=iteration,
        evaluations=evaluations, elapsed_s=time.perf_counter() - began, s2=s2, n_residuals=m,
        rms_config_nm=rms_per_joint(res_config), motion_config=motion_config,
        rms_start_nm=rms_per_joint(res0), rms_nm=rms_per_joint(res),
        motion_start=motion0, motion=motion, replay_config=rep_config, replay_start=rep0,
        replay=rep, history=history)


def _exp(x: float) -> float:
    return math.exp(x) if x < 700.0 else math.inf


def _jacobian(evaluate, x, r, settings: FitSettings, pool, scales) -> np.ndarray:
    """Forward differences in log-parameters (columns replayed in parallel)."""
    h = settings.jacobian_step

    def column(i):
        xi = x.copy()
        xi[i] += h
        return (evaluate(xi)[1].vector(settings, scales) - r) / h

    if pool is None:
        cols = [column(i) for i in range(len(x))]
    else:
        cols = list(pool.map(column, range(len(x))))
    return np.column_stack(cols)


def evaluate_ground(model: SnakeModel, recording: Recording, noise: SensorNoise,
                    settings: FitSettings = FitSettings()) -> tuple[Residuals, Motion | None]:
    """The residuals of ``model`` as it is (e.g. a fitted model on a held-out recording)."""
    rep = replay(model, recording, dt_s=settings.dt_s, settle_s=settings.settle_s)
    return residuals(rep, recording, noise, settings)

"""Torque governor: the largest gait amplitude scale that keeps every servo inside its budget.

Pure (no rclpy): the dynamics node feeds it the model's predictions and applies its decisions
through the gait node's parameters (docs/dynamics.md, "The torque governor").

The budget of joint ``j`` (N·m) is ``torque_fraction * available_stall_torque`` less what the
servo measured beyond the prediction (``|measured - predicted| - residual_margin_nm`` when
positive): an unexpected load (an obstacle, a payload) uses up budget the model cannot see.
A candidate gait fits when, over the model's prediction of it,

- every joint's peak ``|tau|`` after the blend is within its budget, and
- every joint's I²t heating (the over-current monitor's thermal state: 1 = running at the
  continuous rating) ``heating_horizon_s`` ahead stays at or below ``heating_level``. The heating
  is integrated exactly over the predicted torques and continued beyond them with their mean
  square, so a cold servo may run above its continuous rating for a while, a hot one must cool.

The candidates are the requested gait with both amplitudes times a scale ``s``: amplitude, not
frequency, because the torques of a sidewinding body are mostly those of lifting and pushing it
(docs/dynamics.md measures, on the plant, the peak falling 29 % at 0.6 x amplitude and 5 % at
0.6 x frequency), so a frequency cut costs speed and buys almost no torque. The largest fitting
scale is found by regula falsi (Illinois) on the worst joint's use of its budget, bracketed and
stopped at ``tolerance``: the same answer as a bisection to that tolerance in about half the
model runs (:func:`largest_scale`).

:class:`Governor` turns the fitting scale into the scale the robot runs: down at once (the gait
node blends to it), back up only when the fitting scale has stayed at least ``give_back_step``
above the running one for ``give_back_hold_s`` (cooling, the obstacle gone), never above 1 (the
user's request) and never below ``min_scale``. When the model cannot answer it holds the scale it
runs and says why.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
import math

import numpy as np

from fumsnake_dynamics.model import simulation as sim
from fumsnake_gait.gait import GaitParams
from fumsnake_nodekit.checks import require_positive

#: The gait parameters the governor scales (degrees; the gait node's names).
SCALED_PARAMETERS = ('amplitude_h_deg', 'amplitude_v_deg')


#: The heating budget's margin below the winding's temperature limit, K: governed on the whole
#: simulated robot the windings peaked up to 1.8 K above the level's steady temperature (76.5 to
#: 76.8 °C at the level of 75 °C, on the three cases of scripts/governor_defaults.py: blends,
#: and the second between two judgements); 4 K leaves that and as much again below the alarm.
#: (5 K, the first choice, from a 2.2 K lag seen before the gait mirror was refitted live, cost
#: the loaded robot on the grippy floor 22 % of the speed a 3 K margin gave.)
HEATING_MARGIN_K = 4.0


class GovernorError(ValueError):
    """A governor setting or input is invalid."""


def default_budget(servo_model) -> tuple[float, float]:
    """The governor's default budgets for a robot config's ``servo_model``, each from the
    rating of what it protects: (torque fraction, heating level).

    - Peaks: the servo's peak rating (``peak_torque_fraction``, 0.8 of the available stall
      torque for the RX-64: above it the over-current monitor reports ERROR). A walking robot's
      peaks always pass the continuous rating (0.2); the continuous rating is what the heating
      budget protects, over time.
    - Heating: the I²t level whose steady winding temperature is the servo's temperature limit
      less :data:`HEATING_MARGIN_K` (``servo_model.heating_level_for``): 2.07 for the RX-64
      (76 °C at 25 °C ambient; the overheating alarm is at 80 °C, level 2.24).
    """
    return (servo_model.peak_torque_fraction,
            servo_model.heating_level_for(servo_model.temperature_limit_c - HEATING_MARGIN_K))


@dataclass(frozen=True)
class GovernorSettings:
    """The budget and how the governor moves within it (validated)."""

    torque_fraction: float            # of the available stall torque: each joint's peak budget
    heating_level: float = 1.0        # I²t load not to exceed heating_horizon_s ahead
    residual_margin_nm: float = 0.5   # measured - predicted tolerated before a budget shrinks
    heating_horizon_s: float = 10.0   # how far ahead the heating is judged, s
    min_scale: float = 0.2            # never below this fraction of the requested amplitude
    tolerance: float = 0.02           # scale resolution of the search
    give_back_step: float = 0.05      # raise only for at least this much more scale ...
    give_back_hold_s: float = 5.0     # ... that has fitted for this long, s

    def __post_init__(self):
        for name in ('torque_fraction', 'heating_level', 'residual_margin_nm',
                     'heating_horizon_s', 'min_scale', 'tolerance', 'give_back_step',
                     'give_back_hold_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise GovernorError(f'{name} must be a finite number, got {value!r}')
            object.__setattr__(self, name, float(value))
        positive = ('torque_fraction', 'heating_level', 'heating_horizon_s', 'min_scale',
                    'tolerance')
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise GovernorError(f'{name} must be > 0, got {getattr(self, name)}')
        for name in ('residual_margin_nm', 'give_back_step', 'give_back_hold_s'):
            if getattr(self, name) < 0.0:
                raise GovernorError(f'{name} must be >= 0, got {getattr(self, name)}')
        if self.torque_fraction > 1.0:
            raise GovernorError(f'torque_fraction must be <= 1, got {self.torque_fraction}')
        if not self.min_scale < 1.0:
            raise GovernorError(f'min_scale must be < 1, got {self.min_scale}')
        if not self.tolerance < 1.0 - self.min_scale:
            raise GovernorError('tolerance must be smaller than 1 - min_scale')


def budgets_nm(available_torque_nm: float, torque_fraction: float, residual_nm,
               residual_margin_nm: float) -> np.ndarray:
    """Each joint's peak torque budget (N·m): the fraction of the available torque, less the
    measured excess over the prediction beyond the margin (NaN residual: no excess known)."""
    residual = np.abs(np.asarray(residual_nm, dtype=float))
    excess = np.where(np.isfinite(residual), np.maximum(residual - residual_margin_nm, 0.0), 0.0)
    return np.maximum(torque_fraction * available_torque_nm - excess, 0.0)


def heating_after(thermal_now, tau_nm, dt_s: float, *, continuous_torque_nm: float,
                  time_constant_s: float, horizon_s: float, extra_drive=0.0) -> np.ndarray:
    """The I²t thermal state ``horizon_s`` from now per joint.

    Integrated exactly (as :class:`~fumsnake_dynamics.monitor.OverCurrentMonitor` does) over
    ``tau_nm`` (samples ``dt_s`` apart, shape ``(n_samples, n_joints)``), then, for the rest of
    the horizon, driven by the samples' mean square. A horizon shorter than the samples ends
    within them. ``extra_drive`` (per joint, in units of the continuous rating squared) is added
    to every sample's drive: the heat the servos measured beyond the model's
    (:meth:`MeasuredLoad.unexplained_drive`).
    """
    tau = np.atleast_2d(np.asarray(tau_nm, dtype=float))
    drive = (tau / continuous_torque_nm) ** 2 + np.asarray(extra_drive, dtype=float)
    n_used = min(len(drive), max(1, int(round(horizon_s / dt_s))))
    decay = math.exp(-dt_s / time_constant_s)
    # x_n = x_0 d^n + (1 - d) sum_k drive_k d^(n-1-k), summed without a Python loop
    weights = decay ** np.arange(n_used - 1, -1, -1, dtype=float)
    x = np.asarray(thermal_now, dtype=float) * decay ** n_used \
        + (1.0 - decay) * (weights @ drive[:n_used])
    rest_s = horizon_s - n_used * dt_s
    if rest_s > 0.0:
        steady = drive.mean(axis=0)
        keep = math.exp(-rest_s / time_constant_s)
        x = x * keep + steady * (1.0 - keep)
    return x


@dataclass(frozen=True)
class Verdict:
    """How a candidate gait uses its budget, per joint."""

    scale: float
    peak_nm: np.ndarray        # largest |tau| after the blend
    heating: np.ndarray        # I²t state heating_horizon_s ahead
    budget_nm: np.ndarray      # the peak budget it was judged against
    use: np.ndarray            # max(peak / budget, heating / heating_level): <= 1 fits

    @property
    def fits(self) -> bool:
        return bool(np.all(self.use <= 1.0))

    @property
    def worst_joint(self) -> int:
        return int(np.argmax(self.use))


def judge(scale: float, tau_nm, dt_s: float, *, steady_from: int, budgets: np.ndarray,
          thermal_now, continuous_torque_nm: float, time_constant_s: float,
          settings: GovernorSettings, extra_drive=0.0) -> Verdict:
    """The verdict on a predicted torque series (``(n_samples, n_joints)``, ``dt_s`` apart);
    peaks are taken from sample ``steady_from`` on (the blend before it is what runs now)."""
    tau = np.atleast_2d(np.asarray(tau_nm, dtype=float))
    if not np.all(np.isfinite(tau)):
        raise GovernorError('the predicted torques are not finite')
    steady = tau[min(max(steady_from, 0), len(tau) - 1):]
    peak = np.max(np.abs(steady), axis=0)
    heat = heating_after(thermal_now, tau, dt_s, continuous_torque_nm=continuous_torque_nm,
                         time_constant_s=time_constant_s, horizon_s=settings.heating_horizon_s,
                         extra_drive=extra_drive)
    with np.errstate(divide='ignore', invalid='ignore'):
        peak_use = np.where(budgets > 0.0, peak / budgets, np.inf)
    use = np.maximum(peak_use, heat / settings.heating_level)
    return Verdict(scale, peak, heat, np.asarray(budgets, dtype=float), use)


@dataclass(frozen=True)
class Search:
    """The answer of :func:`largest_scale`."""

    scale: float                 # the largest fitting scale found (min_scale if none fits)
    verdict: Verdict | None      # the verdict at that scale (None: min_scale was not run)
    evaluations: int
    fits: bool                   # False: not even min_scale fits


def _use(verdict: Verdict) -> float:
    return float(np.max(verdict.use)) - 1.0


def _bracket(evaluate, settings: GovernorSettings, lo_s: float, lo_g: float,
             lo_v: Verdict | None, hi_s: float, hi_g: float, runs: int) -> Search:
    """Regula falsi (Illinois) inside ``[lo_s fits, hi_s does not]`` down to ``tolerance``."""
    side = 0
    step = settings.tolerance / 2.0
    while hi_s - lo_s > settings.tolerance:
        guess = lo_s - lo_g * (hi_s - lo_s) / (hi_g - lo_g)
        # every guess inside the bracket, at least half a tolerance from both ends
        guess = min(max(guess, lo_s + step), hi_s - step)
        verdict = evaluate(guess)
        runs += 1
        value = _use(verdict)
        if value <= 0.0:
            lo_s, lo_g, lo_v = guess, value, verdict
            if side == -1:
                hi_g /= 2.0      # Illinois: the same end moved twice, halve the other's weight
            side = -1
        else:
            hi_s, hi_g = guess, value
            if side == 1:
                lo_g /= 2.0
            side = 1
    if lo_v is None:             # nothing above min_scale fits: run it to say how it does
        lo_v = evaluate(lo_s)
        return Search(lo_s, lo_v, runs + 1, lo_v.fits)
    return Search(lo_s, lo_v, runs, True)


def largest_scale(evaluate: Callable[[float], Verdict], settings: GovernorSettings) -> Search:
    """The largest scale in ``[min_scale, 1]`` whose verdict fits, to ``tolerance``.

    Assumes the budget use grows with the scale (true of the torques of lifting and pushing; a
    non-monotonic model gives one of the fitting boundaries). Regula falsi with the Illinois
    rule on ``g(s) = max use - 1`` inside the bracket ``[fitting, not fitting]``, which stops
    when the bracket is ``tolerance`` wide; before ``min_scale`` is run its use is taken as 0
    (the first guess is then the linear one). One model run when the request fits.
    """
    top = evaluate(1.0)
    if top.fits:
        return Search(1.0, top, 1, True)
    return _bracket(evaluate, settings, settings.min_scale, -1.0, None, 1.0, _use(top), 1)


def rejudge(evaluate: Callable[[float], Verdict], settings: GovernorSettings,
            running: float) -> Search:
    """The periodic check of the running scale, cheap while nothing changes.

    The running scale no longer fits: search below it. It fits: one more run a
    ``give_back_step`` above it (capped at 1); that fits too: search the largest above it.
    So a steady budget costs one or two model runs, a change a search.
    """
    running = min(max(running, settings.min_scale), 1.0)
    now = evaluate(running)
    if not now.fits:
        if running <= settings.min_scale + 1e-12:
            return Search(running, now, 1, False)
        return _bracket(evaluate, settings, settings.min_scale, -1.0, None, running,
                        _use(now), 1)
    if running >= 1.0:
        return Search(1.0, now, 1, True)
    up_s = min(1.0, running + settings.give_back_step)
    up = evaluate(up_s)
    if not up.fits:
        return Search(running, now, 2, True)
    if up_s >= 1.0:
        return Search(1.0, up, 2, True)
    top = evaluate(1.0)
    if top.fits:
        return Search(1.0, top, 3, True)
    return _bracket(evaluate, settings, up_s, _use(up), up, 1.0, _use(top), 3)


def scaled_values(request: dict, scale: float) -> dict:
    """The gait node's parameter values (degrees) that run ``request`` at ``scale``."""
    out = dict(request)
    for name in SCALED_PARAMETERS:
        out[name] = float(request[name]) * scale
    return out


def scaled_params(params: GaitParams, scale: float) -> GaitParams:
    """``params`` with both amplitudes times ``scale`` (SI)."""
    return replace(params, amplitude_h_rad=params.amplitude_h_rad * scale,
                   amplitude_v_rad=params.amplitude_v_rad * scale)


@dataclass(frozen=True)
class Decision:
    """What the governor runs and why."""

    scale: float
    changed: bool
    reason: str


class Governor:
    """The running scale: lowered at once, given back after a hold, held on model failure."""

    def __init__(self, settings: GovernorSettings, joint_names):
        self.settings = settings
        self.joint_names = tuple(joint_names)
        self.scale = 1.0
        self.reason = 'the request fits the budget'
        self._raise_since_s: float | None = None

    def reset(self) -> None:
        """Back to the request (governor switched off, or a new request to judge afresh)."""
        self.scale = 1.0
        self.reason = 'the request fits the budget'
        self._raise_since_s = None

    def decide(self, search: Search, t_s: float, *, new_request: bool = False) -> Decision:
        """The scale to run after a search made at ``t_s`` (s, any monotonic clock).

        ``new_request``: the search judged a new request (or new budget settings): its largest
        fitting scale runs at once, up or down (the scale of the old request says nothing of
        the new one; the gait node blends to it).
        """
        s = self.settings
        found = min(max(search.scale, s.min_scale), 1.0)
        why = self._why(search)
        if new_request:
            self._raise_since_s = None
            if found >= 1.0:
                return self._set(1.0, 'the request fits the budget')
            return self._set(found, f'lowered: {why}')
        if found < self.scale - 1e-9:
            self._raise_since_s = None
            return self._set(found, f'lowered: {why}')
        if found >= 1.0 and self.scale >= 1.0:
            self._raise_since_s = None
            self.reason = 'the request fits the budget'
            return Decision(self.scale, False, self.reason)
        wanted = found >= 1.0 or found >= self.scale + s.give_back_step
        if not wanted:
            self._raise_since_s = None
            if self.scale < 1.0:
                self.reason = f'holding: {why}'
            return Decision(self.scale, False, self.reason)
        if self._raise_since_s is None:
            self._raise_since_s = t_s
        if t_s - self._raise_since_s < s.give_back_hold_s:
            self.reason = f'holding: {found:.2f} would fit, waiting {s.give_back_hold_s:g} s ' \
                          f'before giving back'
            return Decision(self.scale, False, self.reason)
        self._raise_since_s = None
        if found >= 1.0:
            return self._set(1.0, 'given back: the request fits the budget again')
        return self._set(found, f'given back to {found:.2f}: the budget allows it')

    def hold(self, why: str) -> Decision:
        """The model could not answer: keep the running scale (the last one judged safe)."""
        self._raise_since_s = None
        self.reason = f'holding {self.scale:.2f}: {why}'
        return Decision(self.scale, False, self.reason)

    def _set(self, scale: float, reason: str) -> Decision:
        changed = abs(scale - self.scale) > 1e-9
        self.scale = scale
        self.reason = reason
        return Decision(scale, changed, reason)

    def _why(self, search: Search) -> str:
        v = search.verdict
        if v is None:
            return 'no prediction'
        j = v.worst_joint
        name = self.joint_names[j] if j < len(self.joint_names) else f'joint {j}'
        heat_use = v.heating[j] / self.settings.heating_level
        what = f'heating {v.heating[j]:.2f} (level {self.settings.heating_level:g})' \
            if heat_use >= v.use[j] - 1e-12 \
            else f'peak {v.peak_nm[j]:.2f} N m (budget {v.budget_nm[j]:.2f})'
        if not search.fits:
            return f'{name} {what} even at the smallest scale {search.scale:.2f}'
        return f'{name} {what} at scale {search.scale:.2f}'


class MeasuredLoad:
    """What the servos measured, for the governor (pure; time is an argument).

    The model may underestimate a joint's torque (its ground is the paper's; a payload or an
    obstacle it cannot see): the measured effort says by how much. Kept per joint:

    - ``thermal``: the I²t heating of the *measured* effort (the over-current monitor's model);
      the governor starts its heating prediction from the larger of this and the model's;
    - the mean squares of measured and predicted torque, and of their difference, as
      exponential averages over ``window_s`` (about a gait period): the heat the model does not
      explain (:meth:`unexplained_drive`, added to every candidate's predicted drive, assumed
      the same at every scale) and the RMS residual that lowers a joint's peak budget.

    A joint without a measurement (NaN) keeps its last values.
    """

    def __init__(self, n_joints: int, *, continuous_torque_nm: float, time_constant_s: float,
                 window_s: float = 3.0):
        for name, value in (('continuous_torque_nm', continuous_torque_nm),
                            ('time_constant_s', time_constant_s), ('window_s', window_s)):
            require_positive(name, value, error=GovernorError)
        self.continuous_torque_nm = continuous_torque_nm
        self.time_constant_s = time_constant_s
        self.window_s = window_s
        self.thermal = np.zeros(n_joints)
        self._ms_measured = np.zeros(n_joints)
        self._ms_predicted = np.zeros(n_joints)
        self._ms_residual = np.zeros(n_joints)
        self._t_s: float | None = None

    def update(self, t_s: float, measured_nm, predicted_nm) -> None:
        measured = np.asarray(measured_nm, dtype=float)
        predicted = np.asarray(predicted_nm, dtype=float)
        if measured.shape != self.thermal.shape or predicted.shape != measured.shape:
            raise GovernorError(f'expected {len(self.thermal)} values each')
        dt = 0.0 if self._t_s is None else t_s - self._t_s
        if dt < 0.0:
            return                      # out of order: ignored
        self._t_s = t_s
        ok = np.isfinite(measured) & np.isfinite(predicted)
        heat = math.exp(-dt / self.time_constant_s)
        mean = math.exp(-dt / self.window_s) if dt > 0.0 else 1.0
        tc2 = self.continuous_torque_nm ** 2
        m, p = np.where(ok, measured, 0.0), np.where(ok, predicted, 0.0)
        self.thermal = np.where(ok, self.thermal * heat + (m * m / tc2) * (1.0 - heat),
                                self.thermal)
        for name, value in (('_ms_measured', m * m), ('_ms_predicted', p * p),
                            ('_ms_residual', (m - p) ** 2)):
            old = getattr(self, name)
            setattr(self, name, np.where(ok, old * mean + value * (1.0 - mean), old))

    def unexplained_drive(self) -> np.ndarray:
        """Measured minus predicted mean square torque, in units of the continuous rating
        squared (>= 0)."""
        return np.maximum(self._ms_measured - self._ms_predicted, 0.0) \
            / self.continuous_torque_nm ** 2

    def residual_rms_nm(self) -> np.ndarray:
        """RMS of measured - predicted over the window (N·m)."""
        return np.sqrt(self._ms_residual)


#: The model's step for judging candidates, s: peaks within 1e-3 N m of the 1 ms step on
#: Eq. 21 (docs/dynamics.md, "The torque governor"), at a quarter of the cost.
CANDIDATE_DT_S = 4e-3


@dataclass(frozen=True)
class Situation:
    """Everything one search needs, taken on the executor thread (then read-only).

    ``running``: what the gait node runs now (the dynamics node's
    :class:`~fumsnake_dynamics.gait_follower.BlendedWaves` mirror); ``state``: the model's latest
    state; ``request``: the user's gait (SI); ``blend_s``: the gait node's blend.
    """

    state: object                    # fumsnake_dynamics.model.simulation.ModelState
    running: object                  # fumsnake_dynamics.gait_follower.BlendedWaves
    request: GaitParams
    blend_s: float
    budgets_nm: np.ndarray
    thermal_now: np.ndarray
    continuous_torque_nm: float
    time_constant_s: float
    extra_drive: np.ndarray | float = 0.0
    periods: float = 1.0


def model_evaluator(dyn, situation: Situation, settings: GovernorSettings, *,
                    dt_s: float = CANDIDATE_DT_S) -> Callable[[float], Verdict]:
    """``evaluate(scale)``: the model's verdict on the request at ``scale``, blended in from
    what runs now as the gait node would blend it (runs the model: call it off the executor).

    Raises (from ``evaluate``): DynamicsError when the model fails, GovernorError when its
    torques are not finite.
    """
    state, running = situation.state, situation.running
    joints = state.joints
    t_change = state.t_s

    def evaluate(scale: float) -> Verdict:
        candidate = scaled_params(situation.request, scale)
        source = running.then(candidate, t_change_s=t_change, blend_s=situation.blend_s) \
            .starting_at(state.t_s, joints[0], joints[1])
        duration = source.horizon_s(state.t_s, situation.periods)
        ahead = sim.look_ahead(dyn, state, source, duration_s=duration, dt_s=dt_s)
        steady_from = int(np.searchsorted(ahead.t, source.t_change_s + source.blend_s))
        return judge(scale, ahead.tau, dt_s, steady_from=steady_from,
                     budgets=situation.budgets_nm, thermal_now=situation.thermal_now,
                     continuous_torque_nm=situation.continuous_torque_nm,
                     time_constant_s=situation.time_constant_s, settings=settings,
                     extra_drive=situation.extra_drive)

    return evaluate

"""The dynamics node's torque governor: its parameters, the user's request, the gait node's
parameter service and the ``dynamics_node: governor`` status (ROS side of
:mod:`fumsnake_dynamics.governor`, which holds every decision).

The governor acts only through the gait node's own parameters (``set_parameters_atomically``:
both amplitudes in one change, so the gait node runs one blend), so the gait node stays
model-free. Which changes of the gait node's parameters are the governor's own and which are
the user's: every set it sends is remembered until its parameter event comes back (one event per
set, matched in order, forgotten after :data:`PENDING_TIMEOUT_S`); any other change is the
user's, taken as the new request (the governor then judges that request), never undone.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter

from fumsnake_description import topics
from fumsnake_dynamics.gait_follower import MIRROR_TOL_RAD
from fumsnake_dynamics.governor import (
    SCALED_PARAMETERS,
    Governor,
    GovernorError,
    GovernorSettings,
    MeasuredLoad,
    Search,
    Situation,
    budgets_nm,
    largest_scale,
    model_evaluator,
    rejudge,
    scaled_values,
)
from fumsnake_dynamics.model import DynamicsError
from fumsnake_dynamics.parameters import GOVERNOR
from fumsnake_dynamics.status import governor_report
from fumsnake_gait.gait import apply_changes, params_from_values
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.ros_schema import NodeParameters

#: A set whose parameter event has not come back after this long is forgotten, s.
PENDING_TIMEOUT_S = 2.0
#: The gait node's values are taken as the scale's when within this (degrees).
SAME_DEG = 1e-6
#: A driver's report of a jammed servo counts this long (s): the driver reports at 2 Hz, and
#: at once when a jam is found or cleared; a driver that died while a servo was jammed is
#: forgotten after this.
JAM_REPORT_S = 3.0


class DriverJams:
    """The servos the driver reports jammed (``<driver>: servo <id> (<joint>)`` statuses on
    ``/diagnostics`` whose ``stuck`` is true; docs/driver.md "Jams"). While one is, the driver
    holds every servo: what the servos measure is not the gait's, and the governor holds its
    scale and does not learn from it."""

    def __init__(self):
        self._seen: dict[str, float] = {}

    def update(self, statuses, now_s: float) -> None:
        for status in statuses:
            if ': servo ' not in status.name:
                continue
            stuck = next((kv.value for kv in status.values if kv.key == 'stuck'), None)
            if stuck is None:
                continue
            if stuck == 'True':
                self._seen[status.name] = now_s
            else:
                self._seen.pop(status.name, None)

    def jammed(self, now_s: float) -> list[str]:
        """The names of the servos reported jammed (the status names' servo part)."""
        self._seen = {n: t for n, t in self._seen.items() if now_s - t <= JAM_REPORT_S}
        return sorted(n.split(': ', 1)[1] for n in self._seen)


@dataclass(frozen=True)
class GovernorParameters:
    """The node's governor parameters (``governor_*``): defaults from the robot config and the
    over-current thresholds, validated by :class:`GovernorSettings`."""

    enabled: bool
    settings: GovernorSettings
    period_s: float


def _format(values: dict) -> str:
    return ', '.join(f'{name}={float(values[name]):.4g}' for name in SCALED_PARAMETERS
                     if name in values)


class GovernorLink:
    """Owned by the dynamics node: tracks the request, runs searches on the node's worker and
    sets the gait node's parameters."""

    def __init__(self, node, *, gait_node: str, defaults: dict):
        self.node = node
        self._schema_params = NodeParameters(node, GOVERNOR)
        self.params = self._read(self._schema_params.declare(defaults=defaults))
        self.governor = Governor(self.params.settings, node.joint_names)
        th = node.thresholds
        self.measured = MeasuredLoad(len(node.joint_names),
                                     continuous_torque_nm=th.continuous_torque_nm,
                                     time_constant_s=th.thermal_time_constant_s)
        self._set_client = node.create_client(
            SetParametersAtomically, f'{gait_node}/set_parameters_atomically')
        self.request: dict | None = None       # the user's gait (the gait node's values)
        self.revision = 0                      # +1 on every new request or setting
        self._pending: list[tuple[float, dict]] = []
        self._searching = False
        self._again = False
        self._fresh = True                     # a new request: search from 1, not rejudge
        self.searches = 0
        self.model_runs = 0
        self.search_time_s = math.nan
        self.sets_sent = 0
        self.set_failures = 0
        self.user_changes = 0
        self.last_search: Search | None = None
        self.holding = ''
        self.jams = DriverJams()
        self._was_jammed = False
        self._diagnostics = node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                                     self._on_diagnostics, 50)
        self._schema_params.guard(check=self._validate, apply=self._apply)
        node.create_timer(self.params.period_s, self.trigger)

    # -- parameters ---------------------------------------------------------------------------
    @staticmethod
    def _read(values: dict) -> GovernorParameters:
        """From the values :data:`GOVERNOR` validated. Raises GovernorError."""
        settings = GovernorSettings(
            torque_fraction=values['governor_torque_fraction'],
            heating_level=values['governor_heating_level'],
            residual_margin_nm=values['governor_residual_margin_nm'])
        return GovernorParameters(values['governor_enabled'], settings,
                                  values['governor_period_s'])

    def _validate(self, changes: dict, values: dict) -> None:
        self._read(values)

    def _apply(self, changes: dict, values: dict) -> None:
        was_enabled = self.params.enabled
        self.params = self._read(values)
        self.governor.settings = self.params.settings
        self.revision += 1
        self._fresh = True
        if was_enabled and not self.params.enabled:
            self.governor.reset()
            self.governor.reason = 'disabled: the request runs'
            self._send_scale(1.0)          # the request again, through the gait node's blend
        else:
            self.trigger()

    # -- the gait node's parameters -----------------------------------------------------------
    def gait_known(self, values: dict) -> None:
        """The gait node's values, first read: the request (a restarted dynamics node takes a
        governed gait as the request: docs/dynamics.md)."""
        self.request = dict(values)
        self.revision += 1
        self._fresh = True
        self.trigger()

    def gait_changed(self, changes: dict) -> bool:
        """A parameter event of the gait node: the answer to one of our sets (one event per
        set, matched in order), or the user's change, the new request (a new preset loads its
        values, as in the gait node; the rest of the request stays), judged at once. Whether
        its look-ahead waits for that judgment (:meth:`DynamicsNode.release_lookahead`)."""
        now = time.monotonic()
        self._pending = [(t, v) for t, v in self._pending if now - t < PENDING_TIMEOUT_S]
        for k, (_, values) in enumerate(self._pending):
            if set(changes) == set(values) and all(
                    isinstance(changes[n], (int, float)) and abs(changes[n] - values[n]) < SAME_DEG
                    for n in values):
                del self._pending[k]
                return False
        if self.request is None:
            return False
        judged = self.params.enabled
        self.user_changes += 1
        self.request = apply_changes(self.request, changes)
        self.revision += 1
        self._fresh = True
        self.trigger()
        return judged

    def measured_effort(self, t_s: float, measured_nm, predicted_nm) -> None:
        """A /joint_states effort with the prediction at its stamp (N·m, the node's order);
        not taken while the driver holds the robot for a jam (the efforts are the held robot's
        and the jam's, not the gait's)."""
        if self.jams.jammed(time.monotonic()):
            return
        self.measured.update(t_s, measured_nm, predicted_nm)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        self.jams.update(msg.status, now)
        jammed = bool(self.jams.jammed(now))
        if jammed != self._was_jammed:
            self._was_jammed = jammed
            self.trigger()   # hold at once, or judge again once the jam is over

    # -- searching ----------------------------------------------------------------------------
    def trigger(self) -> None:
        """Judge the running scale (or the new request) on the worker, unless one runs."""
        if not self.params.enabled or self.request is None:
            return
        if self._searching:
            self._again = True
            return
        situation, why = self._situation()
        if situation is None:
            self._hold(why)
            self.node.release_lookahead()
            return
        self._searching = True
        self._again = False
        fresh, self._fresh = self._fresh, False
        self.node.submit_governor_job(self._job, situation, self.revision, self.governor.scale,
                                      fresh)

    def _situation(self) -> tuple[Situation | None, str]:
        node = self.node
        jammed = self.jams.jammed(time.monotonic())
        if jammed:
            return None, (f'the driver holds the robot: {", ".join(jammed)} jammed '
                          "(its efforts are not the gait's)")
        state, mirror = node.tracker.state, node.follower.mirror
        if state is None:
            return None, ('the model is settling (start or a gap in the commands)'
                          if node.tracker.settling is not None else
                          'no commands: nothing to predict')
        if mirror is None:
            return None, "the gait node's gait is not known yet"
        joints = state.joints
        if mirror.mismatch_rad(state.t_s, joints[0]) > MIRROR_TOL_RAD:
            node.resync_gait(state.t_s)   # fitted again, if it went wrong with no change
            return None, 'the gait is not the mirrored wave (starting, stopping or ramping)'
        try:
            request = params_from_values(self.request)
        except (KeyError, ValueError) as exc:
            return None, f'the request is not a gait: {exc}'
        th = node.thresholds
        settings = self.params.settings
        budgets = budgets_nm(th.available_torque_nm, settings.torque_fraction,
                             self.measured.residual_rms_nm(), settings.residual_margin_nm)
        return Situation(state=state, running=mirror, request=request,
                         blend_s=float(self.request.get('blend_s', 1.0)), budgets_nm=budgets,
                         thermal_now=np.maximum(node.monitor.thermal, self.measured.thermal),
                         continuous_torque_nm=th.continuous_torque_nm,
                         time_constant_s=th.thermal_time_constant_s,
                         extra_drive=self.measured.unexplained_drive()), ''

    def _job(self, dyn, situation: Situation, revision: int, running: float, fresh: bool):
        """On the worker: a search (a new request) or a rejudge (the running scale)."""
        began = time.perf_counter()
        settings = self.params.settings
        try:
            evaluate = model_evaluator(dyn, situation, settings)
            search = largest_scale(evaluate, settings) if fresh \
                else rejudge(evaluate, settings, running)
        except (DynamicsError, GovernorError, ValueError) as exc:
            return (revision, fresh, None, f'the model failed: {exc}',
                    time.perf_counter() - began)
        return (revision, fresh, search, '', time.perf_counter() - began)

    def on_result(self, revision: int, fresh: bool, search: Search | None, error: str,
                  compute_s: float) -> None:
        """Back on the executor: decide and apply."""
        self._searching = False
        self.search_time_s = compute_s
        if not self.params.enabled:
            return
        if revision != self.revision:
            self._fresh = True
            self.trigger()          # the request or the budget changed meanwhile: judge again
            return
        sent = False
        if search is None:
            self._hold(error)
        else:
            self.searches += 1
            self.model_runs += search.evaluations
            self.last_search = search
            self.holding = ''
            decision = self.governor.decide(search, time.monotonic(), new_request=fresh)
            self.node.get_logger().debug(f'governor: search {search.scale:.4f} in '
                                         f'{search.evaluations} runs -> {decision}')
            sent = self._send_scale(decision.scale)
        if not sent:
            self.node.release_lookahead()   # what runs is the request judged: look ahead at it
        if self._again:
            self.trigger()

    def on_failure(self, error: str) -> None:
        """The worker job itself failed (not the model): hold and say why."""
        self._searching = False
        self._hold(f'the governor failed: {error}')
        self.node.release_lookahead()

    def _hold(self, why: str) -> None:
        self.holding = why
        self.governor.hold(why)

    # -- applying -----------------------------------------------------------------------------
    def _runs_scale(self, scale: float) -> bool:
        """Whether the gait node runs (or was just sent) the request at ``scale``."""
        values = self.node.follower.values
        if values is None or self.request is None:
            return True
        if self._pending:
            values = {**values, **self._pending[-1][1]}
        wanted = scaled_values(self.request, scale)
        return all(abs(float(values[n]) - wanted[n]) < SAME_DEG for n in SCALED_PARAMETERS)

    def _send_scale(self, scale: float) -> bool:
        """Set the gait node's amplitudes to the request at ``scale``; whether a set was sent."""
        if self.request is None or self._runs_scale(scale):
            return False
        if not self._set_client.service_is_ready():
            self.set_failures += 1
            self.node.get_logger().warning("governor: the gait node's parameter service is "
                                           'not available; scale not applied')
            return False
        wanted = scaled_values(self.request, scale)
        values = {n: wanted[n] for n in SCALED_PARAMETERS}
        request = SetParametersAtomically.Request(
            parameters=[Parameter(n, Parameter.Type.DOUBLE, v).to_parameter_msg()
                        for n, v in values.items()])
        self._pending.append((time.monotonic(), values))
        self.sets_sent += 1
        self.node.get_logger().info(f'governor: scale {scale:.3f} ({_format(values)}): '
                                    f'{self.governor.reason}')
        future = self._set_client.call_async(request)
        future.add_done_callback(lambda f, v=values: self._on_set(f, v))
        return True

    def _on_set(self, future, values: dict) -> None:
        try:
            result = future.result().result
            ok, reason = result.successful, result.reason
        except Exception as exc:  # a service future's failure: counted and logged
            ok, reason = False, str(exc)
        if not ok:
            self.set_failures += 1
            self._pending = [(t, v) for t, v in self._pending if v is not values]
            self.node.get_logger().warning(f'governor: gait node refused {_format(values)}: '
                                           f'{reason}')

    # -- diagnostics --------------------------------------------------------------------------
    def status_values(self) -> tuple[Level, str, dict]:
        """(level, message, key-values) of ``dynamics_node: governor`` (graded by
        :func:`~fumsnake_dynamics.status.governor_report`)."""
        gov = self.governor
        running = self.node.follower.values
        values = {'enabled': self.params.enabled, 'scale': gov.scale, 'reason': gov.reason,
                  'requested': _format(self.request) if self.request else '',
                  'running': _format(running) if running else '',
                  'torque_fraction': self.params.settings.torque_fraction,
                  'heating_level': self.params.settings.heating_level,
                  'residual_margin_nm': self.params.settings.residual_margin_nm,
                  'searches': self.searches, 'model_runs': self.model_runs,
                  'search_time_s': self.search_time_s, 'sets_sent': self.sets_sent,
                  'set_failures': self.set_failures, 'user_changes': self.user_changes}
        search = self.last_search
        if search is not None and search.verdict is not None:
            v = search.verdict
            for i, joint in enumerate(self.node.joint_names):
                values[f'{joint}_predicted_peak_nm'] = float(v.peak_nm[i])
                values[f'{joint}_budget_nm'] = float(v.budget_nm[i])
                values[f'{joint}_heating_ahead'] = float(v.heating[i])
        for i, joint in enumerate(self.node.joint_names):
            values[f'{joint}_measured_heating'] = float(self.measured.thermal[i])
        return governor_report(values, enabled=self.params.enabled, holding=bool(self.holding),
                               scale=gov.scale, reason=gov.reason)


def parameter_defaults(*, torque_fraction: float, heating_level: float,
                       residual_margin_nm: float) -> dict:
    """The ``governor_*`` defaults (one place), from the node's over-current settings."""
    return {'governor_enabled': True, 'governor_torque_fraction': float(torque_fraction),
            'governor_heating_level': float(heating_level),
            'governor_residual_margin_nm': float(residual_margin_nm),
            'governor_period_s': 1.0}


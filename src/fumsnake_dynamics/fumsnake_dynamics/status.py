"""The dynamics node's diagnostics, graded (pure: no rclpy).

Each function returns ``(level, message, key-values)`` of one status; the node names it and
turns it into a message (:func:`fumsnake_nodekit.ros_node.make_status`). Levels are
:class:`fumsnake_nodekit.levels.Level`.
"""

from __future__ import annotations

from fumsnake_dynamics.monitor import JointRisk, RiskThresholds
from fumsnake_nodekit.levels import Level

#: The reason added to a joint flagged with unexpected load.
UNEXPECTED_LOAD = 'unexpected load: measured effort departs from the prediction'


def joint_report(risk: JointRisk, *, flagged: bool, residual_nm: float,
                 thresholds: RiskThresholds,
                 lookahead_peak_at_s: float | None = None) -> tuple[Level, str, dict]:
    """``dynamics_node: <joint>``: the over-current risk, WARN at least while the joint was
    flagged with unexpected load in the report window."""
    level, reasons = Level(risk.level), list(risk.reasons)
    if flagged:
        level = max(level, Level.WARN)
        reasons.append(UNEXPECTED_LOAD)
    values = {
        'torque_nm': risk.torque_nm, 'peak_torque_nm': risk.peak_torque_nm,
        'torque_fraction': risk.torque_fraction, 'thermal_load': risk.thermal_load,
        'lookahead_peak_nm': risk.lookahead_peak_nm,
        'continuous_torque_nm': thresholds.continuous_torque_nm,
        'peak_torque_threshold_nm': thresholds.peak_torque_nm,
        'available_torque_nm': thresholds.available_torque_nm,
        'residual_nm': float(residual_nm),
        'unexpected_load': bool(flagged)}
    if lookahead_peak_at_s is not None:
        values['lookahead_peak_at_s'] = float(lookahead_peak_at_s)
    return level, '; '.join(reasons) or 'ok', values


def joint_reports(risks, detector, thresholds: RiskThresholds,
                  peak_times_s=None) -> list[tuple[str, tuple[Level, str, dict]]]:
    """``(joint, report)`` of every joint (:func:`joint_report`): ``risks`` from
    :meth:`OverCurrentMonitor.assess`, ``detector`` an
    :class:`~fumsnake_dynamics.monitor.UnexpectedLoadDetector` (every flag since its last
    report window), ``peak_times_s`` the last look-ahead's peak times (None: none yet)."""
    flagged = detector.flagged_in_window()
    return [(risk.joint, joint_report(
        risk, flagged=bool(flagged[i]), residual_nm=detector.residual_nm[i],
        thresholds=thresholds,
        lookahead_peak_at_s=None if peak_times_s is None else peak_times_s[i]))
        for i, risk in enumerate(risks)]


def model_report(tracker, follower, *, commands: int, stepped: int, step_time_s: float,
                 joint_state_problems: int,
                 measurements_dropped: int = 0) -> tuple[Level, str, dict]:
    """``dynamics_node: model``: the tracker's phase (WARN after a problem, WARN or ERROR when
    commands came but no state is kept) and the look-ahead's counters.

    ``tracker``: a :class:`~fumsnake_dynamics.tracking.CommandTracker`; ``follower``: a
    :class:`~fumsnake_dynamics.gait_follower.GaitFollower`.
    """
    tr = tracker
    if tr.state is not None:
        phase = 'tracking'
    elif tr.settling is not None:
        phase = 'settling'
    else:
        phase = 'waiting for commands'
    level = Level.OK
    message = phase
    if tr.last_problem:
        level, message = Level.WARN, f'{phase}; last problem: {tr.last_problem}'
    if tr.model_failures:
        level = max(level, Level.WARN)
    values = {'state': phase, 'commands': commands, 'stepped': stepped,
              'rejected_commands': tr.rejected, 'gaps': tr.gaps,
              'model_failures': tr.model_failures, 'last_problem': tr.last_problem,
              'step_time_s': step_time_s, 'lookaheads': follower.count,
              'lookahead_failures': follower.failures,
              'lookahead_gait_refits': follower.refits,
              'gait_parameters_known': follower.values is not None,
              'joint_state_problems': joint_state_problems,
              # measured efforts no prediction reached in time (PendingMeasurements)
              'measurements_dropped': measurements_dropped}
    for key in ('computed_in_s', 'horizon_s', 'worst_joint', 'error'):
        if key in follower.last:
            values[f'lookahead_{key}'] = follower.last[key]
    if tr.state is None and tr.settling is None and commands:
        level = max(level, Level.ERROR if tr.model_failures else Level.WARN)
    return level, message, values


def governor_report(values: dict, *, enabled: bool, holding: bool, scale: float,
                    reason: str) -> tuple[Level, str, dict]:
    """``dynamics_node: governor``: OK while disabled or running the request, WARN while it
    holds (the model cannot answer) or governs below the requested amplitude (``scale`` < 1)."""
    if not enabled:
        return Level.OK, 'disabled: the request runs', values
    if holding:
        return Level.WARN, reason, values
    if scale < 1.0:
        return Level.WARN, f'governing at {scale:.2f} of the requested amplitude: {reason}', values
    return Level.OK, reason, values

"""The governor's loop closed offline: gait generator -> plant (MuJoCo, the RX-64 law) and the
dynamics model in lock-step -> measured and predicted torques -> the governor -> the gait
generator's parameters. Deterministic (no ROS, no wall clock), so a scenario can be swept and
tested quickly; the same pure pieces the nodes run (GaitGenerator, CommandTracker,
OverCurrentMonitor, MeasuredLoad, Governor, model_evaluator), joined the way gait_node,
driver_node and dynamics_node join them. The live stack is what ``governor_scenario.py`` runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from fumsnake_description.robot_config import RobotConfig
from fumsnake_dynamics.gait_follower import BlendedWaves
from fumsnake_dynamics.governor import (
    Governor,
    GovernorSettings,
    MeasuredLoad,
    Situation,
    budgets_nm,
    largest_scale,
    model_evaluator,
    rejudge,
    scaled_params,
)
from fumsnake_dynamics.model import Dynamics, SnakeModel
from fumsnake_dynamics.monitor import OverCurrentMonitor, RiskThresholds
from fumsnake_dynamics.tracking import CommandTracker, Outcome, check_command, start_state
from fumsnake_gait.gait import GaitParams
from fumsnake_gait.gait.generator import GaitGenerator, GeneratorSettings
from fumsnake_sim import offline
from fumsnake_sim.plant import Plant

TEMPERATURE_LIMIT_C = 80.0
COMMAND_PERIOD_S = 0.01


@dataclass
class GovernedRun:
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scale: list = field(default_factory=list)          # (t, scale) at every change
    temperature_c: np.ndarray = field(default_factory=lambda: np.zeros(0))   # (K, J)
    tail_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    first_trip_s: float | None = None
    searches: int = 0
    model_runs: int = 0


def run(robot: RobotConfig, request: GaitParams, duration_s: float, *,
        settings: GovernorSettings | None, period_s: float = 1.0, blend_s: float = 1.0,
        ramp_s: float = 2.0, settle_s: float = 2.0) -> GovernedRun:
    """``duration_s`` of the gait (ramped in, as gait_node starts it) on the plant; with
    ``settings`` the governor judges every ``period_s`` (None: the plain gait)."""
    n_uj = robot.n_universal_joints
    servo = robot.servo_model
    gen = GaitGenerator(GeneratorSettings(n_uj, robot.joint_limit_rad,
                                          servo.no_load_speed_rad_s, ramp_s=ramp_s,
                                          blend_s=blend_s), request)
    gen.start(0.0)
    plant = Plant(robot, initial_joint_rad=np.zeros(robot.n_joints))
    offline.start(plant, np.zeros(robot.n_joints), settle_s=settle_s)
    steps = max(1, round(COMMAND_PERIOD_S / plant.dt_s))

    dyn = Dynamics(SnakeModel.from_config(robot))
    eval_dyn = Dynamics(dyn.model)
    tracker = CommandTracker(dyn)
    available = servo.available_stall_torque_nm
    th = RiskThresholds.from_servo_model(servo,
                                         thermal_time_constant_s=servo.thermal_time_constant_s)
    monitor = OverCurrentMonitor(robot.joint_names, th)
    measured = MeasuredLoad(robot.n_joints, continuous_torque_nm=th.continuous_torque_nm,
                            time_constant_s=th.thermal_time_constant_s)
    governor = Governor(settings, robot.joint_names) if settings else None
    mirror: BlendedWaves | None = None
    out = GovernedRun()
    out.scale.append((0.0, 1.0))
    t_rows, temps, tails = [], [], []
    fresh = True
    n = round(duration_s / COMMAND_PERIOD_S)
    for k in range(n + 1):
        t = k * COMMAND_PERIOD_S
        sample = gen.command(t).sample
        offline.command(plant, sample.q, sample.qd)
        command = check_command(robot.n_joints, t, sample.q, sample.qd, sample.qdd)
        outcome, step = tracker.on_command(command)
        if outcome is Outcome.SETTLE:
            tracker.started(start_state(dyn, command, settle_s=3.0))
            tau = dyn.mixed(tracker.state.q, tracker.state.qd, command.qdd,
                            tracker.state.base).tau
            monitor.update(tau, 0.0)
        elif step is not None:
            tau = step.tau
            monitor.update(tau, COMMAND_PERIOD_S, peak_nm=step.peak_abs_nm)
        torque = plant.joint_torques()
        measured.update(t, torque, tau)
        t_rows.append(t)
        temps.append(plant.servos.temperature_c.copy())
        origins, _ = plant.link_frames()
        tails.append(origins[0, :2].copy())
        if out.first_trip_s is None and np.max(temps[-1]) > TEMPERATURE_LIMIT_C:
            out.first_trip_s = t
        if governor is not None and t >= ramp_s + 0.5:
            if mirror is None:       # the dynamics node's first fit of the running wave
                mirror = BlendedWaves.change(request, request, n_uj, t_fit_s=t,
                                             q_fit=sample.q, qd_fit=sample.qd, t_change_s=t,
                                             blend_s=blend_s)
            if k % round(period_s / COMMAND_PERIOD_S) == 0:
                situation = Situation(
                    state=tracker.state, running=mirror, request=request, blend_s=blend_s,
                    budgets_nm=budgets_nm(available, settings.torque_fraction,
                                          measured.residual_rms_nm(),
                                          settings.residual_margin_nm),
                    thermal_now=np.maximum(monitor.thermal, measured.thermal),
                    continuous_torque_nm=th.continuous_torque_nm,
                    time_constant_s=th.thermal_time_constant_s,
                    extra_drive=measured.unexplained_drive())
                evaluate = model_evaluator(eval_dyn, situation, settings)
                search = largest_scale(evaluate, settings) if fresh \
                    else rejudge(evaluate, settings, governor.scale)
                out.searches += 1
                out.model_runs += search.evaluations
                decision = governor.decide(search, t, new_request=fresh)
                fresh = False
                if decision.changed:
                    new = scaled_params(request, decision.scale)
                    gen.set_params(new, t)
                    mirror = mirror.then(new, t_change_s=t, blend_s=blend_s)
                    out.scale.append((t, decision.scale))
        if k < n:
            plant.step(steps)
    out.t = np.array(t_rows)
    out.temperature_c = np.array(temps)
    out.tail_xy = np.array(tails)
    return out


def speed_m_s(t: np.ndarray, xy: np.ndarray, period_s: float, start_s: float = 0.0) -> float:
    """Mean speed: the displacement over each whole gait period from ``start_s``, summed."""
    marks = np.arange(max(t[0], start_s), t[-1], period_s)
    points = np.array([xy[min(np.searchsorted(t, m), len(xy) - 1)] for m in marks])
    if len(points) < 2:
        return math.nan
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))
                 / (marks[-1] - marks[0]))

"""The jam detector against the simulated robot's plant, offline and in-process.

The plant (MuJoCo, the RX-64 law, :mod:`fumsnake_sim`) is driven by the gait generator as
driver_node drives the servos (:mod:`fumsnake_sim.offline`: goal and Moving Speed per command);
every 10 ms each servo's registers are read the way the driver reads them (Goal Position, Present
Position in position units, Present Load against the Torque Limit, quantised as the registers
are) and fed to one :class:`~fumsnake_driver.jam.JamDetector` per servo, whose actions this rig
carries out on the plant's registers as the driver's controller does (compliance slopes, goal
held at the shaft while jammed). Jams are the plant's own (a locked joint), so what the detector
sees is the physics, never its own output.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math

import numpy as np

from fumsnake_description.robot_config import RobotConfig
from fumsnake_driver import rx64
from fumsnake_driver.jam import (
    GOAL_TRAVEL_UNITS,
    PROBE_SLOPE_UNITS,
    Action,
    JamDetector,
    JamSettings,
    State,
    hold_target,
    retry_goal,
)
from fumsnake_gait.gait import preset
from fumsnake_gait.gait.generator import GaitGenerator, GeneratorSettings
from fumsnake_sim import offline
from fumsnake_sim.plant import Plant
from fumsnake_sim.world import World

UNIT_RAD = rx64.POSITION_UNIT_RAD
PERIOD_S = 0.01
LOAD_FULL_SCALE = rx64.LOAD_FULL_SCALE
#: The goal has moved away from a locked shaft when it is this far from it: beyond the RX-64's
#: compliance margin (1 unit), its resolution and one unit of flicker (1.2°).
AWAY_UNITS = 4
#: ... farther from it than at the lock, and after the goal itself travelled at least the
#: detector's resolution of goal travel (jam.GOAL_TRAVEL_UNITS: the still band and one) from
#: where it was at the lock: at a reversal of a small gait the goal steps a unit or two on
#: and comes back (2 deg: 6 units off a locked shaft at the lock, 7 at the turn; 3 deg: 2, then
#: 4), which no reading of the registers can tell from flicker


@dataclass
class Verdict:
    """One jam verdict or clearing: when, which servo, and the detector's evidence."""

    t_s: float
    joint: int
    action: Action
    evidence: object


@dataclass
class Jam:
    """One jam thrown at the plant: which joint, when it locked and when the goal moved away."""

    joint: int
    locked_s: float
    shaft_reg: int | None = None
    distance_at_lock: int | None = None
    goal_at_lock: int | None = None
    #: the first time after the lock the goal was :data:`AWAY_UNITS` or more from the locked
    #: shaft, farther from it than at the lock, and the goal 3 units from its place at the lock
    #: (:data:`AWAY_UNITS`): the goal moving away (at a reversal of the gait the goal may be a
    #: few units off the shaft when it locks, and comes back)
    away_s: float | None = None
    released_s: float | None = None


@dataclass
class JamRig:
    """The plant, the gait and the detectors, stepped together."""

    robot: RobotConfig
    amplitude_deg: float
    world: World | None = None
    ramp_s: float = 2.0
    #: while a servo is jammed, hold every other one as driver_node does (at its goal of the
    #: hold's start, through :func:`~fumsnake_driver.jam.hold_target` unless ``yield_at_limit``
    #: is off); off: the others follow the gait (the detector alone)
    hold_others: bool = False
    yield_at_limit: bool = True
    verdicts: list[Verdict] = field(default_factory=list)
    jams: list[Jam] = field(default_factory=list)

    def __post_init__(self):
        robot = self.robot
        request = replace(preset('sidewinding'),
                          amplitude_h_rad=math.radians(self.amplitude_deg),
                          amplitude_v_rad=math.radians(self.amplitude_deg))
        self.gait = GaitGenerator(GeneratorSettings(
            robot.n_universal_joints, robot.joint_limit_rad,
            robot.servo_model.no_load_speed_rad_s, ramp_s=self.ramp_s, blend_s=1.0), request)
        self.gait.start(0.0)
        self.plant = Plant(robot, world=self.world, initial_joint_rad=np.zeros(robot.n_joints))
        offline.start(self.plant, np.zeros(robot.n_joints), settle_s=1.0)
        self.n = robot.n_joints
        self.detectors = [JamDetector(JamSettings()) for _ in range(self.n)]
        self.own_slope = self.plant.servos.column('cw_slope_rad').copy()
        self.held_goal: list[float | None] = [None] * self.n
        self.hold_goal: list[float | None] = [None] * self.n   # the others' while one is jammed
        self.t_s = 0.0
        self.stall_nm = self.plant.em.stall_torque_nm

    def registers(self):
        """(goal, position, load fraction) per servo, as the driver reads them."""
        plant = self.plant
        goal = np.round(plant.servos.column('goal_rad') / UNIT_RAD).astype(int)
        position = np.round(plant.servo_angle() / UNIT_RAD).astype(int)
        limit = np.round(plant.servos.column('torque_limit') * LOAD_FULL_SCALE)
        load = np.round(np.abs(plant.servos.torque_nm) / self.stall_nm * LOAD_FULL_SCALE)
        return goal, position, np.minimum(load, LOAD_FULL_SCALE) / np.maximum(limit, 1)

    def lock(self, joint: int) -> None:
        stuck = self.plant.stuck.copy()
        stuck[joint] = True
        self.plant.set_stuck(stuck)
        self.jams.append(Jam(joint, self.t_s))

    def release(self, joint: int) -> None:
        stuck = self.plant.stuck.copy()
        stuck[joint] = False
        self.plant.set_stuck(stuck)
        for jam in self.jams:
            if jam.joint == joint and jam.released_s is None:
                jam.released_s = self.t_s

    def _slope(self, joint: int, units: float | None) -> None:
        for name in ('cw_slope_rad', 'ccw_slope_rad'):
            self.plant.servos.column(name)[joint] = (self.own_slope[joint] if units is None
                                                     else units * UNIT_RAD)

    def run(self, seconds: float) -> None:
        plant = self.plant
        steps = round(PERIOD_S / plant.dt_s)
        for _ in range(round(seconds / PERIOD_S)):
            holding = self.hold_others and any(d.jammed for d in self.detectors)
            last_goals = plant.servos.column('goal_rad').copy()
            _, _, last_load = self.registers()
            sample = self.gait.command(self.t_s).sample
            offline.command(plant, sample.q, sample.qd)
            goals = plant.servos.column('goal_rad')
            shafts = plant.servo_angle()
            for j, held in enumerate(self.held_goal):
                if held is not None:
                    goals[j] = held
                elif self.detectors[j].state is State.RETRYING:   # as the controller does
                    goals[j] = retry_goal(float(shafts[j]), float(goals[j]),
                                          limit_rad=self.robot.joint_limit_rad,
                                          unit_rad=UNIT_RAD)
                elif holding:
                    hold = last_goals[j] if self.hold_goal[j] is None else self.hold_goal[j]
                    if self.yield_at_limit:
                        hold = hold_target(hold, float(shafts[j]), float(last_load[j]))
                    self.hold_goal[j] = goals[j] = hold
            if not holding:
                self.hold_goal = [None] * self.n
            goal, position, load = self.registers()
            for jam in self.jams:
                j = jam.joint
                if jam.shaft_reg is None:
                    jam.shaft_reg = int(position[j])
                    jam.distance_at_lock = abs(int(goal[j]) - jam.shaft_reg)
                    jam.goal_at_lock = int(goal[j])
                distance = abs(int(goal[j]) - jam.shaft_reg)
                if (jam.away_s is None and distance >= AWAY_UNITS
                        and distance > jam.distance_at_lock
                        and abs(int(goal[j]) - jam.goal_at_lock) >= GOAL_TRAVEL_UNITS):
                    jam.away_s = self.t_s
            for j, det in enumerate(self.detectors):
                action = det.update(self.t_s, goal=int(goal[j]), position=int(position[j]),
                                    load_fraction=float(load[j]))
                if action is Action.NONE:
                    continue
                if action in (Action.RELAX, Action.CLEAR):
                    self.verdicts.append(Verdict(self.t_s, j, action, det.evidence))
                if action is Action.STIFFEN or action is Action.RETRY:
                    self._slope(j, PROBE_SLOPE_UNITS)
                else:
                    self._slope(j, None)
                if action is Action.RELAX:
                    self.held_goal[j] = float(plant.servo_angle()[j])
                    goals[j] = self.held_goal[j]
                elif action in (Action.RETRY, Action.CLEAR):
                    self.held_goal[j] = None
            plant.step(steps)
            self.t_s += PERIOD_S

    def first_verdict(self, joint: int, after_s: float, action: Action = Action.RELAX):
        return next((v for v in self.verdicts if v.joint == joint and v.t_s >= after_s
                     and v.action is action), None)

    def false_verdicts(self) -> list[Verdict]:
        """Jam verdicts on a servo that was not locked at that moment."""
        out = []
        for v in self.verdicts:
            if v.action is not Action.RELAX:
                continue
            locked = any(j.joint == v.joint and j.locked_s <= v.t_s
                         and (j.released_s is None or v.t_s <= j.released_s + 0.05)
                         for j in self.jams)
            if not locked:
                out.append(v)
        return out

    def forget(self, joint: int) -> None:
        """The servo released and followed again (as after a retry that cleared it)."""
        self.detectors[joint].reset()
        self.held_goal[joint] = None
        self._slope(joint, None)

"""The cycle's goals: what each servo is sent in the cycle's SYNC_WRITE (the command clamped to
the joint limit, or where its goal can stop; through the goal guard, the resume ramp and the
Moving Speed law), and where the guard starts again (:func:`start_goal`). Pure: functions over
the controller's bus, channels, settings and counters."""

from __future__ import annotations

from collections.abc import Sequence
import math
import struct
from typing import TYPE_CHECKING

from fumsnake_driver import rx64
from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.channel import ServoChannel
from fumsnake_driver.commands import JointCommand
from fumsnake_driver.errors import GoalOutOfRangeError
from fumsnake_driver.guard import GoalLimits, limit_goal, stopping_point
from fumsnake_driver.jam import State, hold_target, retry_goal
from fumsnake_driver.rx64 import Addr

if TYPE_CHECKING:  # its schema's module imports this package's modules
    from fumsnake_driver.parameters import DriverSettings

#: One servo's SYNC_WRITE slice: Goal Position (30) and Moving Speed (32), little-endian.
_GOAL_SLICE = struct.Struct('<HH')
#: The longest time between two goals the guard counts (s): after a longer pause of the bus
#: loop the next goal still moves at most this long's worth of speed.
MAX_GOAL_DT_S = 0.1


def start_goal(ch: ServoChannel, goal_reg: int) -> None:
    """The guard starts again from ``goal_reg`` (a measured position), at rest, and ramps
    to the command at the resume speed: start-up, reconnection, torque on, recovery. The
    next SYNC_WRITE sends this goal again (the time since it was written is not known to
    the cycle); the guard counts from that one."""
    ch.goal_reg, ch.goal_rad = goal_reg, ch.mapping.to_joint(goal_reg)
    ch.goal_velocity_rad_s = 0.0
    ch.goal_s = None
    ch.resuming = True
    ch.resume_gap_rad = 0.0


def write_goals(bus: Rx64Bus, channels: Sequence[ServoChannel], settings: DriverSettings,
                limits: GoalLimits, counters: dict[str, int], command: JointCommand | None,
                now_s: float, *, hold_others: bool = False) -> None:
    """The cycle's SYNC_WRITE: each servo's target (the command, clamped to the joint
    limit; without a fresh command, where its goal can stop) through the guard
    (:func:`~fumsnake_driver.guard.limit_goal`: the servo's rated speed, the acceleration
    limit, the resume ramp), relative to the last goal sent to it.

    While a servo is jammed (``hold_others``) every other servo holds (its target is where
    its goal can stop, as without a command); the jammed one keeps the goal it was relaxed
    to (its shaft), except while it is retried: then it follows the command (with the
    resume ramp, from its shaft)."""
    items = {}
    clamped_joints = 0
    limit = limits.position_rad
    speed_margin = settings.speed_margin
    tracking_gain = settings.tracking_gain_per_s
    min_speed = settings.min_speed_rad_s
    max_speed = limits.speed_rad_s
    resume_speed = settings.resume_speed_rad_s
    for i, ch in enumerate(channels):
        if ch.alarm or ch.position_reg is None:
            continue
        mapping = ch.mapping
        measured = ch.position_rad
        if ch.goal_rad is None:  # never happens after connect()
            start_goal(ch, ch.position_reg)
        jam_state = ch.jam.state
        if jam_state is State.JAMMED:  # relaxed: the goal stays at the jammed shaft
            ch.goal_velocity_rad_s, ch.goal_s = 0.0, now_s
            items[ch.spec.id] = _GOAL_SLICE.pack(ch.goal_reg, rx64.speed_register(
                min(min_speed, max_speed)))
            continue
        if command is not None and (not hold_others or jam_state is State.RETRYING):
            target, velocity = command.positions[i], command.velocities[i]
            if abs(target) > limit:
                clamped_joints += 1
                target = math.copysign(limit, target)
        else:  # hold: where the goal comes to rest (no overshoot and return)
            target = stopping_point(limits, ch.goal_rad, ch.goal_velocity_rad_s)
            velocity = 0.0
            if hold_others and jam_state is State.FOLLOWING:
                # another servo is jammed: one at its torque limit yields to its shaft
                target = hold_target(target, measured, ch.load_fraction)
        if jam_state is State.RETRYING:
            # a retry needs the goal away from the shaft: at least RETRY_NUDGE_UNITS,
            # towards the command (a command near the shaft, or none, proves nothing)
            target = retry_goal(ch.position_rad, target, limit_rad=limit,
                                unit_rad=rx64.POSITION_UNIT_RAD)
        dt = 0.0 if ch.goal_s is None else min(now_s - ch.goal_s, MAX_GOAL_DT_S)
        if ch.resuming:
            before = target - ch.goal_rad   # the gait now against the goal sent last
            goal, goal_velocity = limit_goal(limits, ch.goal_rad, ch.goal_velocity_rad_s,
                                             target, dt, speed_rad_s=resume_speed)
            # until the ramp meets a commanded target: holding (no fresh command yet, as
            # right after a restart) is not the end of the ramp. Meeting a moving gait is
            # landing on it, or the gait passing the goal between two writes (it came
            # towards the goal faster than one write of the ramp covers)
            after = target - goal
            crossed = ch.resume_gap_rad != 0.0 and (before > 0.0) != (ch.resume_gap_rad > 0.0)
            ch.resume_gap_rad = after if command is not None else 0.0
            ch.resuming = command is None or not (abs(after) <= 1e-9 or crossed)
        else:
            goal, goal_velocity = limit_goal(limits, ch.goal_rad, ch.goal_velocity_rad_s,
                                             target, dt)
        # Feed-forward of the commanded velocity plus catch-up on the measured position
        # error: a servo that lags (load, its own dynamics) is allowed to close the gap.
        speed = max(min(abs(velocity), max_speed) * speed_margin
                    + tracking_gain * abs(goal - measured), min_speed)
        if ch.resuming:
            speed = min(speed, resume_speed)
        goal_reg, _ = mapping.to_register(goal)
        if not mapping.in_limits(goal_reg):  # third line of defence
            raise GoalOutOfRangeError(f'servo {ch.spec.id}: goal {goal_reg} outside '
                                      f'{mapping.register_limits}')
        items[ch.spec.id] = _GOAL_SLICE.pack(goal_reg,
                                             rx64.speed_register(min(speed, max_speed)))
        ch.goal_reg, ch.goal_rad = goal_reg, goal
        ch.goal_velocity_rad_s, ch.goal_s = goal_velocity, now_s
    if clamped_joints:
        counters['clamped_joints'] += clamped_joints
        counters['clamped_commands'] += 1
    if items:  # sent together with the cycle's first state read (one write())
        bus.sync_write(Addr.GOAL_POSITION, 4, items, defer=True)

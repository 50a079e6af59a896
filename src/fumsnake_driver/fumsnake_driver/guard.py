"""The command guard's joint limiter: what a servo's goal may do between two writes. No ROS.

Every goal the driver sends passes :func:`limit_goal`, relative to the last goal sent to that
servo (or, after start-up, a reconnection, torque on or an alarm recovery, to its measured
position, with the goal at rest), whatever the command asked for:

- position: within ±``position_rad`` (the joint limit);
- speed: ``|goal_k - goal_(k-1)| <= speed_rad_s * dt`` (the servo's rated no-load speed at its
  supply voltage, or a lower setting): a goal the servo could not follow is never sent;
- acceleration: the goals are samples of one motion accelerating at most at ``accel_rad_s2``
  (the mean speed between two writes changes by at most ``accel_rad_s2`` times the mean of the
  two intervals), which slows down in time to stop on the target instead of overshooting it.

A command far away (a wild 45° from a second publisher, a restarted gait's first pose) is
approached at the limits, never jumped to. A feasible command (the gait: at most 0.84 rad/s and
1.6 rad/s² for the presets) passes with a lag of at most ``v² / (2 a)`` (0.0018 rad, a third of
a register unit, at 200 rad/s²): the goal is kept able to stop on the latest target.

Units: rad, rad/s, rad/s², s.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

#: Phases of the motion computed per call at most (accelerate, cruise, brake, and after a
#: target behind the goal: brake, turn, accelerate again); a float corner case ends early.
_MAX_PHASES = 8
#: Relative tolerance of the phase switches (float rounding on the braking curve).
_REL_TOL = 1e-9


@dataclass(frozen=True)
class GoalLimits:
    """The limits every goal is held to (validated)."""

    position_rad: float
    speed_rad_s: float
    accel_rad_s2: float

    def __post_init__(self):
        for name in ('position_rad', 'speed_rad_s', 'accel_rad_s2'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value}')


def stopping_point(limits: GoalLimits, goal_rad: float, velocity_rad_s: float) -> float:
    """Where a goal moving at ``velocity_rad_s`` comes to rest braking at the acceleration
    limit (within the position limit): the target that holds the joint without overshoot and
    return. :func:`limit_goal` towards it keeps it where it is (the braking is exact)."""
    point = goal_rad + math.copysign(velocity_rad_s * velocity_rad_s
                                     / (2.0 * limits.accel_rad_s2), velocity_rad_s)
    return min(max(point, -limits.position_rad), limits.position_rad)


def limit_goal(limits: GoalLimits, goal_rad: float, velocity_rad_s: float, target_rad: float,
               dt_s: float, *, speed_rad_s: float | None = None) -> tuple[float, float]:
    """The goal ``dt_s`` after ``goal_rad`` (moving at ``velocity_rad_s``) on its way to
    ``target_rad``; ``speed_rad_s`` lowers the speed limit (e.g. the resume ramp).

    The goal follows the time-optimal motion to the target under the limits, in continuous
    time: accelerate at the limit, cruise at the speed limit, brake to rest on the target
    (or, if the target jumped behind it, brake, turn and come back). Sampled at any write
    times, the goals are points of one motion whose speed never exceeds the limit and whose
    acceleration never exceeds its limit, so ``|goal_k - goal_(k-1)| <= speed * dt_k`` and the
    change of the mean speed between two writes is at most ``accel * (dt_(k-1) + dt_k) / 2``.

    Returns ``(goal_rad, velocity_rad_s)``: the goal to send and its speed at that instant,
    the state for the next call. ``dt_s <= 0``: the goal does not move.
    """
    limit = limits.position_rad
    vmax = limits.speed_rad_s if speed_rad_s is None else min(speed_rad_s, limits.speed_rad_s)
    x = min(max(goal_rad, -limit), limit)
    if dt_s <= 0.0:
        return x, velocity_rad_s
    accel = limits.accel_rad_s2
    target = min(max(target_rad, -limit), limit)
    v = min(max(velocity_rad_s, -vmax), vmax)  # a lowered speed limit applies at once
    t = dt_s
    for _ in range(_MAX_PHASES):
        if t <= 0.0:
            break
        error = target - x
        if error == 0.0 and v == 0.0:
            break  # at rest on the target
        s = 1.0 if error > 0.0 or (error == 0.0 and v < 0.0) else -1.0
        d = s * error  # distance to the target, >= 0
        w = s * v      # speed towards it (< 0: moving away)
        if w > 0.0 and w * w >= 2.0 * accel * d * (1.0 - _REL_TOL):
            # on (or beyond) the braking curve: brake at the limit until at rest
            t_stop = w / accel
            if t < t_stop:
                x += s * (w * t - 0.5 * accel * t * t)
                v = s * (w - accel * t)
                break
            landed = w * w <= 2.0 * accel * d * (1.0 + _REL_TOL)
            x = target if landed else x + s * 0.5 * w * t_stop
            v = 0.0
            t -= t_stop
            continue
        if w >= vmax * (1.0 - _REL_TOL):
            # cruising at the speed limit until the braking curve
            t_cruise = max((d - vmax * vmax / (2.0 * accel)) / vmax, 0.0)
            if t < t_cruise:
                x += s * vmax * t
                v = s * vmax
                break
            x += s * vmax * t_cruise
            v = s * vmax
            t -= t_cruise
            continue
        # accelerating towards the target until the speed limit or the braking curve (where
        # the speed would be sqrt(w^2 / 2 + a d))
        tau = min(t, (math.sqrt(0.5 * w * w + accel * d) - w) / accel, (vmax - w) / accel)
        x += s * (w * tau + 0.5 * accel * tau * tau)
        v = s * (w + accel * tau)
        t -= tau
    return min(max(x, -limit), limit), v

"""The goal guard (fumsnake_driver.guard): every goal within the position, speed and
acceleration limits whatever the targets, checked on the sequence of goals it returns (finite
differences computed here), and a feasible gait passing unchanged."""

import math

import numpy as np
import pytest

from fumsnake_driver.guard import GoalLimits, limit_goal, stopping_point

LIMIT = math.radians(30.0)
RATED = 64.0 * 14.8 / 18.5 * 2 * math.pi / 60  # RX-64 no-load speed at 14.8 V: 5.36 rad/s
LIMITS = GoalLimits(position_rad=LIMIT, speed_rad_s=RATED, accel_rad_s2=200.0)
EPS = 1e-9


def run(limits, targets, dts, *, start=0.0, speed=None):
    """Goals and their speeds for a sequence of targets and times between goals."""
    goal, velocity = start, 0.0
    goals, velocities = [], []
    for target, dt in zip(targets, dts, strict=True):
        goal, velocity = limit_goal(limits, goal, velocity, target, dt, speed_rad_s=speed)
        goals.append(goal)
        velocities.append(velocity)
    return np.array(goals), np.array(velocities)


def check_limits(limits, goals, dts, *, start=0.0, speed_rad_s=None):
    """Position, speed and acceleration of the goal sequence (starting at rest at ``start``)
    from its differences: the mean speeds between writes, and their changes over the mean of
    two intervals (the second divided difference of samples at uneven times; for samples of a
    motion with |acceleration| <= a it is within +-a)."""
    vmax = limits.speed_rad_s if speed_rad_s is None else speed_rad_s
    x = np.concatenate([[start], goals])
    v = np.diff(x) / dts
    assert np.all(np.abs(goals) <= limits.position_rad + EPS)
    assert np.all(np.abs(np.diff(x)) <= vmax * dts + EPS)
    a = limits.accel_rad_s2
    assert abs(v[0]) <= a * dts[0] / 2 + 1e-6  # from rest
    assert np.all(np.abs(np.diff(v)) <= a * (dts[1:] + dts[:-1]) / 2 + 1e-6)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_wild_targets_stay_within_every_limit(seed):
    rng = np.random.default_rng(seed)
    n = 3000
    targets = rng.choice([-0.8, 0.8, math.nan], n)  # +-45 deg, and runs of each
    targets = np.where(np.isnan(targets), rng.uniform(-2.0, 2.0, n), targets)
    dts = rng.uniform(0.002, 0.02, n)
    goals, _ = run(LIMITS, targets, dts)
    check_limits(LIMITS, goals, dts)


def test_the_issue_thrash_becomes_a_bounded_dither():
    """A second publisher alternating +-45 deg with a goal at 0 (issue 17: every write jumped
    between -30 and +30 deg, 204 register units): each goal moves at most rated speed x dt."""
    targets = np.array([0.8, -0.8] * 200)
    dts = np.full(len(targets), 0.01)
    goals, velocities = run(LIMITS, targets, dts)
    check_limits(LIMITS, goals, dts)
    steps = np.abs(np.diff(goals))
    assert steps.max() <= RATED * 0.01 + EPS  # 0.0536 rad = 10.5 register units, not 204
    # the goal's speed never reverses within one write: from +5 to -5 rad/s takes 50 ms
    assert np.all(np.abs(np.diff(velocities)) <= 200.0 * 0.01 + 1e-6)


def test_a_step_is_approached_and_landed_on_without_overshoot():
    dts = np.full(200, 0.01)
    goals, velocities = run(LIMITS, np.full(200, 0.5), dts)
    check_limits(LIMITS, goals, dts)
    assert goals.max() <= 0.5 + EPS and np.all(np.diff(goals) >= -EPS)  # monotonic, no overshoot
    reached = int(np.argmax(goals == 0.5))
    assert goals[reached] == 0.5 and np.all(goals[reached:] == 0.5)
    # the time-optimal profile under these limits: accelerate, cruise at the rated speed,
    # brake; it needs at least d / v + v / a seconds
    assert (reached + 1) * 0.01 >= 0.5 / RATED + RATED / 200.0 - 0.01
    assert np.abs(velocities).max() == pytest.approx(RATED)


def test_targets_beyond_the_limit_are_clamped():
    dts = np.full(100, 0.01)
    goals, _ = run(LIMITS, np.full(100, math.radians(45.0)), dts)
    assert goals[-1] == LIMIT and goals.max() == LIMIT


def test_a_lower_speed_limits_the_resume_ramp():
    dts = np.full(100, 0.01)
    goals, _ = run(LIMITS, np.full(100, 0.3), dts, speed=0.5)
    check_limits(LIMITS, goals, dts, speed_rad_s=0.5)
    assert goals[-1] == pytest.approx(0.3, abs=1e-9) and goals[50] < 0.3


def test_a_moving_goal_holds_at_its_stopping_point_without_return():
    goal, velocity = 0.0, 0.0
    for _ in range(30):  # moving at the rated speed
        goal, velocity = limit_goal(LIMITS, goal, velocity, LIMIT, 0.01)
    hold = stopping_point(LIMITS, goal, velocity)
    assert hold == pytest.approx(goal + velocity ** 2 / 400.0)
    goals = []
    for _ in range(40):
        assert stopping_point(LIMITS, goal, velocity) == pytest.approx(hold, abs=1e-9)
        goal, velocity = limit_goal(LIMITS, goal, velocity, hold, 0.01)
        goals.append(goal)
    assert np.all(np.diff(goals) >= -EPS) and goals[-1] == pytest.approx(hold, abs=1e-9)


def test_no_time_no_motion():
    assert limit_goal(LIMITS, 0.1, 0.0, 0.5, 0.0) == (0.1, 0.0)


@pytest.mark.parametrize('loop_hz, max_rad, rms_rad', [
    (100.0, 0.0065, 0.001),  # the default loop rate: some cycles see no new command, some two
    (300.0, 0.008, 0.003),   # flat out: each command seen ~3 times, its steps smoothed
])
def test_the_gait_passes(loop_hz, max_rad, rms_rad):
    """Eq. 20 sidewinding (25 deg, 110 deg/s: 0.84 rad/s, 1.6 rad/s^2 at most) sampled at
    100 Hz, through a loop at ``loop_hz`` with +-10 % jittered periods: the goals stay within
    ~one register unit (0.0051 rad) of the latest command, and no further from the continuous
    wave than the 100 Hz samples themselves are (one command step, 0.0084 rad) plus 0.0015."""
    rng = np.random.default_rng(3)
    amplitude, omega = math.radians(25.0), math.radians(110.0)
    t, goal, velocity = 0.0, 0.0, 0.0
    off_command, off_wave = [], []
    while t < 6.0:
        dt = (1.0 / loop_hz) * (1.0 + 0.2 * (rng.random() - 0.5))
        t += dt
        command = amplitude * math.sin(omega * math.floor(t * 100.0) / 100.0)
        goal, velocity = limit_goal(LIMITS, goal, velocity, command, dt)
        off_command.append(goal - command)
        off_wave.append(goal - amplitude * math.sin(omega * t))
    off_command = np.array(off_command)
    assert np.abs(off_command).max() <= max_rad
    assert np.sqrt(np.mean(off_command ** 2)) <= rms_rad
    assert np.abs(off_wave).max() <= amplitude * omega * 0.01 + 0.0015


def test_limits_validate():
    with pytest.raises(ValueError, match='accel_rad_s2'):
        GoalLimits(position_rad=LIMIT, speed_rad_s=RATED, accel_rad_s2=0.0)
    with pytest.raises(ValueError, match='speed_rad_s'):
        GoalLimits(position_rad=LIMIT, speed_rad_s=math.nan, accel_rad_s2=1.0)

"""Lock-step tracking: settle, step, rejects, gaps, model failures; body poses."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.body import CompiledPoses, TailPose, body_pose, quaternion
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.chart import rotation_zxy
from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_dynamics.tracking import (
    BadCommand,
    CommandTracker,
    Outcome,
    check_command,
    start_state,
)
from fumsnake_gait.gait import preset


@pytest.fixture
def eq21(paper_model):
    source = Eq20Trajectory(preset('sidewinding'), paper_model.n_links - 1)
    times = np.arange(30) * 0.01
    q, qd, qdd = source.sample(times)
    return [check_command(paper_model.n_joints, t, *x)
            for t, *x in zip(times, q, qd, qdd, strict=True)]


def test_check_command_rejects_nan_and_wrong_lengths():
    with pytest.raises(BadCommand, match='positions: expected 4 values, got 3'):
        check_command(4, 0.0, [0, 0, 0], [0] * 4, [0] * 4)
    with pytest.raises(BadCommand, match='velocities hold NaN'):
        check_command(4, 0.0, [0] * 4, [0, math.nan, 0, 0], [0] * 4)
    with pytest.raises(BadCommand, match='not finite'):
        check_command(4, math.inf, [0] * 4, [0] * 4, [0] * 4)


def test_settle_then_step_as_the_library_does(paper_dyn, eq21):
    tracker = CommandTracker(paper_dyn)
    assert tracker.on_command(eq21[0]) == (Outcome.SETTLE, None)
    assert tracker.on_command(eq21[1])[0] is Outcome.PENDING   # kept while settling
    assert tracker.on_command(eq21[2])[0] is Outcome.PENDING
    state = start_state(paper_dyn, eq21[0], settle_s=3.0)
    backlog = tracker.started(state)
    assert backlog == eq21[1:3]
    results = [tracker.on_command(c)[1] for c in backlog + eq21[3:]]
    # the library directly: settle, impulsive start, step()
    ref = sim.impulsive_joint_velocity(paper_dyn, sim.settle(paper_dyn, eq21[0].q).state,
                                       eq21[0].qd)
    ref = sim.ModelState(ref.t_s, ref.q, ref.qd, eq21[0].qdd, ref.base)
    for command, result in zip(eq21[1:], results, strict=True):
        ref_step = sim.step(paper_dyn, ref, command.q, command.qd, command.qdd,
                            command.t_s - ref.t_s)
        ref = ref_step.state
        np.testing.assert_array_equal(result.tau, ref_step.tau)
    np.testing.assert_array_equal(tracker.state.q, ref.q)
    assert tracker.state_before(0.105)[1] is eq21[10]


def test_out_of_order_and_gaps(paper_dyn, eq21):
    tracker = CommandTracker(paper_dyn, max_gap_s=0.05)
    tracker.on_command(eq21[0])
    tracker.started(start_state(paper_dyn, eq21[0], settle_s=0.5))
    tracker.on_command(eq21[1])
    before = tracker.state
    with pytest.raises(BadCommand, match='not after the model state'):
        tracker.on_command(eq21[1])
    assert tracker.state is before and tracker.rejected == 1
    outcome, _ = tracker.on_command(eq21[20])      # 0.19 s later: a gap
    assert outcome is Outcome.SETTLE and tracker.gaps == 1
    assert 'gap of 0.190 s' in tracker.last_problem
    assert tracker.state is None and tracker.settling is eq21[20]


def test_a_model_failure_resettles(paper_dyn, eq21):
    tracker = CommandTracker(paper_dyn)
    tracker.on_command(eq21[0])
    state = start_state(paper_dyn, eq21[0], settle_s=0.5)
    q = state.q.copy()
    q[4] = math.radians(90.0)  # roll at the gimbal lock: the VSOP block is singular
    tracker.started(sim.ModelState(state.t_s, q, state.qd, state.qdd_joints))
    outcome, _ = tracker.on_command(eq21[1])
    assert outcome is Outcome.SETTLE and tracker.model_failures == 1
    assert 'model failed' in tracker.last_problem


def test_quaternion_and_body_pose(paper_model, paper_dyn, eq21):
    rng = np.random.default_rng(3)
    for _ in range(5):
        r = rotation_zxy(*rng.uniform(-3, 3, 3))
        x, y, z, w = quaternion(r)
        rebuilt = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(rebuilt, r, atol=1e-12)
    state = start_state(paper_dyn, eq21[0], settle_s=1.0)
    pose = body_pose(paper_model, state.q, state.qd, state.base)
    np.testing.assert_allclose(pose.link_origins[0], state.q[[2, 1, 0]], atol=1e-12)
    # consecutive links join end to end
    ends = pose.link_origins + paper_model.length_m * pose.link_rotations[:, :, 0]
    np.testing.assert_allclose(ends[:-1], pose.link_origins[1:], atol=1e-12)
    # the twist is the derivative of the pose
    h = 1e-6
    ahead = body_pose(paper_model, state.q + h * state.qd, state.qd, state.base)
    np.testing.assert_allclose((ahead.link_origins[0] - pose.link_origins[0]) / h,
                               pose.tail_linear_velocity, atol=1e-5)
    skew = (ahead.link_rotations[0] - pose.link_rotations[0]) / h @ pose.link_rotations[0].T
    omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    np.testing.assert_allclose(omega, pose.tail_angular_velocity, atol=1e-4)
    # the cheap tail pose equals the chain's
    position, rot, linear, angular = TailPose(paper_model)(state.q, state.qd, state.base)
    np.testing.assert_allclose(position, pose.link_origins[0], atol=1e-12)
    np.testing.assert_allclose(rot, pose.link_rotations[0], atol=1e-12)
    for got, want in zip((linear, angular), pose.tail_twist_in_link1(), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)
    # cylinder markers: z axis along the link
    for quat, rot in zip(pose.cylinder_orientations(), pose.link_rotations, strict=True):
        x, y, z, w = quat
        z_axis = np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])
        np.testing.assert_allclose(z_axis, rot[:, 0], atol=1e-12)


def test_compiled_poses_equal_the_numpy_ones(paper_model):
    """What the node publishes (CompiledPoses) equals TailPose and body_pose, in any chart and
    through every branch of the quaternion (random orientations)."""
    poses = CompiledPoses(paper_model)
    tail = TailPose(paper_model)
    rng = np.random.default_rng(8)
    for k in range(100):
        q = rng.uniform(-3.0, 3.0, paper_model.n_dof)
        qd = rng.normal(0.0, 2.0, paper_model.n_dof)
        base = rotation_zxy(*rng.uniform(-3, 3, 3)) if k % 2 else None
        position, rot, linear, angular = tail(q, qd, base)
        np.testing.assert_allclose(
            poses.tail(q, qd, base), np.concatenate((position, quaternion(rot), linear, angular)),
            atol=1e-12)
        pose = body_pose(paper_model, q, qd, base)
        np.testing.assert_allclose(
            poses.links(q, base), np.hstack((pose.link_centres, pose.cylinder_orientations())),
            atol=1e-12)


def point(q, qd, qdd):
    from types import SimpleNamespace

    return SimpleNamespace(positions=q, velocities=qd, accelerations=qdd)


def test_named_command_reorders_to_the_robots_joints():
    from fumsnake_dynamics.tracking import named_command

    robot = ['a', 'b', 'c']
    same = named_command(robot, robot, [point([1, 2, 3], [4, 5, 6], [7, 8, 9])], 0.5)
    np.testing.assert_array_equal(same.q, [1, 2, 3])
    other = named_command(robot, ['c', 'a', 'b'], [point([3, 1, 2], [6, 4, 5], [9, 7, 8])], 0.5,
                          stamp='s')
    for got, want in ((other.q, [1, 2, 3]), (other.qd, [4, 5, 6]), (other.qdd, [7, 8, 9])):
        np.testing.assert_array_equal(got, want)
    assert other.t_s == 0.5 and other.stamp == 's'


@pytest.mark.parametrize('names, points, match', [
    (['a', 'b', 'x'], [point([0] * 3, [0] * 3, [0] * 3)], "not the robot's"),
    (['a', 'b', 'c'], [], 'expected one trajectory point, got 0'),
    (['c', 'b', 'a'], [point([0] * 2, [0] * 3, [0] * 3)], 'positions: expected 3 values'),
    (['c', 'b', 'a'], [point([0] * 3, [0, math.nan, 0], [0] * 3)], 'velocities hold NaN'),
])
def test_named_command_refuses_what_check_command_refuses_and_other_joints(names, points,
                                                                           match):
    from fumsnake_dynamics.tracking import named_command

    with pytest.raises(BadCommand, match=match):
        named_command(['a', 'b', 'c'], names, points, 0.0)


def test_settled_start_is_start_state_with_its_torques(paper_dyn, eq21):
    from fumsnake_dynamics.tracking import settled_start

    command, state, tau = settled_start(paper_dyn, eq21[0], 1.0)
    ref = start_state(paper_dyn, eq21[0], settle_s=1.0)
    assert command is eq21[0]
    np.testing.assert_array_equal(state.q, ref.q)
    np.testing.assert_array_equal(tau, paper_dyn.mixed(ref.q, ref.qd, command.qdd,
                                                       ref.base).tau)


def test_interval_is_from_the_state_before_the_latest(paper_dyn, eq21):
    tracker = CommandTracker(paper_dyn)
    tracker.on_command(eq21[0])
    assert tracker.interval_s(0.0) == 0.0
    tracker.started(start_state(paper_dyn, eq21[0], settle_s=1.0))
    tracker.on_command(eq21[1])
    assert tracker.interval_s(eq21[1].t_s) == pytest.approx(0.01)

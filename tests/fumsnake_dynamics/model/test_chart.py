"""VSOP charts: the same physics in another chart; runs through the gimbal lock of the paper."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.model import Dynamics, reference
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.chart import angles_zxy, paper_angles, rechart, rotation_zxy
from fumsnake_dynamics.model.kinematics import forward_kinematics, link_motion
from fumsnake_dynamics.model.trajectory import Eq20Trajectory, HeldPose, half_step_times
from fumsnake_gait.gait import preset


def _random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_zxy_angles_round_trip():
    rng = np.random.default_rng(71)
    for _ in range(50):
        angles = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        np.testing.assert_allclose(angles_zxy(rotation_zxy(*angles)), angles, atol=1e-12)


def test_chart_rotates_the_vsop_hinges_in_both_implementations(paper_dyn, paper_model):
    """R_tail = B Rz(q4) Rx(q5) Ry(q6) R_tail(0), compiled and reference alike."""
    rng = np.random.default_rng(72)
    zero = forward_kinematics(paper_model, np.zeros(paper_model.n_dof))[5][:3, :3]
    for _ in range(5):
        base = _random_rotation(rng)
        q = rng.uniform(-1, 1, paper_model.n_dof)
        world = forward_kinematics(paper_model, q, base)
        expected = base @ rotation_zxy(*q[3:6]) @ zero
        np.testing.assert_allclose(world[5][:3, :3], expected, atol=1e-12)
        np.testing.assert_allclose(world[2][:3, 3], q[[2, 1, 0]], atol=1e-15)  # slides x, y, z
        q[0] = -0.01  # partly below ground: the contact terms take part
        qd = rng.normal(size=paper_model.n_dof)
        fast = paper_dyn.terms(q, qd, base)
        ref = reference.terms(paper_model, q, qd, base)
        for name in ('M', 'H', 'G', 'F'):
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-11,
                                       atol=1e-11, err_msg=name)


def test_rechart_keeps_the_physical_state_and_the_torques(paper_dyn, paper_model, random_state):
    rng = np.random.default_rng(73)
    for _ in range(5):
        q, qd = random_state(paper_model, rng, below_ground=True)
        qdd_j = rng.normal(size=paper_model.n_joints)
        base = _random_rotation(rng)
        y = np.concatenate((q[:6], qd[:6]))
        new_base, new_y = rechart(base, y)
        q2 = np.concatenate((new_y[:6], q[6:]))
        qd2 = np.concatenate((new_y[6:], qd[6:]))
        before = link_motion(paper_model, q, qd, np.zeros_like(q), base)
        after = link_motion(paper_model, q2, qd2, np.zeros_like(q), new_base)
        np.testing.assert_allclose(after.cg, before.cg, atol=1e-12)
        np.testing.assert_allclose(after.rotation, before.rotation, atol=1e-12)
        np.testing.assert_allclose(after.velocity, before.velocity, atol=1e-12)
        np.testing.assert_allclose(after.omega, before.omega, atol=1e-12)
        a = paper_dyn.mixed(q, qd, qdd_j, base)
        b = paper_dyn.mixed(q2, qd2, qdd_j, new_base)
        np.testing.assert_allclose(b.tau, a.tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(paper_angles(new_base, new_y[3:6]),
                                   paper_angles(base, y[3:6]), atol=1e-12)


def test_free_body_tumbles_through_many_gimbal_locks(paper_model):
    """Rolling at 4 rev/s about its axis in the air (no gravity, no ground) for 1 s: the paper
    chart would stop at the first roll = 90 deg; with charts, momentum and energy stay put up to
    RK4's truncation error (dt^4: 1.2e-6 at 1 ms, 4.6e-9 at 0.25 ms, the same order as without
    re-charting), so the re-charts themselves add nothing."""
    model = paper_model.with_ground(enabled=False, gravity_m_s2=0.0)
    dyn = Dynamics(model)
    q_j = Eq20Trajectory(preset('sidewinding'), 5).sample(np.array([0.3]))[0][0]
    dt, n = 2.5e-4, 4000
    qa, qda, qdda = HeldPose(q_j).sample(half_step_times(0.0, dt, n))
    y0 = np.zeros(12)
    y0[9:12] = (0.5, 8 * math.pi, 1.0)
    run = dyn.integrate(0.0, y0, qa, qda, qdda, dt)
    assert len(run.charts) >= 5

    def invariants(k):
        base = run.charts[run.chart[k]]
        q = np.concatenate((run.vsop[k], q_j))
        qd = np.concatenate((run.vsop_rate[k], np.zeros_like(q_j)))
        motion = link_motion(model, q, qd, np.zeros_like(q), base)
        inertia = np.diag(model.inertia_cg)
        angular = sum(r @ inertia @ r.T @ w + np.cross(c, model.mass_kg * v)
                      for r, w, c, v in zip(motion.rotation, motion.omega, motion.cg,
                                            motion.velocity, strict=True))
        return angular, reference.kinetic_energy(model, q, qd, base)

    l0, e0 = invariants(0)
    l1, e1 = invariants(-1)
    assert np.abs(l1 - l0).max() < 2e-8 * np.abs(l0).max()
    assert abs(e1 - e0) < 2e-8 * e0


def test_rolling_gait_runs_on_the_ground(paper_dyn, paper_model):
    source = Eq20Trajectory(preset('rolling'), paper_model.n_links - 1)
    settled = sim.settle(paper_dyn, source.sample(np.array([0.0]))[0][0], duration_s=1.0)
    run = sim.run(paper_dyn, settled.state, source, duration_s=6.0)
    assert len(run.charts) > 1  # it went past roll = 60 deg
    assert np.all(np.isfinite(run.tau))
    assert np.all(np.isfinite(run.paper_vsop()))
    assert np.abs(run.tau).max() < 5.0
    state = sim.state_at(run, source)
    assert state.base is not None  # ends in a chart of its own
    np.testing.assert_allclose(state.paper_vsop, run.paper_vsop()[-1], atol=1e-12)
    ahead = sim.look_ahead(paper_dyn, state, source)
    assert np.all(np.isfinite(ahead.peak_abs_nm))
    np.testing.assert_allclose(ahead.vsop[0], run.paper_vsop()[-1], atol=1e-12)
    np.testing.assert_allclose(ahead.tau[0], run.tau[-1], atol=1e-9)


def test_identity_chart_is_the_paper_chart():
    angles = np.array([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(paper_angles(np.eye(3), angles), angles)
    with pytest.raises(TypeError):
        rotation_zxy(0.1, 0.2)

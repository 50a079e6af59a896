"""Eqs. 16-19 (mixed inverse dynamics), its singular-block guard, and conservation laws."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.model import Dynamics, NonFiniteState, SingularVSOPBlock, reference
from fumsnake_dynamics.model.chart import rotation_zxy
from fumsnake_dynamics.model.kinematics import link_motion
from fumsnake_dynamics.model.trajectory import Eq20Trajectory, HeldPose, half_step_times
from fumsnake_gait.gait import preset


def test_mixed_solution_satisfies_eq16(paper_dyn, paper_model, random_state):
    rng = np.random.default_rng(51)
    for _ in range(10):
        q, qd = random_state(paper_model, rng, below_ground=True)
        qdd_j = rng.normal(0.0, 3.0, paper_model.n_joints)
        res = paper_dyn.mixed(q, qd, qdd_j)
        t = reference.terms(paper_model, q, qd)
        qdd = np.concatenate((res.qdd_vsop, qdd_j))
        lhs = t.M @ qdd + t.H + t.G + t.F
        np.testing.assert_allclose(lhs[:6], 0.0, atol=1e-10)
        np.testing.assert_allclose(lhs[6:], res.tau, atol=1e-10)


def test_compiled_and_numpy_mixed_agree(paper_model, random_state):
    rng = np.random.default_rng(52)
    q, qd = random_state(paper_model, rng, below_ground=True)
    qdd_j = rng.normal(0.0, 3.0, paper_model.n_joints)
    a = Dynamics(paper_model).mixed(q, qd, qdd_j)
    b = Dynamics(paper_model, backend='numpy').mixed(q, qd, qdd_j)
    np.testing.assert_allclose(a.qdd_vsop, b.qdd_vsop, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(a.tau, b.tau, rtol=1e-10, atol=1e-10)
    assert a.pivot == pytest.approx(b.pivot, rel=1e-9)


@pytest.mark.parametrize('backend', ['compiled', 'numpy'])
@pytest.mark.parametrize('roll_deg', [90.0, -90.0, 89.9999])
def test_gimbal_lock_of_the_vsop_block_is_reported(paper_model, backend, roll_deg):
    dyn = Dynamics(paper_model, backend=backend)
    q = np.zeros(paper_model.n_dof)
    q[4] = math.radians(roll_deg)
    q[0] = 0.5  # in the air
    with pytest.raises(SingularVSOPBlock, match='roll = \\+/-90 deg'):
        dyn.mixed(q, np.zeros_like(q), np.zeros(paper_model.n_joints))


def test_moderate_roll_is_accepted(paper_dyn, paper_model):
    q = np.zeros(paper_model.n_dof)
    q[4] = math.radians(80.0)
    q[0] = 0.5
    res = paper_dyn.mixed(q, np.zeros_like(q), np.zeros(paper_model.n_joints))
    assert res.pivot > 1e-3
    np.testing.assert_allclose(res.qdd_vsop[0], -9.81, rtol=1e-12)  # free fall along z


def test_integrate_reports_gimbal_lock_with_its_time(paper_model):
    free = paper_model.with_ground(enabled=False, gravity_m_s2=0.0)
    dyn = Dynamics(free)
    n = 200
    times = half_step_times(0.0, 1e-3, n)
    qa, qda, qdda = HeldPose(np.zeros(free.n_joints)).sample(times)
    y0 = np.zeros(12)
    y0[4] = math.radians(80.0)
    y0[10] = math.radians(100.0)  # rolling at 100 deg/s reaches 90 deg after 0.1 s
    with pytest.raises(SingularVSOPBlock, match=r'at t = 0\.(099|1) s'):
        dyn.integrate(0.0, y0, qa, qda, qdda, 1e-3, rechart_roll_rad=None)
    run = dyn.integrate(0.0, y0, qa, qda, qdda, 1e-3)  # default: re-charts at 60 deg
    assert len(run.charts) == 2
    # a straight body rolls freely about its axis: 80 + 100 * 0.2 = 100 deg after 0.2 s
    final = rotation_zxy(*run.paper_vsop()[-1, 3:6])
    np.testing.assert_allclose(final, rotation_zxy(0.0, math.radians(100.0), 0.0), atol=1e-9)


def test_non_finite_input_is_rejected(paper_dyn, paper_model):
    q = np.zeros(paper_model.n_dof)
    qd = np.zeros(paper_model.n_dof)
    qd[3] = math.nan
    with pytest.raises(NonFiniteState, match='qd'):
        paper_dyn.mixed(q, qd, np.zeros(paper_model.n_joints))
    with pytest.raises(ValueError, match='shape'):
        paper_dyn.mixed(q[:5], q[:5], np.zeros(paper_model.n_joints))


def _momentum(model, q, qd):
    motion = link_motion(model, q, qd, np.zeros_like(q))
    inertia = np.diag(model.inertia_cg)
    linear = np.zeros(3)
    angular = np.zeros(3)
    for k in range(model.n_links):
        p = model.mass_kg * motion.velocity[k]
        rot = motion.rotation[k]
        linear += p
        angular += rot @ inertia @ rot.T @ motion.omega[k] + np.cross(motion.cg[k], p)
    return linear, angular


def test_free_snake_conserves_momentum_while_its_joints_move(paper_model):
    """No ground, no gravity: the joint torques are internal, so the linear and angular
    momentum of the whole body stay constant while it sidewinds in the air (RK4, 1 ms, 2 s:
    tolerance 1e-10 relative; measured ~1e-12)."""
    free = paper_model.with_ground(enabled=False, gravity_m_s2=0.0)
    dyn = Dynamics(free)
    dt, n = 1e-3, 2000
    source = Eq20Trajectory(preset('sidewinding'), free.n_links - 1)
    qa, qda, qdda = source.sample(half_step_times(0.0, dt, n))
    y0 = np.array([0, 0, 0, 0, 0, 0, 0.1, 0.2, -0.1, 0.3, -0.2, 0.1])
    run = dyn.integrate(0.0, y0, qa, qda, qdda, dt)
    p0, l0 = _momentum(free, np.concatenate((run.vsop[0], qa[0])),
                       np.concatenate((run.vsop_rate[0], qda[0])))
    p1, l1 = _momentum(free, np.concatenate((run.vsop[-1], qa[-1])),
                       np.concatenate((run.vsop_rate[-1], qda[-1])))
    assert np.abs(p1 - p0).max() < 1e-10 * np.abs(p0).max()
    assert np.abs(l1 - l0).max() < 1e-10 * np.abs(l0).max()
    assert np.abs(run.vsop[-1] - run.vsop[0]).max() > 0.1  # it did move


def test_rigid_body_in_free_flight_conserves_energy(paper_model):
    """Joints held, gravity on, no ground: T + V constant (tolerance 1e-10 J over 2 s)."""
    model = paper_model.with_ground(enabled=False)
    dyn = Dynamics(model)
    q_j = Eq20Trajectory(preset('sidewinding'), 5).sample(np.array([0.0]))[0][0]
    dt, n = 1e-3, 2000
    qa, qda, qdda = HeldPose(q_j).sample(half_step_times(0.0, dt, n))
    y0 = np.array([0, 0, 0, 0, 0, 0, 0.1, 0.2, -0.1, 0.3, -0.2, 0.1])
    run = dyn.integrate(0.0, y0, qa, qda, qdda, dt)

    def energy(k):
        q = np.concatenate((run.vsop[k], q_j))
        qd = np.concatenate((run.vsop_rate[k], np.zeros_like(q_j)))
        return reference.kinetic_energy(model, q, qd) + reference.potential_energy(model, q)

    assert abs(energy(-1) - energy(0)) < 1e-10
    assert run.vsop[-1, 0] < -15.0  # it fell about g t^2 / 2 = 19.6 m
    # free fall: the joints feel what they would feel without gravity (equivalence principle)
    weightless = Dynamics(model.with_ground(gravity_m_s2=0.0)).integrate(0.0, y0, qa, qda, qdda,
                                                                          dt)
    np.testing.assert_allclose(run.tau, weightless.tau, atol=1e-10)

"""Runs of the model: the settled start, the paper's claims on its own case, look-ahead, step.

The paper's case: config/paper_sim.yaml (Table 2) following Eq. 21 (preset 'sidewinding') for
10 s at dt = 1 ms, after 3 s of settling with the joints held at the gait's t = 0 pose.
"""

import numpy as np
import pytest

from fumsnake_dynamics.model import Dynamics, DynamicsError, TrajectoryMismatch, fast
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.kinematics import link_motion
from fumsnake_dynamics.model.trajectory import (
    Eq20Trajectory,
    GeneratorTrajectory,
    QuinticSegment,
    half_step_times,
)
from fumsnake_gait.gait import GaitGenerator, GeneratorSettings, preset

PERIOD_S = 360.0 / 110.0


@pytest.fixture(scope='module')
def source(paper_model):
    return Eq20Trajectory(preset('sidewinding'), paper_model.n_links - 1)


@pytest.fixture(scope='module')
def settled(paper_dyn, source):
    return sim.settle(paper_dyn, source.sample(np.array([0.0]))[0][0])


@pytest.fixture(scope='module')
def paper_run(paper_dyn, settled, source):
    return sim.run(paper_dyn, settled.state, source, duration_s=10.0, dt_s=1e-3)


def _window(run, t0, t1):
    mask = (run.t >= t0) & (run.t < t1)
    return np.abs(run.tau[mask]).max(axis=0)


def _com(model, vsop, q_joints):
    q = np.concatenate((vsop, q_joints))
    return link_motion(model, q, np.zeros_like(q), np.zeros_like(q)).cg.mean(axis=0)


def test_settling_comes_to_rest_on_the_ground(settled, paper_dyn, paper_model):
    assert settled.residual_rate < sim.SETTLED_RATE
    t = paper_dyn.terms(settled.state.q, settled.state.qd)
    weight = paper_model.n_links * paper_model.mass_kg * 9.81
    assert t.contact[:, 2].sum() == pytest.approx(weight, rel=1e-3)  # the ground carries it
    assert np.abs(t.contact[:, :2]).max() < 1e-3                      # and nothing slides


def test_claim_torques_are_periodic_after_the_start(paper_run):
    second = _window(paper_run, PERIOD_S, 2 * PERIOD_S)
    third = _window(paper_run, 2 * PERIOD_S, 3 * PERIOD_S)
    np.testing.assert_allclose(third, second, rtol=0.01)
    t = paper_run.t[(paper_run.t >= PERIOD_S) & (paper_run.t < 2 * PERIOD_S)]
    shifted = np.column_stack([np.interp(t + PERIOD_S, paper_run.t, paper_run.tau[:, j])
                               for j in range(paper_run.tau.shape[1])])
    now = np.column_stack([np.interp(t, paper_run.t, paper_run.tau[:, j])
                           for j in range(paper_run.tau.shape[1])])
    rms_change = np.sqrt(np.mean((shifted - now) ** 2))
    assert rms_change < 0.01 * np.sqrt(np.mean(now ** 2))


def test_claim_start_spike_appears_only_from_an_unsettled_start(paper_dyn, paper_model,
                                                                source, paper_run):
    steady = _window(paper_run, PERIOD_S, 3 * PERIOD_S).max()
    assert _window(paper_run, 0.0, 0.5).max() < 0.5 * steady  # settled: no spike
    q0 = source.sample(np.array([0.0]))[0][0]
    unsettled = sim.ModelState(0.0, np.concatenate((sim.resting_on_ground(paper_dyn, q0), q0)),
                               np.zeros(paper_model.n_dof), np.zeros(paper_model.n_joints))
    run = sim.run(paper_dyn, unsettled, source, duration_s=2.0)
    assert _window(run, 0.0, 0.5).max() > 1.2 * steady


def test_claim_middle_joints_peak_above_the_end_joints(paper_run):
    peaks = _window(paper_run, PERIOD_S, 10.0)
    for axis in (0, 1):  # horizontal, vertical
        p = peaks[axis::2]
        assert min(p[1], p[2], p[3]) > max(p[0], p[4])


def test_eq21_body_rests_rolled_so_horizontal_joints_carry_weight_too(settled, paper_run):
    """Evidence for docs/dynamics.md: with Eq. 21's identical h and v waves every universal
    joint bends along its diagonal, the held t = 0 pose rolls about 50 deg onto its side, and
    stays so while sidewinding: the claim 'vertical above horizontal' then fails at joints 1-3."""
    assert 40.0 < np.degrees(settled.state.q[4]) < 60.0
    roll_deg = np.degrees(paper_run.vsop[:, 4])
    assert 40.0 < roll_deg.min() < roll_deg.max() < 60.0
    peaks = _window(paper_run, PERIOD_S, 10.0)
    h, v = peaks[0::2], peaks[1::2]
    assert list(v > h) == [False, False, False, True, True]


def test_claim_body_moves_sideways(paper_run, paper_model, source):
    q_start = source.sample(paper_run.t[[0, -1]])[0]
    start = _com(paper_model, paper_run.vsop[0], q_start[0])
    end = _com(paper_model, paper_run.vsop[-1], q_start[1])
    moved = end - start
    # the body lies along x: sideways is y
    assert abs(moved[1]) > 0.3
    assert abs(moved[1]) > 5.0 * abs(moved[0])


def test_look_ahead_from_a_mid_run_state_predicts_the_run(paper_dyn, paper_run, source):
    k = 4000
    state = sim.state_at(paper_run, source, k)
    ahead = sim.look_ahead(paper_dyn, state, source)
    n = len(ahead.t)
    assert ahead.t[-1] == pytest.approx(paper_run.t[k] + PERIOD_S, abs=1e-3)
    np.testing.assert_allclose(ahead.tau, paper_run.tau[k:k + n], atol=1e-9)
    np.testing.assert_allclose(ahead.peak_abs_nm, np.abs(ahead.tau).max(axis=0))
    rows = np.searchsorted(ahead.t, ahead.peak_time_s)
    np.testing.assert_allclose(np.abs(ahead.tau[rows, np.arange(len(rows))]), ahead.peak_abs_nm)


def test_look_ahead_of_a_live_generator(paper_dyn, paper_model, paper_config):
    settings = GeneratorSettings(
        n_universal_joints=5, joint_limit_rad=paper_config.joint_limit_rad,
        max_speed_rad_s=paper_config.servo_model.no_load_speed_rad_s, ramp_s=1.0)
    gen = GaitGenerator(settings, preset('sidewinding'))
    state = sim.settle(paper_dyn, np.zeros(paper_model.n_joints), duration_s=1.0).state
    gen.start(0.0)
    ahead = sim.look_ahead(paper_dyn, state, GeneratorTrajectory(gen), duration_s=2.0)
    assert gen.state(0.0).value == 'starting'  # the live generator was not advanced
    assert np.all(np.isfinite(ahead.tau))
    assert 0.05 < ahead.peak_abs_nm.max() < 2.0


def test_lock_step_stepping_follows_the_direct_run(paper_dyn, paper_run, source):
    state = sim.state_at(paper_run, source, 2000)
    period_s = 0.01
    for i in range(1, 51):
        q, qd, qdd = (x[0] for x in source.sample(np.array([state.t_s + period_s])))
        result = sim.step(paper_dyn, state, q, qd, qdd, period_s)
        state = result.state
        k = 2000 + 10 * i
        assert state.t_s == pytest.approx(paper_run.t[k])
        np.testing.assert_allclose(result.tau, paper_run.tau[k], atol=1e-5)
    np.testing.assert_allclose(state.vsop, paper_run.vsop[2500], atol=1e-7)


def test_a_trajectory_that_starts_elsewhere_is_rejected(paper_dyn, settled, paper_model):
    other = Eq20Trajectory(preset('sidewinding'), paper_model.n_links - 1, t0_s=0.7)
    with pytest.raises(TrajectoryMismatch, match='rad away'):
        sim.run(paper_dyn, settled.state, other, duration_s=0.1)


def test_impulsive_start_keeps_the_vsop_momentum(paper_dyn, settled, source):
    qd_j = source.sample(np.array([0.0]))[1][0]
    after = sim.impulsive_joint_velocity(paper_dyn, settled.state, qd_j)
    m_before = paper_dyn.terms(settled.state.q, settled.state.qd).M
    np.testing.assert_allclose((m_before @ after.qd)[:6], (m_before @ settled.state.qd)[:6],
                               atol=1e-12)


def test_numpy_backend_integrates_the_same(paper_model, settled, source):
    a = sim.run(Dynamics(paper_model), settled.state, source, duration_s=0.02)
    b = sim.run(Dynamics(paper_model, backend='numpy'), settled.state, source, duration_s=0.02)
    np.testing.assert_allclose(a.tau, b.tau, atol=1e-10)
    np.testing.assert_allclose(a.vsop, b.vsop, atol=1e-12)


def test_rk4_converges_at_one_millisecond(paper_dyn, settled, source):
    """The convergence study in small (docs/dynamics.md has the 10 s table): torque peaks at
    dt = 1 ms within 2 mN m of dt = 0.125 ms, the tail within 10 um, and errors shrink with
    dt. (Eq. 5's force jumps at touch-down, so the order is below RK4's 4.)"""
    ref = sim.run(paper_dyn, settled.state, source, duration_s=2.0, dt_s=1.25e-4)
    peak_ref = np.abs(ref.tau).max(axis=0)
    errors = {}
    for dt in (4e-3, 1e-3):
        run = sim.run(paper_dyn, settled.state, source, duration_s=2.0, dt_s=dt)
        errors[dt] = (np.abs(np.abs(run.tau).max(axis=0) - peak_ref).max(),
                      np.abs(run.vsop[-1, :3] - ref.vsop[-1, :3]).max())
    assert errors[1e-3][0] < 2e-3
    assert errors[1e-3][1] < 1e-5
    assert errors[1e-3][0] < errors[4e-3][0]
    assert errors[1e-3][1] < errors[4e-3][1]


def test_compiled_quintic_samples_equal_the_numpy_segment():
    rng = np.random.default_rng(11)
    for n_sub in (1, 7, 10, 13):
        t0, dt = rng.uniform(-5.0, 50.0), rng.uniform(1e-3, 0.05)
        start, end = rng.normal(size=(3, 10)), rng.normal(size=(3, 10))
        h = dt / n_sub
        expected = QuinticSegment(t0, t0 + dt, tuple(start), tuple(end)).sample(
            half_step_times(t0, h, n_sub))
        got = [np.empty((2 * n_sub + 1, 10)) for _ in range(3)]
        fast.quintic_samples(t0, dt, n_sub, *start, *end, *got)
        for a, b in zip(got, expected, strict=True):
            np.testing.assert_array_equal(a, b)


def test_lock_stepper_equals_step(paper_dyn, settled, source):
    """The node's compiled path gives step()'s numbers to the last bit, for jittered command
    intervals (9 to 13 substeps)."""
    rng = np.random.default_rng(5)
    times = np.cumsum(np.r_[0.0, rng.uniform(0.0085, 0.0125, 150)])
    qa, qda, qdda = source.sample(times)
    start = sim.impulsive_joint_velocity(paper_dyn, settled.state, qda[0])
    start = sim.ModelState(0.0, start.q, start.qd, qdda[0].copy(), start.base)
    stepper = sim.LockStepper(paper_dyn)
    a = b = start
    for k in range(1, len(times)):
        ref = sim.step(paper_dyn, a, qa[k], qda[k], qdda[k], times[k] - a.t_s)
        got = stepper.step(b, qa[k], qda[k], qdda[k], times[k] - b.t_s)
        a, b = ref.state, got.state
        np.testing.assert_array_equal(got.tau, ref.tau)
        np.testing.assert_array_equal(got.peak_abs_nm, ref.peak_abs_nm)
        np.testing.assert_array_equal(b.q, a.q)
        np.testing.assert_array_equal(b.qd, a.qd)
        np.testing.assert_array_equal(b.qdd_joints, a.qdd_joints)
        assert b.t_s == a.t_s
    assert stepper.fallbacks == 0


def test_lock_stepper_hands_chart_changes_and_failures_to_step(paper_dyn, paper_model,
                                                              settled, source):
    q_j, qd_j, qdd_j = (x[0] for x in source.sample(np.array([0.01])))
    stepper = sim.LockStepper(paper_dyn)
    rolled = settled.state.q.copy()
    rolled[4] = np.radians(70.0)   # past the re-chart roll: step() changes chart on the way
    state = sim.ModelState(0.0, rolled, settled.state.qd, np.zeros(paper_model.n_joints))
    ref = sim.step(paper_dyn, state, q_j, qd_j, qdd_j, 0.01)
    got = stepper.step(state, q_j, qd_j, qdd_j, 0.01)
    assert stepper.fallbacks == 1 and ref.state.base is not None
    np.testing.assert_array_equal(got.tau, ref.tau)
    np.testing.assert_array_equal(got.state.base, ref.state.base)
    locked = settled.state.q.copy()
    locked[4] = np.radians(90.0)   # gimbal lock, and no re-chart: the VSOP block is singular
    state = sim.ModelState(0.0, locked, settled.state.qd, np.zeros(paper_model.n_joints))
    with pytest.raises(DynamicsError) as expected:
        sim.step(paper_dyn, state, q_j, qd_j, qdd_j, 0.01)
    with pytest.raises(type(expected.value), match='VSOP block'):
        stepper.step(state, q_j, qd_j, qdd_j, 0.01)
    with pytest.raises(DynamicsError, match='dt must be finite'):
        stepper.step(settled.state, q_j, qd_j, qdd_j, 0.0)
    numpy_stepper = sim.LockStepper(Dynamics(paper_model, backend='numpy'))
    state = sim.ModelState(0.0, settled.state.q, settled.state.qd, np.zeros_like(q_j))
    got = numpy_stepper.step(state, q_j, qd_j, qdd_j, 0.01)
    assert numpy_stepper.fallbacks == 1
    np.testing.assert_allclose(got.tau, sim.step(paper_dyn, state, q_j, qd_j, qdd_j, 0.01).tau,
                               atol=1e-10)

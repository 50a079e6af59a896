"""The torque governor's pure core (fumsnake_dynamics.governor)."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.gait_follower import BlendedWaves
from fumsnake_dynamics.governor import (
    CANDIDATE_DT_S,
    HEATING_MARGIN_K,
    Governor,
    GovernorError,
    GovernorSettings,
    Search,
    Situation,
    Verdict,
    budgets_nm,
    default_budget,
    heating_after,
    judge,
    largest_scale,
    model_evaluator,
    rejudge,
    scaled_params,
    scaled_values,
)
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_dynamics.monitor import OverCurrentMonitor, RiskThresholds
from fumsnake_gait.gait import preset

JOINTS = ('a', 'b', 'c')


def settings(**kw):
    base = dict(torque_fraction=0.5, heating_level=1.0, residual_margin_nm=0.5,
                heating_horizon_s=10.0, min_scale=0.2, tolerance=0.02, give_back_step=0.05,
                give_back_hold_s=5.0)
    base.update(kw)
    return GovernorSettings(**base)


def bisection(fits, lo, hi, tol):
    """The reference: plain bisection of a fits(scale) predicate (lo fits, hi does not)."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if fits(mid):
            lo = mid
        else:
            hi = mid
    return lo


def synthetic(peaks_at_one, exponent, budget):
    """evaluate(scale) of a model whose peaks grow as scale**exponent (no heating)."""
    calls = []

    def evaluate(scale):
        calls.append(scale)
        peak = np.asarray(peaks_at_one) * scale ** exponent
        return Verdict(scale, peak, np.zeros(len(peak)), np.full(len(peak), budget),
                       peak / budget)
    return evaluate, calls


def test_settings_are_validated():
    with pytest.raises(GovernorError, match='torque_fraction'):
        settings(torque_fraction=1.5)
    with pytest.raises(GovernorError, match='heating_level'):
        settings(heating_level=0.0)
    with pytest.raises(GovernorError, match='finite'):
        settings(residual_margin_nm=math.nan)
    with pytest.raises(GovernorError, match='min_scale'):
        settings(min_scale=1.0)


def test_budget_is_the_fraction_less_the_unexplained_load():
    b = budgets_nm(4.0, 0.25, [0.2, -1.3, np.nan, 5.0], 0.5)
    # 1.0 N m each; joint 2 measured 1.3 beyond the prediction: 0.8 of it is unexplained
    np.testing.assert_allclose(b, [1.0, 0.2, 1.0, 0.0])


def test_heating_matches_the_monitor_step_by_step():
    rng = np.random.default_rng(3)
    tau = rng.normal(0.0, 1.2, (500, 3))
    dt, tc, T = 0.004, 0.8, 60.0
    th = RiskThresholds(available_torque_nm=4.0, continuous_torque_nm=tc, peak_torque_nm=3.0,
                        thermal_time_constant_s=T)
    monitor = OverCurrentMonitor(JOINTS, th)
    monitor.thermal = np.array([0.3, 1.5, 0.0])
    x0 = monitor.thermal.copy()
    for row in tau:
        monitor.update(row, dt)
    inside = heating_after(x0, tau, dt, continuous_torque_nm=tc, time_constant_s=T,
                           horizon_s=500 * dt)
    np.testing.assert_allclose(inside, monitor.thermal, rtol=1e-10)
    # beyond the samples: continued with their mean square (a constant torque of that RMS)
    rms = np.sqrt(np.mean(tau ** 2, axis=0))
    monitor.update(rms, 8.0)
    beyond = heating_after(x0, tau, dt, continuous_torque_nm=tc, time_constant_s=T,
                           horizon_s=500 * dt + 8.0)
    np.testing.assert_allclose(beyond, monitor.thermal, rtol=1e-10)


def test_judge_takes_peaks_after_the_blend_and_heating_over_all():
    tau = np.zeros((100, 2))
    tau[10, 0] = 5.0                 # during the blend: not the candidate's
    tau[60:, 1] = 0.9
    v = judge(0.7, tau, 0.01, steady_from=50, budgets=np.array([1.0, 1.0]),
              thermal_now=np.zeros(2), continuous_torque_nm=1.0, time_constant_s=60.0,
              settings=settings(heating_horizon_s=1.0))
    np.testing.assert_allclose(v.peak_nm, [0.0, 0.9])
    assert v.fits and v.worst_joint == 1
    hot = judge(0.7, tau, 0.01, steady_from=50, budgets=np.array([1.0, 1.0]),
                thermal_now=np.array([0.0, 1.2]), continuous_torque_nm=1.0,
                time_constant_s=60.0, settings=settings(heating_horizon_s=1.0))
    assert not hot.fits and hot.heating[1] > 1.0
    with pytest.raises(GovernorError):
        judge(1.0, np.full((3, 2), np.nan), 0.01, steady_from=0, budgets=np.ones(2),
              thermal_now=np.zeros(2), continuous_torque_nm=1.0, time_constant_s=60.0,
              settings=settings())


@pytest.mark.parametrize('seed', range(6))
def test_largest_scale_equals_bisection_in_fewer_runs(seed):
    rng = np.random.default_rng(seed)
    peaks = rng.uniform(0.5, 3.0, 4)
    exponent = rng.uniform(0.6, 2.2)
    s = settings()
    evaluate, calls = synthetic(peaks, exponent, budget=1.0)
    found = largest_scale(evaluate, s)
    truth = (1.0 / peaks.max()) ** (1.0 / exponent)     # the exact boundary
    if truth >= 1.0:
        assert found.scale == 1.0 and len(calls) == 1
        return
    if truth <= s.min_scale:
        assert found.scale == s.min_scale
        return
    fits = lambda x: bool(np.all(peaks * x ** exponent <= 1.0))  # noqa: E731
    reference = bisection(fits, s.min_scale, 1.0, s.tolerance)
    assert found.fits and fits(found.scale)
    assert truth - s.tolerance <= found.scale <= truth
    assert abs(found.scale - reference) <= s.tolerance
    assert found.evaluations == len(calls) <= 7   # bisection of 0.8 to 0.02: 1 + 6 runs


def test_nothing_fits():
    evaluate, _ = synthetic([10.0, 1.0], 1.0, budget=1.0)
    found = largest_scale(evaluate, settings())
    assert not found.fits and found.scale == pytest.approx(0.2)


def test_rejudge_is_cheap_when_nothing_changes_and_searches_when_it_does():
    s = settings()
    evaluate, calls = synthetic([2.0], 1.0, budget=1.0)      # boundary 0.5
    steady = rejudge(evaluate, s, 0.49)
    assert steady.scale == 0.49 and len(calls) == 2           # 0.49 fits, 0.54 does not
    calls.clear()
    lower = rejudge(evaluate, s, 0.8)                         # no longer fits: search below
    assert 0.48 <= lower.scale <= 0.5 and lower.fits
    calls.clear()
    cool, _ = synthetic([0.5], 1.0, budget=1.0)               # all fits now: back to 1
    assert rejudge(cool, s, 0.4).scale == 1.0
    some, _ = synthetic([1.25], 1.0, budget=1.0)              # boundary 0.8
    up = rejudge(some, s, 0.4)
    assert 0.78 <= up.scale <= 0.8


def verdict_search(scale, fits=True):
    use = np.array([0.9 if fits else 1.2, 0.1])
    return Search(scale, Verdict(scale, np.array([0.9, 0.1]), np.zeros(2), np.ones(2), use),
                  3, fits)


def test_governor_lowers_at_once_and_gives_back_after_the_hold():
    gov = Governor(settings(give_back_hold_s=5.0), ('j1', 'j2'))
    d = gov.decide(verdict_search(0.6), 0.0)
    assert d.changed and d.scale == 0.6 and d.reason.startswith('lowered')
    assert 'j1' in d.reason
    # a little more would fit: not enough to move
    d = gov.decide(verdict_search(0.62), 1.0)
    assert not d.changed and d.scale == 0.6
    # enough more fits: only after it has fitted for 5 s
    assert not gov.decide(verdict_search(0.8), 2.0).changed
    assert not gov.decide(verdict_search(0.8), 6.5).changed
    d = gov.decide(verdict_search(0.8), 7.0)
    assert d.changed and d.scale == 0.8 and d.reason.startswith('given back')
    # a drop interrupts the wait
    assert gov.decide(verdict_search(0.5), 8.0).scale == 0.5
    assert not gov.decide(verdict_search(1.0), 9.0).changed
    assert not gov.decide(verdict_search(0.55), 10.0).changed   # the wait starts anew
    assert not gov.decide(verdict_search(1.0), 11.0).changed
    assert gov.decide(verdict_search(1.0), 16.0).scale == 1.0


def test_governor_holds_on_failure_and_reset_restores_the_request():
    gov = Governor(settings(), ('j1', 'j2'))
    gov.decide(verdict_search(0.5), 0.0)
    d = gov.hold('the model failed: singular block')
    assert d.scale == 0.5 and not d.changed and 'singular' in d.reason
    gov.reset()
    assert gov.scale == 1.0


def test_scaling_touches_the_amplitudes_only():
    request = {'amplitude_h_deg': 25.0, 'amplitude_v_deg': 20.0, 'omega_h_deg_s': 110.0,
               'gait': 'sidewinding'}
    out = scaled_values(request, 0.5)
    assert out == {'amplitude_h_deg': 12.5, 'amplitude_v_deg': 10.0, 'omega_h_deg_s': 110.0,
                   'gait': 'sidewinding'}
    p = preset('sidewinding')
    q = scaled_params(p, 0.4)
    assert q.amplitude_h_rad == pytest.approx(0.4 * p.amplitude_h_rad)
    assert q.omega_v_rad_s == p.omega_v_rad_s and q.phase_h_rad == p.phase_h_rad


@pytest.fixture(scope='module')
def walking(paper_dyn):
    """The paper's robot walking Eq. 21 for 4 s, and the mirror of that gait."""
    params = preset('sidewinding')
    n_uj = paper_dyn.model.n_links - 1
    source = Eq20Trajectory(params, n_uj)
    state = sim.settle(paper_dyn, source.sample(np.array([0.0]))[0][0]).state
    run = sim.run(paper_dyn, state, source, duration_s=4.0)
    state = sim.state_at(run, source)
    q, qd, _ = source.sample(np.array([state.t_s]))
    mirror = BlendedWaves.change(params, params, n_uj, t_fit_s=state.t_s, q_fit=q[0],
                                 qd_fit=qd[0], t_change_s=state.t_s, blend_s=1.0)
    return params, state, mirror


def test_the_model_search_equals_the_bisection_of_the_offline_model(paper_dyn, walking):
    params, state, mirror = walking
    s = settings(torque_fraction=0.5)
    n = paper_dyn.model.n_joints if hasattr(paper_dyn.model, 'n_joints') \
        else 2 * (paper_dyn.model.n_links - 1)
    situation = Situation(state=state, running=mirror, request=params, blend_s=1.0,
                          budgets_nm=np.full(n, 0.55), thermal_now=np.zeros(n),
                          continuous_torque_nm=0.6, time_constant_s=60.0)
    evaluate = model_evaluator(paper_dyn, situation, s)
    found = largest_scale(evaluate, s)
    # the reference: bisection of an independent run of the model at 1 ms per candidate
    fine = model_evaluator(paper_dyn, situation, s, dt_s=1e-3)
    reference = bisection(lambda x: fine(x).fits, s.min_scale, 1.0, s.tolerance)
    assert found.fits and 0.3 < found.scale < 1.0          # the budget binds
    assert abs(found.scale - reference) <= s.tolerance
    assert found.evaluations <= 6
    # the candidate's step: peaks as the 1 ms step's
    np.testing.assert_allclose(evaluate(found.scale).peak_nm, fine(found.scale).peak_nm,
                               atol=5e-3)
    assert CANDIDATE_DT_S == 4e-3


def test_a_new_request_runs_its_own_largest_scale_at_once():
    gov = Governor(settings(), ('j1', 'j2'))
    gov.decide(verdict_search(0.6), 0.0)
    d = gov.decide(verdict_search(0.63), 0.1, new_request=True)   # up, without the hold
    assert d.changed and d.scale == 0.63
    d = gov.decide(verdict_search(1.0), 0.2, new_request=True)
    assert d.scale == 1.0 and d.reason == 'the request fits the budget'


def test_measured_load_heats_as_the_monitor_and_says_what_the_model_missed():
    from fumsnake_dynamics.governor import MeasuredLoad
    tc, T = 0.8, 60.0
    load = MeasuredLoad(3, continuous_torque_nm=tc, time_constant_s=T, window_s=2.0)
    th = RiskThresholds(available_torque_nm=4.0, continuous_torque_nm=tc, peak_torque_nm=3.0,
                        thermal_time_constant_s=T)
    monitor = OverCurrentMonitor(JOINTS, th)
    rng = np.random.default_rng(5)
    predicted = np.array([0.5, 1.0, 0.2])
    for k in range(1, 3001):                       # 30 s at 100 Hz
        measured = np.array([1.0, 1.0, np.nan]) + rng.normal(0.0, 0.01, 3)
        load.update(k * 0.01, measured, predicted)
        monitor.update(np.nan_to_num(measured), 0.01)
    np.testing.assert_allclose(load.thermal[:2], monitor.thermal[:2], rtol=0.02)
    assert load.thermal[2] == 0.0                  # never measured
    # joint 0: 1 N m measured where 0.5 was predicted: 0.75 N m^2 of unexplained mean square
    np.testing.assert_allclose(load.unexplained_drive(), [0.75 / tc ** 2, 0.0, 0.0],
                               atol=0.01)
    np.testing.assert_allclose(load.residual_rms_nm(), [0.5, 0.0, 0.0], atol=0.02)
    # the governor's heating with that drive: as a constant 1 N m in the monitor
    ahead = heating_after(np.zeros(3), np.tile(predicted, (100, 1)), 0.01,
                          continuous_torque_nm=tc, time_constant_s=T, horizon_s=30.0,
                          extra_drive=load.unexplained_drive())
    assert ahead[0] == pytest.approx(monitor.thermal[0], rel=0.03)


def test_default_budgets_come_from_the_ratings_of_what_they_protect():
    """Peaks: the servo's peak rating. Heating: the level at which the plant's own winding
    (fumsnake_sim's electromechanics, an independent description of the same servo) settles
    HEATING_MARGIN_K below the temperature limit, at the torque that level means."""
    from fumsnake_description.robot_config import load_robot_config
    from fumsnake_sim.servo import ServoElectromechanics
    robot = load_robot_config('fumsnake5.yaml')
    servo = robot.servo_model
    torque_fraction, heating_level = default_budget(servo)
    assert torque_fraction == servo.peak_torque_fraction == 0.8
    # level L = (tau / tau_continuous)^2 steady: the RMS torque of that level
    tau = math.sqrt(heating_level) * servo.continuous_torque_fraction \
        * servo.available_stall_torque_nm
    winding = ServoElectromechanics.from_config(robot)
    steady_c = winding.ambient_c + winding.steady_rise_k(tau)
    assert steady_c == pytest.approx(servo.temperature_limit_c - HEATING_MARGIN_K, abs=0.1)
    assert heating_level == pytest.approx(2.07, abs=0.005)

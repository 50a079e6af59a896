"""The rebuilt gait of the look-ahead equals what the gait generator commands."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.gait_follower import BlendedWaves, fit_phases
from fumsnake_gait.gait import GaitGenerator, GaitParams, GeneratorSettings, preset, preset_degrees

N_UJ = 5


def generator(params, ramp_s=0.5, blend_s=1.0):
    return GaitGenerator(GeneratorSettings(n_universal_joints=N_UJ,
                                           joint_limit_rad=math.radians(30.0),
                                           max_speed_rad_s=6.0, ramp_s=ramp_s,
                                           blend_s=blend_s), params)


def commands(gen, times):
    out = [gen.command(float(t)).sample for t in times]
    return (np.array([s.q for s in out]), np.array([s.qd for s in out]),
            np.array([s.qdd for s in out]))


@pytest.mark.parametrize('name', ['sidewinding', 'rolling', 'turning', 'vertical_wave'])
def test_fit_phases_recovers_the_running_wave(name):
    params = preset(name)
    gen = generator(params)
    gen.start(0.3)
    rng = np.random.default_rng(4)
    for t in rng.uniform(1.0, 20.0, 5):
        q, qd, _ = (x[0] for x in commands(gen, [t]))
        th, tv = fit_phases(params, q, qd)
        if params.amplitude_h_rad > 0:
            assert math.remainder(th - params.omega_h_rad_s * (t - 0.3), 2 * math.pi) == \
                pytest.approx(0.0, abs=1e-9)
        if params.amplitude_v_rad > 0:
            assert math.remainder(tv - params.omega_v_rad_s * (t - 0.3), 2 * math.pi) == \
                pytest.approx(0.0, abs=1e-9)


def test_one_change_and_nested_changes_equal_the_generator():
    old = preset('sidewinding')
    gen = generator(old)
    gen.start(0.0)
    t_fit = 2.01
    q_fit, qd_fit, _ = (x[0] for x in commands(gen, [t_fit]))
    first = GaitParams.from_degrees(**{**preset_degrees('sidewinding'), 'amplitude_h_deg': 30.0,
                                       'omega_h_deg_s': 150.0})
    second = GaitParams.from_degrees(**{**preset_degrees('sidewinding'), 'amplitude_v_deg': 10.0,
                                        'omega_v_deg_s': 60.0, 'omega_h_deg_s': 60.0})
    gen.set_params(first, 2.5)
    mirror = BlendedWaves.change(old, first, N_UJ, t_fit_s=t_fit, q_fit=q_fit, qd_fit=qd_fit,
                                 t_change_s=2.5, blend_s=1.0)
    times = np.linspace(2.0, 3.0, 101)
    expected = commands(gen, times)
    for got, want in zip(mirror.sample(times), expected, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    gen.set_params(second, 3.1)    # during the first blend: nested, as the generator nests
    mirror = mirror.then(second, t_change_s=3.1, blend_s=1.0)
    times = np.linspace(3.0, 6.0, 301)
    expected = commands(gen, times)
    for got, want in zip(mirror.sample(times), expected, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    assert mirror.mismatch_rad(4.0, expected[0][100]) < 1e-9


def test_correction_starts_exactly_at_the_model_joints_and_fades():
    p = preset('sidewinding')
    mirror = BlendedWaves.change(p, p, N_UJ, t_fit_s=0.0, q_fit=np.zeros(10),
                                 qd_fit=np.zeros(10), t_change_s=0.0, blend_s=1.0)
    rng = np.random.default_rng(1)
    dq, dqd = rng.normal(0, 0.01, 10), rng.normal(0, 0.05, 10)
    q0, qd0, _ = (x[0] for x in mirror.sample(np.array([0.5])))
    fixed = mirror.starting_at(0.5, q0 + dq, qd0 + dqd)
    q, qd, _ = (x[0] for x in fixed.sample(np.array([0.5])))
    np.testing.assert_allclose(q, q0 + dq, atol=1e-15)
    np.testing.assert_allclose(qd, qd0 + dqd, atol=1e-13)
    late = np.array([0.5 + 0.2 + 1e-6, 2.0])
    for got, want in zip(fixed.sample(late), mirror.sample(late), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)
    # derivatives of the corrected source are consistent (central differences)
    t, h = np.array([0.6]), 1e-6
    qp, qdp, _ = fixed.sample(t + h)
    qm, qdm, _ = fixed.sample(t - h)
    _, qd_c, qdd_c = fixed.sample(t)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd_c, atol=1e-6)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd_c, atol=1e-4)


def test_horizon_is_the_rest_of_the_blend_plus_periods():
    p = preset('sidewinding')
    mirror = BlendedWaves.change(p, p, N_UJ, t_fit_s=0.0, q_fit=np.zeros(10),
                                 qd_fit=np.zeros(10), t_change_s=1.0, blend_s=1.0)
    assert mirror.horizon_s(1.2, 1.0) == pytest.approx(0.8 + 360.0 / 110.0)
    assert mirror.horizon_s(5.0, 2.0) == pytest.approx(2 * 360.0 / 110.0)


class History:
    """A CommandTracker's view for the planner: ``state_before`` and ``state``."""

    def __init__(self, entries):
        self.entries = entries
        self.state = entries[-1][0] if entries else None

    def state_before(self, t_s):
        best = None
        for state, command in self.entries:
            if state.t_s <= t_s:
                best = (state, command)
        return best or (self.entries[0] if self.entries else None)


def walking(times):
    """A walking gait's commands at ``times`` as (state, command) pairs."""
    from types import SimpleNamespace

    gen = generator(preset('sidewinding'))
    gen.start(0.0)
    q, qd, qdd = commands(gen, times)
    out = []
    for k, t in enumerate(times):
        command = SimpleNamespace(t_s=float(t), q=q[k], qd=qd[k], qdd=qdd[k])
        out.append((SimpleNamespace(t_s=float(t), joints=(q[k], qd[k], qdd[k])), command))
    return out


VALUES = {**preset_degrees('sidewinding'), 'gait': 'sidewinding', 'blend_s': 1.0,
          'rate_hz': 100.0}


def follower():
    from fumsnake_dynamics.gait_follower import GaitFollower

    return GaitFollower(N_UJ, periods=1.0)


def test_follower_takes_the_values_once_and_fills_the_defaults():
    f = follower()
    change = f.take_values({**VALUES, 'blend_s': None}, 3.0)
    assert change.old == change.new == preset('sidewinding') and change.t_change_s == 3.0
    assert f.values['blend_s'] == 1.0                 # the gait node's default
    assert f.take_values(VALUES, 4.0) is None         # known already (an event came first)


def test_follower_reads_a_change_as_the_gait_node_does():
    f = follower()
    assert f.take_changes({'amplitude_h_deg': 10.0}, 1.0) == ({}, None)   # values not known
    f.take_values(VALUES, 0.0)
    changes, change = f.take_changes({'gait': 'lateral_undulation', 'use_sim_time': False}, 5.0)
    assert changes == {'gait': 'lateral_undulation'}
    assert change.new == preset('lateral_undulation') and change.old == preset('sidewinding')
    assert f.take_changes({'rate_hz': 50.0}, 6.0)[1] is None               # the wave is the same
    with pytest.raises(ValueError):
        f.take_changes({'gait': 'moonwalk'}, 7.0)
    assert f.values['gait'] == 'lateral_undulation'                         # left as it was


def test_follower_plans_the_blend_the_gait_node_runs():
    f = follower()
    f.take_values(VALUES, 0.0)
    history = History(walking(np.arange(300, 320) * 0.01))
    _, change = f.take_changes({'amplitude_h_deg': 10.0}, 3.15)
    request = f.plan(change, history)
    assert f.refits == 1 and request.seq == 1 and request.t_change_s == 3.15
    assert request.state.t_s == pytest.approx(3.15, abs=0.011)   # the state before the change
    assert request.duration_s == pytest.approx(3.15 + 1.0 - request.state.t_s + 360.0 / 110.0)
    assert not f.superseded(request)
    _, again = f.take_changes({'amplitude_h_deg': 12.0}, 3.19)
    newer = f.plan(again, history, hold=True)
    assert f.superseded(request) and f.refits == 1      # the mirror went on without a refit
    assert f.release() is newer and f.release() is None


def test_follower_waits_for_a_model_state():
    f = follower()
    change = f.take_values(VALUES, 0.0)
    assert f.plan(change, History([])) is None and f.waiting is change
    assert f.retry_waiting(History(walking([3.0, 3.01]))) is not None
    assert f.waiting is None and f.retry_waiting(History([])) is None


def test_follower_counts_results_and_failures():
    from types import SimpleNamespace

    f = follower()
    ahead = SimpleNamespace(peak_abs_nm=np.array([1.0, 3.0]), t=np.array([1.0, 2.5]),
                            peak_time_s=np.array([1.2, 2.0]))
    assert f.finished(None, ['a', 'b']) is None and f.superseded_count == 1
    assert f.finished((None, ahead, 0.05), ['a', 'b']) is ahead
    assert f.count == 1 and f.last['worst_joint'] == 'b' and f.last['horizon_s'] == 1.5
    f.failed('boom')
    assert f.failures == 1 and f.last == {'error': 'boom'}


def test_a_mirror_fitted_in_the_start_ramp_is_fitted_again_once_the_gait_walks():
    """The dynamics node up before the gait began: its first fit fell in the gait node's start
    ramp and the mirror never matched the walking commands after it (the governor held its
    scale for whole runs, and the look-ahead of the ramp's fit stayed an ERROR). ``resync`` fits
    the running gait again from the commands, at most every RESYNC_S."""
    from fumsnake_dynamics.gait_follower import MIRROR_TOL_RAD, RESYNC_S

    f = follower()
    assert f.resync(3.0, History(walking([3.0]))) is None          # values not known yet
    change = f.take_values(VALUES, 0.1)
    # fitted in the ramp: the commands are no steady wave of the parameters, and nothing is
    # predicted from it (a look-ahead of a gait that does not run: ERROR at every start)
    assert f.plan(change, History(walking([0.05, 0.1]))) is None
    assert f.unsteady == 1 and f.mirror is not None and f.count == 0
    later = walking(np.arange(300, 311) * 0.01)
    _, command = later[-1]
    assert f.mirror.mismatch_rad(command.t_s, command.q) > MIRROR_TOL_RAD
    request = f.resync(3.1, History(later))
    assert request is not None and f.resyncs == 1
    for _, command in walking(np.arange(310, 400, 7) * 0.01):   # and it holds from there
        assert f.mirror.mismatch_rad(command.t_s, command.q) < MIRROR_TOL_RAD, command.t_s
    assert f.resync(3.1 + RESYNC_S / 2, History(later)) is None      # not again so soon
    assert f.resync(3.11 + RESYNC_S, History(later)) is not None and f.resyncs == 2

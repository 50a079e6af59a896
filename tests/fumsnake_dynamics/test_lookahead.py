"""The rebuilt gait of the look-ahead equals what the gait generator commands."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.lookahead import (
    BlendedWaves,
    fit_phases,
    gait_values_after,
    params_from_values,
)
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


def test_a_preset_change_loads_its_parameters_like_the_gait_node():
    values = {**preset_degrees('sidewinding'), 'gait': 'sidewinding'}
    after = gait_values_after(values, {'gait': 'lateral_undulation', 'omega_h_deg_s': 90.0})
    assert after['amplitude_v_deg'] == 0.0 and after['omega_h_deg_s'] == 90.0
    assert params_from_values(after).amplitude_v_rad == 0.0
    with pytest.raises(ValueError, match='finite'):
        params_from_values({**after, 'phase_h_deg': math.nan})

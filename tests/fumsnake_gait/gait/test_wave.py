"""Eq. 20 against an independent evaluation, derivatives against finite differences."""

import math

import numpy as np
import pytest

from fumsnake_gait.gait import GaitParams, InvalidGaitParameters, eq20, preset, validate_params

LIMIT = math.radians(30.0)
MAX_SPEED = 6.0


def paper_eq20_deg(t, i, axis_params):
    """phi^i(t) = alpha sin(omega t + (i-1) beta) + gamma, everything in degrees (Eq. 20)."""
    alpha, omega, beta, gamma = axis_params
    return alpha * math.sin(math.radians(omega * t + (i - 1) * beta)) + gamma


EQ21 = (25.0, 110.0, -50.0, 0.0)  # alpha, omega (deg/s), beta, gamma of Eq. 21


@pytest.mark.parametrize('t', [0.0, 0.25, 1.0, 1.7, 3.3, 10.0])
def test_sidewinding_preset_equals_eq20_with_eq21_values(t):
    sample = eq20(preset('sidewinding'), 5, t)
    for i in range(1, 6):
        expected = math.radians(paper_eq20_deg(t, i, EQ21))
        assert sample.q[2 * (i - 1)] == pytest.approx(expected, abs=1e-12)      # horizontal
        assert sample.q[2 * (i - 1) + 1] == pytest.approx(expected, abs=1e-12)  # vertical


def test_known_values_at_t0():
    q = eq20(preset('sidewinding'), 5, 0.0).q
    # joint 1: sin(0) = 0; joint 2: 25 sin(-50 deg) = -19.1511 deg
    assert q[0] == 0.0
    assert math.degrees(q[2]) == pytest.approx(-19.151111, abs=1e-6)


def test_offsets_and_vertical_phase():
    params = GaitParams.from_degrees(
        amplitude_h_deg=10, omega_h_deg_s=40, phase_h_deg=30, offset_h_deg=5,
        amplitude_v_deg=20, omega_v_deg_s=-60, phase_v_deg=-10, offset_v_deg=-3, phase_hv_deg=90)
    t = 0.8
    q = eq20(params, 3, t).q
    for i in range(1, 4):
        assert math.degrees(q[2 * i - 2]) == pytest.approx(paper_eq20_deg(t, i, (10, 40, 30, 5)))
        v = 20 * math.sin(math.radians(-60 * t + (i - 1) * -10 + 90)) - 3
        assert math.degrees(q[2 * i - 1]) == pytest.approx(v)


@pytest.mark.parametrize('name', ['sidewinding', 'lateral_undulation', 'vertical_wave',
                                  'rolling', 'turning'])
def test_derivatives_match_finite_differences(name):
    params = preset(name)
    h = 1e-5
    for t in np.random.default_rng(7).uniform(0.0, 20.0, size=8):
        s = eq20(params, 4, t)
        plus, minus = eq20(params, 4, t + h), eq20(params, 4, t - h)
        np.testing.assert_allclose(s.qd, (plus.q - minus.q) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(s.qdd, (plus.qd - minus.qd) / (2 * h), atol=1e-7)


def test_phase_origin_shifts_time():
    params = preset('sidewinding')
    a = eq20(params, 4, 2.5)
    b = eq20(params, 4, 1.0, theta_h0_rad=params.omega_h_rad_s * 1.5,
             theta_v0_rad=params.omega_v_rad_s * 1.5)
    np.testing.assert_allclose(a.q, b.q, atol=1e-14)


@pytest.mark.parametrize('changes, match', [
    ({'amplitude_h_deg': 31.0}, 'amplitude_h_deg \\+ \\|offset_h_deg\\| = 31 deg exceeds'),
    ({'amplitude_v_deg': 25.0, 'offset_v_deg': -6.0}, 'offset_v_deg'),
    ({'amplitude_h_deg': -1.0}, 'amplitude_h_deg must be >= 0'),
    ({'omega_h_deg_s': float('nan')}, 'omega_h_deg_s must be finite'),
    ({'phase_v_deg': float('inf')}, 'phase_v_deg must be finite'),
    ({'omega_v_deg_s': 2000.0}, 'no-load speed'),
])
def test_invalid_parameters_are_rejected_with_the_reason(changes, match):
    values = {**preset('sidewinding').to_degrees(), **changes}
    with pytest.raises(InvalidGaitParameters, match=match):
        validate_params(GaitParams.from_degrees(**values), joint_limit_rad=LIMIT,
                        max_speed_rad_s=MAX_SPEED)


def test_limit_exactly_reached_is_accepted():
    values = {**preset('sidewinding').to_degrees(), 'amplitude_h_deg': 20.0,
              'offset_h_deg': -10.0}
    validate_params(GaitParams.from_degrees(**values), joint_limit_rad=LIMIT,
                    max_speed_rad_s=MAX_SPEED)


def test_degree_round_trip():
    params = preset('rolling')
    assert GaitParams.from_degrees(**params.to_degrees()) == pytest.approx(params)

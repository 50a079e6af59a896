"""What a gait parameter change means: the values after a set, the wave they run, the blend."""

import math

import numpy as np
import pytest

from fumsnake_gait.gait import (
    FOLLOWED,
    PARAMETER_NAMES,
    GaitParams,
    UnknownPreset,
    apply_changes,
    blend,
    params_from_values,
    preset,
    preset_degrees,
    smoothstep5,
)
from fumsnake_gait.parameters import GAIT_NODE

SIDEWINDING = {**preset_degrees('sidewinding'), 'gait': 'sidewinding', 'blend_s': 1.0,
               'rate_hz': 100.0}


def test_followed_are_the_wave_and_what_changes_the_commands():
    assert set(PARAMETER_NAMES) < set(FOLLOWED)
    assert set(FOLLOWED) - set(PARAMETER_NAMES) == {'gait', 'blend_s', 'rate_hz'}
    assert set(FOLLOWED) <= set(GAIT_NODE.names)


def test_a_new_preset_loads_its_values_but_those_set_with_it():
    after = apply_changes(SIDEWINDING, {'gait': 'lateral_undulation', 'omega_h_deg_s': 90.0})
    assert after['gait'] == 'lateral_undulation'
    assert after['amplitude_v_deg'] == 0.0                 # the preset's
    assert after['omega_h_deg_s'] == 90.0                  # set in the same call
    assert after['blend_s'] == 1.0                         # untouched
    assert SIDEWINDING['amplitude_v_deg'] == 25.0          # the input is not changed


def test_the_same_preset_again_keeps_the_values():
    values = {**SIDEWINDING, 'amplitude_h_deg': 10.0}
    assert apply_changes(values, {'gait': 'sidewinding'})['amplitude_h_deg'] == 10.0


def test_other_changes_are_taken_as_they_are():
    after = apply_changes(SIDEWINDING, {'amplitude_h_deg': 12.0, 'blend_s': 2.0})
    assert after == {**SIDEWINDING, 'amplitude_h_deg': 12.0, 'blend_s': 2.0}


def test_an_unknown_preset_is_refused():
    with pytest.raises(UnknownPreset, match='moonwalk'):
        apply_changes(SIDEWINDING, {'gait': 'moonwalk'})


def test_params_from_values_in_degrees():
    assert params_from_values(SIDEWINDING) == preset('sidewinding')
    assert isinstance(params_from_values({**SIDEWINDING, 'amplitude_h_deg': 3}), GaitParams)


@pytest.mark.parametrize('bad', [math.nan, math.inf, 'ten', True, None])
def test_params_from_values_refuses_what_is_not_a_finite_number(bad):
    with pytest.raises(ValueError, match='phase_h_deg must be a finite number'):
        params_from_values({**SIDEWINDING, 'phase_h_deg': bad})


def test_params_from_values_needs_every_wave_parameter():
    values = dict(SIDEWINDING)
    del values['offset_v_deg']
    with pytest.raises(KeyError):
        params_from_values(values)


def test_smoothstep5_vectorised_equals_the_scalar():
    u = np.linspace(-0.5, 1.5, 41)
    w, dw, ddw = smoothstep5(u)
    for k, x in enumerate(u):
        assert (w[k], dw[k], ddw[k]) == pytest.approx(smoothstep5(float(x)), abs=1e-15)


def test_blend_goes_from_a_to_b_with_matching_rates():
    rng = np.random.default_rng(7)
    a = tuple(rng.normal(size=4) for _ in range(3))
    b = tuple(rng.normal(size=4) for _ in range(3))
    for k in range(3):
        np.testing.assert_allclose(blend(a, b, 0.0, 2.0)[k], a[k])
        np.testing.assert_allclose(blend(a, b, 2.0, 2.0)[k], b[k])
    # constant a and b: the rates are those of (1 - w) a + w b, checked by differences
    still = (a[0], np.zeros(4), np.zeros(4))
    target = (b[0], np.zeros(4), np.zeros(4))
    h, t = 1e-5, 0.7
    qp, qm = blend(still, target, t + h, 2.0)[0], blend(still, target, t - h, 2.0)[0]
    np.testing.assert_allclose(blend(still, target, t, 2.0)[1], (qp - qm) / (2 * h), atol=1e-7)


def test_blend_of_many_times_equals_one_time_each():
    rng = np.random.default_rng(3)
    times = np.linspace(-0.2, 1.3, 16)
    a = tuple(rng.normal(size=(16, 4)) for _ in range(3))
    b = tuple(rng.normal(size=(16, 4)) for _ in range(3))
    rows = blend(a, b, times, 1.0)
    for k, t in enumerate(times):
        one = blend(tuple(x[k] for x in a), tuple(x[k] for x in b), float(t), 1.0)
        for x, y in zip(rows, one, strict=True):
            np.testing.assert_allclose(x[k], y, rtol=1e-12, atol=1e-12)

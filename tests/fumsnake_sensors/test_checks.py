"""The one "finite and > 0" check of the pure modules."""

import math

import pytest

from fumsnake_sensors.checks import require_positive


@pytest.mark.parametrize('value', [1e-12, 0.5, 3, 1e300])
def test_a_finite_positive_number_is_returned_as_it_is(value):
    assert require_positive('x', value) == value


@pytest.mark.parametrize('value', [0.0, -0.0, -1.0, math.nan, math.inf, -math.inf])
def test_anything_else_is_a_value_error_naming_the_argument(value):
    with pytest.raises(ValueError, match=rf'^rate_s must be finite and > 0, got {value}$'):
        require_positive('rate_s', value)

"""The one 'finite and > 0' check."""

import math

import pytest

from fumsnake_nodekit.checks import require_positive


def test_a_positive_finite_number_passes_through():
    assert require_positive('rate_hz', 50.0) == 50.0
    assert require_positive('n', 3) == 3


@pytest.mark.parametrize('bad', [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_anything_else_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r'rate_hz must be a finite number > 0, got'):
        require_positive('rate_hz', bad)


def test_the_error_type_can_be_the_callers():
    class DomainError(ValueError):
        pass

    with pytest.raises(DomainError):
        require_positive('x', 0.0, error=DomainError)

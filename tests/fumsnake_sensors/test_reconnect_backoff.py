"""The reconnect delay: min_s doubling up to max_s, reset by a success."""

import math

import pytest

from fumsnake_sensors.reconnect_backoff import ReconnectBackoff


@pytest.mark.parametrize('min_s, max_s', [(0.5, 3.0), (0.1, 0.4), (0.25, 0.25), (0.3, 100.0)])
def test_doubles_caps_and_resets(min_s, max_s):
    b = ReconnectBackoff(min_s, max_s)
    delays = [b.fail() for _ in range(12)]
    # independently: the k-th failure in a row waits min_s * 2**k, never more than max_s
    assert delays == pytest.approx([min(max_s, min_s * 2.0 ** k) for k in range(12)])
    assert b.failures == 12
    b.succeed()
    assert b.failures == 0
    assert b.fail() == min_s


def test_the_documented_example():
    b = ReconnectBackoff(0.5, 3.0)
    assert [b.fail() for _ in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]


@pytest.mark.parametrize('min_s, max_s, match', [
    (0.0, 1.0, 'min_s must be a finite number > 0'),
    (-1.0, 1.0, 'min_s must be a finite number > 0'),
    (math.nan, 1.0, 'min_s must be a finite number > 0'),
    (0.5, math.inf, 'max_s must be a finite number > 0'),
    (2.0, 1.0, 'need min_s <= max_s'),
])
def test_bad_limits_are_value_errors(min_s, max_s, match):
    with pytest.raises(ValueError, match=match):
        ReconnectBackoff(min_s, max_s)

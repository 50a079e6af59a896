"""A node's start (fumsnake_nodekit.startup): WARN "connecting" until its own timeout."""

import pytest

from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.startup import CONNECTING_KEY, Startup


def test_connecting_is_warn_with_how_long_then_error_after_the_timeout():
    start = Startup(started_s=100.0, timeout_s=20.0)
    assert start.connecting and not start.timed_out(119.9)
    level, message = start.grade(102.34, 'the servo bus on /dev/ttyUSB0')
    assert level == Level.WARN
    assert message == 'connecting to the servo bus on /dev/ttyUSB0 for 2.3 s'
    level, message = start.grade(120.5, 'the servo bus on /dev/ttyUSB0', 'no reply from IDs [3]')
    assert level == Level.ERROR and start.timed_out(120.5)
    assert message == ('the servo bus on /dev/ttyUSB0: not connected after 20.5 s '
                       '(startup_timeout_s 20): no reply from IDs [3]')
    assert start.values(101.0) == {CONNECTING_KEY: True, 'connecting_s': 1.0}


def test_once_up_it_says_how_long_it_took_and_the_first_time_counts():
    start = Startup(started_s=10.0)
    start.up(13.5)
    start.up(50.0)
    assert not start.connecting and not start.timed_out(1000.0)
    assert start.values(60.0) == {CONNECTING_KEY: False, 'connecting_s': 3.5}
    # a status of the node whose own part has not answered yet says so
    assert start.values(12.0, connecting=True) == {CONNECTING_KEY: True, 'connecting_s': 2.0}


def test_the_timeout_must_be_positive():
    with pytest.raises(ValueError, match='startup_timeout_s'):
        Startup(started_s=0.0, timeout_s=0.0)

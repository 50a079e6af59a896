"""One diagnostic-level vocabulary: ints in the cores, the message's byte at the ROS edge."""

import pytest

from fumsnake_nodekit.levels import Level, as_level, level_name


def test_levels_are_the_diagnostic_status_values_and_combine_with_max():
    from diagnostic_msgs.msg import DiagnosticStatus

    assert [int(x) for x in (Level.OK, Level.WARN, Level.ERROR, Level.STALE)] == [0, 1, 2, 3]
    assert [bytes([x]) for x in Level] == [DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                           DiagnosticStatus.ERROR, DiagnosticStatus.STALE]
    assert max(Level.OK, Level.WARN) is Level.WARN


@pytest.mark.parametrize('value, level', [(0, Level.OK), (b'\x01', Level.WARN),
                                          (Level.ERROR, Level.ERROR), (bytearray(b'\x03'),
                                                                       Level.STALE)])
def test_as_level_takes_ints_and_the_messages_byte(value, level):
    assert as_level(value) is level


@pytest.mark.parametrize('bad', [7, -1, b'', b'\x00\x01'])
def test_as_level_refuses_what_is_not_a_level(bad):
    with pytest.raises(ValueError):
        as_level(bad)


def test_make_status_takes_either_and_sends_the_byte():
    from diagnostic_msgs.msg import DiagnosticStatus

    from fumsnake_nodekit.ros_node import make_status

    for level in (Level.WARN, 1, b'\x01'):
        status = make_status('x', hardware_id='h', level=level, message='m')
        assert status.level == DiagnosticStatus.WARN


def test_a_level_is_named_and_a_byte_that_is_none_stays_a_number():
    assert [level_name(v) for v in (0, 1, 2, 3, 7)] == ['OK', 'WARN', 'ERROR', 'STALE', '7']

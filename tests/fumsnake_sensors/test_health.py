"""The levels and messages of a link board and of the head camera on /diagnostics: each rule
of docs/interfaces.md, and which one wins when several apply."""

import pytest

from fumsnake_nodekit.levels import Level
from fumsnake_sensors.health import RATE_WARN_FRACTION, Grade, grade_board, grade_camera

BOARD = dict(port_open=True, port_state='open at 1000000 baud', silent_s=0.01,
             silent_timeout_s=0.5, rate_hz=100.0, expected_rate_hz=100.0, new_crc_errors=0,
             new_lost_frames=0, events='')


@pytest.mark.parametrize('changes, grade', [
    ({}, (Level.OK, '100.0 Hz')),
    ({'port_open': False, 'port_state': 'cannot open /dev/x'},
     (Level.ERROR, 'bus port down: cannot open /dev/x')),
    ({'silent_s': None}, (Level.ERROR, 'silent: no frame yet')),
    ({'silent_s': 0.74}, (Level.ERROR, 'silent for 0.7 s')),
    ({'silent_s': 0.5}, (Level.OK, '100.0 Hz')),                  # at the timeout: not yet
    ({'new_crc_errors': 3}, (Level.WARN, '100.0 Hz, 3 CRC errors, 0 lost frames in the last '
                                         'period')),
    ({'new_lost_frames': 2}, (Level.WARN, '100.0 Hz, 0 CRC errors, 2 lost frames in the last '
                                          'period')),
    ({'rate_hz': 89.9}, (Level.WARN, '89.9 Hz, 0 CRC errors, 0 lost frames in the last '
                                     'period')),
    ({'rate_hz': 90.0}, (Level.OK, '90.0 Hz')),
    ({'events': 'brown_out 0.4 s ago (1 in total)'},
     (Level.WARN, '100.0 Hz; status: brown_out 0.4 s ago (1 in total)')),
    # the first rule that applies wins; recent events are always appended
    ({'port_open': False, 'port_state': 'gone', 'silent_s': None, 'new_crc_errors': 1},
     (Level.ERROR, 'bus port down: gone')),
    ({'silent_s': 3.0, 'new_crc_errors': 1, 'events': 'ir_fault 1.0 s ago (2 in total)'},
     (Level.ERROR, 'silent for 3.0 s; status: ir_fault 1.0 s ago (2 in total)')),
    ({'new_crc_errors': 1, 'events': 'e'},
     (Level.WARN, '100.0 Hz, 1 CRC errors, 0 lost frames in the last period; status: e')),
])
def test_board(changes, grade):
    assert grade_board(**{**BOARD, **changes}) == Grade(*grade)


@pytest.mark.parametrize('expected_hz', [1.0, 25.0, 100.0, 1000.0])
def test_board_rate_threshold_is_the_fraction_of_the_poll_rate(expected_hz):
    below = dict(BOARD, expected_rate_hz=expected_hz, rate_hz=0.899 * expected_hz)
    at = dict(BOARD, expected_rate_hz=expected_hz, rate_hz=0.9 * expected_hz)
    assert RATE_WARN_FRACTION == 0.9
    assert grade_board(**below).level == Level.WARN
    assert grade_board(**at).level == Level.OK


CAMERA = dict(connected=True, state='streaming', silent_s=0.03, stale_timeout_s=1.0, fps=30.0,
              expected_fps=30.0, dropped=0, decode_errors=0)


@pytest.mark.parametrize('changes, grade', [
    ({}, (Level.OK, '30.0 fps')),
    ({'connected': False, 'state': 'refused'}, (Level.ERROR, 'disconnected: refused')),
    ({'silent_s': None}, (Level.ERROR, 'no frames')),
    ({'silent_s': 1.5}, (Level.ERROR, 'no frames')),
    ({'dropped': 4}, (Level.WARN, '30.0 fps, 4 dropped')),
    ({'fps': 26.9}, (Level.WARN, '26.9 fps, 0 dropped')),
    ({'fps': 27.0}, (Level.OK, '27.0 fps')),
    ({'decode_errors': 2}, (Level.WARN, '30.0 fps, 0 dropped, 2 decode errors')),
    ({'connected': False, 'state': 'x', 'silent_s': None}, (Level.ERROR, 'disconnected: x')),
    ({'silent_s': 2.0, 'dropped': 3}, (Level.ERROR, 'no frames')),
])
def test_camera(changes, grade):
    assert grade_camera(**{**CAMERA, **changes}) == Grade(*grade)


def test_grades_are_in_the_one_level_vocabulary():
    """The grades are fumsnake_description's Level (the byte is made in make_status only)."""
    assert isinstance(grade_board(**BOARD).level, Level)
    assert isinstance(grade_camera(**CAMERA).level, Level)

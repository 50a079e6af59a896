"""One servo's /diagnostics level: lost and corrupted replies show even while readings stay fresh
(the soak's dropped / corrupted replies were invisible: every servo stayed OK)."""

import pytest

from fumsnake_driver.servo_status import ERROR, OK, STALE, WARN, servo_status


def servo(**changes):
    base = {'alarm': False, 'error': 0, 'error_flags': 'none', 'stuck': False, 'age_s': 0.01,
            'comm_errors': {'no_reply': 0, 'corrupt': 0, 'rejected': 0}}
    base.update(changes)
    return base


def errors(no_reply=0, corrupt=0, rejected=0):
    return {'no_reply': no_reply, 'corrupt': corrupt, 'rejected': rejected}


@pytest.mark.parametrize('now, before, level', [
    (errors(), errors(), OK),
    (errors(no_reply=3), errors(no_reply=3), OK),          # old errors: OK again
    (errors(no_reply=4), errors(no_reply=3), WARN),        # one lost reply since the last report
    (errors(corrupt=7), errors(corrupt=2), WARN),
    (errors(rejected=5), errors(), OK),                    # a refused instruction is not the wire
])
def test_fresh_readings_with_lost_or_corrupted_replies_warn(now, before, level):
    got, message = servo_status(servo(comm_errors=now), connected=True, previous_errors=before)
    assert got == level
    if level == WARN:
        lost = now['no_reply'] - before['no_reply']
        bad = now['corrupt'] - before['corrupt']
        assert f'{lost} replies lost, {bad} corrupted' in message


def test_first_report_has_nothing_to_compare_with():
    assert servo_status(servo(comm_errors=errors(no_reply=9)), connected=True,
                        previous_errors=None) == (OK, 'ok')


@pytest.mark.parametrize('changes, connected, level', [
    ({'age_s': 0.6}, True, ERROR),
    ({'age_s': 0.6}, False, STALE),
    ({'alarm': True, 'error': 32, 'error_flags': 'overload'}, True, ERROR),
    ({'error': 1, 'error_flags': 'input_voltage'}, True, WARN),
    ({'stuck': True}, True, ERROR),
    ({'stuck': True}, False, STALE),
])
def test_the_other_conditions_keep_their_levels(changes, connected, level):
    assert servo_status(servo(**changes), connected=connected, previous_errors=None)[0] == level


def test_a_disconnected_bus_stays_stale_whatever_was_lost():
    got, _ = servo_status(servo(comm_errors=errors(no_reply=50)), connected=False,
                          previous_errors=errors())
    assert got == STALE

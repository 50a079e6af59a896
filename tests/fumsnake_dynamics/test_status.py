"""The dynamics node's diagnostics, graded without ROS."""

from types import SimpleNamespace

import numpy as np
import pytest

from fumsnake_dynamics.monitor import (
    OverCurrentMonitor,
    RiskThresholds,
    UnexpectedLoadDetector,
)
from fumsnake_dynamics.status import UNEXPECTED_LOAD, joint_reports, model_report
from fumsnake_nodekit.levels import Level

JOINTS = ('joint1_h', 'joint1_v')
TH = RiskThresholds(available_torque_nm=10.0, continuous_torque_nm=2.0, peak_torque_nm=5.0,
                    thermal_time_constant_s=60.0)


def reports(torques, *, loaded=(False, False), peak_times=None):
    monitor = OverCurrentMonitor(JOINTS, TH)
    monitor.update(np.asarray(torques, dtype=float), 0.01)
    detector = UnexpectedLoadDetector(JOINTS, threshold_nm=0.5, hold_s=0.0)
    detector.update(0.0, np.where(loaded, 3.0, 0.0), np.zeros(2))
    return dict(joint_reports(monitor.assess(), detector, TH, peak_times))


def test_a_quiet_joint_is_ok():
    level, message, values = reports([0.1, 0.1])['joint1_h']
    assert (level, message) == (Level.OK, 'ok')
    assert values['unexpected_load'] is False and values['continuous_torque_nm'] == 2.0
    assert 'lookahead_peak_at_s' not in values


@pytest.mark.parametrize('torque, level', [(3.0, Level.WARN), (6.0, Level.ERROR)])
def test_torque_grades_warn_and_error(torque, level):
    got, message, _ = reports([torque, 0.0])['joint1_h']
    assert got is level and 'torque above the' in message


def test_unexpected_load_raises_a_quiet_joint_to_warn_only_that_joint():
    out = reports([0.1, 0.1], loaded=(False, True))
    level, message, values = out['joint1_v']
    assert level is Level.WARN and UNEXPECTED_LOAD in message and values['residual_nm'] == 3.0
    assert out['joint1_h'][0] is Level.OK


def test_an_error_stays_an_error_with_unexpected_load():
    assert reports([6.0, 0.0], loaded=(True, False))['joint1_h'][0] is Level.ERROR


def test_lookahead_peak_times_are_reported_per_joint():
    out = reports([0.1, 0.1], peak_times=np.array([1.5, 2.5]))
    assert out['joint1_v'][2]['lookahead_peak_at_s'] == 2.5


def tracker(**kw):
    base = dict(state=None, settling=None, last_problem='', model_failures=0, rejected=0,
                gaps=0)
    return SimpleNamespace(**{**base, **kw})


FOLLOWER = SimpleNamespace(count=2, failures=0, refits=1, values={'gait': 'x'},
                           last={'computed_in_s': 0.1, 'peak_times_s': [1.0]})


def model(tr, commands=10):
    return model_report(tr, FOLLOWER, commands=commands, stepped=5, step_time_s=0.001,
                        joint_state_problems=0)


def test_model_tracking_is_ok_with_the_lookahead_counters():
    level, message, values = model(tracker(state=object()))
    assert (level, message) == (Level.OK, 'tracking')
    assert values['lookaheads'] == 2 and values['lookahead_gait_refits'] == 1
    assert values['gait_parameters_known'] is True and values['lookahead_computed_in_s'] == 0.1
    assert 'lookahead_peak_times_s' not in values


def test_a_problem_warns_and_names_itself():
    level, message, _ = model(tracker(settling=object(), last_problem='gap of 0.3 s'))
    assert level is Level.WARN and message == 'settling; last problem: gap of 0.3 s'


@pytest.mark.parametrize('failures, level', [(0, Level.WARN), (1, Level.ERROR)])
def test_no_state_after_commands_warns_or_errs_after_a_model_failure(failures, level):
    assert model(tracker(model_failures=failures))[0] is level
    assert model(tracker(), commands=0)[0] is Level.OK    # no commands yet: waiting is fine


@pytest.mark.parametrize('enabled, holding, scale, level, message', [
    (False, False, 0.5, Level.OK, 'disabled: the request runs'),
    (True, True, 1.0, Level.WARN, 'no state'),
    (True, False, 0.8, Level.WARN, 'governing at 0.80 of the requested amplitude: no state'),
    (True, False, 1.0, Level.OK, 'no state'),
])
def test_governor_grades(enabled, holding, scale, level, message):
    from fumsnake_dynamics.status import governor_report

    values = {'scale': scale}
    assert governor_report(values, enabled=enabled, holding=holding, scale=scale,
                           reason='no state') == (level, message, values)

"""Over-current grading and the unexpected-load detector, against closed-form expectations."""

import math

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.monitor import (
    OverCurrentMonitor,
    RiskThresholds,
    UnexpectedLoadDetector,
)
from fumsnake_nodekit.levels import Level

JOINTS = ('joint1_h', 'joint1_v', 'joint2_h')


def thresholds(**kw):
    base = dict(available_torque_nm=4.0, continuous_torque_nm=0.8, peak_torque_nm=3.2,
                thermal_time_constant_s=10.0)
    return RiskThresholds(**{**base, **kw})


def test_thresholds_from_the_robot_config():
    servo = load_robot_config('fumsnake5.yaml').servo_model
    th = RiskThresholds.from_servo_model(servo, thermal_time_constant_s=30.0)
    available = 5.3 * 14.8 / 18.5  # stall torque scaled to the supply voltage
    assert th.available_torque_nm == pytest.approx(available)
    assert th.continuous_torque_nm == pytest.approx(0.2 * available)
    assert th.peak_torque_nm == pytest.approx(0.8 * available)


def test_instantaneous_levels_for_exactly_the_joints_over_the_thresholds():
    monitor = OverCurrentMonitor(JOINTS, thresholds())
    monitor.update([0.5, -1.0, 3.5], dt_s=0.0)  # dt 0: no heating
    levels = [risk.level for risk in monitor.assess()]
    assert levels == [Level.OK, Level.WARN, Level.ERROR]
    risk = monitor.assess()[2]
    assert risk.torque_fraction == pytest.approx(3.5 / 4.0)
    assert 'torque above the error threshold' in risk.reasons


def test_thermal_state_matches_the_first_order_solution():
    monitor = OverCurrentMonitor(JOINTS, thresholds())
    tau = np.array([0.4, 1.2, 0.0])
    dt, steps = 0.01, 1500
    for _ in range(steps):
        monitor.update(tau, dt)
    t = dt * steps
    expected = (tau / 0.8) ** 2 * (1 - math.exp(-t / 10.0))
    np.testing.assert_allclose(monitor.thermal, expected, rtol=1e-12)


def test_heating_warns_after_the_predicted_time_at_sustained_overload():
    monitor = OverCurrentMonitor(JOINTS, thresholds())
    ratio = 1.5  # 1.5x the continuous rating: instantaneous WARN, heating WARN later
    t_warn = -10.0 * math.log(1 - 1 / ratio ** 2)
    tau = [0.0, ratio * 0.8, 0.0]
    t = 0.0
    while monitor.thermal[1] < 1.0:
        monitor.update(tau, 0.001)
        t += 0.001
    assert t == pytest.approx(t_warn, abs=0.002)
    assert 'heating (I²t) above the warning threshold' in monitor.assess()[1].reasons


def test_lookahead_grades_before_the_torque_arrives():
    monitor = OverCurrentMonitor(JOINTS, thresholds())
    monitor.update([0.1, 0.1, 0.1], 0.01)
    assert all(r.level == Level.OK for r in monitor.assess())
    monitor.set_lookahead([0.2, 1.0, 4.0])
    assert [r.level for r in monitor.assess()] == [Level.OK, Level.WARN, Level.ERROR]
    assert monitor.assess()[2].lookahead_peak_nm == 4.0


def test_bad_inputs():
    monitor = OverCurrentMonitor(JOINTS, thresholds())
    with pytest.raises(ValueError, match='finite torques'):
        monitor.update([0.0, float('nan'), 0.0], 0.01)
    with pytest.raises(ValueError, match='finite torques'):
        monitor.update([0.0, 0.0], 0.01)
    with pytest.raises(ValueError, match='peak_torque_nm <= available'):
        thresholds(peak_torque_nm=5.0)
    with pytest.raises(ValueError, match='thermal_time_constant_s'):
        thresholds(thermal_time_constant_s=0.0)


def test_unexpected_load_needs_the_residual_to_persist():
    detector = UnexpectedLoadDetector(JOINTS, threshold_nm=0.5, hold_s=0.3)
    predicted = np.array([0.2, -0.3, 1.0])
    t = 0.0
    for _ in range(20):  # 0.2 s of a large residual on joint1_v only
        residual = detector.update(t, predicted + [0.1, 0.9, -0.2], predicted)
        t += 0.01
    np.testing.assert_allclose(residual, [0.1, 0.9, -0.2])
    assert detector.flagged_joints() == []
    for _ in range(15):
        detector.update(t, predicted + [0.1, 0.9, -0.2], predicted)
        t += 0.01
    assert detector.flagged_joints() == ['joint1_v']
    detector.update(t, predicted, predicted)  # the load goes away
    assert detector.flagged_joints() == []


def test_a_short_flag_between_two_reports_stays_in_the_window():
    """Reported at 1 Hz, a flag that lasted 0.3 s is still seen at the next report."""
    detector = UnexpectedLoadDetector(JOINTS, threshold_nm=0.5, hold_s=0.1)
    zero = np.zeros(3)
    t = 0.0
    for load in [0.0] * 30 + [1.0] * 40 + [0.0] * 30:     # 0.4 s above, 0.3 s of it flagged
        detector.update(t, [0.0, load, 0.0], zero)
        t += 0.01
    assert not detector.flagged().any()                       # gone by now
    assert detector.flagged_in_window().tolist() == [False, True, False]
    detector.reset_window()
    assert not detector.flagged_in_window().any()


def test_unexpected_load_ignores_missing_measurements():
    detector = UnexpectedLoadDetector(JOINTS, threshold_nm=0.5, hold_s=0.0)
    residual = detector.update(0.0, [np.nan, 2.0, 0.0], [0.0, 0.0, 0.0])
    assert np.isnan(residual[0])
    assert detector.flagged_joints() == ['joint1_v']


# The mock bus (its mock/emulated_servo.py) emulates the servo's own protections: overload
# alarm when |load| exceeds the torque capacity (the available stall torque at Torque Limit 100 %)
# for 0.5 s; temperature first order towards 25 C + 70 K (tau / stall)^2 with a 60 s time
# constant, overheating alarm at the RX-64's default limit of 80 C. Re-implemented here from
# those stated constants, independently of both packages' code.
MOCK_TRIP_S, MOCK_TAU_TH_S, AMBIENT_C, RISE_K, LIMIT_C = 0.5, 60.0, 25.0, 70.0, 80.0


def mock_alarm_time(fraction_of_stall: float, dt: float, t_end: float) -> float:
    over_s, temp, t = 0.0, AMBIENT_C, 0.0
    while t < t_end:
        t += dt
        over_s = over_s + dt if fraction_of_stall > 1.0 else 0.0
        temp += (AMBIENT_C + RISE_K * fraction_of_stall ** 2 - temp) * dt / MOCK_TAU_TH_S
        if over_s >= MOCK_TRIP_S or temp >= LIMIT_C:
            return t
    return math.inf


@pytest.mark.parametrize('fraction', [0.15, 0.5, 0.9, 0.95, 1.3])
def test_warnings_come_before_the_servos_own_shutdown(fraction):
    servo = load_robot_config('fumsnake5.yaml').servo_model
    th = RiskThresholds.from_servo_model(
        servo, thermal_time_constant_s=servo.thermal_time_constant_s)
    assert th.thermal_time_constant_s == MOCK_TAU_TH_S   # aligned with the mock's heating
    dt, t_end = 0.01, 300.0
    alarm = mock_alarm_time(fraction, dt, t_end)
    monitor = OverCurrentMonitor(['j'], th)
    tau = [fraction * th.available_torque_nm]
    t, first_warn, first_error, first_heat_warn = 0.0, math.inf, math.inf, math.inf
    while t < min(alarm, t_end):
        monitor.update(tau, dt)
        t += dt
        level = monitor.assess()[0].level
        if level >= Level.WARN:
            first_warn = min(first_warn, t)
        if level >= Level.ERROR:
            first_error = min(first_error, t)
        if monitor.thermal[0] >= th.thermal_warn:
            first_heat_warn = min(first_heat_warn, t)
            break
    if fraction <= servo.continuous_torque_fraction:
        assert first_warn == math.inf and alarm == math.inf   # within the rating: silent
        return
    assert first_warn <= dt                    # the torque itself is graded at once
    if fraction > 1.0:
        # overload: a torque condition (0.5 s above capacity), caught by the torque grade at
        # once (ERROR above the peak fraction < 1); heating is far too slow for it
        assert alarm == pytest.approx(MOCK_TRIP_S, abs=2 * dt)
        assert first_error <= dt
    elif alarm < math.inf:
        # overheating: the 60 s I²t warns long before the mock's temperature limit
        assert first_heat_warn < 0.1 * alarm


def test_peak_since_the_last_report_is_graded():
    monitor = OverCurrentMonitor(JOINTS, thresholds())
    monitor.update([0.1, 0.1, 0.1], 0.01, peak_nm=[0.1, 1.0, 0.1])  # a substep peak
    monitor.update([0.1, 0.1, 0.1], 0.01)
    assert [r.level for r in monitor.assess()] == [Level.OK, Level.WARN, Level.OK]
    assert monitor.assess()[1].peak_torque_nm == 1.0
    monitor.reset_window()
    assert [r.level for r in monitor.assess()] == [Level.OK, Level.OK, Level.OK]


def test_prediction_history_gives_the_latest_at_or_before_a_time():
    from fumsnake_dynamics.monitor import PredictionHistory

    history = PredictionHistory(maxlen=3)
    assert not history
    for t in (1.0, 2.0, 3.0, 4.0):
        history.add(t, np.array([t]))
    assert history
    assert history.at(2.5)[0] == 2.0 and history.at(4.0)[0] == 4.0 and history.at(9.0)[0] == 4.0
    assert history.at(0.5)[0] == 2.0     # older than every kept one (1.0 fell out): the oldest
    assert history.latest_t_s == 4.0


def test_a_measurement_waits_for_the_prediction_of_its_time():
    """A joint state taken before the model stepped to its time is judged once it has, against
    the prediction at or before its own stamp, not the older one that was newest on arrival."""
    from fumsnake_dynamics.monitor import PendingMeasurements, PredictionHistory

    history = PredictionHistory()
    pending = PendingMeasurements(history, maxlen=3)
    assert pending.ready() == []
    history.add(1.00, np.array([1.0]))
    pending.add(0.995, np.array([9.0]), 'a')      # covered: the model is past it
    pending.add(1.005, np.array([10.0]), 'b')     # the model has not stepped to it yet
    pending.add(1.015, np.array([11.0]), 'c')
    assert [(t, m[0], p[0], s) for t, m, p, s in pending.ready()] == [(0.995, 9.0, 1.0, 'a')]
    assert pending.ready() == []                  # 'b' and 'c' wait
    history.add(1.01, np.array([2.0]))            # past 'b': judged against 1.00, at or before it
    assert [(t, p[0], s) for t, _, p, s in pending.ready()] == [(1.005, 1.0, 'b')]
    history.add(1.02, np.array([3.0]))
    # 'c' against 1.01, where on arrival the newest was 1.00 (an older stroke's torque)
    assert [(t, p[0], s) for t, _, p, s in pending.ready()] == [(1.015, 2.0, 'c')]
    for k in range(5):                            # nothing covers them: the oldest go
        pending.add(2.0 + k, np.array([0.0]))
    assert pending.dropped == 2 and pending.ready() == []


def test_in_joint_order_maps_names_and_drops_what_is_not_finite():
    from fumsnake_dynamics.monitor import in_joint_order

    out = in_joint_order(['a', 'b', 'c'], ['c', 'x', 'a', 'b'], [3.0, 9.0, 1.0, math.inf])
    np.testing.assert_array_equal(out[:1], [1.0])
    assert np.isnan(out[1]) and out[2] == 3.0

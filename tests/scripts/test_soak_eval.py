"""The soak's verdict (scripts/lib/soak_eval.py) on made-up diagnostics, streams and samples,
each number checked against a hand count."""

import pytest
import soak_eval as se
import soak_schedule as ss

SERVOS = {1: 'joint1_h', 2: 'joint1_v'}
ABSENT = next(k for k in ss.KINDS if k.name == 'absent servo')
BURST = next(k for k in ss.KINDS if k.name == 'parameter burst')


def fault(kind=ABSENT, start=10.0, end=13.0, servo=1):
    return ss.Fault(0, kind, start, end, servo, SERVOS.get(servo, ''), '')


def reports(log, name, levels_by_time):
    for t, level in levels_by_time:
        log.add(t, name, level)


def test_detected_when_its_status_leaves_ok_and_recovered_when_ok_and_flowing():
    log = se.DiagnosticsLog()
    # 2 Hz reports: OK, ERROR from 10.5 to 13.5, OK from 14.0
    reports(log, 'driver_node: servo 1 (joint1_h)',
            [(t / 2, 2 if 21 <= t <= 27 else 0) for t in range(0, 40)])
    reports(log, 'driver_node: servo 2 (joint1_v)', [(t / 2, 0) for t in range(0, 40)])
    streams = {'/joint_states': [t / 100 for t in range(2000)]}
    inj = se.Injection(fault(), 10.2, 13.1)
    out = se.evaluate_fault(inj, log, streams, end_s=20.0)
    assert out.detected_s == pytest.approx(10.5 - 10.2)
    assert out.detected_by == 'driver_node: servo 1 (joint1_h)'
    # first OK report after 13.1 is at 14.0; the next /joint_states after it at 14.01
    assert out.recovered_s == pytest.approx(14.01 - 13.1)
    assert out.window == (10.2, pytest.approx(14.01))
    assert out.ok


def test_an_ok_report_sent_before_the_clearing_is_not_a_recovery():
    log = se.DiagnosticsLog()
    reports(log, 'driver_node: servo 1 (joint1_h)', [(10.5, 2), (12.0, 2), (13.0, 0)])
    out = se.evaluate_fault(se.Injection(fault(), 10.0, 13.5), log,
                            {'/joint_states': [14.0, 15.0]}, end_s=20.0)
    assert out.detected_s == pytest.approx(0.5)
    assert out.recovered_s is None and not out.ok


def test_silence_is_stale_and_counts_as_detection():
    log = se.DiagnosticsLog()
    # a killed node: reports every 0.5 s until 10.0, again from 14.0 (after a restart)
    reports(log, 'driver_node: bus', [(t / 2, 0) for t in range(0, 21)]
            + [(t / 2, 0) for t in range(28, 40)])
    kill = ss.kill_kind('driver_node')
    inj = se.Injection(ss.Fault(0, kill, 10.1, 18.1), 10.1, 10.1, recover_after_s=12.5)
    out = se.evaluate_fault(inj, log, {'/joint_states': [14.2, 14.3]}, end_s=20.0)
    assert out.detected_s == pytest.approx(10.0 + se.STALE_S - 10.1)
    assert out.recovered_s == pytest.approx(14.2 - 10.1)


def test_not_detected_when_its_status_stays_ok():
    log = se.DiagnosticsLog()
    reports(log, 'driver_node: servo 1 (joint1_h)', [(t / 2, 0) for t in range(0, 40)])
    out = se.evaluate_fault(se.Injection(fault(), 10.0, 13.0), log,
                            {'/joint_states': [14.0]}, end_s=20.0)
    assert out.detected_s is None and not out.ok


def test_the_burst_needs_no_detection_but_every_set_answered():
    log = se.DiagnosticsLog()
    inj = se.Injection(fault(BURST, servo=0), 10.0, 11.0,
                       detail={'sent': 60, 'answered': 60, 'all_answered': True})
    assert se.evaluate_fault(inj, log, {'/fumsnake/joint_commands': [11.5]}, end_s=20.0).ok
    inj.detail['all_answered'] = False
    assert not se.evaluate_fault(inj, log, {'/fumsnake/joint_commands': [11.5]},
                                 end_s=20.0).ok


def test_stream_coverage_counts_holes_outside_the_windows_only():
    # 10 Hz over [0, 30] s with holes 5.0-7.0 (outside) and 12.0-16.0 (inside a 11-17 window)
    times = [t / 10 for t in range(301) if not (50 < t < 70 or 120 < t < 160)]
    cov = se.stream_coverage('/x', times, [(11.0, 17.0)], start_s=0.0, end_s=30.0)
    assert cov.outside_s == pytest.approx(30.0 - 6.0)
    # the 2 s hole misses all but one period: 1.9 s
    assert cov.missing_s == pytest.approx(1.9)
    assert cov.longest_gap_s == pytest.approx(1.9)
    assert cov.share == pytest.approx(1 - 1.9 / 24.0)
    assert cov.rate_hz == pytest.approx((len(times) - 1) / 30.0)


def test_a_missing_stream_misses_everything():
    cov = se.stream_coverage('/x', [], [(5.0, 10.0)], start_s=0.0, end_s=20.0)
    assert cov.missing_s == pytest.approx(15.0) and cov.share == pytest.approx(0.0)


def test_memory_growth_from_minute_two_of_the_last_start():
    mib = 2**20
    samples = [(t, 0, (100 + t // 60) * mib) for t in range(0, 601, 5)]
    m = se.memory('gait_node', samples)
    assert (m.start_b, m.from_b, m.end_b) == (100 * mib, 102 * mib, 110 * mib)
    assert m.growth_b == 8 * mib and m.restarts == 0
    restarted = samples[:20] + [(t, 1, 90 * mib) for t in range(100, 601, 5)]
    m = se.memory('driver_node', restarted)
    assert m.restarts == 1 and m.from_b == 90 * mib and m.growth_b == 0
    short = se.memory('x', [(0, 0, mib), (60, 0, 2 * mib)])
    assert short.growth_b is None


def test_the_report_lists_every_broken_bound_and_the_table_says_pass_or_fail():
    log = se.DiagnosticsLog()
    reports(log, 'driver_node: servo 1 (joint1_h)', [(10.5, 2), (14.0, 0)])
    injections = [se.Injection(fault(), 10.0, 13.0)]
    streams = {'/joint_states': [t / 100 for t in range(0, 3000)],
               '/rosout': [1.0, 25.0]}
    kinds = [k.name for k in ss.KINDS]
    good = se.evaluate(injections, log, streams, kinds=kinds, exits=[], goals_beyond_limit=0,
                       goal_writes=100, rss={'x': [(0.0, 0, 2**20)]}, start_s=0.0, end_s=29.0)
    assert good.failures() == []
    assert [c.topic for c in good.coverage] == ['/joint_states']   # /rosout is events
    table = se.format_table(good)
    assert table.endswith('PASS')
    assert 'absent servo' in table and 'goals beyond the joint limit on the bus: 0' in table
    bad = se.evaluate(injections, log, streams, kinds=kinds,
                      exits=[se.NodeExit(5.0, 'mock_bus', 1, False),
                             se.NodeExit(6.0, 'gait_node', -9, True)],
                      goals_beyond_limit=3, goal_writes=100, rss={}, start_s=0.0, end_s=29.0)
    assert bad.failures() == ['3 goals beyond the joint limit on the bus',
                              'unplanned exit of mock_bus (code 1) at 5.0 s']
    assert 'FAIL' in se.format_table(bad)


def test_a_status_that_was_warn_before_the_fault_must_rise_above_it_and_come_back_to_it():
    log = se.DiagnosticsLog()
    # a busy host: WARN (a low rate) before, ERROR during, WARN again after the fault
    reports(log, 'driver_node: servo 1 (joint1_h)',
            [(t / 2, 2 if 21 <= t <= 27 else 1) for t in range(0, 40)])
    streams = {'/joint_states': [t / 100 for t in range(2000)]}
    out = se.evaluate_fault(se.Injection(fault(), 10.2, 13.1), log, streams, end_s=20.0)
    assert out.from_warn
    assert out.detected_s == pytest.approx(10.5 - 10.2)       # WARN at 10.0 does not count
    assert out.recovered_s == pytest.approx(14.01 - 13.1)     # back at WARN at 14.0
    log = se.DiagnosticsLog()
    reports(log, 'driver_node: servo 1 (joint1_h)', [(t / 2, 1) for t in range(0, 40)])
    out = se.evaluate_fault(se.Injection(fault(), 10.2, 13.1), log, streams, end_s=20.0)
    assert out.detected_s is None                              # WARN throughout: not seen


def test_a_counter_that_grows_detects_a_fault_on_a_status_that_was_warn_already():
    corrupt = next(k for k in ss.KINDS if k.name == 'corrupted frames')
    log = se.DiagnosticsLog()
    # WARN throughout (a low rate); CRC errors 3 before the fault, 3 + 4 per report during it
    for t in range(0, 40):
        crc = 3 + 4 * max(0, min(t, 27) - 20)
        log.add(t / 2, 'link_sensors_node: link2 board', 1, {'crc_errors': crc})
    out = se.evaluate_fault(se.Injection(ss.Fault(0, corrupt, 10.2, 13.1), 10.2, 13.1), log,
                            {'/fumsnake/link1/cell_forces': [14.5]}, end_s=20.0)
    assert out.detected_s == pytest.approx(10.5 - 10.2)       # the first report with 7
    assert out.detected_by == 'link_sensors_node: link2 board'
    assert out.recovered_s == pytest.approx(14.5 - 13.1)      # WARN again at 13.5, then data


def test_a_counter_fault_has_recovered_when_its_counter_stops_though_a_rate_warn_stays():
    """A board OK before the fault, WARN on a low rate after it (a busy host, for the rest of
    the run): the CRC errors stopping is the recovery; a WARN on which they still grow is not."""
    corrupt = next(k for k in ss.KINDS if k.name == 'corrupted frames')
    log = se.DiagnosticsLog()
    # reports at 1 Hz: OK with 2 errors until 10; errors 2 + 5 per report from 11 to 14 (the
    # fault 10.2 .. 13.1: the report at 14 still counts its last period), none after; WARN from 11
    for t in range(0, 20):
        crc = 2 + 5 * max(0, min(t, 14) - 10)
        log.add(float(t), 'link_sensors_node: link1 board', 0 if t <= 10 else 1,
                {'crc_errors': crc})
    probe = [t / 10 for t in range(200)]
    out = se.evaluate_fault(se.Injection(ss.Fault(0, corrupt, 10.2, 13.1), 10.2, 13.1), log,
                            {'/fumsnake/link1/cell_forces': probe}, end_s=20.0)
    assert out.detected_s == pytest.approx(11.0 - 10.2)
    # 14: grew from 17 to 22 (not yet); 15: 22 again: recovered, the next sample at 15.1
    assert out.recovered_s == pytest.approx(15.1 - 13.1)
    assert out.ok
    # a counter that never stops growing: never recovered, whatever the level
    log = se.DiagnosticsLog()
    for t in range(0, 20):
        log.add(float(t), 'link_sensors_node: link1 board', 0 if t <= 10 else 1,
                {'crc_errors': 2 + 5 * max(0, t - 10)})
    out = se.evaluate_fault(se.Injection(ss.Fault(0, corrupt, 10.2, 13.1), 10.2, 13.1), log,
                            {'/fumsnake/link1/cell_forces': probe}, end_s=20.0)
    assert out.recovered_s is None and not out.ok


def test_the_header_stamp_is_read_from_the_cdr_bytes_of_stamped_types():
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_797_000_000, 123_456_789
    msg.name = ['joint1_h']
    raw = serialize_message(msg)
    assert se.header_stamp_ns(raw) == 1_797_000_000 * 10**9 + 123_456_789
    assert se.header_stamp_ns(b'\x00\x00\x00\x00') is None
    typestore = get_typestore(Stores.ROS2_JAZZY)
    assert se.starts_with_header(typestore, 'sensor_msgs/msg/JointState')
    assert se.starts_with_header(typestore, 'diagnostic_msgs/msg/DiagnosticArray')
    assert not se.starts_with_header(typestore, 'visualization_msgs/msg/MarkerArray')


def test_reports_stamped_out_of_order_are_kept_in_time_order():
    log = se.DiagnosticsLog()
    for t, level in ((1.0, 0), (3.0, 2), (2.0, 1), (4.0, 0)):
        log.add(t, 's', level)
    assert log.level_before('s', 2.5) == 1
    assert log.first_not_ok('s', 0.0, 5.0) == 2.0
    assert log.ok_again('s', 2.0) == 4.0


def test_the_window_lasts_until_every_stream_of_the_lane_flows_again():
    """The servo lane's streams: /joint_states (the probe) is back at 14.01 s, but the model's
    prediction (a node catching up on its queue) only at 15.5 s: the window ends there, and
    a hole of the prediction before it is the fault's, not missing."""
    log = se.DiagnosticsLog()
    reports(log, 'driver_node: servo 1 (joint1_h)',
            [(t / 2, 2 if 21 <= t <= 27 else 0) for t in range(0, 40)])
    effort = [t / 100 for t in range(0, 1050)] + [t / 100 for t in range(1550, 2000)]
    streams = {'/joint_states': [t / 100 for t in range(2000)],
               '/fumsnake/predicted_effort': effort}
    out = se.evaluate_fault(se.Injection(fault(), 10.2, 13.1), log, streams, end_s=20.0)
    assert out.recovered_s == pytest.approx(14.01 - 13.1)     # the probe's recovery
    assert out.window == (10.2, pytest.approx(15.5))
    cover = se.stream_coverage('/fumsnake/predicted_effort', effort, [out.window],
                               start_s=5.0, end_s=19.99)
    assert cover.missing_s == pytest.approx(0.0)
    # a stream that does not come back within the recovery limit: the window ends at the limit
    streams['/fumsnake/predicted_effort'] = [t / 100 for t in range(0, 1050)]
    out = se.evaluate_fault(se.Injection(fault(), 10.2, 13.1), log, streams, end_s=40.0)
    assert out.window == (10.2, pytest.approx(13.1 + se.RECOVERY_LIMIT_S))


def test_latency_is_reported_as_the_99th_percentile():
    assert se.percentile([0.01] * 99 + [2.0], 99) == 0.01
    assert se.percentile([0.01] * 98 + [2.0, 3.0], 99) == 2.0
    cover = se.stream_coverage('/x', [0.0, 1.0], [], start_s=0.0, end_s=1.0, latency_p99_s=0.5)
    assert cover.latency_p99_s == 0.5


STUCK = next(k for k in ss.KINDS if k.name == 'stuck servo')
OVERLOAD = next(k for k in ss.KINDS if k.name == 'overload')
EVERY = next(k for k in ss.KINDS if k.name == 'dropped replies')


def test_a_fault_waits_until_the_stack_can_see_it():
    """Its statuses must have reported within STALE_S, their node no longer connecting, and be
    below ERROR (an ERROR already there could not show the fault)."""
    log = se.DiagnosticsLog()
    servo1, servo2 = 'driver_node: servo 1 (joint1_h)', 'driver_node: servo 2 (joint1_v)'
    assert se.unseen(fault(), log, 5.0, set()) == \
        'driver_node: servo 1 (joint1_h): no report yet'
    reports(log, servo1, [(1.0, 3)])                                      # STALE: connecting
    assert se.unseen(fault(), log, 1.5, {servo1}) == f'{servo1}: still connecting'
    assert se.unseen(fault(), log, 5.0, set()) == f'{servo1}: no report for 4.0 s'
    reports(log, servo1, [(4.8, 2)])
    assert se.unseen(fault(), log, 5.0, set()) == f'{servo1}: at ERROR already'
    reports(log, servo1, [(5.5, 1)])                                      # WARN: visible
    assert se.unseen(fault(), log, 6.0, set()) == ''
    # a fault of every servo waits for each of them
    reports(log, servo2, [(3.0, 0)])
    assert se.unseen(fault(EVERY), log, 6.0, set()) == f'{servo2}: no report for 3.0 s'
    # the burst has no status to wait for
    assert se.unseen(fault(BURST), log, 6.0, set()) == ''


def test_jam_reports_count_only_inside_the_injected_stuck_servos_windows():
    """And those of an injected overload on that servo: pushed off its goal by 1.5 x its stall
    torque and held there at its limit, it does not follow either."""
    stuck = se.Injection(ss.Fault(0, STUCK, 20.0, 23.0, 2, 'joint1_v', ''), 20.1, 23.2)
    other = se.Injection(fault(), 10.0, 13.0)
    overload = se.Injection(ss.Fault(0, OVERLOAD, 40.0, 42.0, 1, 'joint1_h', ''), 40.0, 42.0)
    jams = [(20.8, 'driver_node: servo 2 (joint1_v)'),     # the injected jam
            (27.9, 'driver_node: servo 2 (joint1_v)'),     # cleared at its retry: inside
            (28.5, 'driver_node: servo 2 (joint1_v)'),     # 5.3 s after the clearing: false
            (21.0, 'driver_node: servo 1 (joint1_h)'),     # another servo meanwhile: false
            (11.0, 'driver_node: servo 1 (joint1_h)'),     # an absent servo is no jam: false
            (40.6, 'driver_node: servo 1 (joint1_h)'),     # the overloaded servo
            (40.6, 'driver_node: servo 2 (joint1_v)')]     # its neighbour: false
    assert se.jam_reports_outside(jams, [stuck, other, overload]) == \
        [jams[2], jams[3], jams[4], jams[6]]
    # a neighbour the overload held at its own limit: its alarm shutdown followed within
    # STALL_ALARM_S, so it was stalled (not a false report); a shutdown later than that, or
    # one outside an overload's window, proves nothing
    neighbour = 'driver_node: servo 2 (joint1_v)'
    assert se.jam_reports_outside(jams, [stuck, other, overload],
                                  alarm_shutdowns=[(40.95, neighbour)]) == jams[2:5]
    assert se.jam_reports_outside(jams, [stuck, other, overload],
                                  alarm_shutdowns=[(40.6 + se.STALL_ALARM_S + 0.1, neighbour)]) \
        == [jams[2], jams[3], jams[4], jams[6]]
    assert se.jam_reports_outside(jams, [stuck, other, overload],
                                  alarm_shutdowns=[(21.3, 'driver_node: servo 1 (joint1_h)')]) \
        == [jams[2], jams[3], jams[4], jams[6]]
    # or one the plant shows at its limit and not following before the report (a payload
    # soak: 4.1-4.5 N m of 4.24, the joint within 0.6 deg for 0.3 s while its goal went 4.7)
    plant = se.PlantBlocked(limit_nm=4.24)
    for k in range(30):     # 25 Hz, 39.4-40.6 s: at the limit and still from 40.2 s
        t = 39.4 + 0.04 * k
        still = t >= 40.2
        q = 0.002 * (-1) ** k if still else 0.01 * k
        plant.add(t, ['joint1_h', 'joint1_v'], [0.0, q], [1.0, 4.2 if still else 2.0])
    assert plant.before(40.6, 'joint1_v') and not plant.before(40.6, 'joint1_h')
    assert not plant.before(40.25, 'joint1_v')      # not yet for BLOCKED_S
    assert se.jam_reports_outside(jams, [stuck, other, overload], plant=plant) == jams[2:5]
    # the same outside an overload's window proves nothing: 21.0 s stays false
    assert (21.0, 'driver_node: servo 1 (joint1_h)') in se.jam_reports_outside(
        jams, [stuck, other, overload], plant=plant)
    moving = se.PlantBlocked(limit_nm=4.24)     # at the limit but moving with its goal
    for k in range(30):
        moving.add(39.4 + 0.04 * k, ['joint1_v'], [0.01 * k], [4.2])
    assert not moving.before(40.6, 'joint1_v')
    assert se.joint_of('driver_node: servo 4 (joint2_v)') == 'joint2_v'
    log = se.DiagnosticsLog()
    report = se.evaluate([overload], log, {}, kinds=[], exits=[], goals_beyond_limit=0,
                         goal_writes=0, rss={}, start_s=0.0, end_s=50.0,
                         jam_reports=jams[3:4] + jams[5:6],
                         postponed=[('overload', 3.2, 'driver_node: bus: still connecting')],
                         skipped=[])
    assert [f for f in report.failures() if 'jammed' in f] == [
        'driver_node: servo 1 (joint1_h) reported jammed at 21.0 s, no jam injected there']
    table = se.format_table(report)
    assert ('jam reports outside the injected stuck servos and overloads: 1 (of 2 jam reports, '
            '1 of them on an overloaded servo or one it stalled; must be 0)') in table
    assert 'overload: waited 3.2 s (driver_node: bus: still connecting)' in table

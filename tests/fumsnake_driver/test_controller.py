"""Controller (start-up, cycle, watchdog, alarms, reconnection) against the mock bus on a pty,
in-process and without ROS. Expected register values are computed here from the RX-64 units."""

import dataclasses
import math
import time

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver import rx64
from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.commands import validate_command
from fumsnake_driver.controller import Controller
from fumsnake_driver.errors import (
    BusError,
    CommandRejectedError,
    GoalOutOfRangeError,
    ServoCheckError,
)
from fumsnake_driver.goals import MAX_GOAL_DT_S, write_goals
from fumsnake_driver.health import SILENT_HOLD_READS, bus_status
from fumsnake_driver.jam import RETRY_S
from fumsnake_driver.mock.emulated_bus import Faults, MockBus
from fumsnake_driver.mock.emulated_servo import ServoPhysics
from fumsnake_driver.mock.pty_server import PtyServer
from fumsnake_driver.parameters import DriverSettings

CONFIG = load_robot_config('fumsnake5.yaml')
NAMES = CONFIG.joint_names
LIMIT_REGS = (410, 614)  # 512 -+ floor(30 / (300/1023)) = 512 -+ 102


def test_validate_command_reorders_and_rejects():
    cmd = validate_command(NAMES, list(reversed(NAMES)), list(range(8)), [])
    assert cmd.positions == tuple(float(7 - i) for i in range(8))
    assert cmd.velocities == (0.0,) * 8
    with pytest.raises(CommandRejectedError, match='NaN'):
        validate_command(NAMES, NAMES, [math.nan] + [0.0] * 7, [])
    with pytest.raises(CommandRejectedError, match='NaN'):
        validate_command(NAMES, NAMES, [0.0] * 8, [math.inf] + [0.0] * 7)
    with pytest.raises(CommandRejectedError, match='unknown'):
        validate_command(NAMES, list(NAMES[:7]) + ['tail'], [0.0] * 8, [])
    with pytest.raises(CommandRejectedError, match='expected 8'):
        validate_command(NAMES, NAMES[:7], [0.0] * 7, [])
    with pytest.raises(CommandRejectedError, match='positions'):
        validate_command(NAMES, NAMES, [0.0] * 7, [])
    with pytest.raises(CommandRejectedError, match='duplicate'):
        validate_command(NAMES, list(NAMES[:7]) + ['joint1_h'], [0.0] * 8, [])


def test_settings_validate():
    with pytest.raises(ValueError, match='command_timeout_s'):
        DriverSettings(command_timeout_s=0.0)
    with pytest.raises(ValueError, match='return_delay_us'):
        DriverSettings(return_delay_us=3)


#: The rig's reply timeout (s): the real bus's is 10 ms (Rx64Bus).
RIG_REPLY_TIMEOUT_S = 0.05


@pytest.fixture
def rig(tmp_path):
    physics = ServoPhysics(stall_torque_nm=CONFIG.servo_model.available_stall_torque_nm,
                           no_load_speed_rad_s=CONFIG.servo_model.no_load_speed_rad_s,
                           overload_trip_s=0.2)
    mock = MockBus(CONFIG.servo_ids, wire_timing=True, physics=physics)
    for servo in mock.servos:  # factory-like settings the driver must change
        servo.table[rx64.Addr.RETURN_DELAY_TIME] = 250
    server = PtyServer(mock, tmp_path / 'bus')
    server.start()
    settings = DriverSettings(alarm_clear_s=0.2, reconnect_min_s=0.05, reconnect_max_s=0.2,
                              resume_speed_rad_s=2.0, stuck_timeout_s=0.2,
                              min_speed_rad_s=1.5)
    # the rig's replies come from a thread of this process: on a loaded host it can miss the
    # real bus's 10 ms (a servo "absent" at connect failed four tests at once at load 10-12);
    # these tests judge the controller's logic, the reply timing is test_bus's and the rigs'
    ctrl = Controller(CONFIG, settings, Rx64Bus(str(tmp_path / 'bus'), 1_000_000,
                                                reply_timeout_s=RIG_REPLY_TIMEOUT_S))
    try:
        yield mock, server, ctrl
    finally:
        ctrl.shutdown()
        server.stop()


#: How long a rig may take to connect (s): the start-up's reads and writes of eight servos
#: took a little more than 0.1 s on a quiet host once, where 0.1 s was all a test gave it; a
#: connect fails at the first reply later than RIG_REPLY_TIMEOUT_S and is tried again after
#: the back-off, and with three busy test workers beside it 5 s of tries once all failed.
CONNECT_TIMEOUT_S = 20.0


def run(ctrl, seconds, command=None, period_s=0.01, *, connect=False) -> list[float]:
    """Cycle ``ctrl`` every ``period_s`` for ``seconds`` (wall clock); with ``connect``, until
    it is connected (at most CONNECT_TIMEOUT_S) and then ``seconds`` more (a connect that
    took longer than ``seconds`` left no connected cycle: the hold of the connect itself was
    seen as the test's, ci61); returns the cycle times it was given."""
    start = time.monotonic()
    end = None if connect else start + seconds
    times = []
    while True:
        now = time.monotonic()
        if end is None and ctrl.connected:
            end = now + seconds
        if end is None and now >= start + CONNECT_TIMEOUT_S or end is not None and now >= end:
            break
        times.append(now)
        if command is not None:
            ctrl.submit_command(NAMES, command, [0.0] * 8, now)
        ctrl.cycle(now)
        time.sleep(max(0.0, period_s - (time.monotonic() - now)))
    return times


def test_start_up_writes_and_verifies_settings(rig):
    mock, _, ctrl = rig
    ctrl.connect(time.monotonic())
    time.sleep(0.05)  # the torque-on broadcast has no reply: let the mock take it
    for servo in mock.servos:
        assert (servo.get(rx64.Addr.CW_ANGLE_LIMIT), servo.get(rx64.Addr.CCW_ANGLE_LIMIT)) == \
            LIMIT_REGS
        assert servo.get(rx64.Addr.RETURN_DELAY_TIME) == 0
        assert servo.get(rx64.Addr.STATUS_RETURN_LEVEL) == 2
        assert servo.get(rx64.Addr.ALARM_SHUTDOWN) == 0x24
        assert servo.get(rx64.Addr.MAX_TORQUE) == 1023
        assert servo.get(rx64.Addr.TORQUE_ENABLE) == 1
        assert servo.get(rx64.Addr.GOAL_POSITION) == servo.get(rx64.Addr.PRESENT_POSITION)
    assert 'RESET' not in mock.stats.per_instruction


def test_missing_and_wrong_servos_are_named(rig):
    mock, _, ctrl = rig
    mock.set_faults(Faults(absent_ids=frozenset({3, 5})))
    mock.servo(7).table[0] = 28  # an RX-28 at ID 7
    with pytest.raises(ServoCheckError) as info:
        ctrl.connect(time.monotonic())
    assert 'no reply from IDs [3, 5]' in str(info.value)
    assert "wrong model at IDs ['7 (model 28)']" in str(info.value)
    assert not ctrl.bus.is_open


def test_command_is_clamped_and_followed(rig):
    mock, _, ctrl = rig
    times = run(ctrl, 0.1, connect=True)
    assert ctrl.connected
    command = [math.radians(45.0), -math.radians(45.0), 0.2] + [0.0] * 5
    mock.take_goal_writes()
    times += run(ctrl, 1.0, command)
    writes = mock.take_goal_writes()
    assert max(w.value for w in writes if w.servo_id == 1) == 614
    assert min(w.value for w in writes if w.servo_id == 2) == 410
    assert all(w.accepted and LIMIT_REGS[0] <= w.value <= LIMIT_REGS[1] for w in writes)
    assert ctrl.counters['clamped_commands'] > 0
    sample = ctrl.latest_sample()
    assert math.degrees(sample.positions[0]) == pytest.approx(102 * 300 / 1023, abs=0.01)
    assert sample.positions[2] == pytest.approx(0.2, abs=rx64.POSITION_UNIT_RAD)
    # the loop rate it reports is that of the cycles it was given (over its last 100; the
    # first two, connecting and the first connected one, count no interval): how fast a loaded
    # host lets the loop run is scripts/bench_driver.py's figure
    last = times[2:][-100:]
    assert ctrl.loop_rate_hz() == pytest.approx((len(last) - 1) / (last[-1] - last[0]),
                                                rel=0.05)


def test_each_goal_moves_by_the_rated_speed_over_the_measured_interval(rig):
    """The guard's step is the servo's rated speed times the interval the controller measured
    since its last write to that servo (the cycle times it is given, irregular here: 2-60 ms,
    and once a pause beyond the cap), never a nominal period's worth; at most
    MAX_GOAL_DT_S's worth after any pause. Far targets (+-45 deg) keep the goals at the limit."""
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    assert ctrl.connected
    rated = CONFIG.servo_model.no_load_speed_rad_s
    rng = np.random.default_rng(3)
    intervals = np.concatenate([rng.uniform(0.002, 0.06, 60), [0.25],
                                rng.uniform(0.002, 0.06, 40)])
    now = time.monotonic()
    ctrl.cycle(now)
    mock.take_goal_writes()
    steps = []   # (interval, largest change of any servo's goal), one per cycle
    previous = {s.id: s.get(rx64.Addr.GOAL_POSITION) for s in mock.servos}
    for k, dt in enumerate(intervals):
        now += dt
        target = math.radians(45.0) * (1 if (k // 20) % 2 == 0 else -1)
        ctrl.submit_command(NAMES, [target] * 8, [0.0] * 8, now)
        ctrl.cycle(now)
        writes = mock.take_goal_writes()
        assert {w.servo_id for w in writes} == set(CONFIG.servo_ids)   # one write each
        change = max(abs(w.value - previous[w.servo_id]) for w in writes)
        previous.update({w.servo_id: w.value for w in writes})
        steps.append((dt, change))
    for dt, change in steps:
        allowed = rated * min(dt, MAX_GOAL_DT_S) / rx64.POSITION_UNIT_RAD + 1.0
        assert change <= allowed, (dt, change, allowed)
    # and the goals did move at the rated speed where the intervals were long
    assert max(change / (rated * min(dt, MAX_GOAL_DT_S) / rx64.POSITION_UNIT_RAD)
               for dt, change in steps if dt > 0.03) > 0.8


def test_moving_speed_adds_catch_up_on_the_position_error(rig):
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)  # connected, holding the start pose (0 rad)
    mock.set_faults(Faults(stuck_ids=frozenset({1})))  # servo 1 stays at 0 rad
    for ch in ctrl.channels:   # a lasting error, not yet judged a jam (test_jam.py)
        ch.jam.settings = dataclasses.replace(ch.jam.settings, hold_s=10.0)
    target = 0.3
    end = time.monotonic() + 0.4  # the guard brings the goal to 0.3 rad in ~0.12 s
    while time.monotonic() < end:
        now = time.monotonic()
        ctrl.submit_command(NAMES, [target] + [0.0] * 7, [0.05] + [0.0] * 7, now)
        ctrl.cycle(now)
        time.sleep(0.01)
    assert mock.servo(1).get(rx64.Addr.GOAL_POSITION) == 512 + round(target /
                                                                      rx64.POSITION_UNIT_RAD)
    # 1.2 x 0.05 rad/s feed-forward + 8 /s x 0.3 rad error = 2.46 rad/s (above min 1.5 rad/s);
    # 0.111 rpm per Moving Speed unit, rounded up
    unit_rad_s = 0.111 * 2 * math.pi / 60
    expected = math.ceil((1.2 * 0.05 + 8.0 * target) / unit_rad_s)
    assert mock.servo(1).get(rx64.Addr.MOVING_SPEED) == pytest.approx(expected, abs=1)
    assert mock.servo(2).get(rx64.Addr.MOVING_SPEED) == math.ceil(1.5 / unit_rad_s)


def test_goal_outside_limit_is_never_written(rig, monkeypatch):
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.take_goal_writes()
    monkeypatch.setattr(rx64.JointMapping, 'to_register', lambda self, q: (700, False))
    with pytest.raises(GoalOutOfRangeError, match='700'):
        write_goals(ctrl.bus, ctrl.channels, ctrl.settings, ctrl.limits, ctrl.counters, None,
                    time.monotonic())
    time.sleep(0.05)
    assert all(w.value != 700 for w in mock.take_goal_writes())


def test_watchdog_holds_position(rig):
    mock, _, ctrl = rig
    run(ctrl, 0.6, [0.3] + [0.0] * 7, connect=True)
    assert not ctrl.holding
    run(ctrl, 0.7)  # command_timeout_s = 0.5
    assert ctrl.holding and ctrl.counters['watchdog_holds'] == 1
    held = mock.servo(1).get(rx64.Addr.GOAL_POSITION)
    run(ctrl, 0.2)
    assert mock.servo(1).get(rx64.Addr.GOAL_POSITION) == held


def test_alarm_shutdown_recovery_without_jump(rig):
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.set_faults(Faults(overload_ids=frozenset({2})))
    run(ctrl, 0.6, [0.0, 0.2] + [0.1] * 6)
    ch = ctrl.channels[1]
    assert ch.alarm and ch.alarms == 1
    assert ctrl.channels[2].position_reg == round(512 + 0.1 / rx64.POSITION_UNIT_RAD)  # others go
    assert mock.servo(2).get(rx64.Addr.TORQUE_LIMIT) == 0
    mock.set_faults(Faults())
    mock.servo(2).external_torque_nm = 0.0
    mock.take_goal_writes()
    measured = mock.servo(2).get(rx64.Addr.PRESENT_POSITION)
    # each cycle's goal for servo 2, with the time the cycle was given, until it is on the
    # command (0.2 rad at the resume speed: ~0.4 s; 3 s at most)
    commanded = round(512 + 0.2 / rx64.POSITION_UNIT_RAD)
    writes = []
    end = time.monotonic() + 3.0
    while time.monotonic() < end and not (writes and writes[-1][1] == commanded):
        now = time.monotonic()
        ctrl.submit_command(NAMES, [0.0, 0.2] + [0.1] * 6, [0.0] * 8, now)
        ctrl.cycle(now)
        writes += [(now, w.value) for w in mock.take_goal_writes() if w.servo_id == 2]
        time.sleep(max(0.0, 0.01 - (time.monotonic() - now)))
    assert not ch.alarm and ch.recoveries == 1
    assert writes[0][1] == measured                                # restart where it is
    # then towards the command at the resume speed over each interval the controller was given
    # (however irregular a loaded host made them), never a jump
    resume = ctrl.settings.resume_speed_rad_s
    for (t0, a), (t1, b) in zip(writes, writes[1:], strict=False):
        allowed = resume * min(t1 - t0, MAX_GOAL_DT_S) / rx64.POSITION_UNIT_RAD + 1.0
        assert abs(b - a) <= allowed, (t1 - t0, b - a, allowed)
    assert writes[-1][1] == commanded                               # and it got there
    assert mock.servo(2).get(rx64.Addr.TORQUE_LIMIT) == 1023


def test_port_loss_reconnect_and_resume(rig):
    mock, server, ctrl = rig
    run(ctrl, 0.2, [0.2] * 8, connect=True)
    server.set_present(False)
    run(ctrl, 0.3, [0.2] * 8)
    assert not ctrl.connected and ctrl.counters['port_errors'] >= 1
    assert ctrl.last_error
    server.set_present(True)
    run(ctrl, 0.1, [0.2] * 8, connect=True)
    assert ctrl.connected and ctrl.counters['reconnects'] == 2
    # back on the command from where it was read: the resume ramp (~0.4 s here), cycled until
    # it is there (a fixed 0.5 s after the port came back once ended on 0.0, at load ~5)
    def position():   # None until the reconnected bus was read
        sample = ctrl.latest_sample()
        return None if sample is None else sample.positions[0]

    end = time.monotonic() + CONNECT_TIMEOUT_S
    while (position() is None or abs(position() - 0.2) > 0.05) and time.monotonic() < end:
        run(ctrl, 0.05, [0.2] * 8)
    assert position() == pytest.approx(0.2, abs=0.05)


def test_a_reconnection_ends_a_jam_report_and_a_jam_still_there_is_found_again(rig):
    mock, server, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.set_faults(Faults(stuck_ids=frozenset({4})))
    run(ctrl, 1.0, [0.0, 0.0, 0.0, 0.4] + [0.0] * 4)
    assert ctrl.channels[3].reported_jam
    server.set_present(False)
    run(ctrl, 0.3, [0.0, 0.0, 0.0, 0.4] + [0.0] * 4)
    server.set_present(True)
    ctrl.jam_changed = False
    end = time.monotonic() + 2.0
    while not ctrl.connected and time.monotonic() < end:
        run(ctrl, 0.05, [0.0, 0.0, 0.0, 0.4] + [0.0] * 4)
    assert ctrl.connected and not ctrl.channels[3].reported_jam and ctrl.jam_changed
    assert not ctrl.health(time.monotonic()).servos[3].stuck
    run(ctrl, 1.0, [0.0, 0.0, 0.0, 0.4] + [0.0] * 4)   # still jammed: found again
    assert ctrl.channels[3].reported_jam and ctrl.channels[3].jam.jams == 2


def test_estop_torques_off_every_servo(rig):
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    ctrl.request_torque(False)
    run(ctrl, 0.05)
    assert [s.get(rx64.Addr.TORQUE_ENABLE) for s in mock.servos] == [0] * 8
    ctrl.request_torque(True)
    run(ctrl, 0.05)
    assert [s.get(rx64.Addr.TORQUE_ENABLE) for s in mock.servos] == [1] * 8


def test_dropped_and_corrupt_replies_are_counted_not_fatal(rig):
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.set_faults(Faults(drop_reply_rate=0.2, corrupt_checksum_rate=0.2))
    run(ctrl, 0.5, [0.1] * 8)
    errors = [ch.comm_errors for ch in ctrl.channels]
    assert sum(e['no_reply'] for e in errors) > 0 and sum(e['corrupt'] for e in errors) > 0
    assert ctrl.connected


def test_a_jammed_servo_is_relaxed_the_others_hold_and_it_clears_when_it_moves(rig):
    """The mock's jammed servo (no plant: its load rises over the compliance slope to the
    limit, its shaft does not move): found with its evidence, relaxed to its shaft (no more
    push), every other servo holds; once free it is cleared at its next retry and the servos
    follow again. (The detector against the plant: test_jam.py.)"""
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.set_faults(Faults(stuck_ids=frozenset({4})))
    run(ctrl, 1.0, [0.0, 0.0, 0.0, 0.4] + [0.0] * 4)
    jammed = ctrl.channels[3]
    assert jammed.jam.jammed and jammed.reported_jam and not ctrl.channels[2].jam.jammed
    health = ctrl.health(time.monotonic())
    assert health.servos[3].stuck and health.servos[3].jam.load_fraction >= 0.9
    assert 'goal travelled' in health.servos[3].jam.evidence
    assert health.holding and ctrl.counters['jam_holds'] >= 1
    # relaxed: its goal is its shaft (the mock's jam torque is 0 there)
    assert abs(mock.servo(4).get(rx64.Addr.GOAL_POSITION)
               - mock.servo(4).get(rx64.Addr.PRESENT_POSITION)) <= 1
    # the others hold: a new command for servo 3 is not followed
    before = mock.servo(3).get(rx64.Addr.GOAL_POSITION)
    run(ctrl, 0.3, [0.0, 0.0, 0.3, 0.4] + [0.0] * 4)
    assert mock.servo(3).get(rx64.Addr.GOAL_POSITION) == before
    mock.set_faults(Faults())
    run(ctrl, RETRY_S + 1.0, [0.0, 0.0, 0.3, 0.4] + [0.0] * 4)
    assert not jammed.jam.jammed and not jammed.reported_jam
    assert not ctrl.health(time.monotonic()).servos[3].stuck
    assert jammed.position_rad == pytest.approx(0.4, abs=0.05)
    assert ctrl.channels[2].position_rad == pytest.approx(0.3, abs=0.05)
    # the probe's stiff slopes are never left behind
    assert mock.servo(4).get(rx64.Addr.CW_COMPLIANCE_SLOPE) == 32


def test_a_jammed_servos_alarm_keeps_it_jammed_and_the_others_held(rig):
    """The jammed servo's own overload alarm (torque off) does not free its shaft: it stays
    jammed and every other servo holds; it is retried after it recovers and cleared when it
    follows (a soak: the hold ended at the alarm, the gait resumed, and the neighbour on the
    same universal joint stalled against the locked axis)."""
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.set_faults(Faults(stuck_ids=frozenset({4})))
    command = [0.0, 0.0, 0.0, 0.4] + [0.0] * 4
    run(ctrl, 1.0, command)
    jammed = ctrl.channels[3]
    assert jammed.jam.jammed
    mock.set_faults(Faults(stuck_ids=frozenset({4}), overload_ids=frozenset({4})))
    assert wait_cycles(ctrl, lambda: jammed.alarm, 3.0, command)
    assert jammed.jam.jammed and ctrl.holding and jammed.reported_jam
    before = mock.servo(3).get(rx64.Addr.GOAL_POSITION)
    command = [0.0, 0.0, 0.3, 0.4] + [0.0] * 4
    run(ctrl, 0.3, command)
    assert mock.servo(3).get(rx64.Addr.GOAL_POSITION) == before     # still held
    mock.set_faults(Faults())
    mock.servo(4).external_torque_nm = 0.0
    assert wait_cycles(ctrl, lambda: not jammed.alarm and not jammed.jam.jammed,
                       RETRY_S + 3.0, command)
    run(ctrl, 0.5, command)
    assert ctrl.channels[2].position_rad == pytest.approx(0.3, abs=0.05)
    assert jammed.position_rad == pytest.approx(0.4, abs=0.05)


def wait_cycles(ctrl, predicate, timeout_s, command) -> bool:
    """Cycle ``ctrl`` with ``command`` until ``predicate()`` or ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run(ctrl, 0.05, command)
        if predicate():
            return True
    return False


def test_while_one_servo_is_jammed_one_held_at_its_limit_yields_to_its_shaft(rig):
    """The jam hold: every other servo holds where its goal stops, but one whose load sits at
    its torque limit there (a payload it cannot lift, a link pushed into the floor: a soak once
    found joint3_v 'jammed' so, 0.1 s into a hold) is sent to its shaft; one below the limit
    keeps its hold. (The simple mock has no payload: the readings of such a servo are set on
    its channel before the cycle, as the bus would have read them.)"""
    mock, _, ctrl = rig
    run(ctrl, 0.1, connect=True)
    mock.set_faults(Faults(stuck_ids=frozenset({4})))
    run(ctrl, 1.0, [0.0, 0.0, 0.0, 0.4] + [0.0] * 4)
    assert ctrl.channels[3].jam.jammed
    loaded, light = ctrl.channels[5], ctrl.channels[6]
    for ch, load in ((loaded, 1.0), (light, 0.5)):
        ch.goal_rad, ch.goal_velocity_rad_s = ch.position_rad + 0.1, 0.0
        ch.load_reg = round(load * ch.torque_limit_reg)   # the direction bit clear: CCW
    shafts = (loaded.position_rad, light.position_rad)
    ctrl.cycle(time.monotonic())
    assert abs(loaded.goal_rad - shafts[0]) < 0.1 - 1e-3      # on its way to the shaft
    assert light.goal_rad == pytest.approx(shafts[1] + 0.1)   # held where it stopped
    run(ctrl, 0.2)
    assert abs(loaded.goal_rad - loaded.position_rad) <= 2 * rx64.POSITION_UNIT_RAD
    assert not loaded.jam.jammed and not light.jam.jammed


def test_a_servo_that_stops_answering_holds_the_others_until_it_answers_again(rig):
    """A servo gone from the bus (its data line broken, its power on: the mock's absent ID
    keeps its last goal) is a joint that no longer moves with the gait: after SILENT_HOLD_READS
    unanswered reads every other servo holds as for a jam; once it answers again they follow,
    ramped. A loop the host delayed is no silence."""
    mock, _, ctrl = rig
    run(ctrl, 0.3, [0.0] * 8, connect=True)
    time.sleep(0.5)         # the loop delayed: every reading 0.5 s old, every servo answers
    run(ctrl, 0.05, [0.0] * 8)
    assert not ctrl.silent_servos() and not ctrl.holding
    mock.set_faults(Faults(absent_ids=frozenset({2})))
    assert wait_cycles(ctrl, lambda: ctrl.silent_servos(), 5.0, [0.0] * 8)
    assert ctrl.channels[1].unanswered >= SILENT_HOLD_READS
    assert [ch.spec.id for ch in ctrl.silent_servos()] == [2]
    run(ctrl, 0.05, [0.0] * 8)    # the next cycle holds (a cycle decides before its reads)
    assert ctrl.holding and ctrl.counters['silent_holds'] == 1
    held = mock.servo(5).get(rx64.Addr.GOAL_POSITION)
    run(ctrl, 0.3, [0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    assert mock.servo(5).get(rx64.Addr.GOAL_POSITION) == held     # not followed
    assert 'not answering' in bus_status(ctrl.health(time.monotonic()), node_name='driver_node',
                                         port='bus', failures=0, last_failure='').message
    mock.set_faults(Faults())
    assert wait_cycles(ctrl, lambda: not ctrl.holding, 5.0,
                       [0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    run(ctrl, 1.0, [0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    assert not ctrl.silent_servos() and not ctrl.holding
    assert ctrl.channels[4].position_rad == pytest.approx(0.3, abs=0.05)
    assert ctrl.counters['silent_holds'] == 1 and ctrl.counters['jam_holds'] == 0


def test_start_up_with_lost_replies_fails_cleanly_or_succeeds(rig):
    mock, _, ctrl = rig
    mock.set_faults(Faults(drop_reply_rate=0.3))
    outcomes = set()
    for _ in range(6):
        try:
            ctrl.connect(time.monotonic())
            outcomes.add('connected')
            assert all(ch.position_reg is not None for ch in ctrl.channels)
        except BusError:  # never a TypeError from a missing first reading
            outcomes.add('failed')
        ctrl.bus.close()
    assert outcomes
    mock.set_faults(Faults())
    run(ctrl, 0.3, connect=True)
    assert ctrl.connected


def test_while_waiting_runs_once_per_cycle_with_the_first_reply_on_the_wire(rig):
    mock, _, ctrl = rig
    calls = []

    def while_waiting():
        # the cycle's SYNC_WRITE and first READ are out; no reply has been taken yet
        calls.append((ctrl.counters['cycles'], ctrl.bus._pending_read is not None))

    # connecting (again after a start-up read a loaded host let time out): no cycle, not called
    deadline = time.monotonic() + 10.0
    while not ctrl.connected and time.monotonic() < deadline:
        ctrl.cycle(time.monotonic(), while_waiting)
        time.sleep(0.01)
    assert ctrl.connected and calls == []
    for _ in range(20):
        ctrl.cycle(time.monotonic(), while_waiting)
    assert calls == [(k, True) for k in range(20)]
    assert ctrl.counters['cycles'] == 20
    # the replies were taken as they came (a late one is lost on a loaded host, not garbled)
    assert all(ch.comm_errors['corrupt'] == 0 == ch.comm_errors['rejected']
               for ch in ctrl.channels)


def test_holding_before_the_first_command_keeps_the_resume_ramp(rig):
    """A (re)started driver that cycles before its first command holds; the command that
    comes then is approached at resume_speed_rad_s (here 2 rad/s), not at the rated speed:
    holding is not the end of the ramp (CI once saw a restarted driver jump: 11 register units
    in 8 ms when the gait's first command came a few cycles late)."""
    mock, _, ctrl = rig
    held = run(ctrl, 0.15, connect=True)     # connected, holding: no command at all
    start = ctrl.channels[0].goal_rad
    target = start + 0.6
    goals = []
    end = time.monotonic() + 0.2
    while time.monotonic() < end:
        now = time.monotonic()
        ctrl.submit_command(NAMES, [target] * 8, [0.0] * 8, now)
        ctrl.cycle(now)
        goals.append((now, ctrl.channels[0].goal_rad))
        time.sleep(max(0.0, 0.01 - (time.monotonic() - now)))
    assert ctrl.channels[0].resuming              # 0.6 rad at 2 rad/s takes 0.3 s
    # from the last holding write (the guard counts from it) to the last goal: at most the
    # resume speed over the time the controller was given, however late a loaded host ran
    # the first commanded cycle
    elapsed = goals[-1][0] - held[-1]
    moved = goals[-1][1] - start
    assert 0.0 < moved <= 2.0 * elapsed + 1e-6, (moved, elapsed)

"""The driver's health values and their grading: one servo's /diagnostics level (lost and
corrupted replies show even while readings stay fresh: the soak's dropped / corrupted replies
were invisible, every servo stayed OK), the bus status, and the values crossing the bus
process's pipe."""

import dataclasses
import math
import pickle

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.bus_process import BusLoopSettings, make_controller
from fumsnake_driver.commands import REJECT_KINDS
from fumsnake_driver.health import (
    BusHealth,
    CommErrors,
    Counters,
    HealthGrader,
    JamReport,
    ServoHealth,
    bus_status,
    servo_level,
    servo_status,
)
from fumsnake_driver.parameters import DriverSettings
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.startup import Startup

CONFIG = load_robot_config('fumsnake5.yaml')


def servo(**changes):
    base = ServoHealth(id=3, joint='joint2_yaw', alarm=False, stuck=False, error=0,
                       error_flags='none', temperature_c=40.0, voltage_v=12.0, age_s=0.01,
                       alarms=0, recoveries=0, comm_errors=CommErrors(), position_rad=0.1,
                       goal_register=530, last_error='', resuming=False)
    return dataclasses.replace(base, **changes)


def bus(**changes):
    base = BusHealth(state='running', connected=True, last_error='', loop_rate_hz=250.0,
                     counters=Counters(), torque_wanted=True, holding=False,
                     servos=(servo(),))
    return dataclasses.replace(base, **changes)


def errors(no_reply=0, corrupt=0, rejected=0):
    return CommErrors(no_reply=no_reply, corrupt=corrupt, rejected=rejected)


@pytest.mark.parametrize('now, before, level', [
    (errors(), errors(), Level.OK),
    (errors(no_reply=3), errors(no_reply=3), Level.OK),          # old errors: OK again
    (errors(no_reply=4), errors(no_reply=3), Level.WARN),  # one lost reply since the last report
    (errors(corrupt=7), errors(corrupt=2), Level.WARN),
    (errors(rejected=5), errors(), Level.OK),  # a refused instruction is not the wire
])
def test_fresh_readings_with_lost_or_corrupted_replies_warn(now, before, level):
    got, message = servo_level(servo(comm_errors=now), connected=True, previous_errors=before)
    assert got == level
    if level == Level.WARN:
        lost = now.no_reply - before.no_reply
        bad = now.corrupt - before.corrupt
        assert f'{lost} replies lost, {bad} corrupted' in message


def test_first_report_has_nothing_to_compare_with():
    assert servo_level(servo(comm_errors=errors(no_reply=9)), connected=True,
                       previous_errors=None) == (Level.OK, 'ok')


@pytest.mark.parametrize('changes, connected, level', [
    ({'age_s': 0.6}, True, Level.ERROR),
    ({'age_s': 0.6}, False, Level.STALE),
    ({'alarm': True, 'error': 32, 'error_flags': 'overload'}, True, Level.ERROR),
    ({'error': 1, 'error_flags': 'input_voltage'}, True, Level.WARN),
    ({'stuck': True}, True, Level.ERROR),
    ({'stuck': True}, False, Level.STALE),
])
def test_the_other_conditions_keep_their_levels(changes, connected, level):
    assert servo_level(servo(**changes), connected=connected, previous_errors=None)[0] == level


def test_a_disconnected_bus_stays_stale_whatever_was_lost():
    got, _ = servo_level(servo(comm_errors=errors(no_reply=50)), connected=False,
                         previous_errors=errors())
    assert got == Level.STALE


@pytest.mark.parametrize('changes, failures, level, message', [
    ({}, 0, Level.OK, 'running'),
    ({'holding': True}, 0, Level.OK, 'running, holding (no fresh command)'),
    ({}, 2, Level.WARN, 'running'),
    ({'connected': False, 'last_error': 'no reply from IDs [1]'}, 0, Level.ERROR,
     'disconnected: no reply from IDs [1]'),
    ({'connected': False}, 1, Level.ERROR, 'disconnected: connecting'),
    # a servo the cycle found silent (SILENT_HOLD_READS unanswered reads): every servo holds
    ({'holding': True, 'silent_ids': (3,)}, 0, Level.WARN,
     'running, every servo holds: servo 3 (joint2_yaw) not answering'),
    # readings 0.3 s old in a late report are no silence (the cycle reads them every 10 ms)
    ({'servos': (servo(age_s=0.3),)}, 0, Level.OK, 'running'),
    ({'holding': True, 'silent_ids': (5,),
      'servos': (servo(stuck=True), servo(id=5, joint='joint3_yaw', age_s=0.3))}, 0, Level.WARN,
     'running, every servo holds: servo 3 (joint2_yaw) jammed, servo 5 (joint3_yaw) not '
     'answering'),
])
def test_bus_status_levels_and_messages(changes, failures, level, message):
    status = bus_status(bus(**changes), node_name='driver_node', port='/dev/ttyUSB0',
                        failures=failures, last_failure='')
    assert (status.name, status.hardware_id) == ('driver_node: bus', '/dev/ttyUSB0')
    assert (status.level, status.message) == (level, message)


def test_bus_status_values_are_the_documented_keys_then_every_counter():
    status = bus_status(bus(counters=Counters(cycles=7, refused_goals=1)), node_name='driver_node',
                        port='/tmp/bus', failures=1, last_failure='ValueError: x')
    head = ['port', 'state', 'loop_rate_hz', 'torque_wanted', 'thread_errors',
            'last_thread_error', 'last_error', 'jammed']
    assert list(status.values)[:len(head)] == head
    assert list(status.values)[len(head):] == [f.name for f in dataclasses.fields(Counters)]
    assert status.values['cycles'] == 7 and status.values['thread_errors'] == 1


def test_the_grader_names_each_servo_and_warns_on_new_lost_replies_only():
    grader = HealthGrader('driver_node', '/tmp/bus')
    first = grader.grade(bus(servos=(servo(comm_errors=errors(no_reply=2)),)), failures=0,
                         last_failure='')
    assert [s.name for s in first] == ['driver_node: bus', 'driver_node: servo 3 (joint2_yaw)']
    servo_status = first[1]
    assert servo_status.hardware_id == 'rx64-id3' and servo_status.level == Level.OK
    assert {k: servo_status.values[k] for k in ('no_reply', 'corrupt', 'rejected')} == {
        'no_reply': 2, 'corrupt': 0, 'rejected': 0}
    assert servo_status.values['loop_rate_hz'] == 250.0
    second = grader.grade(bus(servos=(servo(comm_errors=errors(no_reply=3)),)), failures=0,
                          last_failure='')
    assert second[1].level == Level.WARN and '1 replies lost, 0 corrupted' in second[1].message
    third = grader.grade(bus(servos=(servo(comm_errors=errors(no_reply=3)),)), failures=0,
                         last_failure='')
    assert third[1].level == Level.OK


def test_counters_add_the_commands_rejected_by_the_node():
    counters = Counters(rejected_commands=2, rejected_names=2)
    got = counters.with_rejected({'names': 1, 'points': 3})
    assert (got.rejected_commands, got.rejected_names, got.rejected_points) == (6, 3, 3)
    assert {f'rejected_{k}' for k in REJECT_KINDS} <= {f.name for f in dataclasses.fields(got)}


def test_a_late_report_ages_and_a_silent_loop_is_stale():
    health = bus()
    assert health.aged(0.25).servos[0].age_s == pytest.approx(0.26)
    stale = health.stale(4.0)
    assert (stale.connected, stale.state, stale.last_error) == (
        False, 'stale', 'bus process silent for 4.0 s')


def test_the_controllers_health_crosses_a_pipe_unchanged():
    ctrl = make_controller(CONFIG, DriverSettings(),
                           BusLoopSettings(port='/nonexistent', baud=1_000_000))
    health = ctrl.health(1.0)
    assert isinstance(health, BusHealth) and not health.connected
    assert [s.joint for s in health.servos] == list(CONFIG.joint_names)
    assert all(math.isinf(s.age_s) for s in health.servos)
    copy = pickle.loads(pickle.dumps(health))
    assert copy.counters == health.counters and copy.state == health.state
    assert [s.id for s in copy.servos] == [s.id for s in health.servos]
    with pytest.raises(dataclasses.FrozenInstanceError):
        health.connected = True


def test_a_jammed_servo_is_error_with_its_evidence_and_the_bus_says_every_servo_holds():
    report = JamReport(state='jammed', jams=1, probes=2, goal_travel_rad=0.2,
                       shaft_travel_rad=0.005, load_fraction=1.0, still_s=0.6,
                       evidence='goal travelled 11.5 deg, shaft 0.3 deg in 0.60 s, load 100 % '
                                'of the torque limit')
    jammed = servo(stuck=True, jam=report)
    level, message = servo_level(jammed, connected=True, previous_errors=None)
    assert level == Level.ERROR
    assert 'jammed' in message and 'goal travelled 11.5 deg, shaft 0.3 deg' in message
    assert 'load 100 % of the torque limit' in message
    status = servo_status(jammed, node_name='driver_node', connected=True, loop_rate_hz=100.0,
                          previous_errors=None)
    assert status.values['stuck'] is True and status.values['jam_state'] == 'jammed'
    assert status.values['jam_goal_travel_rad'] == 0.2
    assert status.values['jam_load_fraction'] == 1.0 and status.values['jams'] == 1
    bus_report = bus_status(bus(servos=(jammed,), holding=True), node_name='driver_node',
                            port='/tmp/bus', failures=0, last_failure='')
    assert bus_report.level == Level.WARN
    assert 'every servo holds: servo 3 (joint2_yaw) jammed' in bus_report.message
    assert bus_report.values['jammed'] == 'servo 3 (joint2_yaw)'


def test_while_the_driver_connects_at_start_the_bus_warns_and_the_servos_are_stale():
    """Never connected since the node started: WARN "connecting ... for 2.0 s" (the last error
    in brackets), the servos STALE "connecting", every status with connecting true; ERROR
    after startup_timeout_s; once it was up, a lost bus is ERROR at once."""
    down = bus(connected=False, state='disconnected', last_error='no reply from IDs [3]')
    start = Startup(started_s=10.0, timeout_s=20.0)
    grader = HealthGrader('driver_node', '/tmp/bus')
    statuses = grader.grade(down, failures=0, last_failure='', startup=start, now_s=12.0)
    assert statuses[0].level == Level.WARN
    assert statuses[0].message == ('connecting to the servo bus on /tmp/bus for 2.0 s (last: '
                                   'no reply from IDs [3])')
    assert statuses[1].level == Level.STALE and 'connecting for 2.0 s' in statuses[1].message
    assert all(s.values['connecting'] is True for s in statuses)
    late = grader.grade(down, failures=0, last_failure='', startup=start, now_s=31.0)
    assert late[0].level == Level.ERROR and 'not connected after 21.0 s' in late[0].message
    start.up(32.0)
    lost = grader.grade(down, failures=0, last_failure='', startup=start, now_s=40.0)
    assert lost[0].level == Level.ERROR and lost[0].message.startswith('disconnected')
    assert lost[1].level == Level.STALE and 'bus disconnected' in lost[1].message
    assert lost[0].values['connecting'] is False and lost[0].values['connecting_s'] == 22.0

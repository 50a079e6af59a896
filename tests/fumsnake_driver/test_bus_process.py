"""BusProcess: the bus loop in a child process against the mock bus on a pty (this process),
without ROS: samples, commands, torque requests, rejected input, stop, a dead child restarted."""

import math
import os
import signal
import threading
import time

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver import rx64
from fumsnake_driver.bus_process import (
    MAX_INPUTS_PER_CYCLE,
    BusLoopSettings,
    BusProcess,
    _Loop,
    make_controller,
)
from fumsnake_driver.errors import CommandRejectedError
from fumsnake_driver.mock.emulated_bus import MockBus
from fumsnake_driver.mock.pty_server import PtyServer
from fumsnake_driver.parameters import DriverSettings
from support.sched import autogroup_enabled
from support.workspace import wait_for

CONFIG = load_robot_config('fumsnake5.yaml')
NAMES = CONFIG.joint_names


class Received:
    def __init__(self):
        self.samples = []
        self.events = []
        self._lock = threading.Lock()

    def sample(self, sample):
        with self._lock:
            self.samples.append(sample)

    def event(self, kind, text):
        with self._lock:
            self.events.append((kind, text))

    def last(self):
        with self._lock:
            return self.samples[-1] if self.samples else None


@pytest.fixture
def rig(tmp_path):
    mock = MockBus(CONFIG.servo_ids, wire_timing=True)
    server = PtyServer(mock, tmp_path / 'bus')
    server.start()
    got = Received()
    proc = BusProcess(CONFIG, DriverSettings(loop_rate_hz=0.0, command_timeout_s=5.0),
                      BusLoopSettings(port=str(tmp_path / 'bus'), baud=1_000_000,
                                      health_period_s=0.1),
                      on_sample=got.sample, on_event=got.event)
    try:
        assert wait_for(lambda: proc.health(time.monotonic()).connected, 15.0), \
            proc.health(time.monotonic()).last_error
        yield mock, proc, got
    finally:
        proc.stop()
        server.stop()


def test_samples_follow_a_command_and_stop_torques_off(rig):
    mock, proc, got = rig
    target = [0.2 * (-1) ** i for i in range(len(NAMES))]
    proc.submit_command(NAMES, target, [0.0] * len(NAMES), time.monotonic())
    assert wait_for(lambda: got.last() is not None
                    and all(abs(p - t) < 0.02 for p, t in zip(got.last().positions, target,
                                                              strict=True)), 10.0)
    assert got.last().names == NAMES
    # the servos hold the commanded goal registers (computed from the units, not the driver)
    for spec, t in zip(sorted(CONFIG.servos, key=lambda s: NAMES.index(s.joint)), target,
                       strict=True):
        zero = rx64.POSITION_CENTRE + spec.zero_offset_rad / rx64.POSITION_UNIT_RAD
        expected = round(zero + spec.sign * t / rx64.POSITION_UNIT_RAD)
        assert mock.servo(spec.id).get(rx64.Addr.GOAL_POSITION) == expected
    health = proc.health(time.monotonic())
    assert health.counters.commands == 1 and health.counters.cycles > 10
    # publication is rate-limited to publish_period_s (100 Hz) although the loop may run
    # faster: a sample a cycle up to that (how many cycles a loaded host allows is
    # scripts/bench_driver.py's figure)
    t0, n0 = time.monotonic(), len(got.samples)
    assert wait_for(lambda: len(got.samples) >= n0 + 80, 30.0)
    rate = (len(got.samples) - n0) / (time.monotonic() - t0)
    cycles = proc.health(time.monotonic()).loop_rate_hz
    assert rate <= 105 and rate <= 1.1 * cycles, (rate, cycles)
    assert rate >= 0.8 * min(100.0, cycles), (rate, cycles)
    proc.stop()
    assert not any(s.torque_enabled for s in mock.servos)


def test_bad_commands_rejected_counted_not_sent(rig):
    mock, proc, _ = rig
    before = [s.get(rx64.Addr.GOAL_POSITION) for s in mock.servos]
    with pytest.raises(CommandRejectedError, match='NaN'):
        proc.submit_command(NAMES, [math.nan] + [0.3] * 7, [], time.monotonic())
    with pytest.raises(CommandRejectedError, match='unknown'):
        proc.submit_command(list(NAMES[:7]) + ['tail'], [0.3] * 8, [], time.monotonic())
    with pytest.raises(CommandRejectedError, match='positions'):
        proc.submit_command(NAMES, [0.3] * 7, [], time.monotonic())
    with pytest.raises(CommandRejectedError, match='duplicate'):
        proc.submit_command(list(NAMES[:7]) + [NAMES[0]], [0.3] * 8, [], time.monotonic())
    proc.reject('points')  # e.g. a trajectory with two points, refused by the node
    with pytest.raises(ValueError, match='kind'):
        proc.reject('other')
    assert wait_for(lambda: proc.health(time.monotonic()).counters.rejected_commands
                    == 5, 2.0)
    counters = proc.health(time.monotonic()).counters
    assert {k: getattr(counters, f'rejected_{k}')
            for k in ('nonfinite', 'names', 'lengths', 'points')} \
        == {'nonfinite': 1, 'names': 2, 'lengths': 1, 'points': 1}
    time.sleep(0.2)
    assert [s.get(rx64.Addr.GOAL_POSITION) for s in mock.servos] == before
    assert proc.health(time.monotonic()).counters.commands == 0


def test_hold_forgets_the_command_at_once(rig):
    mock, proc, _ = rig
    proc.submit_command(NAMES, [0.5] * 8, [], time.monotonic())  # goal register 512 + 98
    assert wait_for(lambda: mock.servo(1).get(rx64.Addr.GOAL_POSITION) > 512 + 5, 5.0, 0.001)
    proc.hold()  # long before command_timeout_s (5 s): the goals stop where they can
    assert wait_for(lambda: proc.health(time.monotonic()).holding, 1.0)
    time.sleep(0.1)
    held = mock.servo(1).get(rx64.Addr.GOAL_POSITION)
    time.sleep(0.3)
    assert mock.servo(1).get(rx64.Addr.GOAL_POSITION) == held < 512 + 90
    counters = proc.health(time.monotonic()).counters
    assert counters.interlock_holds == 1 and counters.watchdog_holds == 0
    proc.submit_command(NAMES, [0.5] * 8, [], time.monotonic())  # the next command resumes
    assert wait_for(lambda: mock.servo(1).get(rx64.Addr.GOAL_POSITION) == 512 + 98, 5.0)


class EndlessCommands:
    """A pipe end that always has another command (a flood faster than the loop)."""

    def __init__(self, limit=10_000):
        self.taken = 0
        self.limit = limit

    def poll(self, timeout=0.0):
        return True

    def recv(self):
        self.taken += 1
        if self.taken > self.limit:
            raise RuntimeError('the loop never stops taking inputs')
        return ('command', NAMES, (0.1,) * 8, (0.0,) * 8, time.monotonic())


def test_a_flood_of_commands_delays_a_cycle_by_a_bounded_amount():
    """The loop takes at most MAX_INPUTS_PER_CYCLE inputs before a cycle, however many are
    waiting (before: it took inputs as long as there were any, and a node sending faster
    than it consumed stopped its cycles)."""
    ctrl = make_controller(CONFIG, DriverSettings(), BusLoopSettings(port='/nonexistent',
                                                                     baud=1_000_000))
    rx = EndlessCommands()
    loop = _Loop(ctrl, BusLoopSettings(port='/nonexistent', baud=1_000_000), rx, None)
    loop.wait(0.0)
    assert rx.taken == MAX_INPUTS_PER_CYCLE
    assert ctrl.counters['commands'] == MAX_INPUTS_PER_CYCLE


def test_a_flood_of_commands_does_not_stop_the_loop(rig):
    """Commands sent as fast as the node can: the loop keeps cycling and ends on the
    latest."""
    mock, proc, _ = rig
    cycles0 = proc.health(time.monotonic()).counters.cycles
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < 1.0:
        proc.submit_command(NAMES, [0.1] * 8, [], time.monotonic())
        sent += 1
    proc.submit_command(NAMES, [-0.1] * 8, [], time.monotonic())
    assert wait_for(lambda: proc.health(time.monotonic()).counters.commands == sent + 1,
                    10.0)
    assert proc.health(time.monotonic()).counters.cycles - cycles0 > 50
    assert sent > 2000
    assert wait_for(lambda: mock.servo(1).get(rx64.Addr.GOAL_POSITION) == 512 - 20, 5.0)


def test_torque_request_is_applied_and_acknowledged(rig):
    mock, proc, _ = rig
    assert all(s.torque_enabled for s in mock.servos)
    proc.request_torque(False)
    assert proc.wait_applied(2.0)
    assert not any(s.torque_enabled for s in mock.servos)
    assert proc.health(time.monotonic()).torque_wanted is False
    proc.request_torque(True)
    assert proc.wait_applied(2.0)
    assert all(s.torque_enabled for s in mock.servos)


def test_a_dead_bus_process_is_reported_and_restarted(rig):
    mock, proc, got = rig
    proc.request_torque(False)
    assert proc.wait_applied(2.0)
    old_pid = proc._proc.pid
    os.kill(old_pid, signal.SIGKILL)
    assert wait_for(lambda: proc.failures == 1, 5.0)
    assert 'exited' in proc.last_failure
    assert ('exited', proc.last_failure) in got.events
    assert wait_for(lambda: proc._proc.pid != old_pid and proc._proc.is_alive(), 5.0)
    n = len(got.samples)
    assert wait_for(lambda: len(got.samples) > n + 10, 15.0)
    # the new loop keeps what was asked last: torque off
    time.sleep(0.3)
    assert not any(s.torque_enabled for s in mock.servos)


def test_a_rate_limited_loop_sends_each_sample_right_after_its_cycle(tmp_path):
    """At loop_rate_hz the wait to the next cycle is idle: a sample leaves when its cycle ends,
    not one period later (the flat-out loop sends it in the next cycle's first wire wait)."""
    mock = MockBus(CONFIG.servo_ids, wire_timing=True)
    server = PtyServer(mock, tmp_path / 'bus')
    server.start()
    ages = []

    def on_sample(sample):
        ages.append(time.monotonic() - sample.stamp_s)
    period_s = 0.1
    proc = BusProcess(CONFIG, DriverSettings(loop_rate_hz=1 / period_s),
                      BusLoopSettings(port=str(tmp_path / 'bus'), baud=1_000_000),
                      on_sample=on_sample, on_event=lambda kind, text: None)
    try:
        assert wait_for(lambda: len(ages) >= 12, 20.0)
    finally:
        proc.stop()
        server.stop()
    # a cycle of eight servos takes ~3 ms; a sample held to the next cycle would be >= 0.1 s old
    steady = sorted(ages[2:])
    assert steady[len(steady) // 2] < period_s / 2, steady


@pytest.mark.parametrize('own_session', [False, True])
def test_the_bus_loop_leaves_the_session_only_when_asked(tmp_path, own_session):
    """Default: the loop stays in the session the node was launched in (one scheduling group
    with a mock launched alongside). own_session: a session of its own whose autogroup has the
    loop's niceness (5 here: raising it needs no privilege)."""
    if own_session and not autogroup_enabled():
        pytest.skip('needs Linux autogroup scheduling')
    proc = BusProcess(CONFIG, DriverSettings(loop_rate_hz=50.0),
                      BusLoopSettings(port=str(tmp_path / 'absent'), baud=1_000_000,
                                      health_period_s=0.05, nice=5, own_session=own_session),
                      on_sample=lambda sample: None, on_event=lambda kind, text: None)
    try:  # a health report: the child is past its set-up
        assert wait_for(lambda: proc._health_s is not None, 15.0)
        pid = proc._proc.pid
        assert os.getpriority(os.PRIO_PROCESS, pid) == 5
        if own_session:
            assert os.getsid(pid) == pid
            with open(f'/proc/{pid}/autogroup') as f:
                assert f.read().split()[-2:] == ['nice', '5']
        else:
            assert os.getsid(pid) == os.getsid(0)
    finally:
        proc.stop()

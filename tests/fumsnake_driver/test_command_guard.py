"""The command guard against a second publisher, and a driver that crashes and restarts, with
installed mock_bus, driver_node and gait_node processes (issue 17, command path).

The bus is watched through the mock's ground truth (every goal register value written, with
its time): an observer independent of the driver. The guard promises (fumsnake_driver.guard)
that between two of its writes a servo's goal changes by at most the servo's rated speed
(RX-64 at 14.8 V: 5.36 rad/s, computed here from the ROBOTIS figures) times the interval the
driver measured between them, and never more than MAX_GOAL_DT_S's worth after any pause; that
promise, on irregular intervals, is checked exactly where the test gives the controller its
clock (tests/fumsnake_driver/test_controller.py). Here the mock sees the intervals its own
way: it stamps a write with its servo's physics clock, stepped when a packet arrives, and the
arrival is a pty delivery that a loaded machine delays; when the whole machine stalls, the
driver's next write can reach the mock a few ms after the one before although the driver had
50 ms between them (a step of 57 units "in 6 ms" seen so). So, in terms that hold whatever the
host does:

- no step beyond the guard's cap (MAX_GOAL_DT_S at the rated speed: 105 units; issue 17's goal
  jumped 204 units between two writes);
- over every window of WINDOW_S or more, the goal's path (the sum of its steps) within the
  rated speed over the window plus STALL_S (10 %);
- where the goal chased a far target, its steepest SPEED_WINDOW_S window at >= 80 % of the
  rated speed (the limit is a speed the goal runs at, not a brake).

The stamps are on the servo clock, not the test's: parts of the log are taken by its length at
a moment (the mock flushes it every 0.1 s).

The tests run in file order on one rig; the last one replaces the rig's driver.
"""

import bisect
import json
import math
import os
from pathlib import Path
import signal
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
import rclpy
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.goals import MAX_GOAL_DT_S
from fumsnake_nodekit.ros_node import STREAM_QOS
from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import NodeProcess, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.stack]

CONFIG = load_robot_config('fumsnake5.yaml')
NAMES = CONFIG.joint_names
UNIT_RAD = math.radians(300.0 / 1023.0)           # one position register unit
RATED_RAD_S = 64.0 * (14.8 / 18.5) * 2 * math.pi / 60   # 64 rpm at 18.5 V, scaled to 14.8 V
#: The most the mock's clock may fall behind the driver's over a window (a stall of the
#: machine), s.
STALL_S = 0.1
#: Windows of writes at least this long hold the goal's path to the rated speed within
#: STALL_S / WINDOW_S = 10 %.
WINDOW_S = 1.0
#: The window in which a goal chasing a far target must reach the rated speed.
SPEED_WINDOW_S = 0.1
CENTRE = 512
GAIT_REGS = round(math.radians(25.0) / UNIT_RAD)  # the sidewinding amplitude: 85 units
COMMAND_TOPIC = '/fumsnake/joint_commands'


def cap_units(speed_rad_s: float = RATED_RAD_S) -> float:
    """The largest goal change (register units) the guard makes in one write: MAX_GOAL_DT_S
    at ``speed_rad_s``, and a unit of rounding."""
    return speed_rad_s * MAX_GOAL_DT_S / UNIT_RAD + 1.0


#: How long a goal write takes at most to reach the mock's file (s): its 0.1 s flush period
#: and the pipe from its serving process.
LOG_DELAY_S = 0.3


class GoalLog:
    """The mock's ground-truth file: goal writes per servo, as (t_s, value), t_s on the mock's
    servo clock."""

    def __init__(self, path: Path):
        self.path = path

    def _lines(self) -> list[str]:
        return self.path.read_text().split('\n')[:-1]  # the last may be partial

    def mark(self) -> int:
        """The writes logged so far: those before it happened before now; those after it
        happened after now - LOG_DELAY_S."""
        return len(self._lines())

    def writes(self, start: int = 0, end: int | None = None) -> dict:
        out = {sid: [] for sid in CONFIG.servo_ids}
        for line in self._lines()[start:end]:
            w = json.loads(line)
            out[w['id']].append((w['t_s'], w['value']))
        return out


def worst_step_ratio(writes: dict, speed_rad_s: float = RATED_RAD_S) -> tuple[float, str]:
    """The largest goal change between two consecutive writes over the guard's cap
    (:func:`cap_units`; <= 1: within it), and where."""
    worst, where = 0.0, ''
    for sid, seq in writes.items():
        for (t0, g0), (t1, g1) in zip(seq, seq[1:], strict=False):
            ratio = abs(g1 - g0) / cap_units(speed_rad_s)
            if ratio > worst:
                worst, where = ratio, f'servo {sid}: {g0} -> {g1} in {1e3 * (t1 - t0):.2f} ms'
    return worst, where


def windows(seq: list, window_s: float):
    """Each write's window: (its index, the index of the first write ``window_s`` or more
    after it)."""
    j = 0
    for i, (t0, _) in enumerate(seq):
        j = max(j, i + 1)
        while j < len(seq) and seq[j][0] < t0 + window_s:
            j += 1
        if j == len(seq):
            return
        yield i, j


def path_ratio(seq: list, i: int, j: int, speed_rad_s: float) -> float:
    """The goal's path from write ``i`` to write ``j`` (the sum of its register steps) over
    what the speed allows in that time (plus STALL_S, a unit of rounding, one more at each
    turn of the goal)."""
    moves = [g1 - g0 for (_, g0), (_, g1) in zip(seq[i:j], seq[i + 1:j + 1], strict=True)
             if g1 != g0]
    turns = sum(1 for a, b in zip(moves, moves[1:], strict=False) if (a > 0) != (b > 0))
    allowed = speed_rad_s * (seq[j][0] - seq[i][0] + STALL_S) / UNIT_RAD + 1.0
    return sum(abs(d) for d in moves) / (allowed + turns)


def worst_path_ratio(writes: dict, speed_rad_s: float = RATED_RAD_S,
                     window_s: float = WINDOW_S) -> tuple[float, str]:
    """Over every window of ``window_s`` or more, the goal's path (the sum of its register
    steps) over what the speed allows in it (the window and STALL_S at ``speed_rad_s``, a
    unit of rounding, one more at each turn of the goal), and where."""
    worst, where = 0.0, ''
    for sid, seq in writes.items():
        for i, j in windows(seq, window_s):
            ratio = path_ratio(seq, i, j, speed_rad_s)
            if ratio > worst:
                worst, where = ratio, (f'servo {sid}: {1e3 * (seq[j][0] - seq[i][0]):.1f} ms '
                                       f'from {seq[i]}')
    return worst, where


def fastest_window(writes: dict, window_s: float = SPEED_WINDOW_S) -> float:
    """The goal's highest mean speed over a window of ``window_s`` or more, rad/s."""
    fastest = 0.0
    for seq in writes.values():
        for i, j in windows(seq, window_s):
            (t0, g0), (t1, g1) = seq[i], seq[j]
            fastest = max(fastest, abs(g1 - g0) * UNIT_RAD / (t1 - t0))
    return fastest


class Rogue:
    """A second publisher on the command topic, from its own node, at ~200 Hz: out-of-range
    commands (45 deg for a quarter of a second, then -60 deg, and so on) with every third
    one NaN or misnamed instead."""

    def __init__(self, context, name: str):
        self.node = rclpy.create_node(name, context=context)
        self.pub = self.node.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
        self.sent = {'45deg': 0, '-60deg': 0, 'nan': 0, 'misnamed': 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            k += 1
            if k % 3:
                kind = '45deg' if int((time.monotonic() - t0) / 0.25) % 2 == 0 else '-60deg'
            else:
                kind = 'nan' if k % 6 else 'misnamed'
            names = list(NAMES)
            if kind == '45deg':
                q = [math.radians(45.0)] * 8
            elif kind == '-60deg':
                q = [math.radians(-60.0)] * 8
            elif kind == 'nan':
                q = [math.nan] + [math.radians(45.0)] * 7
            else:
                names[3] = 'joint9_v'
                q = [math.radians(-60.0)] * 8
            self.pub.publish(JointTrajectory(joint_names=names, points=[
                JointTrajectoryPoint(positions=q, velocities=[50.0] * 8)]))
            self.sent[kind] += 1
            time.sleep(0.005)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.node.destroy_node()


def level(status: DiagnosticStatus) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


def value(status: DiagnosticStatus, key: str) -> str:
    return next(kv.value for kv in status.values if kv.key == key)


class Probe:
    def __init__(self, node):
        self.node = node
        self.diag = Collector(node, DiagnosticArray, '/diagnostics')
        self.commands = Collector(node, JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
        self.truth = node.create_client(Trigger, '/mock_bus/ground_truth')

    def status(self, name: str, since: int = 0) -> DiagnosticStatus | None:
        for array in reversed(self.diag.snapshot()[since:]):
            for status in array.status:
                if status.name == name:
                    return status
        return None

    def wait_status(self, name, predicate, timeout_s=10.0, since=0) -> DiagnosticStatus:
        def check():
            status = self.status(name, since)
            return status is not None and predicate(status)
        assert wait_for(check, timeout_s), f'{name}: last status {self.status(name)}'
        return self.status(name, since)

    def ground_truth(self) -> dict:
        assert self.truth.wait_for_service(timeout_sec=5.0)
        future = self.truth.call_async(Trigger.Request())
        assert wait_for(future.done, 5.0)
        return json.loads(future.result().message)


def start_driver(install, port: str, log_dir: Path) -> NodeProcess:
    """driver_node with its defaults (allowed_command_sources: the gait node; the rated speed;
    resume_speed_rad_s 0.5)."""
    return NodeProcess(install, 'fumsnake_driver', 'driver_node', log_dir=log_dir,
                       params={'port': port, 'diagnostics_rate_hz': 5.0})


@pytest.fixture(scope='module')
def rig(colcon_install, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('guard_rig')
    port = str(tmp / 'servo_bus')
    procs = {
        'mock': NodeProcess(colcon_install, 'fumsnake_driver', 'mock_bus', log_dir=tmp,
                            params={'port': port, 'ground_truth_path': str(tmp / 'goals.jsonl')}),
        'driver': start_driver(colcon_install, port, tmp),
        'gait': NodeProcess(colcon_install, 'fumsnake_gait', 'gait_node', log_dir=tmp,
                            params={'ramp_s': 0.5}),
    }
    try:
        with ros_context() as context:
            node = rclpy.create_node('guard_test_probe', context=context)
            probe = Probe(node)
            with Spinner(context, node):
                # walking: the gait's commands reach the bus
                probe.wait_status('driver_node: command sources',
                                  lambda s: 'commanded by /gait_node' in s.message, 30.0)
                assert wait_for(lambda: probe.ground_truth()['goal_max'].get('1', 0)
                                > CENTRE + GAIT_REGS // 2, 15.0), \
                    procs['driver'].output()[-3000:]
                yield probe, context, procs, GoalLog(tmp / 'goals.jsonl'), (colcon_install,
                                                                              port, tmp)
            node.destroy_node()
    finally:
        codes = {name: p.stop() for name, p in procs.items()}
    assert codes == {'mock': 0, 'driver': 0, 'gait': 0}, \
        '\n'.join(p.output()[-2000:] for p in procs.values())


def test_a_publisher_not_allowed_is_refused_reported_and_the_servos_hold(rig):
    """A second node ('rogue_commander') beside the gait: every command is refused while it is
    there (rclpy cannot tell which publisher sent a message), the refusal is on /diagnostics
    with its name, the servos hold, the gait node keeps running; when it is gone the servos
    follow the gait again. At the bus: no goal beyond the gait's amplitude, none faster than
    the rated speed."""
    probe, context, _, log, _ = rig
    start = log.mark()
    rogue = Rogue(context, 'rogue_commander')
    try:
        status = probe.wait_status('driver_node: command sources',
                                   lambda s: level(s) == 2 and 'rogue_commander' in s.message)
        assert '/rogue_commander' in status.message and 'gait_node' in value(status, 'allowed')
        # the brake to a stop takes 54 ms at most (full speed, 200 rad/s^2)
        time.sleep(0.1 + LOG_DELAY_S)
        held_from = log.mark()
        time.sleep(2.0)
        status = probe.status('driver_node: command sources')
        # unsubscribed while it is there: its flood never reaches the driver
        assert level(status) == 2 and value(status, 'subscribed') == 'False'
        assert '/rogue_commander' in status.message and 'unsubscribed' in status.message
        bus = probe.status('driver_node: bus')
        assert int(value(bus, 'interlock_holds')) >= 1
        # the gait node keeps running: it reports at 1 Hz, OK while it achieves at least half
        # its rate (how fast a loaded host lets it run is scripts/bench_gait.py's figure)
        gait = probe.wait_status('gait_node: gait', lambda s: True, 5.0)
        assert level(gait) == 0 and float(value(gait, 'achieved_rate_hz')) > 0.0
        held_until = log.mark()
    finally:
        rogue.stop()
    # the servos held: no goal changed
    held = log.writes(held_from, held_until)
    for sid, seq in held.items():
        assert len(seq) > 100 and len({g for _, g in seq}) == 1, (sid, seq[:3], seq[-3:])
    # commands are taken again: the goals move
    probe.wait_status('driver_node: command sources',
                      lambda s: level(s) == 0 and 'commanded by /gait_node' in s.message)
    moving_from = log.mark()
    time.sleep(1.0)
    after = log.writes(moving_from)
    assert all(len({g for _, g in seq}) > 10 for seq in after.values())
    writes = log.writes(start)
    assert all(abs(g - CENTRE) <= GAIT_REGS + 1 for seq in writes.values() for _, g in seq)
    worst, where = worst_step_ratio(writes)
    assert worst <= 1.0, where
    worst, where = worst_path_ratio(writes)
    assert worst <= 1.0, where


def test_an_allowed_second_publisher_is_reported_and_its_wild_commands_are_approached(rig):
    """A second node under the gait's own name (two gait nodes, or a name spoofed: the filter
    cannot tell) sends 45 deg, -60 deg, NaN and misnamed commands beside the gait (issue 17:
    every servo's goal jumped between -30 and +30 deg, 204 register units, from one write to
    the next). Reported on /diagnostics as a second publisher; NaN and misnamed commands are
    rejected and counted each; at the bus no goal changes by more than the rated speed allows
    between two writes, and none leaves +-30 deg."""
    probe, context, _, log, _ = rig
    before = probe.status('driver_node: bus')
    rejected = {k: int(value(before, k)) for k in ('rejected_nonfinite', 'rejected_names')}
    start = log.mark()
    rogue = Rogue(context, 'gait_node')
    try:
        # WARN "2 publishers"; before it, for a moment, the second publisher's first commands
        # may be refused only for want of discovery (WARN "waiting for discovery to name the
        # publisher", ros_command_sources.DISCOVERY_GRACE_S: once the only WARN the test saw)
        status = probe.wait_status('driver_node: command sources', lambda s: level(s) == 1
                                   and s.message.startswith('2 publishers'))
        assert status.message.startswith('2 publishers') and 'gait_node' in status.message

        def both_extremes_reached() -> bool:   # the rogue's 45 and -60 deg, clamped to 30
            seen = log.writes(start)
            return all(seq and max(g for _, g in seq) >= CENTRE + 100
                       and min(g for _, g in seq) <= CENTRE - 100 for seq in seen.values())
        assert wait_for(both_extremes_reached, 15.0)
        # and long enough for the limits to be tried many times over (~2 s)
        assert wait_for(lambda: all(len(seq) > 200 for seq in log.writes(start).values()),
                        30.0)
        bus = probe.wait_status('driver_node: bus', lambda s: int(value(s, 'rejected_names'))
                                > rejected['rejected_names'] + 50)
        assert int(value(bus, 'rejected_nonfinite')) > rejected['rejected_nonfinite'] + 50
        assert int(value(bus, 'clamped_commands')) > 0
        # the gait node keeps running: it reports at 1 Hz, OK while it achieves at least half
        # its rate (how fast a loaded host lets it run is scripts/bench_gait.py's figure)
        gait = probe.wait_status('gait_node: gait', lambda s: True, 5.0)
        assert level(gait) == 0 and float(value(gait, 'achieved_rate_hz')) > 0.0
    finally:
        rogue.stop()
    time.sleep(LOG_DELAY_S)
    writes = log.writes(start)
    assert all(len(seq) > 200 for seq in writes.values())
    values = [g for seq in writes.values() for _, g in seq]
    assert max(values) >= CENTRE + 100 and min(values) <= CENTRE - 100  # the rogue got through
    assert all(410 <= g <= 614 for g in values)                          # never beyond +-30 deg
    worst, where = worst_step_ratio(writes)
    assert worst <= 1.0, where
    # over windows: the rated speed within 4 %, and the goals did run at it (the rogue's 45
    # and -60 deg were approached at the servo's speed, not slower)
    worst, where = worst_path_ratio(writes)
    assert worst <= 1.0, where
    assert fastest_window(writes) >= 0.8 * RATED_RAD_S
    assert probe.ground_truth()['refused_goals'] == 0


def test_a_killed_driver_restarts_from_the_measured_positions_without_a_jump(rig):
    """SIGKILL the running driver (its bus loop torques off when its pipe closes), start a
    new one: its first goals are the positions the servos are at (within a register unit),
    it ramps to the gait at resume_speed_rad_s (0.5 rad/s) and then follows it, never faster
    than the rated speed."""
    probe, _, procs, log, (install, port, tmp) = rig
    probe.wait_status('driver_node: command sources', lambda s: level(s) == 0)
    old = procs['driver']
    time.sleep(1.0)  # walking
    os.kill(old.proc.pid, signal.SIGKILL)
    assert wait_for(lambda: not old.alive(), 5.0)
    assert wait_for(lambda: set(probe.ground_truth()['torque_enable'].values()) == {0}, 5.0)
    old.stop()
    time.sleep(LOG_DELAY_S)
    present = {int(k): v for k, v in probe.ground_truth()['present_position'].items()}
    assert any(abs(v - CENTRE) > 10 for v in present.values())  # stopped mid-wave
    start = log.mark()
    (tmp / 'restart').mkdir()
    procs['driver'] = start_driver(install, port, tmp / 'restart')
    assert wait_for(lambda: set(probe.ground_truth()['torque_enable'].values()) == {1}, 30.0), \
        procs['driver'].output()[-3000:]
    restarted_at = time.monotonic()
    # ramping in, then walking: at 0.5 rad/s the ramp chases a gait that moves at up to
    # 0.84 rad/s, so it meets the gait within about a gait period (3.3 s), as the wave turns
    assert wait_for(lambda: goals_follow_the_gait(probe) is None, 15.0), \
        goals_follow_the_gait(probe)
    time.sleep(LOG_DELAY_S)
    writes = log.writes(start)
    messages = probe.commands.snapshot()
    received = probe.commands.receive_times[:len(messages)]
    first_command = messages[bisect.bisect_right(received, restarted_at) - 1]
    resume = 0.5
    ramps = 0
    for spec in CONFIG.servos:
        seq = writes[spec.id]
        # the torque-on WRITE and the first cycle's SYNC_WRITE repeating it: where the servo
        # is; then the ramp's first step (its size is the resume speed over the first cycle,
        # checked with the ramp's below)
        first = [g for _, g in seq[:2]]
        assert len(first) == 2 and all(abs(g - present[spec.id]) <= 1 for g in first), \
            (spec.id, present[spec.id], seq[:3])
        # ramping: the gait is this far away, and the two close in at 0.5 + 0.84 rad/s at most
        q = first_command.points[0].positions[list(first_command.joint_names).index(spec.joint)]
        distance = abs(present[spec.id] - (CENTRE + spec.sign * q / UNIT_RAD)) * UNIT_RAD
        ramp = [(t, g) for t, g in seq if t <= seq[0][0] + distance / (resume + 0.84)]
        # the whole ramp's path within the resume speed (a goal at the rated speed would be
        # ten times as far)
        if len(ramp) > 2:
            ramps += 1
            assert path_ratio(ramp, 0, len(ramp) - 1, resume) <= 1.0, \
                (spec.id, ramp[:3], ramp[-3:])
    assert ramps >= 4   # most servos were stopped mid-wave, away from the gait's pose
    worst, where = worst_step_ratio(writes)
    assert worst <= 1.0, where
    worst, where = worst_path_ratio(writes)
    assert worst <= 1.0, where
    # and then the goals follow the gait: sampled through the mock's service, every goal lies
    # within the positions the gait commanded around that moment
    # (each sample within 3 s: on a loaded host the driver may see the gait's publisher
    # vanish from the graph for a moment, and hold, as it must, until it is back)
    for _ in range(10):
        if not wait_for(lambda: goals_follow_the_gait(probe) is None, 3.0):
            bus = probe.status('driver_node: bus')
            raise AssertionError((goals_follow_the_gait(probe),
                                  probe.status('driver_node: command sources').message,
                                  [(kv.key, kv.value) for kv in bus.values]))
        time.sleep(0.1)


#: A goal follows the gait when it lies within what the gait commanded over this long before
#: it was read (s): the driver's cycle, the bus, and a stall of a loaded machine.
FOLLOW_WINDOW_S = 0.25


def goals_follow_the_gait(probe) -> tuple | None:
    """None when every servo's goal, read through the mock's service, lies within the positions
    the gait commanded around that moment (FOLLOW_WINDOW_S, +- 3 units); else the first that
    does not: (servo, goal, the first commanded registers)."""
    asked = time.monotonic()
    goals = probe.ground_truth()['goal_position']
    answered = time.monotonic()
    messages = probe.commands.snapshot()
    received = probe.commands.receive_times[:len(messages)]
    window = messages[bisect.bisect_left(received, asked - FOLLOW_WINDOW_S):
                      bisect.bisect_right(received, answered)]
    if not window:   # a moment without a command (a loaded host): not yet, ask again
        return 'no gait command around the moment'
    for spec in CONFIG.servos:
        regs = [CENTRE + spec.sign * m.points[0].positions[
            list(m.joint_names).index(spec.joint)] / UNIT_RAD for m in window]
        if not min(regs) - 3 <= goals[str(spec.id)] <= max(regs) + 3:
            return spec.id, goals[str(spec.id)], regs[:3]
    return None

"""driver_node and mock_bus as separate processes from their installed executables.

One mock + driver pair is shared by the tests of this module (they run in file order); each fault
switch of the mock is thrown through its parameters, the driver must report it on /diagnostics
and recover, and the mock's ground truth must never show a goal outside +-30 deg.
"""

import json
import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fumsnake_description.robot_config import load_robot_config
from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import NodeProcess, wait_for

pytestmark = pytest.mark.integration

NAMES = load_robot_config('fumsnake5.yaml').joint_names
UNIT_DEG = 300.0 / 1023.0
LIMIT_DEG = 102 * UNIT_DEG  # the largest register step inside +-30 deg: 29.91 deg
MOCK = '/mock_bus'
DRIVER = '/driver_node'


class Commander:
    """Publishes the current command at 50 Hz from a thread (like the gait node, slower)."""

    def __init__(self, node):
        self.pub = node.create_publisher(JointTrajectory, '/fumsnake/joint_commands', 10)
        self.positions = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            if self.positions is not None:
                self.publish(NAMES, self.positions, [0.0] * len(self.positions))
            time.sleep(0.02)

    def publish(self, names, positions, velocities):
        msg = JointTrajectory()
        msg.joint_names = list(names)
        point = JointTrajectoryPoint()
        point.positions = [float(p) for p in positions]
        point.velocities = [float(v) for v in velocities]
        point.accelerations = [0.0] * len(positions)
        msg.points = [point]
        self.pub.publish(msg)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)


class Probe:
    def __init__(self, node):
        self.node = node
        self.joints = Collector(node, JointState, '/joint_states')
        self.diag = Collector(node, DiagnosticArray, '/diagnostics')
        self.commander = Commander(node)
        self.mock_params = node.create_client(SetParameters, f'{MOCK}/set_parameters')
        self.truth = node.create_client(Trigger, f'{MOCK}/ground_truth')
        self.estop = node.create_client(Trigger, f'{DRIVER}/estop')
        self.torque = node.create_client(SetBool, f'{DRIVER}/torque_enable')

    def call(self, client, request, timeout_s=5.0):
        assert client.wait_for_service(timeout_sec=timeout_s), client.srv_name
        future = client.call_async(request)
        assert wait_for(future.done, timeout_s), f'{client.srv_name} did not answer'
        return future.result()

    def set_mock(self, **values):
        params = []
        for name, value in values.items():
            if isinstance(value, list):
                params.append(Parameter(name, Parameter.Type.INTEGER_ARRAY, value))
            else:
                params.append(Parameter(name, value=value))
        result = self.call(self.mock_params,
                           SetParameters.Request(parameters=[p.to_parameter_msg()
                                                             for p in params]))
        assert all(r.successful for r in result.results), [r.reason for r in result.results]

    def ground_truth(self) -> dict:
        return json.loads(self.call(self.truth, Trigger.Request()).message)

    def status(self, name_part: str) -> DiagnosticStatus | None:
        for array in reversed(self.diag.snapshot()):
            for status in array.status:
                if status.name.startswith('driver_node') and name_part in status.name:
                    return status
        return None

    def wait_status(self, name_part, predicate, timeout_s=8.0) -> DiagnosticStatus:
        def check():
            status = self.status(name_part)
            return status is not None and predicate(status)
        assert wait_for(check, timeout_s), f'{name_part}: last status {self.status(name_part)}'
        return self.status(name_part)

    def latest_joints(self) -> JointState | None:
        messages = self.joints.snapshot()
        return messages[-1] if messages else None


def value(status: DiagnosticStatus, key: str) -> str:
    return next(kv.value for kv in status.values if kv.key == key)


def level(status: DiagnosticStatus) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


OK, WARN, ERROR, STALE = 0, 1, 2, 3


@pytest.fixture(scope='module')
def rig(colcon_install, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('driver_rig')
    port = str(tmp / 'servo_bus')
    mock = NodeProcess(colcon_install, 'fumsnake_driver', 'mock_bus', log_dir=tmp, params={
        'port': port, 'ground_truth_path': str(tmp / 'goals.jsonl'), 'overload_trip_s': 0.3})
    driver = NodeProcess(colcon_install, 'fumsnake_driver', 'driver_node', log_dir=tmp, params={
        'port': port, 'diagnostics_rate_hz': 5.0, 'reconnect_min_s': 0.2,
        'reconnect_max_s': 1.0, 'alarm_clear_s': 0.3, 'stuck_timeout_s': 0.3,
        'min_speed_rad_s': 1.5, 'resume_speed_rad_s': 2.0,
        'allowed_command_sources': ['driver_test_probe']})
    try:
        with ros_context() as context:
            node = rclpy.create_node('driver_test_probe', context=context)
            probe = Probe(node)
            with Spinner(context, node):
                assert wait_for(lambda: probe.latest_joints() is not None, 20.0), \
                    driver.output()[-3000:]
                yield probe, mock, driver, tmp
                probe.commander.stop()
            node.destroy_node()
    finally:
        driver_rc = driver.stop()
        mock_rc = mock.stop()
        assert (driver_rc, mock_rc) == (0, 0), (driver.log_path.read_text()[-3000:]
                                                + mock.log_path.read_text()[-2000:])


def wait_joint(probe, index, target_rad, tol_rad=0.006, timeout_s=6.0):
    def close():
        msg = probe.latest_joints()
        return msg is not None and abs(msg.position[index] - target_rad) <= tol_rad
    assert wait_for(close, timeout_s), (probe.latest_joints(), target_rad)


def test_joint_states_follow_commands(rig):
    probe, *_ = rig
    target = [0.2, -0.2, 0.1, -0.1, 0.05, -0.05, 0.15, -0.15]
    probe.commander.positions = target
    for i, q in enumerate(target):
        wait_joint(probe, i, q)
    msg = probe.latest_joints()
    assert list(msg.name) == list(NAMES)
    assert len(msg.velocity) == len(msg.effort) == 8
    assert msg.header.stamp.sec > 0
    # gravity-only load on the mock: vertical joints lifted carry m g L/4 cos q (0.41 N m)
    assert abs(msg.effort[1]) == pytest.approx(0.8375 * 9.81 * 0.05 * math.cos(0.2), abs=0.02)
    assert msg.effort[0] == pytest.approx(0.0, abs=0.01)
    status = probe.wait_status(': bus', lambda s: float(value(s, 'loop_rate_hz')) > 80)
    assert level(status) == OK
    times = probe.joints.receive_times[-50:]
    assert (len(times) - 1) / (times[-1] - times[0]) > 70  # published at ~100 Hz
    # stamped with the time of each cycle's reads: strictly increasing, what the dynamics node
    # (which refuses a stamp not after the previous one) needs
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
              for m in probe.joints.snapshot()[-50:]]
    assert all(later > earlier for earlier, later in zip(stamps[:-1], stamps[1:], strict=True))


def test_45_degrees_reaches_the_bus_as_30(rig):
    probe, *_ = rig
    probe.commander.positions = [math.radians(45.0), math.radians(-45.0)] + [0.0] * 6
    wait_joint(probe, 0, math.radians(LIMIT_DEG))
    wait_joint(probe, 1, -math.radians(LIMIT_DEG))
    truth = probe.ground_truth()
    assert truth['goal_max']['1'] == 614 and truth['goal_min']['2'] == 410
    assert truth['max_abs_goal_deg']['1'] == pytest.approx(LIMIT_DEG, abs=1e-3)
    status = probe.wait_status(': bus', lambda s: int(value(s, 'clamped_commands')) > 0)
    assert int(value(status, 'clamped_joints')) >= 2


def test_bad_commands_are_rejected_counted_and_not_sent(rig):
    probe, *_ = rig
    probe.commander.positions = [0.0] * 8
    wait_joint(probe, 2, 0.0)
    kinds = ('rejected_commands', 'rejected_nonfinite', 'rejected_names', 'rejected_lengths',
             'rejected_points')
    status = probe.status(': bus')
    before = {k: int(value(status, k)) for k in kinds}
    probe.commander.positions = None  # only the bad commands now
    time.sleep(0.1)
    marker = 0.4  # would be goal 512 + 78 = 590 on servo 3
    probe.commander.publish(NAMES, [marker] * 7 + [math.nan], [0.0] * 8)
    probe.commander.publish(list(NAMES[:7]) + ['joint9_h'], [marker] * 8, [0.0] * 8)
    probe.commander.publish(NAMES, [marker] * 7, [0.0] * 7)
    probe.commander.publish(NAMES, [marker] * 8, [math.inf] * 8)
    two_points = JointTrajectory(joint_names=list(NAMES), points=[
        JointTrajectoryPoint(positions=[marker] * 8), JointTrajectoryPoint(positions=[0.0] * 8)])
    probe.commander.pub.publish(two_points)
    status = probe.wait_status(': bus', lambda s: int(value(s, 'rejected_commands'))
                               >= before['rejected_commands'] + 5)
    assert {k: int(value(status, k)) - before[k] for k in kinds} == {
        'rejected_commands': 5, 'rejected_nonfinite': 2, 'rejected_names': 1,
        'rejected_lengths': 1, 'rejected_points': 1}
    time.sleep(0.3)
    truth = probe.ground_truth()
    assert truth['goal_max']['3'] < 590
    assert abs(probe.latest_joints().position[2]) < 0.01


def test_fault_absent_id(rig):
    probe, *_ = rig
    probe.commander.positions = [0.1] * 8
    probe.set_mock(absent_ids=[3])
    status = probe.wait_status('servo 3 ', lambda s: level(s) == ERROR)
    assert 'no reading' in status.message and int(value(status, 'no_reply')) > 0
    # the others keep working: fresh readings (a reply a loaded host made late is reported
    # as lost, a WARN, as it must be)
    other = probe.status('servo 4 ')
    assert level(other) != ERROR and 'no reading' not in other.message, other
    probe.set_mock(absent_ids=[])
    probe.wait_status('servo 3 ', lambda s: level(s) == OK)
    wait_joint(probe, 2, 0.1)


def test_fault_dropped_replies_and_corrupt_checksums(rig):
    probe, *_ = rig
    servos = [f'servo {i} ' for i in range(1, 9)]

    def total(key):
        return sum(int(value(probe.status(s), key)) for s in servos)
    drops, corrupt = total('no_reply'), total('corrupt')
    probe.set_mock(drop_reply_rate=0.2, corrupt_checksum_rate=0.2)
    probe.commander.positions = [-0.1] * 8
    assert wait_for(lambda: total('no_reply') > drops + 20 and total('corrupt') > corrupt + 20,
                    8.0)
    n = len(probe.joints.snapshot())
    assert wait_for(lambda: len(probe.joints.snapshot()) > n + 10, 5.0)   # they keep flowing
    assert level(probe.status(': bus')) == OK
    # the servos' readings stay fresh, yet the lost and corrupted replies show (the soak found
    # them invisible: every servo stayed OK)
    assert wait_for(lambda: any(level(probe.status(s)) == WARN and 'replies lost' in
                                probe.status(s).message for s in servos), 3.0)
    probe.set_mock(drop_reply_rate=0.0, corrupt_checksum_rate=0.0)
    for i in range(8):
        wait_joint(probe, i, -0.1)
    assert wait_for(lambda: all(level(probe.status(s)) == OK for s in servos), 5.0)


def test_fault_extra_latency(rig):
    probe, *_ = rig
    probe.set_mock(extra_latency_s=0.004)   # 8 reads x 4 ms: about 30 cycles/s
    probe.wait_status(': bus', lambda s: float(value(s, 'loop_rate_hz')) < 40)
    probe.commander.positions = [0.05] * 8
    wait_joint(probe, 0, 0.05)
    probe.set_mock(extra_latency_s=0.0)
    # well above the ~30 cycles/s the latency allowed (how fast a loaded host lets the loop
    # run otherwise is scripts/bench_driver.py's figure)
    probe.wait_status(': bus', lambda s: float(value(s, 'loop_rate_hz')) > 50)


def test_fault_stuck_servo(rig):
    probe, *_ = rig
    probe.set_mock(stuck_ids=[5])
    probe.commander.positions = [0.05, 0.05, 0.05, 0.05, 0.35, 0.05, 0.05, 0.05]
    status = probe.wait_status('servo 5 ', lambda s: level(s) == ERROR)
    assert 'not following' in status.message and 'goal travelled' in status.message
    assert float(value(status, 'jam_load_fraction')) >= 0.9
    assert 'servo 5 (joint3_h) jammed' in probe.status(': bus').message
    probe.set_mock(stuck_ids=[])
    probe.wait_status('servo 5 ', lambda s: level(s) == OK)
    wait_joint(probe, 4, 0.35)


def test_fault_port_disappears_and_returns(rig):
    probe, *_ = rig
    reconnects = int(value(probe.status(': bus'), 'reconnects'))
    probe.set_mock(port_present=False)
    status = probe.wait_status(': bus', lambda s: level(s) == ERROR)
    assert 'disconnected' in status.message
    time.sleep(1.0)
    probe.set_mock(port_present=True)
    status = probe.wait_status(': bus', lambda s: level(s) == OK, timeout_s=10)
    assert int(value(status, 'reconnects')) == reconnects + 1
    probe.commander.positions = [-0.05] * 8
    wait_joint(probe, 0, -0.05)


def test_fault_overload_alarm_and_recovery(rig):
    probe, *_ = rig
    probe.commander.positions = [0.0] * 8
    wait_joint(probe, 1, 0.0)
    probe.set_mock(overload_ids=[2])
    status = probe.wait_status('servo 2 ', lambda s: level(s) == ERROR)
    assert 'alarm' in status.message and 'OVERLOAD' in value(status, 'error_flags')
    probe.commander.positions = [0.1] * 8
    wait_joint(probe, 0, 0.1)                       # the others keep working
    probe.set_mock(overload_ids=[])
    status = probe.wait_status('servo 2 ', lambda s: level(s) == OK
                               and int(value(s, 'recoveries')) >= 1)
    wait_joint(probe, 1, 0.1)


def test_fault_supply_voltage(rig):
    probe, *_ = rig
    probe.set_mock(supply_voltage_v=20.0)        # above Max Voltage Limit 19.0 V
    status = probe.wait_status('servo 1 ', lambda s: 'INPUT_VOLTAGE' in value(s, 'error_flags'))
    assert level(status) == WARN
    probe.set_mock(supply_voltage_v=14.8)
    probe.wait_status('servo 1 ', lambda s: level(s) == OK)


def test_without_a_plant_the_load_is_gravity_and_nothing_of_the_stack_reaches_it(rig):
    """The standalone mock bus (no plant) loads a lifted vertical joint with half a link's
    weight at half its length (m g L/4 cos q); a predicted_effort published beside it is
    not an input of the mocks any more (the plant issue removed that path)."""
    probe, *_ = rig
    pub = probe.node.create_publisher(JointState, '/fumsnake/predicted_effort', 10)
    lifted = 0.3
    probe.commander.positions = [0.0, 0.0, 0.0, lifted, 0.0, 0.0, 0.0, 0.0]
    wait_joint(probe, 3, lifted)
    config = load_robot_config('fumsnake5.yaml')
    links = config.links
    expected = links.mass_kg * config.ground.gravity_m_s2 * links.length_m / 4 * math.cos(lifted)
    stall_nm = config.servo_model.available_stall_torque_nm
    tolerance = 2 * stall_nm / 1023 + expected * 0.02    # Present Load resolution, position
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        msg = JointState()
        msg.name = list(NAMES)
        msg.effort = [3.0] * len(NAMES)
        pub.publish(msg)
        time.sleep(0.05)
        joints = probe.latest_joints()
        assert abs(joints.effort[3] - expected) <= tolerance, joints.effort
        assert abs(joints.effort[2]) <= tolerance          # horizontal: no gravity work
    probe.node.destroy_publisher(pub)


def test_estop_and_torque_enable(rig):
    probe, *_ = rig
    response = probe.call(probe.estop, Trigger.Request())
    assert response.success, response.message
    assert wait_for(lambda: set(probe.ground_truth()['torque_enable'].values()) == {0}, 2.0)
    response = probe.call(probe.torque, SetBool.Request(data=True))
    assert response.success, response.message
    assert wait_for(lambda: set(probe.ground_truth()['torque_enable'].values()) == {1}, 2.0)


def test_ground_truth_never_outside_the_limit(rig):
    probe, _, _, tmp = rig
    truth = probe.ground_truth()
    assert truth['goal_writes'] > 1000
    assert truth['refused_goals'] == 0
    assert truth['max_abs_goal_deg_all'] <= 30.0
    lines = (tmp / 'goals.jsonl').read_text().split('\n')[:-1]  # the last may be partial
    values = [json.loads(line)['value'] for line in lines]
    assert values and all(410 <= v <= 614 for v in values)


def test_shutdown_torques_off_and_exits_zero(rig):
    probe, mock, driver, _ = rig
    assert 'Traceback' not in driver.output() and 'Traceback' not in mock.output()
    assert value(probe.status(': bus'), 'thread_errors') == '0'
    rc = driver.stop()
    assert rc == 0, driver.log_path.read_text()[-4000:]
    assert set(probe.ground_truth()['torque_enable'].values()) == {0}


def test_driver_alone_reports_error_and_keeps_running(colcon_install, tmp_path):
    """No bus: WARN "connecting" (with the port's error) until startup_timeout_s, servos STALE
    "connecting", then ERROR; the node keeps running."""
    driver = NodeProcess(colcon_install, 'fumsnake_driver', 'driver_node', log_dir=tmp_path,
                         params={'port': str(tmp_path / 'nothing_here'),
                                 'diagnostics_rate_hz': 5.0, 'startup_timeout_s': 8.0})
    try:
        with ros_context() as context:
            node = rclpy.create_node('driver_alone_probe', context=context)
            diag = Collector(node, DiagnosticArray, '/diagnostics')

            def bus_at(wanted):
                for array in diag.snapshot():
                    for s in array.status:
                        if s.name == 'driver_node: bus' and level(s) == wanted \
                                and 'nothing_here' in s.message:
                            return s
                return None

            def servo_connecting():
                return any(s.name.startswith('driver_node: servo') and level(s) == STALE
                           and 'connecting for' in s.message
                           for array in diag.snapshot() for s in array.status)
            with Spinner(context, node):
                assert wait_for(lambda: bus_at(WARN), 15.0), driver.output()
                assert bus_at(WARN).message.startswith('connecting to the servo bus on ')
                assert servo_connecting()
                assert wait_for(lambda: bus_at(ERROR), 20.0), driver.output()
                assert 'not connected after' in bus_at(ERROR).message
                time.sleep(1.0)
                assert driver.alive()
            node.destroy_node()
    finally:
        rc = driver.stop()
        assert rc == 0, driver.log_path.read_text()[-4000:]

"""The torque governor live: gait_node and dynamics_node in one process (dynamics_node's
EventsExecutor). A risky request is scaled down through the gait node's parameters, a user's
change while governing becomes the new request, disabling restores the request, and no command
ever exceeds the joint limit or the servos' speed."""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory

from fumsnake_dynamics.dynamics_node import COMMAND_TOPIC, DynamicsNode
from support.rclpy_helpers import Collector, Spinner, ros_context

DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
BUDGET_NM = 0.7     # the model's peaks on the paper's robot: 0.55 N m at 20 deg, 0.86 at 30 deg


def wait_for(predicate, timeout_s, what, link=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    state = '' if link is None else (
        f': scale {link.governor.scale}, reason {link.governor.reason!r}, searches '
        f'{link.searches}, sets {link.sets_sent}, failures {link.set_failures}, request '
        f'{link.request}, peaks {link.last_search.verdict.peak_nm if link.last_search else None}'
        f' budgets {link.last_search.verdict.budget_nm if link.last_search else None}')
    raise AssertionError(f'timed out waiting for {what}{state}')


def amplitudes(gait):
    return (gait.get_parameter('amplitude_h_deg').value,
            gait.get_parameter('amplitude_v_deg').value)


def governor_status(diagnostics):
    for array in reversed(diagnostics.snapshot()):
        for status in array.status:
            if status.name == 'dynamics_node: governor':
                return status, {kv.key: kv.value for kv in status.values}
    return None, {}


def driver_report(stuck: str) -> DiagnosticArray:
    """The driver's status of servo 4 as driver_node publishes it (docs/driver.md "Jams")."""
    return DiagnosticArray(status=[DiagnosticStatus(
        name='driver_node: servo 4 (joint2_v)', level=b'\x02' if stuck == 'True' else b'\x00',
        values=[KeyValue(key='stuck', value=stuck), KeyValue(key='jam_state', value='jammed')])])


def test_governor_scales_the_request_follows_the_user_and_restores_it(paper_config):
    from fumsnake_gait.gait_node import GaitNode
    available = paper_config.servo_model.available_stall_torque_nm
    with ros_context() as context:
        gait = GaitNode(context=context, parameter_overrides=[
            Parameter('robot_config', value='paper_sim.yaml'), Parameter('ramp_s', value=0.5),
            Parameter('amplitude_h_deg', value=20.0), Parameter('amplitude_v_deg', value=20.0)])
        node = DynamicsNode(context=context, parameter_overrides=[
            Parameter('robot_config', value='paper_sim.yaml'),
            Parameter('governor_torque_fraction', value=BUDGET_NM / available),
            Parameter('governor_period_s', value=0.5)])
        probe = Node('governor_probe', context=context)
        commands = Collector(probe, JointTrajectory, COMMAND_TOPIC, DEEP)
        diagnostics = Collector(probe, DiagnosticArray, '/diagnostics', DEEP)
        link = node.governing
        try:
            with Spinner(context, gait, node, probe, executor_class=EventsExecutor):
                wait_for(lambda: node.follower.count >= 1 and link.searches >= 1, 15.0,
                         'the first look-ahead and governor search')
                # the start fits the budget: nothing is touched
                assert link.governor.scale == 1.0 and amplitudes(gait) == (20.0, 20.0)
                # a risky request: 30 deg at 200 deg/s peaks above the budget
                assert gait.set_parameters_atomically([
                    Parameter('amplitude_h_deg', value=30.0),
                    Parameter('amplitude_v_deg', value=30.0),
                    Parameter('omega_h_deg_s', value=200.0),
                    Parameter('omega_v_deg_s', value=200.0)]).successful
                wait_for(lambda: amplitudes(gait)[0] < 30.0, 10.0, 'the governed amplitude', link)
                scale = link.governor.scale
                assert 0.3 < scale < 1.0
                assert amplitudes(gait) == (30.0 * scale, 30.0 * scale)
                assert link.request['amplitude_h_deg'] == 30.0
                assert link.request['omega_h_deg_s'] == 200.0
                assert link.last_search.verdict.fits
                assert np.max(link.last_search.verdict.peak_nm) <= BUDGET_NM
                # a status once the blend to it is over and the gait is the mirrored wave again
                # (while the gait node blends, the governor holds: 'holding 0.70: the gait is
                # not the mirrored wave'; on a loaded host that once outlasted a fixed 1.5 s)
                wait_for(lambda: governor_status(diagnostics)[0] is not None
                         and governor_status(diagnostics)[0].message.startswith('governing at'),
                         10.0, 'a governing status', link)
                status, values = governor_status(diagnostics)
                assert status.level == b'\x01' and status.message.startswith('governing at')
                assert values['requested'].startswith('amplitude_h_deg=30,')
                assert values['running'].startswith(f'amplitude_h_deg={30.0 * scale:.4g},')
                assert abs(float(values['scale']) - scale) < 1e-5
                assert 'peak' in values['reason'] and 'budget 0.7' in values['reason']
                # while governing the user asks for less frequency: the new request, judged
                user_changes = link.user_changes
                assert gait.set_parameters_atomically([
                    Parameter('omega_h_deg_s', value=120.0),
                    Parameter('omega_v_deg_s', value=120.0)]).successful
                wait_for(lambda: link.user_changes > user_changes
                         and not link._searching and link.request['omega_h_deg_s'] == 120.0,
                         10.0, 'the new request judged', link)
                assert link.request['amplitude_h_deg'] == 30.0     # the request is kept
                wait_for(lambda: amplitudes(gait)[0] != 30.0 * scale, 10.0,
                         'the new request governed', link)
                assert gait.get_parameter('omega_h_deg_s').value == 120.0   # never fought
                new_scale = link.governor.scale
                assert 0.3 < new_scale < 1.0
                assert amplitudes(gait) == (30.0 * new_scale, 30.0 * new_scale)
                # the driver reports a jammed servo (it holds every servo): the governor
                # holds its scale and does not learn from the measured efforts; it judges
                # again once the jam is cleared
                jam_pub = probe.create_publisher(DiagnosticArray, '/diagnostics', 10)
                held_scale, measured_t = link.governor.scale, link.measured.thermal.copy()
                for stuck in ('True', 'True', 'False'):
                    jam_pub.publish(driver_report(stuck))
                    if stuck == 'True':
                        wait_for(lambda: 'jammed' in link.holding, 5.0, 'the hold', link)
                        assert 'servo 4 (joint2_v) jammed' in link.governor.reason
                        link.measured_effort(0.0, np.ones(len(node.joint_names)) * 3.0,
                                             np.zeros(len(node.joint_names)))
                        assert np.array_equal(link.measured.thermal, measured_t)
                        assert link.governor.scale == held_scale
                wait_for(lambda: 'jammed' not in link.governor.reason and not link._searching,
                         5.0, 'judging again after the jam', link)
                # switched off: the request runs again, through the gait node's blend
                node.set_parameters([Parameter('governor_enabled', value=False)])
                wait_for(lambda: amplitudes(gait) == (30.0, 30.0), 5.0, 'the request restored',
                         link)
                wait_for(lambda: governor_status(diagnostics)[1].get('enabled') == 'False',
                         10.0, 'a status of the governor switched off', link)
                status, values = governor_status(diagnostics)
                assert status.level == b'\x00' and values['enabled'] == 'False'
        finally:
            probe.destroy_node()
            node.destroy_node()
            gait.destroy_node()
    # no command beyond the joint limit or the servos' speed, and no step between commands
    limit = paper_config.joint_limit_rad
    speed = paper_config.servo_model.no_load_speed_rad_s
    msgs = commands.snapshot()
    assert len(msgs) > 100     # the whole run: 3-4 s of commands at 50 Hz, through each change
    q = np.array([m.points[0].positions for m in msgs])
    qd = np.array([m.points[0].velocities for m in msgs])
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs])
    assert np.max(np.abs(q)) <= limit + 1e-12
    assert np.max(np.abs(qd)) <= speed + 1e-9
    steps = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    assert np.max(steps) <= speed * 1.05

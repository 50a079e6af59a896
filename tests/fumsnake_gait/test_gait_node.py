"""gait_node in-process: rate, message contents, services, parameter validation."""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from fumsnake_description.robot_config import load_robot_config
from fumsnake_gait.gait import GaitState, eq20, preset
from fumsnake_gait.gait_node import COMMAND_TOPIC, GaitNode
from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import wait_for

LIMIT = math.radians(30.0)


@pytest.fixture
def gait(request):
    """A running gait_node plus a probe node subscribed to its commands."""
    overrides = getattr(request, 'param', {})
    with ros_context() as context:
        node = GaitNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        probe = node.__class__.__mro__[1]('gait_probe', context=context)
        commands = Collector(probe, JointTrajectory, COMMAND_TOPIC)
        diagnostics = Collector(probe, DiagnosticArray, '/diagnostics')
        with Spinner(context, node, probe):
            yield node, probe, commands, diagnostics
        probe.destroy_node()
        node.destroy_node()


def stamp_s(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def stamp_period_s(commands, count: int) -> float:
    """The median time between the stamps of the next ``count`` commands (the node's timer:
    how often a loaded host lets it fire is scripts/bench_gait.py's figure)."""
    first = len(commands.snapshot())
    assert wait_for(lambda: len(commands.snapshot()) >= first + count, 30.0)
    return float(np.median(np.diff([stamp_s(m) for m in commands.snapshot()[first:]])))


def test_publishes_at_the_configured_rate_with_stamped_commands(gait):
    node, _, commands, _ = gait
    assert stamp_period_s(commands, 150) == pytest.approx(0.01, abs=0.001)
    msgs = commands.snapshot()
    msg = msgs[-1]
    robot = load_robot_config('fumsnake5.yaml')
    assert list(msg.joint_names) == list(robot.joint_names)
    assert len(msg.points) == 1
    point = msg.points[0]
    assert len(point.positions) == len(point.velocities) == len(point.accelerations) == 8
    assert max(abs(p) for p in point.positions) <= LIMIT


def test_commands_follow_eq20_once_walking(gait):
    node, _, commands, _ = gait
    node.generator.with_settings(ramp_s=0.2)  # applies to the next transition
    node.generator.stop(node._now_s())
    time.sleep(0.3)
    start = node._now_s()
    node.generator.start(start)
    time.sleep(0.8)
    msg = commands.snapshot()[-1]
    t = (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec - node._epoch_ns) * 1e-9
    assert t > start + 0.2
    expected = eq20(preset('sidewinding'), 4, t - start)
    np.testing.assert_allclose(msg.points[0].positions, expected.q, atol=1e-9)
    np.testing.assert_allclose(msg.points[0].velocities, expected.qd, atol=1e-9)


@pytest.mark.parametrize('gait', [{'autostart': False, 'ramp_s': 0.3}], indirect=True)
def test_start_and_stop_services(gait):
    node, probe, commands, _ = gait
    time.sleep(0.4)
    assert np.allclose(commands.snapshot()[-1].points[0].positions, 0.0)
    start = probe.create_client(Trigger, '/gait_node/start')
    stop = probe.create_client(Trigger, '/gait_node/stop')
    assert start.wait_for_service(timeout_sec=5.0)
    assert _call(start).success
    assert not _call(start).success  # already walking
    time.sleep(0.8)
    assert np.max(np.abs(commands.snapshot()[-1].points[0].positions)) > 0.05
    reply = _call(stop)
    assert reply.success and 'straight' in reply.message
    time.sleep(0.6)
    assert node.generator.state(node._now_s()) is GaitState.IDLE
    np.testing.assert_allclose(commands.snapshot()[-1].points[0].positions, 0.0, atol=1e-12)


def _call(client):
    future = client.call_async(Trigger.Request())
    deadline = time.monotonic() + 5.0
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    return future.result()


@pytest.mark.parametrize('changes, reason', [
    ({'amplitude_h_deg': 40.0}, 'exceeds the joint limit'),
    ({'amplitude_v_deg': 20.0, 'offset_v_deg': 15.0}, 'exceeds the joint limit'),
    ({'omega_h_deg_s': float('nan')}, 'must be finite'),
    ({'gait': 'slither'}, 'gait must be one of'),
    ({'rate_hz': 0.0}, 'rate_hz must be a finite number > 0'),
    ({'rate_hz': -5.0}, 'rate_hz must be a finite number > 0'),
    ({'ramp_s': float('nan')}, 'ramp_s'),
])
def test_rejected_parameter_set_leaves_the_running_gait_untouched(gait, changes, reason):
    node, _, commands, diagnostics = gait
    params_before = node.generator.params
    values_before = {name: node.get_parameter(name).value for name in changes}
    results = node.set_parameters_atomically([Parameter(k, value=v) for k, v in changes.items()])
    assert not results.successful
    assert reason in results.reason
    assert node.generator.params == params_before
    assert {name: node.get_parameter(name).value for name in changes} == values_before
    assert node.rejected_count == 1
    count = len(commands.snapshot())
    assert wait_for(lambda: len(commands.snapshot()) > count + 50, 30.0)  # still publishing
    reports = len(diagnostics.snapshot())
    assert wait_for(lambda: len(diagnostics.snapshot()) > reports, 10.0)  # a report since
    status = diagnostics.snapshot()[-1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert values['rejected_parameter_sets'] == '1'
    assert reason in values['last_rejection']


def test_valid_change_applies_and_a_preset_fills_the_other_parameters(gait):
    node, _, commands, _ = gait
    result = node.set_parameters([Parameter('gait', value='lateral_undulation')])[0]
    assert result.successful
    assert node.generator.params == preset('lateral_undulation')
    time.sleep(0.3)
    assert node.get_parameter('amplitude_v_deg').value == 0.0  # synced from the preset
    result = node.set_parameters([Parameter('offset_h_deg', value=5.0)])[0]
    assert result.successful
    assert node.generator.params.offset_h_rad == pytest.approx(math.radians(5.0))
    assert node.get_parameter('gait').value == 'lateral_undulation'


def test_rate_change_takes_effect(gait):
    node, _, commands, _ = gait
    assert node.set_parameters([Parameter('rate_hz', value=50.0)])[0].successful
    stamp_period_s(commands, 5)    # the timer made anew
    assert stamp_period_s(commands, 60) == pytest.approx(0.02, abs=0.002)


def test_invalid_overrides_at_start_are_one_clear_error():
    with ros_context() as context:
        with pytest.raises(ValueError, match='rate_hz must be a finite number > 0'):
            GaitNode(context=context, parameter_overrides=[Parameter('rate_hz', value=-1.0)])
        with pytest.raises(ValueError, match='exceeds the joint limit'):
            GaitNode(context=context, parameter_overrides=[
                Parameter('amplitude_h_deg', value=29.0), Parameter('offset_h_deg', value=3.0)])


def test_integer_and_string_values():
    with ros_context() as context:
        node = GaitNode(context=context, parameter_overrides=[
            Parameter('rate_hz', value=50), Parameter('amplitude_h_deg', value=20)])
        assert node.settings.rate_hz == 50.0
        assert node.generator.params.amplitude_h_rad == pytest.approx(math.radians(20))
        result = node.set_parameters([Parameter('omega_v_deg_s', value='fast')])[0]
        assert not result.successful and 'omega_v_deg_s must be a number' in result.reason
        node.destroy_node()

"""gait_node, mock_bus, driver_node and dynamics_node as installed processes: the measured
effort follows the prediction, and a load the model does not know on one servo (an external
overload, or a stuck servo driving into its jam) is flagged as unexpected load on that joint and
nowhere else."""

import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from fumsnake_description.robot_config import load_robot_config
from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import NodeProcess, wait_for

pytestmark = pytest.mark.integration

ROBOT = load_robot_config('fumsnake5.yaml')


def joint_statuses(array):
    out = {}
    for status in array.status:
        if status.name.startswith('dynamics_node: '):
            name = status.name.removeprefix('dynamics_node: ')
            if name in ROBOT.joint_names:
                out[name] = status
    return out


@pytest.fixture
def robot(colcon_install, tmp_path):
    port = str(tmp_path / 'servo_bus')
    procs = [
        # a long overload trip, so the servo keeps carrying the injected load during the test
        NodeProcess(colcon_install, 'fumsnake_driver', 'mock_bus', log_dir=tmp_path,
                    params={'port': port, 'overload_trip_s': 60.0}),
        NodeProcess(colcon_install, 'fumsnake_driver', 'driver_node', log_dir=tmp_path,
                    params={'port': port}),
        NodeProcess(colcon_install, 'fumsnake_gait', 'gait_node', log_dir=tmp_path,
                    params={'ramp_s': 0.5}),
        NodeProcess(colcon_install, 'fumsnake_dynamics', 'dynamics_node', log_dir=tmp_path,
                    params={'residual_hold_s': 0.3}),
    ]
    try:
        with ros_context() as context:
            node = rclpy.create_node('dynamics_integration_probe', context=context)
            residuals = Collector(node, JointState, '/fumsnake/effort_residual')
            diagnostics = Collector(node, DiagnosticArray, '/diagnostics')
            mock_params = node.create_client(SetParameters, '/mock_bus/set_parameters')
            with Spinner(context, node):
                yield residuals, diagnostics, mock_params, procs
            node.destroy_node()
    finally:
        codes = [p.stop() for p in procs]
    assert codes == [0, 0, 0, 0], '\n'.join(p.output()[-2000:] for p in procs)


@pytest.mark.parametrize('fault', [
    'overload_ids',  # 1.5 x stall torque hung on the servo
    'stuck_ids',     # the output shaft jammed: the servo drives into the jam
])
def test_an_unknown_load_on_one_servo_is_flagged_on_its_joint_only(robot, fault):
    residuals, diagnostics, mock_params, procs = robot
    assert wait_for(lambda: len(residuals.snapshot()) > 100, 30.0), \
        '\n'.join(p.output()[-1500:] for p in procs)
    time.sleep(2.0)   # walking, the mock feeling the predicted torques
    healthy_from = len(diagnostics.snapshot())
    time.sleep(2.0)
    for array in diagnostics.snapshot()[healthy_from:]:
        for joint, status in joint_statuses(array).items():
            assert 'unexpected load' not in status.message, (joint, status.message)
    # the measured effort follows the prediction: small residuals everywhere
    recent = residuals.snapshot()[-50:]
    assert max(abs(e) for m in recent for e in m.effort) < 0.3

    servo = next(s for s in ROBOT.servos if s.joint == 'joint3_v')
    request = SetParameters.Request(parameters=[
        Parameter(fault, Parameter.Type.INTEGER_ARRAY, [servo.id]).to_parameter_msg()])
    assert mock_params.wait_for_service(timeout_sec=5.0)
    future = mock_params.call_async(request)
    assert wait_for(future.done, 5.0) and future.result().results[0].successful
    injected_from = len(diagnostics.snapshot())

    def flagged():
        for array in diagnostics.snapshot()[injected_from:]:
            status = joint_statuses(array).get('joint3_v')
            if status is not None and 'unexpected load' in status.message:
                return True
        return False

    assert wait_for(flagged, 5.0), [joint_statuses(a)['joint3_v'].message
                                    for a in diagnostics.snapshot()[injected_from:]
                                    if 'joint3_v' in joint_statuses(a)]
    time.sleep(1.5)
    for array in diagnostics.snapshot()[injected_from:]:
        for joint, status in joint_statuses(array).items():
            if joint != 'joint3_v':
                assert 'unexpected load' not in status.message, (joint, status.message)

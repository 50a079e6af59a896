"""The simulated robot's plant, mock_bus, driver_node, gait_node and dynamics_node as installed
processes (one stack for the module): a load the model does not know on one servo (an external
overload, or a stuck servo driving into its jam) is flagged as unexpected load on that joint,
from the plant's physics; each fault is cleared after its test and the flags with it.

The residual of free walking is what the model and the plant disagree by (docs/dynamics.md,
"The model against the plant": up to ~1.6 N m on fumsnake5 with Eq. 21 offline, ~2.5 N m with
the stream's timing on a busy machine), so the dynamics node runs with an unexpected-load
threshold above it (``RESIDUAL_THRESHOLD_NM``); the faults hold the servo at its torque limit
(4.24 N m) against the prediction."""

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

pytestmark = [pytest.mark.integration, pytest.mark.stack]

ROBOT = load_robot_config('fumsnake5.yaml')
RESIDUAL_THRESHOLD_NM = 3.0
#: The driver's jam hold in this rig: longer than any test here (no jam verdict).
JAM_DETECTION_OFF_S = 3600.0
RESIDUAL_HOLD_S = 0.3


def joint_statuses(array):
    out = {}
    for status in array.status:
        if status.name.startswith('dynamics_node: '):
            name = status.name.removeprefix('dynamics_node: ')
            if name in ROBOT.joint_names:
                out[name] = status
    return out


#: Free walking before a fault: this long without an unexpected-load flag on any joint (s).
HEALTHY_S = 2.0


@pytest.fixture(scope='module')
def robot(colcon_install, tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp('five_nodes')
    port = str(tmp_path / 'servo_bus')
    plant_port = str(tmp_path / 'plant')
    procs = [
        NodeProcess(colcon_install, 'fumsnake_sim', 'plant', log_dir=tmp_path,
                    params={'port': plant_port}),
        # a long overload trip, so the servo keeps carrying the injected load during the test
        NodeProcess(colcon_install, 'fumsnake_driver', 'mock_bus', log_dir=tmp_path,
                    params={'port': port, 'overload_trip_s': 60.0, 'plant_port': plant_port}),
        # the dynamics node's detection alone: the driver's jam detector would relax the
        # faulted servo and hold every other one within a fraction of a second (the residuals
        # of a held robot are not the walking one's); the jam detector is
        # tests/fumsnake_driver/test_jam.py's, both together the soak's
        NodeProcess(colcon_install, 'fumsnake_driver', 'driver_node', log_dir=tmp_path,
                    params={'port': port, 'stuck_timeout_s': JAM_DETECTION_OFF_S}),
        NodeProcess(colcon_install, 'fumsnake_gait', 'gait_node', log_dir=tmp_path,
                    params={'ramp_s': 0.5}),
        NodeProcess(colcon_install, 'fumsnake_dynamics', 'dynamics_node', log_dir=tmp_path,
                    params={'residual_hold_s': RESIDUAL_HOLD_S,
                            'residual_threshold_nm': RESIDUAL_THRESHOLD_NM,
                            # the detection alone: the governor would lower the gait as the
                            # load rises (tests/fumsnake_dynamics/test_governor*.py)
                            'governor_enabled': False}),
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
    assert codes == [0] * len(procs), '\n'.join(p.output()[-2000:] for p in procs)


@pytest.mark.parametrize('fault, alone', [
    # 1.5 x stall torque forced on the joint: it twists the body, which its neighbours feel
    # too (the body is one mechanism): the faulted joint is flagged and carries by far the
    # largest residual
    ('overload_ids', False),
    # the output shaft jammed: the servo drives into the jam, the others walk on
    ('stuck_ids', True),
])
def test_an_unknown_load_on_one_servo_is_flagged_on_its_joint(robot, fault, alone):
    residuals, diagnostics, mock_params, procs = robot
    assert wait_for(lambda: len(residuals.snapshot()) > 100, 30.0), \
        '\n'.join(p.output()[-1500:] for p in procs)
    # walking on the plant's floor (after the previous test's fault: it was cleared), no joint
    # flagged for HEALTHY_S
    assert wait_for(lambda: flagged_for(diagnostics, HEALTHY_S) == set(), 30.0), \
        flagged_for(diagnostics, HEALTHY_S)
    # what the model and the plant disagree by in free walking: not zero, and above the
    # threshold for less than the hold on every joint (a touch-down peak on a busy host can
    # pass 3 N m for a sample or two: 3.4 N m was seen; that is what the hold is for)
    recent = residuals.snapshot()[-100:]
    worst = max(abs(e) for m in recent for e in m.effort)
    assert worst > 0.05, worst
    longest_s, joint = longest_above(recent, RESIDUAL_THRESHOLD_NM)
    assert longest_s < RESIDUAL_HOLD_S, (f'{joint} above {RESIDUAL_THRESHOLD_NM} N m for '
                                         f'{longest_s:.2f} s in free walking (worst {worst:.2f})')

    servo = next(s for s in ROBOT.servos if s.joint == 'joint3_v')
    set_fault(mock_params, fault, [servo.id])
    try:
        check_flagged(residuals, diagnostics, alone)
    finally:
        set_fault(mock_params, fault, [])


def longest_above(messages, threshold_nm: float) -> tuple[float, str | None]:
    """The longest time (by the header stamps) any joint's residual stayed above
    ``threshold_nm`` in ``messages``, and that joint: from the first sample above to the last
    one before it fell back (a lower bound of the monitor's persistence)."""
    longest, joint = 0.0, None
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in messages]
    for j, name in enumerate(messages[0].name):
        since = None
        for t, m in zip(stamps, messages, strict=True):
            if abs(m.effort[j]) > threshold_nm:
                since = t if since is None else since
                if t - since > longest:
                    longest, joint = t - since, name
            else:
                since = None
    return longest, joint


def set_fault(mock_params, fault: str, servo_ids: list[int]) -> None:
    request = SetParameters.Request(parameters=[
        Parameter(fault, Parameter.Type.INTEGER_ARRAY, servo_ids).to_parameter_msg()])
    assert mock_params.wait_for_service(timeout_sec=5.0)
    future = mock_params.call_async(request)
    assert wait_for(future.done, 5.0) and future.result().results[0].successful


def flagged_for(diagnostics, seconds: float) -> set[str] | None:
    """The joints flagged with unexpected load in the reports of the last ``seconds`` (by the
    probe's clock); None while the reports cover less than that."""
    arrays = diagnostics.snapshot()
    times = diagnostics.receive_times[:len(arrays)]
    if not times or times[-1] - times[0] < seconds:
        return None
    recent = [a for a, t in zip(arrays, times, strict=True) if t >= times[-1] - seconds]
    return {joint for array in recent for joint, status in joint_statuses(array).items()
            if 'unexpected load' in status.message}


def check_flagged(residuals, diagnostics, alone: bool) -> None:
    """The injected load on joint3_v is flagged there, with the largest residual (and, when
    ``alone``, nowhere else)."""
    injected_from = len(diagnostics.snapshot())
    residuals_from = len(residuals.snapshot())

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
    names = list(residuals.snapshot()[-1].name)
    after = residuals.snapshot()[residuals_from:]
    mean_abs = {name: sum(abs(m.effort[j]) for m in after) / len(after)
                for j, name in enumerate(names)}
    others = max(v for name, v in mean_abs.items() if name != 'joint3_v')
    assert mean_abs['joint3_v'] > 1.5 * others, mean_abs
    if alone:
        for array in diagnostics.snapshot()[injected_from:]:
            for joint, status in joint_statuses(array).items():
                if joint != 'joint3_v':
                    assert 'unexpected load' not in status.message, (joint, status.message)

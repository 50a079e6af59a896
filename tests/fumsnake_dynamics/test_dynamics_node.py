"""dynamics_node in-process: predictions equal the offline library's, WARN for exactly the joints
over the threshold, the look-ahead warning precedes the torque, bad commands and gaps."""

import math
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import MarkerArray

from fumsnake_dynamics.dynamics_node import (
    COMMAND_TOPIC,
    MARKERS_TOPIC,
    ODOMETRY_TOPIC,
    PREDICTED_EFFORT_TOPIC,
    DynamicsNode,
)
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_gait.gait import preset
from fumsnake_nodekit.ros_node import STREAM_QOS
from support.rclpy_helpers import Collector, Spinner, ros_context
from support.workspace import wait_for

RATE_HZ = 100.0
DEEP = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
EPOCH_NS = 1_700_000_000 * 10**9


def _matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def stamp_at(t_s: float) -> Time:
    ns = EPOCH_NS + round(t_s * 1e9)
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def command_msg(names, t_s, q, qd, qdd) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = stamp_at(t_s)
    msg.joint_names = list(names)
    msg.points = [JointTrajectoryPoint(positions=list(map(float, q)),
                                       velocities=list(map(float, qd)),
                                       accelerations=list(map(float, qdd)))]
    return msg


@pytest.fixture
def node_factory():
    """``make(**overrides) -> (node, probe)``: a dynamics_node and a probe, spinning."""
    made = []
    with ros_context() as context:
        def make(**overrides):
            overrides.setdefault('allowed_command_sources', ['dynamics_probe'])
            node = DynamicsNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in overrides.items()])
            probe = Node('dynamics_probe', context=context)
            # the executor dynamics_node's main() spins in
            spinner = Spinner(context, node, probe, executor_class=EventsExecutor)
            spinner.__enter__()
            made.append((node, probe, spinner))
            return node, probe
        yield make
        for node, probe, spinner in made:
            spinner.__exit__(None, None, None)
            probe.destroy_node()
            node.destroy_node()


def publish_paced(node, publisher, msgs, *, lag=5, timeout_s=60.0):
    """Publish commands, never more than ``lag`` ahead of what the node has processed."""
    deadline = time.monotonic() + timeout_s
    for k, msg in enumerate(msgs):
        while node.stepped < k - lag and time.monotonic() < deadline:
            time.sleep(0.0005)
        publisher.publish(msg)
    while node.stepped < len(msgs) and time.monotonic() < deadline:
        time.sleep(0.01)


def wait_for_subscriber(publisher, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)


def level_of(status) -> int:
    level = status.level
    return level[0] if isinstance(level, bytes) else int(level)


def eq21_commands(names, n_commands):
    source = Eq20Trajectory(preset('sidewinding'), len(names) // 2)
    times = np.arange(n_commands) / RATE_HZ
    q, qd, qdd = source.sample(times)
    return times, q, qd, qdd


def offline_step_chain(dyn, times, q, qd, qdd):
    """The model library driven the way the node is meant to: settle, then step()."""
    settled = sim.settle(dyn, q[0], t_end_s=times[0]).state
    state = sim.impulsive_joint_velocity(dyn, settled, qd[0])
    state = sim.ModelState(state.t_s, state.q, state.qd, qdd[0].copy(), state.base)
    taus = [dyn.mixed(state.q, state.qd, qdd[0], state.base).tau]
    peaks = [np.abs(taus[0])]
    for k in range(1, len(times)):
        step = sim.step(dyn, state, q[k], qd[k], qdd[k], times[k] - times[k - 1])
        state = step.state
        taus.append(step.tau)
        peaks.append(step.peak_abs_nm)
    return np.array(taus), np.array(peaks)


N_COMMANDS = 400  # 4 s: more than one gait period (3.27 s)


@pytest.fixture(scope='module')
def offline(paper_dyn):
    names = paper_dyn.model.joint_names
    times, q, qd, qdd = eq21_commands(names, N_COMMANDS)
    taus, peaks = offline_step_chain(paper_dyn, times, q, qd, qdd)
    return times, q, qd, qdd, taus, peaks


def test_predictions_equal_the_offline_library(node_factory, offline, paper_dyn):
    times, q, qd, qdd, taus, _ = offline
    node, probe = node_factory(robot_config='paper_sim.yaml')
    efforts = Collector(probe, JointState, PREDICTED_EFFORT_TOPIC, DEEP)
    odometry = Collector(probe, Odometry, ODOMETRY_TOPIC, DEEP)
    markers = Collector(probe, MarkerArray, MARKERS_TOPIC, DEEP)
    tf = Collector(probe, TFMessage, '/tf', DEEP)
    pub = probe.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
    wait_for_subscriber(pub)
    names = node.joint_names
    publish_paced(node, pub, [command_msg(names, t, *x)
                              for t, *x in zip(times, q, qd, qdd, strict=True)])
    msgs = efforts.wait_for(N_COMMANDS, timeout_s=10.0)
    assert len(msgs) == N_COMMANDS
    assert [m.header.stamp for m in msgs] == [stamp_at(t) for t in times]
    assert list(msgs[0].name) == list(names)
    published = np.array([m.effort for m in msgs])
    np.testing.assert_allclose(published, taus, rtol=0, atol=1e-9)

    # independently: the library's run() on the exact Eq. 21 trajectory (1 ms RK4 grid); the
    # node's quintic between 10 ms samples is within 1e-4 N m of it
    source = Eq20Trajectory(preset('sidewinding'), len(names) // 2)
    start = sim.settle(paper_dyn, q[0]).state
    run = sim.run(paper_dyn, start, source, duration_s=times[-1])
    np.testing.assert_allclose(published, run.tau[::10], rtol=0, atol=2e-4)

    # odometry: link1's pose from the model, REP-103 frames
    odos = odometry.wait_for(N_COMMANDS // 2, timeout_s=5.0)
    assert len(odos) == N_COMMANDS // 2   # 50 Hz of command time
    odo = odos[-1]
    assert (odo.header.frame_id, odo.child_frame_id) == ('odom', 'link1_dh')
    k = round((odo.header.stamp.sec * 10**9 + odo.header.stamp.nanosec - EPOCH_NS) * 1e-6)
    assert odo.pose.pose.position.x == pytest.approx(run.vsop[k, 2], abs=1e-5)
    assert odo.pose.pose.position.y == pytest.approx(run.vsop[k, 1], abs=1e-5)
    assert odo.pose.pose.position.z == pytest.approx(run.vsop[k, 0], abs=1e-5)
    # odom -> link1 on /tf with every odometry: the URDF's link1, at the tail link's centre
    # (half a link along its x axis from the odometry's tail-end joint), z = -y of the DH frame
    tfs = tf.wait_for(len(odos), timeout_s=5.0)
    assert len(tfs) == len(odos)
    by_stamp = {(m.transforms[0].header.stamp.sec, m.transforms[0].header.stamp.nanosec):
                m.transforms[0] for m in tfs}
    for o in odos[::10]:
        t_ = by_stamp[(o.header.stamp.sec, o.header.stamp.nanosec)]
        assert (t_.header.frame_id, t_.child_frame_id) == ('odom', 'link1')
        rot = _matrix(o.pose.pose.orientation)
        p = o.pose.pose.position
        expected = np.array([p.x, p.y, p.z]) + 0.1 * rot[:, 0]   # paper_sim: L = 0.2 m
        v = t_.transform.translation
        np.testing.assert_allclose([v.x, v.y, v.z], expected, atol=1e-12)
        np.testing.assert_allclose(_matrix(t_.transform.rotation),
                                   np.column_stack([rot[:, 0], rot[:, 2], -rot[:, 1]]),
                                   atol=1e-12)
    marker_msgs = markers.snapshot()
    assert 35 <= len(marker_msgs) <= 45  # 10 Hz of model time over 4 s
    assert len(marker_msgs[-1].markers) == 6
    assert {m.header.frame_id for m in marker_msgs[-1].markers} == {'odom'}


def test_warn_for_exactly_the_joints_over_the_threshold(node_factory, offline, paper_config):
    times, q, qd, qdd, _, peaks = offline
    peak = peaks.max(axis=0)
    # a threshold between the joints' peaks, well away from each of them
    threshold = 0.6
    assert np.min(np.abs(peak - threshold)) > 0.03
    fraction = threshold / paper_config.servo_model.available_stall_torque_nm
    node, probe = node_factory(robot_config='paper_sim.yaml', continuous_torque_fraction=fraction)
    diagnostics = Collector(probe, DiagnosticArray, '/diagnostics', DEEP)
    pub = probe.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
    wait_for_subscriber(pub)
    names = node.joint_names
    publish_paced(node, pub, [command_msg(names, t, *x)
                              for t, *x in zip(times, q, qd, qdd, strict=True)])
    time.sleep(1.3)  # one more diagnostics period
    warned, reported_peak = set(), {}
    for array in diagnostics.snapshot():
        for status in array.status:
            joint = status.name.removeprefix('dynamics_node: ')
            if joint not in names:
                continue
            values = {kv.key: kv.value for kv in status.values}
            reported_peak[joint] = max(reported_peak.get(joint, 0.0),
                                       float(values['peak_torque_nm']))
            if level_of(status) == 1:
                warned.add(joint)
    expected = {n for n, p in zip(names, peak, strict=True) if p > threshold}
    assert expected and expected != set(names)
    assert warned == expected
    for joint, value in reported_peak.items():
        assert value == pytest.approx(peak[names.index(joint)], rel=1e-5)


def test_bad_commands_and_gaps_are_counted_and_do_not_corrupt_the_state(node_factory, offline):
    times, q, qd, qdd, taus, _ = offline
    node, probe = node_factory(robot_config='paper_sim.yaml')
    efforts = Collector(probe, JointState, PREDICTED_EFFORT_TOPIC, DEEP)
    pub = probe.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
    wait_for_subscriber(pub)
    names = node.joint_names
    good = [command_msg(names, t, *x)
            for t, *x in zip(times[:60], q[:60], qd[:60], qdd[:60], strict=True)]
    nan = command_msg(names, times[30] + 0.005, q[30], qd[30], qdd[30])
    nan.points[0].positions[3] = math.nan
    short = command_msg(names[:-1], times[30] + 0.005, q[30][:-1], qd[30][:-1], qdd[30][:-1])
    stale = command_msg(names, times[10], q[10], qd[10], qdd[10])  # goes back in time
    msgs = good[:31] + [nan, short, stale] + good[31:]
    deadline = time.monotonic() + 30
    for k, msg in enumerate(msgs):
        while node.stepped + node.tracker.rejected < k - 5 and time.monotonic() < deadline:
            time.sleep(0.0005)
        pub.publish(msg)
    assert efforts.wait_for(60, timeout_s=10.0)
    assert node.tracker.rejected == 3
    published = np.array([m.effort for m in efforts.snapshot()])
    np.testing.assert_allclose(published, taus[:60], rtol=0, atol=1e-9)  # as if never sent
    # a gap: 0.5 s without commands -> counted, the model re-settles at the new pose
    later = [command_msg(names, t + 0.5, *x)
             for t, *x in zip(times[60:70], q[60:70], qd[60:70], qdd[60:70],
                                 strict=True)]
    for msg in later:
        pub.publish(msg)
        time.sleep(0.005)
    assert efforts.wait_for(70, timeout_s=10.0)
    assert node.tracker.gaps == 1
    assert node.tracker.state is not None
    status = node._model_status()
    values = {kv.key: kv.value for kv in status.values}
    assert values['gaps'] == '1' and values['rejected_commands'] == '3'
    assert 'gap of 0.510 s' in values['last_problem']


def test_bad_config_is_one_clear_error(node_factory):
    from fumsnake_description.errors import ConfigError
    with pytest.raises(ConfigError, match='no_such_robot'):
        node_factory(robot_config='no_such_robot.yaml')
    with pytest.raises(ValueError, match='max_command_gap_s'):
        node_factory(max_command_gap_s=-1.0)


@pytest.mark.parametrize('executor_class', [EventsExecutor, SingleThreadedExecutor])
def test_lookahead_warns_before_the_torque_arrives(paper_config, executor_class):
    """gait_node and dynamics_node in one process: a risky parameter change is warned about
    (look-ahead) before the predicted torque crosses the threshold. In the EventsExecutor
    (dynamics_node's main) and rclpy's default executor: the parameter client, the parameter
    events and the worker's results handed back as executor tasks work in both."""
    from fumsnake_gait.gait_node import GaitNode
    threshold = 1.0  # N m: Eq. 21 peaks at 0.81 on this robot
    fraction = threshold / paper_config.servo_model.available_stall_torque_nm
    with ros_context() as context:
        gait = GaitNode(context=context, parameter_overrides=[
            Parameter('robot_config', value='paper_sim.yaml'), Parameter('ramp_s', value=0.5)])
        node = DynamicsNode(context=context, parameter_overrides=[
            Parameter('robot_config', value='paper_sim.yaml'),
            Parameter('continuous_torque_fraction', value=fraction),
            # the warning, not the governor; and not a gap of the stream: both nodes share
            # this process's GIL, which a loaded host once held from them for 0.254 s
            Parameter('max_command_gap_s', value=2.0),
            Parameter('governor_enabled', value=False)])
        probe = Node('dynamics_probe', context=context)
        efforts = Collector(probe, JointState, PREDICTED_EFFORT_TOPIC, DEEP)
        diagnostics = Collector(probe, DiagnosticArray, '/diagnostics', DEEP)
        try:
            with Spinner(context, gait, node, probe, executor_class=executor_class):
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline and not (
                        node.follower.count >= 1 and node.tracker.state is not None):
                    time.sleep(0.05)
                assert node.follower.count >= 1, 'no start-up look-ahead'
                time.sleep(0.5)
                steady = node.monitor.lookahead_peak_nm.copy()
                assert np.all(steady < threshold)  # Eq. 21 on the paper's robot: OK
                n_before = len(efforts.snapshot())
                result = gait.set_parameters_atomically([  # one `ros2 param set` each
                    Parameter('amplitude_h_deg', value=30.0),
                    Parameter('amplitude_v_deg', value=30.0),
                    Parameter('omega_h_deg_s', value=200.0),
                    Parameter('omega_v_deg_s', value=200.0)])
                assert result.successful

                # 4 s of predictions at the gait's 100 Hz after the change (the blend and
                # more than a period of the new gait)
                assert wait_for(lambda: len(efforts.snapshot()) > n_before + 400, 60.0)
        finally:
            probe.destroy_node()
            node.destroy_node()
            gait.destroy_node()
    names = list(node.joint_names)
    warn_stamp = {}
    for array in diagnostics.snapshot():
        for status in array.status:
            joint = status.name.removeprefix('dynamics_node: ')
            if joint in names and 'look-ahead peak torque above' in status.message:
                warn_stamp.setdefault(joint, _ns(array.header.stamp))
    crossing = {}
    for msg in efforts.snapshot()[n_before:]:
        for joint, tau in zip(msg.name, msg.effort, strict=True):
            if abs(tau) > threshold:
                crossing.setdefault(joint, _ns(msg.header.stamp))
    assert node.tracker.gaps == 0, node.tracker.last_problem
    assert set(crossing) <= set(warn_stamp)
    for joint, t_cross in crossing.items():
        lead_s = (t_cross - warn_stamp[joint]) * 1e-9
        assert lead_s > 0.0, f'{joint}: warned {lead_s:.3f} s after the torque crossed'
    # (how long the look-ahead takes is scripts/bench_dynamics_node.py's figure)
    assert node.follower.last['computed_in_s'] > 0.0
    # the look-ahead predicted what then happened: its torques at the published stamps. The
    # rebuilt gait matches the commands to ~1e-4 rad (the event is stamped just before the gait
    # node applies the change); that shifts a link's touch-down (Eq. 5's force jump) slightly,
    # so a few samples near landings differ, the rest and the peaks agree.
    ahead = node.follower.result
    inside = [((_ns(m.header.stamp) - node._epoch_ns) * 1e-9, m.effort)
              for m in efforts.snapshot()]
    inside = [(t, e) for t, e in inside if ahead.t[0] <= t <= ahead.t[-1]]
    # enough of them to compare: half the window at the gait's 100 Hz (a loaded host publishes
    # fewer predictions: 178 in the 2.3 s window once, 77 Hz, where "> 200" was asked; ci68)
    span_s = ahead.t[-1] - ahead.t[0]
    assert len(inside) >= 0.5 * span_s * 100.0, (len(inside), span_s)
    published = np.abs(np.array([e for _, e in inside]))
    times = np.array([t for t, _ in inside])
    predicted = np.abs(np.array([np.interp(times, ahead.t, ahead.tau[:, j])
                                 for j in range(len(names))]).T)
    close = np.all(np.abs(published - predicted) < 0.02, axis=1)
    assert np.mean(close) > 0.9
    # Per-joint peaks. A touch-down spike is ~1 ms wide and the 1e-4 rad difference shifts it by
    # a fraction of a step, so a 100 Hz sample may land on it in the prediction and not in the
    # run, or the other way round: at each published stamp the look-ahead gives a range, its
    # smallest and largest 1 ms sample within +-2 ms; the published peak lies within 5 % of
    # the peaks of the two ends.
    near = np.abs(ahead.t[None, :] - times[:, None]) <= 2.0e-3 + 1e-9
    low = np.array([np.abs(ahead.tau[row]).min(axis=0) for row in near])
    high = np.array([np.abs(ahead.tau[row]).max(axis=0) for row in near])
    peak_published = published.max(axis=0)
    assert np.all(peak_published >= 0.95 * low.max(axis=0)), (peak_published, low.max(axis=0))
    assert np.all(peak_published <= 1.05 * high.max(axis=0)), (peak_published, high.max(axis=0))


def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def test_residual_flags_unexpected_load_on_exactly_the_loaded_joint(node_factory, offline):
    """A measured effort that departs from the prediction on one joint (a jammed servo pushing
    against its goal) for longer than residual_hold_s is flagged there and nowhere else."""
    times, q, qd, qdd, taus, _ = offline
    node, probe = node_factory(robot_config='paper_sim.yaml')
    residuals = Collector(probe, JointState, '/fumsnake/effort_residual', DEEP)
    pub = probe.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
    measured_pub = probe.create_publisher(JointState, '/joint_states', STREAM_QOS)
    wait_for_subscriber(pub)
    wait_for_subscriber(measured_pub)
    names = list(node.joint_names)
    n = 120
    publish_paced(node, pub, [command_msg(names, t, *x) for t, *x in
                              zip(times[:n], q[:n], qd[:n], qdd[:n], strict=True)])
    stuck = names.index('joint3_v')
    for k in range(40, n):   # 0.8 s of measurements, the driver's order reversed
        effort = taus[k].copy()
        effort[stuck] += 1.2   # N m more than the model predicts
        msg = JointState(name=names[::-1], effort=effort[::-1].tolist())
        msg.header.stamp = stamp_at(times[k])
        measured_pub.publish(msg)
        time.sleep(0.002)
    got = residuals.wait_for(n - 40, timeout_s=5.0)
    assert len(got) == n - 40
    last = np.array(got[-1].effort)
    assert last[stuck] == pytest.approx(1.2, abs=1e-9)
    np.testing.assert_allclose(np.delete(last, stuck), 0.0, atol=1e-9)
    assert node.detector.flagged_joints() == ['joint3_v']
    statuses = {s.name: s for s in node._joint_statuses()}
    assert level_of(statuses['dynamics_node: joint3_v']) == 1
    assert 'unexpected load' in statuses['dynamics_node: joint3_v'].message
    others = [s for name, s in statuses.items() if name != 'dynamics_node: joint3_v']
    assert all('unexpected load' not in s.message for s in others)

"""`identify` on a short recording of the simulated robot's plant (MuJoCo, offline, written as a
standard bag), and the fitted config running in dynamics_node."""

import math
import time

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics import identify
from fumsnake_dynamics.dynamics_node import COMMAND_TOPIC, PREDICTED_EFFORT_TOPIC, DynamicsNode
from fumsnake_dynamics.identification.bag_input import recording_from_run
from fumsnake_dynamics.model import Dynamics, SnakeModel
from fumsnake_dynamics.model import simulation as sim
from fumsnake_gait.gait import preset
from fumsnake_gait.gait.wave import eq20
from fumsnake_nodekit.ros_node import STREAM_QOS
from fumsnake_runs.bag import read_run
from fumsnake_sim import offline_bag
from fumsnake_sim.plant import Plant
from support.rclpy_helpers import Collector, Spinner, ros_context

DURATION_S = 8.0


@pytest.fixture(scope='module')
def plant_bag(tmp_path_factory):
    """8 s of Eq. 21 on paper_sim's plant, recorded as the stack records a run."""
    robot = load_robot_config('paper_sim.yaml')
    params = preset('sidewinding')
    n = robot.n_universal_joints
    plant = Plant(robot, initial_joint_rad=np.asarray(eq20(params, n, 0.0).q))
    bag = tmp_path_factory.mktemp('plant') / 'run'
    summary = offline_bag.record(plant, lambda t: eq20(params, n, t), DURATION_S, bag,
                                 settle_s=1.0, seed=15)
    return robot, bag, summary


def test_the_bag_holds_what_identify_reads(plant_bag):
    robot, bag, summary = plant_bag
    run = read_run(bag)
    rec = recording_from_run(run, robot.joint_names, robot.link_names)
    assert len(rec.t_command_s) == round(DURATION_S / 0.01) + 1
    assert 'command accelerations differentiated from the velocities' not in rec.notes
    assert 'link forces from load cells' in rec.notes
    assert rec.t_pose_s is not None and rec.excluded_s == ()
    # efforts are the plant's torques rounded to Present Load counts
    count = robot.servo_model.available_stall_torque_nm / 1023
    np.testing.assert_allclose(rec.effort_nm, np.round(summary['torque_nm'] / count) * count,
                               atol=1e-12)
    # the load cells carry the body's weight (the measured forces, made vertical by the
    # model's link orientations, sum to m g n on average)
    weight = robot.links.count * robot.links.mass_kg * robot.ground.gravity_m_s2
    total = sum(np.linalg.norm(f, axis=1).mean() for _, f in rec.link_forces)
    assert total == pytest.approx(weight, rel=0.1)


def test_identify_fits_the_plant_and_writes_config_report_plot(plant_bag, tmp_path):
    robot, bag, _ = plant_bag
    out = tmp_path / 'fitted.yaml'
    code = identify.main([str(bag), '--config', 'paper_sim.yaml', '--friction', 'coulomb',
                          '--out', str(out), '--max-iterations', '4', '--quiet'])
    assert code == 0
    fitted = load_robot_config(out)
    assert fitted.ground.friction == 'coulomb'
    assert fitted.ground.coulomb_tangential > 0 and fitted.ground.coulomb_normal > 0
    assert fitted.servos == robot.servos and fitted.sim == robot.sim
    report = out.with_suffix('.md').read_text()
    assert out.with_suffix('.png').stat().st_size > 10_000
    for name in robot.joint_names:
        assert f'| {name} |' in report
    assert 'body motion (fitted)' in report and 'mu_n' in report

    # independently of the replay: the fitted model stepped through the commands the way the
    # dynamics node steps it, against the bag's efforts; the report's RMS are these
    run = read_run(bag)
    rec = recording_from_run(run, robot.joint_names, robot.link_names)
    dyn = Dynamics(SnakeModel.from_config(fitted))
    taus = _step_chain(dyn, rec.t_command_s, rec.q_command_rad, rec.qd_command_rad_s,
                       rec.qdd_command_rad_s2)
    valid = rec.t_command_s >= rec.start_s + 3.0
    rms = np.sqrt(np.mean((taus[valid] - rec.effort_nm[valid]) ** 2, axis=0))
    rows = [line for line in report.splitlines() if line.startswith('| joint')]
    reported = np.array([float(r.split('|')[4]) for r in rows[1:]])
    np.testing.assert_allclose(reported, rms, atol=0.01)
    paper = np.array([float(r.split('|')[2]) for r in rows[1:]])
    assert np.mean(reported) < np.mean(paper)   # better than the paper's ground on average


def test_identify_rejects_a_bag_it_cannot_fit(tmp_path, capsys):
    assert identify.main([str(tmp_path / 'missing'), '--config', 'paper_sim.yaml']) == 2
    assert 'identify:' in capsys.readouterr().err


def _step_chain(dyn, times, q, qd, qdd):
    state = sim.settle(dyn, q[0], t_end_s=times[0], duration_s=2.0).state
    state = sim.impulsive_joint_velocity(dyn, state, qd[0])
    state = sim.ModelState(state.t_s, state.q, state.qd, qdd[0].copy(), state.base)
    stepper = sim.LockStepper(dyn)
    taus = [dyn.mixed(state.q, state.qd, qdd[0], state.base).tau]
    for k in range(1, len(times)):
        step = stepper.step(state, q[k], qd[k], qdd[k], times[k] - times[k - 1])
        state = step.state
        taus.append(step.tau)
    return np.array(taus)


def test_dynamics_node_runs_a_fitted_config(plant_bag, tmp_path):
    robot, bag, _ = plant_bag
    out = tmp_path / 'fitted.yaml'
    assert identify.main([str(bag), '--config', 'paper_sim.yaml', '--friction', 'both',
                          '--out', str(out), '--max-iterations', '1', '--quiet',
                          '--no-plot']) == 0
    fitted = load_robot_config(out)
    assert fitted.ground.friction == 'both'
    names = robot.joint_names
    n_commands = 60
    times = np.arange(n_commands) / 100.0
    samples = [eq20(preset('sidewinding'), len(names) // 2, t) for t in times]
    q, qd, qdd = (np.array([getattr(s, f) for s in samples]) for f in ('q', 'qd', 'qdd'))
    want = _node_chain(Dynamics(SnakeModel.from_config(fitted)), times, q, qd, qdd)
    with ros_context() as context:
        node = DynamicsNode(context=context, parameter_overrides=[
            Parameter('robot_config', value=str(out)),
            Parameter('allowed_command_sources', value=['identify_probe'])])
        probe = Node('identify_probe', context=context)
        try:
            assert node.model.ground.friction == 'both'
            efforts = Collector(probe, JointState, PREDICTED_EFFORT_TOPIC,
                                QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE))
            pub = probe.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
            with Spinner(context, node, probe, executor_class=EventsExecutor):
                deadline = time.monotonic() + 5.0
                while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                    time.sleep(0.01)
                time.sleep(0.2)
                for k in range(n_commands):
                    while node.stepped < k - 5 and time.monotonic() < deadline + 30.0:
                        time.sleep(0.0005)
                    pub.publish(_command(names, times[k], q[k], qd[k], qdd[k]))
                msgs = efforts.wait_for(n_commands, timeout_s=20.0)
        finally:
            probe.destroy_node()
            node.destroy_node()
    assert len(msgs) == n_commands
    np.testing.assert_allclose(np.array([m.effort for m in msgs]), want, rtol=0, atol=1e-9)


def _node_chain(dyn, times, q, qd, qdd):
    """The dynamics node's own start: the default settle, then step() per command."""
    state = sim.settle(dyn, q[0], t_end_s=times[0]).state
    state = sim.impulsive_joint_velocity(dyn, state, qd[0])
    state = sim.ModelState(state.t_s, state.q, state.qd, qdd[0].copy(), state.base)
    taus = [dyn.mixed(state.q, state.qd, qdd[0], state.base).tau]
    for k in range(1, len(times)):
        step = sim.step(dyn, state, q[k], qd[k], qdd[k], times[k] - times[k - 1])
        state = step.state
        taus.append(step.tau)
    return np.array(taus)


def _command(names, t_s, q, qd, qdd):
    from builtin_interfaces.msg import Time
    ns = 1_700_000_000 * 10**9 + round(t_s * 1e9)
    msg = JointTrajectory()
    msg.header.stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    msg.joint_names = list(names)
    msg.points = [JointTrajectoryPoint(positions=list(map(float, q)),
                                       velocities=list(map(float, qd)),
                                       accelerations=list(map(float, qdd)))]
    return msg


def test_weights_follow_the_sensors_config():
    """The load-cell sigma comes from link_sensors.yaml's calibration (gain and its scatter)."""
    from fumsnake_dynamics.identification.recording import SensorNoise
    from fumsnake_sensors.calibration import load_link_sensors_config
    robot = load_robot_config('fumsnake5.yaml')
    sensors = load_link_sensors_config('', robot)
    noise = SensorNoise.for_robot(robot, sensors)
    gains = np.array([g for b in sensors.boards for g in b.gain_n_per_count])
    assert noise.cell_gain_n_per_count == pytest.approx(gains.mean())
    assert noise.cell_gain_scatter == pytest.approx(gains.std() / gains.mean())
    assert 0.01 < noise.cell_gain_scatter < 0.04
    assert noise.normal_sigma_n(np.array([0.0]))[0] == pytest.approx(
        math.sqrt(8) * gains.mean() * 2.0)

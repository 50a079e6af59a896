"""Identification on synthetic data: the project's own model run with known, perturbed ground
constants, its torques quantised as the RX-64's Present Load with noise, its normal forces with
load-cell noise; the fit, started from the config's constants, recovers every one within 3 %."""

import math

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.identification import fit as identification
from fumsnake_dynamics.identification.recording import (
    Recording,
    SensorNoise,
    fault_spans,
)
from fumsnake_dynamics.identification.replay import CommandSource, replay
from fumsnake_dynamics.model import SnakeModel
from fumsnake_dynamics.model.trajectory import Eq20Trajectory, QuinticSegment
from fumsnake_gait.gait import preset


def synthetic_recording(robot, truth_model, *, duration_s, seed, cell_sigma_n=0.05):
    """Commands of Eq. 21 at 100 Hz; what a robot whose ground is ``truth_model``'s measures."""
    source = Eq20Trajectory(preset('sidewinding'), robot.n_universal_joints)
    t = np.arange(0.0, duration_s + 1e-9, 0.01)
    q, qd, qdd = source.sample(t)
    commands_only = Recording(robot.joint_names, t, q, qd, qdd, t, np.zeros_like(q))
    truth = replay(truth_model, commands_only)
    noise = SensorNoise.for_robot(robot)
    rng = np.random.default_rng(seed)
    count = noise.effort_count_nm
    tau = truth.at(t, truth.tau)
    effort = np.round((tau + rng.normal(0.0, 0.5 * count, tau.shape)) / count) * count
    forces = []
    for k in range(robot.links.count):
        vertical = truth.at(t, truth.normal[:, k])
        up = truth.at(t, truth.up_in_link[:, k, :])
        forces.append((t, up * vertical[:, None] + rng.normal(0.0, cell_sigma_n, (len(t), 3))))
    return Recording(robot.joint_names, t, q, qd, qdd, t, effort, tuple(forces), t,
                     truth.at(t, truth.tail_xy), truth.at(t, truth.tail_yaw)), noise


PERTURBED = dict(stiffness_n_m=800.0 * 1.2, damping_n_s_m=25.0 * 0.8,
                 friction_tangential_s_m=0.3 * 1.3, friction_normal_s_m=0.6 * 0.75)


@pytest.mark.parametrize('config, friction, truth', [
    ('paper_sim.yaml', 'viscous', PERTURBED),
    ('fumsnake5.yaml', 'coulomb', dict(stiffness_n_m=650.0, damping_n_s_m=30.0,
                                       friction='coulomb', coulomb_tangential=0.25,
                                       coulomb_normal=0.45)),
])
def test_fit_recovers_every_constant_within_3_percent(config, friction, truth):
    robot = load_robot_config(config)
    model = SnakeModel.from_config(robot)
    recording, noise = synthetic_recording(robot, model.with_ground(**truth), duration_s=5.0,
                                           seed=15)
    result = identification.fit(model, recording, noise,
                                identification.FitSettings(friction=friction, transient_s=1.0))
    for name in result.names:
        assert result.values[name] == pytest.approx(truth[name], rel=0.03), name
        low, high = result.ci95[name]
        assert low < result.values[name] < high
    # the fit explains the torques down to the sensor: quantisation and noise, a few mN m
    assert np.all(result.rms_nm < 2.0 * noise.effort_sigma_nm)
    assert np.all(result.rms_nm < result.rms_start_nm)
    assert abs(result.motion.angle_error_deg) < 1.0 and abs(result.motion.speed_error) < 0.02


def test_the_replay_of_the_true_model_reproduces_its_measurements():
    """The residual blocks are what they claim: zero torque residual but for the sensor."""
    robot = load_robot_config('paper_sim.yaml')
    model = SnakeModel.from_config(robot)
    recording, noise = synthetic_recording(robot, model, duration_s=2.0, seed=3,
                                           cell_sigma_n=0.0)
    settings = identification.FitSettings(transient_s=0.5, motion_window_s=0.5, dt_s=1e-3)
    res, motion = identification.evaluate_ground(model, recording, noise, settings)
    count = noise.effort_count_nm
    assert np.abs(res.raw_torque_nm).max() < 3.0 * count
    for block in res.normal:
        assert np.abs(block).max() < 1e-6
    assert res.motion.shape == (3, 2) and np.abs(res.motion).max() < 1e-9
    assert abs(motion.angle_error_deg) < 1e-6


def test_sensor_noise_from_the_rx64_and_the_load_cells():
    robot = load_robot_config('fumsnake5.yaml')
    noise = SensorNoise.for_robot(robot)
    full = 5.3 * 14.8 / 18.5
    assert noise.effort_count_nm == pytest.approx(full / 1023)
    assert noise.effort_sigma_nm == pytest.approx(math.hypot(full / 1023 / math.sqrt(12),
                                                             0.01 * full))
    sigma = noise.normal_sigma_n(np.array([0.0, 10.0]))
    assert sigma[0] == pytest.approx(math.sqrt(8) * 0.01 * 2.0)
    assert sigma[1] == pytest.approx(math.sqrt(8 * 0.02 ** 2 + (0.025 * 10.0) ** 2))


def test_command_source_is_the_quintic_through_the_samples():
    rng = np.random.default_rng(7)
    t = np.array([0.0, 0.01, 0.025, 0.03])
    q, qd, qdd = (rng.normal(size=(4, 3)) for _ in range(3))
    source = CommandSource(t, q, qd, qdd)
    times = np.linspace(0.0, 0.03, 31)
    got = source.sample(times)
    for k in range(3):
        inside = (times >= t[k]) & (times <= t[k + 1])
        seg = QuinticSegment(t[k], t[k + 1], (q[k], qd[k], qdd[k]),
                             (q[k + 1], qd[k + 1], qdd[k + 1]))
        want = seg.sample(times[inside])
        for a, b in zip(got, want, strict=True):
            assert a[inside] == pytest.approx(b, rel=1e-9, abs=1e-9)


class _Diag:
    def __init__(self, t, name, level):
        self.t, self.name, self.level = t, name, level


def test_fault_spans_merge_non_ok_samples_and_ignore_the_models_own_flags():
    diags = [_Diag(1.0, 'driver_node: bus', 0), _Diag(5.0, 'driver_node: servo 3', 2),
             _Diag(6.0, 'driver_node: servo 3', 2), _Diag(9.5, 'link_sensors: link2', 1),
             _Diag(7.0, 'dynamics_node: over-current', 1)]
    assert fault_spans(diags, margin_s=1.0) == ((4.0, 7.0), (8.5, 10.5))
    rec = Recording(('a',), np.array([0.0, 20.0]), np.zeros((2, 1)), np.zeros((2, 1)),
                    np.zeros((2, 1)), np.zeros(0), np.zeros((0, 1)),
                    excluded_s=((4.0, 7.0),))
    assert list(rec.valid(np.array([1.0, 3.5, 5.0, 7.5, 21.0]), transient_s=2.0)) == [
        False, True, False, True, False]

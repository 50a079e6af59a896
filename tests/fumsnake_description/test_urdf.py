"""The URDF: generated from the robot config, parsed by yourdfpy and MuJoCo, its forward
kinematics the dynamics model's link frames (1e-9 m), its sensor frames fumsnake_sensors'."""

import io
import math

import mujoco
import numpy as np
import pytest
import yourdfpy

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import load_robot_config
from fumsnake_description.urdf import main, read_sensor_mounts, robot_urdf, urdf
from fumsnake_dynamics.model.kinematics import forward_kinematics, link_motion
from fumsnake_dynamics.model.robot import SnakeModel
from fumsnake_sensors.calibration import load_link_sensors_config, sensor_frames
from support.workspace import SRC

TOL = 1e-9
SHIPPED = SRC / 'fumsnake_description' / 'urdf' / 'fumsnake5.urdf'


@pytest.fixture(scope='module')
def robot():
    return load_robot_config()


@pytest.fixture(scope='module')
def text():
    return robot_urdf()


@pytest.fixture(scope='module')
def parsed(text):
    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False)


def _rot_x(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _pose(rot, xyz):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, xyz
    return t


def test_the_installed_urdf_is_the_generators_output(text):
    assert SHIPPED.read_text() == text, (
        'regenerate: ros2 run fumsnake_description urdf -o '
        'src/fumsnake_description/urdf/fumsnake5.urdf')


def test_yourdfpy_parses_it_with_the_stacks_joints_and_limits(parsed, robot):
    assert parsed.validate()
    assert tuple(parsed.actuated_joint_names) == robot.joint_names
    # independent figures: RX-64, 5.3 N m and 64 rpm at 18.5 V, run at 14.8 V; +-30 deg
    effort = 5.3 * 14.8 / 18.5
    speed = 64.0 * 14.8 / 18.5 * 2.0 * math.pi / 60.0
    for name in robot.joint_names:
        joint = parsed.joint_map[name]
        assert joint.type == 'revolute'
        assert joint.limit.lower == pytest.approx(-math.radians(30.0), abs=1e-12)
        assert joint.limit.upper == pytest.approx(math.radians(30.0), abs=1e-12)
        assert joint.limit.effort == pytest.approx(effort, rel=1e-12)
        assert joint.limit.velocity == pytest.approx(speed, rel=1e-12)
    assert parsed.base_link == 'link1'
    expected_frames = {f'link{k}{suffix}' for k in range(1, 6)
                       for suffix in ['', '_dh'] + [f'_ir{j}' for j in range(1, 9)]
                       + [f'_cell{j}' for j in range(1, 9)]}
    expected_frames |= {f'ujoint{i}' for i in range(1, 5)}
    expected_frames |= {'head_camera', 'head_camera_optical'}
    assert set(parsed.link_map) == expected_frames


def test_inertial_and_shell_from_the_config(parsed, robot):
    m, r, length = 0.8375, 0.07, 0.2
    for name in robot.link_names:
        link = parsed.link_map[name]
        assert link.inertial.mass == m
        np.testing.assert_allclose(np.diag(link.inertial.inertia),
                                   [m * r * r / 2, m * (3 * r * r + length ** 2) / 12,
                                    m * (3 * r * r + length ** 2) / 12], rtol=1e-12)
        np.testing.assert_array_equal(link.inertial.origin, np.eye(4))
        cylinders = [v.geometry.cylinder for v in link.collisions if v.geometry.cylinder]
        spheres = [v for v in link.collisions if v.geometry.sphere]
        assert [(c.radius, c.length) for c in cylinders] == [(r, pytest.approx(length - 2 * r))]
        # the capsule spans the link: sphere ends at +-L/2
        ends = sorted(v.origin[0, 3] + sign * v.geometry.sphere.radius
                      for v in spheres for sign in (-1, 1))
        assert ends[0] == pytest.approx(-length / 2) and ends[-1] == pytest.approx(length / 2)
    for i in range(1, 5):
        assert parsed.link_map[f'ujoint{i}'].inertial is None   # massless, as in the model


def test_forward_kinematics_is_the_dynamics_models_link_frames(parsed, robot):
    """At seeded random joint angles and a random body pose: every link's DH frame relative to
    link1's equals kinematics.py's, and link<k> sits at its CG with link<k>_dh's x axis."""
    model = SnakeModel.from_config(robot)
    rng = np.random.default_rng(13)
    limit = robot.joint_limit_rad
    worst = 0.0
    for _ in range(20):
        q = np.concatenate([rng.uniform(-1.0, 1.0, 6),
                            rng.uniform(-limit, limit, model.n_joints)])
        parsed.update_cfg(dict(zip(robot.joint_names, q[6:], strict=True)))
        world = forward_kinematics(model, q)
        tail = world[model.link_frames[0]]
        cg = link_motion(model, q, np.zeros_like(q), np.zeros_like(q)).cg
        urdf_tail = parsed.get_transform('link1_dh', 'link1')
        for k, frame in enumerate(model.link_frames, start=1):
            expected = np.linalg.inv(tail) @ world[frame]
            got = np.linalg.inv(urdf_tail) @ parsed.get_transform(f'link{k}_dh', 'link1')
            np.testing.assert_allclose(got, expected, rtol=0, atol=TOL)
            worst = max(worst, float(np.abs(got[:3, 3] - expected[:3, 3]).max()))
            # link<k>: at the CG, x along the link, z = -y of the DH frame (REP-103: up)
            link = world[model.link_frames[0]] @ np.linalg.inv(urdf_tail) @ \
                parsed.get_transform(f'link{k}', 'link1')
            np.testing.assert_allclose(link[:3, 3], cg[k - 1], rtol=0, atol=TOL)
            np.testing.assert_allclose(link[:3, :3], world[frame][:3, :3] @ _rot_x(math.pi / 2),
                                       rtol=0, atol=TOL)
    assert worst < TOL


def test_zero_pose_is_rep103_straight_along_x(parsed, robot):
    parsed.update_cfg(dict.fromkeys(robot.joint_names, 0.0))
    for k in range(1, 6):
        np.testing.assert_allclose(parsed.get_transform(f'link{k}', 'link1'),
                                   _pose(np.eye(3), [0.2 * (k - 1), 0, 0]), atol=1e-15)
    # joint<i>_h bends the head left (about z), joint<i>_v lowers it (about y)
    parsed.update_cfg({'joint1_h': 0.3})
    assert parsed.get_transform('link2', 'link1')[1, 3] > 0
    parsed.update_cfg({'joint1_h': 0.0, 'joint1_v': 0.3})
    assert parsed.get_transform('link2', 'link1')[2, 3] < 0
    parsed.update_cfg({'joint1_v': 0.0})
    # optical frame: z forward (head's x), x right (-y), y down (-z), at the head's front end
    cam = parsed.get_transform('head_camera_optical', 'link5')
    np.testing.assert_allclose(cam[:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(cam[:3, 3], [0.1, 0, 0], atol=1e-15)


def test_sensor_frames_are_the_link_boards(parsed, robot):
    frames = sensor_frames(load_link_sensors_config('', robot))
    assert len(frames) == 5 * 16
    for frame in frames:
        t = parsed.get_transform(frame.child, frame.parent)
        np.testing.assert_allclose(t[:3, 3], frame.xyz_m, atol=1e-15)
        x, y, z, w = frame.quaternion_xyzw
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(t[:3, :3], rot, atol=1e-12)
        joint = parsed.joint_map[f'{frame.child}_joint']
        assert (joint.type, joint.parent) == ('fixed', frame.parent)   # on its own link


def test_mujoco_reads_it_and_agrees_on_every_frame(text, parsed, robot):
    model = mujoco.MjModel.from_xml_string(text)
    data = mujoco.MjData(model)
    assert [model.joint(i).name for i in range(model.njnt)] == list(robot.joint_names)
    for name in robot.joint_names:
        np.testing.assert_allclose(model.joint(name).range, [-math.radians(30), math.radians(30)])
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-robot.joint_limit_rad, robot.joint_limit_rad, robot.n_joints)
        for name, value in zip(robot.joint_names, q, strict=True):
            data.qpos[model.joint(name).qposadr[0]] = value
        mujoco.mj_kinematics(model, data)
        parsed.update_cfg(dict(zip(robot.joint_names, q, strict=True)))
        root = _pose(data.body('link1').xmat.reshape(3, 3), data.body('link1').xpos)
        for frame in parsed.link_map:
            body = data.body(frame)
            got = np.linalg.inv(root) @ _pose(body.xmat.reshape(3, 3), body.xpos)
            np.testing.assert_allclose(got, parsed.get_transform(frame, 'link1'),
                                       rtol=0, atol=TOL)


def test_other_robots_and_the_command_line(tmp_path, capsys):
    paper = load_robot_config('paper_sim.yaml')
    parsed = yourdfpy.URDF.load(io.StringIO(urdf(paper, read_sensor_mounts())),
                                build_scene_graph=True, load_meshes=False)
    assert tuple(parsed.actuated_joint_names) == paper.joint_names   # six links, ten joints
    assert main(['paper_sim.yaml']) == 0
    assert capsys.readouterr().out == urdf(paper, read_sensor_mounts())
    out = tmp_path / 'robot.urdf'
    assert main(['-o', str(out)]) == 0
    assert out.read_text() == SHIPPED.read_text()
    assert main(['no_such_robot.yaml']) == 1
    assert 'no_such_robot.yaml' in capsys.readouterr().err
    bad = tmp_path / 'sensors.yaml'
    bad.write_text('link_sensors: {cells: [{name: c, position_m: [0, 0]}]}\n')
    with pytest.raises(ConfigError, match='link_sensors'):
        read_sensor_mounts(bad)


def test_a_sensor_mount_with_an_unknown_key_is_rejected_naming_its_path(tmp_path):
    bad = tmp_path / 'sensors.yaml'
    bad.write_text('link_sensors:\n  ir_sensors:\n'
                   '    - {name: ir1, position_m: [0, 0, 0], direction: [2, 0, 0]}\n'
                   '    - {name: ir2, position_m: [0, 0, 0], direction: [0, 1, 0], fov_deg: 6}\n'
                   '  cells: []\n')
    with pytest.raises(ConfigError) as info:
        read_sensor_mounts(bad)
    assert info.value.key == 'link_sensors.ir_sensors[1]'
    assert "unknown key(s) ['fov_deg']" in str(info.value)

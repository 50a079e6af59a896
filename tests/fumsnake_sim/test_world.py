"""world: the plant's MJCF from the robot config, and the scene's `world:` section."""

import math

import mujoco
import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.model.kinematics import forward_kinematics
from fumsnake_dynamics.model.robot import SnakeModel
from fumsnake_sensors.calibration import load_link_sensors_config
from fumsnake_sensors.mock.scripted_scene import MOCK_SECTIONS, parse_scene
from fumsnake_sim.errors import SimConfigError
from fumsnake_sim.world import SceneBody, StartPose, World, mjcf, parse_world

#: The DH link frame in the REP-103 link frame: x the same, y = -z, z = y (rotation -90 deg
#: about x), and back.
DH_FROM_LINK = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])
LINK_FROM_DH = DH_FROM_LINK.T


@pytest.mark.parametrize('config', ['fumsnake5.yaml', 'paper_sim.yaml'])
def test_link_frames_equal_the_dynamics_model_at_random_joint_angles(config):
    """MuJoCo composes the hinges itself; the dynamics model uses the paper's DH recursion.
    Relative to the tail link, every link frame agrees at seeded random angles. The plant's
    link frames are REP-103 (x along the link, z up when flat); the paper's DH link frame has
    its z along the link's vertical joint axis instead: the same frame turned by -90 deg about
    x (``DH_FROM_LINK``)."""
    robot = load_robot_config(config)
    model = mujoco.MjModel.from_xml_string(mjcf(robot))
    data = mujoco.MjData(model)
    snake = SnakeModel.from_config(robot)
    rng = np.random.default_rng(7)
    limit = robot.joint_limit_rad
    qadr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
            for n in robot.joint_names]
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f'link{k}')
              for k in range(1, robot.links.count + 1)]
    for _ in range(10):
        joints = rng.uniform(-limit, limit, len(robot.joint_names))
        data.qpos[qadr] = joints
        mujoco.mj_kinematics(model, data)
        q = np.concatenate([np.zeros(6), joints])
        frames = forward_kinematics(snake, q)[snake.link_frames]
        tail_model = np.linalg.inv(frames[0])
        tail_plant = np.eye(4)
        tail_plant[:3, :3] = data.xmat[bodies[0]].reshape(3, 3)
        tail_plant[:3, 3] = data.xpos[bodies[0]]
        tail_plant = np.linalg.inv(tail_plant)
        for k, body in enumerate(bodies):
            plant = np.eye(4)
            plant[:3, :3] = data.xmat[body].reshape(3, 3)
            plant[:3, 3] = data.xpos[body]
            np.testing.assert_allclose(tail_plant @ plant,
                                       DH_FROM_LINK @ tail_model @ frames[k] @ LINK_FROM_DH,
                                       atol=1e-9)


def test_joints_stops_mass_and_sensor_sites():
    robot = load_robot_config('fumsnake5.yaml')
    model = mujoco.MjModel.from_xml_string(mjcf(robot))
    assert model.njnt == 1 + len(robot.joint_names)       # the free tail + 8 hinges
    for name in robot.joint_names:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert model.jnt_limited[j]
        np.testing.assert_allclose(model.jnt_range[j], [-math.radians(30), math.radians(30)])
        assert model.dof_armature[model.jnt_dofadr[j]] == robot.sim.servo.armature_kg_m2
    total = sum(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f'link{k}')]
                for k in range(1, 6))
    assert total == pytest.approx(5 * robot.links.mass_kg)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, 'head_camera') >= 0


def test_floor_friction_is_along_then_across_the_link():
    robot = load_robot_config('fumsnake5.yaml')
    model = mujoco.MjModel.from_xml_string(mjcf(robot))
    assert model.npair == robot.links.count
    np.testing.assert_allclose(model.pair_friction[:, :2],
                               [[robot.sim.friction_along, robot.sim.friction_across]] * 5)


def test_scene_bodies_and_start_pose():
    data = {'scene': {'world': {
        'start': {'x_m': 0.5, 'y_m': -0.2, 'yaw_deg': 90.0},
        'bodies': [{'name': 'wall', 'shape': 'box', 'size_m': [0.1, 2.0, 0.3],
                    'position_m': [1.0, 0.0, 0.15]},
                   {'name': 'post', 'shape': 'cylinder', 'radius_m': 0.05, 'height_m': 0.4,
                    'position_m': [0.5, 0.6, 0.2], 'mass_kg': 2.0}]}}}
    world = parse_world(data)
    assert world.start == StartPose(0.5, -0.2, 90.0)
    assert world.bodies[0] == SceneBody('wall', 'box', (1.0, 0.0, 0.15), size_m=(0.1, 2.0, 0.3))
    assert world.bodies[1].mass_kg == 2.0
    model = mujoco.MjModel.from_xml_string(mjcf(load_robot_config('fumsnake5.yaml'), world))
    wall = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, 'wall')
    np.testing.assert_allclose(model.geom_size[wall], [0.05, 1.0, 0.15])
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, 'post_free') >= 0


@pytest.mark.parametrize('world, key', [
    ({'bodies': [{'name': 'a', 'shape': 'sphere', 'position_m': [0, 0, 0]}]}, 'shape'),
    ({'bodies': [{'name': 'a', 'shape': 'box', 'position_m': [0, 0, 0]}]}, 'size_m'),
    ({'bodies': [{'name': 'a', 'shape': 'box', 'size_m': [1, 1, -1],
                  'position_m': [0, 0, 0]}]}, 'size_m[2]'),
    ({'bodies': [{'name': 'a', 'shape': 'box', 'size_m': [1, 1, 1], 'radius_m': 1.0,
                  'position_m': [0, 0, 0]}]}, 'bodies[0]'),
    ({'start': {'x_m': 'left'}}, 'start.x_m'),
    ({'walls': []}, 'scene.world'),
])
def test_bad_scene_bodies_name_their_key(world, key):
    with pytest.raises(SimConfigError, match=key.replace('[', r'\[').replace(']', r'\]')):
        parse_world({'scene': {'world': world}}, source='scene.yaml')


def test_no_world_section_is_an_empty_floor():
    assert parse_world({'scene': {'noise_counts': 2.0}}) == World()
    assert parse_world(None) == World()


@pytest.mark.parametrize('scene, key, unknown', [
    ({'world': {'bodies': [{'name': 'a', 'shape': 'box', 'size_m': [1, 1, 1],
                            'position_m': [0, 0, 0], 'colour': 'red'}]}},
     'scene.world.bodies[0]', 'colour'),
    ({'world': {'start': {'x_m': 0.0, 'z_m': 0.1}}}, 'scene.world.start', 'z_m'),
    ({'wrold': {'bodies': []}}, 'scene', 'wrold'),        # a typo of the section itself
])
def test_unknown_key_is_rejected_naming_its_path(scene, key, unknown):
    with pytest.raises(SimConfigError) as info:
        parse_world({'scene': scene}, source='scene.yaml')
    assert info.value.key == key
    assert str(info.value) == f"scene.yaml: {key}: unknown key(s) ['{unknown}'] (a typo?)"
    with pytest.raises(SimConfigError, match=r"unknown key\(s\) \['sceen'\]"):
        parse_world({'sceen': scene})


def test_the_mock_boards_sections_and_the_world_share_one_scene_file():
    """Each reader accepts the other's sections: a scene with all of them parses in both."""
    robot = load_robot_config('fumsnake5.yaml')
    example = {'noise_counts': 1.0, 'seed': 2, 'line_noise_bytes': 1,
               'contacts': [{'link': 'link2', 'force_n': [0.0, 1.0, 0.0]}],
               'obstacles': [{'link': 'link5', 'sensor': 'ir3', 'start_m': 0.7, 'end_m': 0.2}],
               'silent': [{'link': 'link4', 'start_s': 1.0}],
               'corrupt': [{'link': 'link3', 'every_n': 10}],
               'world': {'start': {'yaw_deg': 45.0}}}
    assert sorted(example) == sorted((*MOCK_SECTIONS, 'world'))
    assert parse_world({'scene': example}).start == StartPose(0.0, 0.0, 45.0)
    scene = parse_scene({'scene': example}, load_link_sensors_config('', robot))
    assert (scene.seed, len(scene.corrupt)) == (2, 1)

"""TF: the fixed offsets between the link frames, the robot_state_publisher stand-in's transforms
(against yourdfpy), the tree walk of the bag test, and docs/interfaces.md's "TF tree" table
against the URDF and the nodes' rates."""

import functools
import importlib.util
import io
import math
import sys

import numpy as np
import pytest

from fumsnake_description.frames import (
    as_matrix,
    ground_pose,
    link_from_dh,
    link_from_tail_joint,
    quaternion_multiply,
)
from fumsnake_description.urdf import robot_urdf
from support.interfaces_doc import tf_rows
from support.tf_tree import TfTree, frame_pattern
from support.workspace import REPO


@functools.cache
def _stand_in():
    path = REPO / 'dev' / 'robot_state_publisher' / 'robot_state_publisher.py'
    spec = importlib.util.spec_from_file_location('robot_state_publisher_stand_in', path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module   # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _random_pose(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(rng.uniform(-2, 2, 3)), tuple(q)


def _trans_x(d):
    t = np.eye(4)
    t[0, 3] = d
    return t


def test_link_frames_from_the_model_and_the_plant_frames():
    rng = np.random.default_rng(3)
    rot_x_90 = np.eye(4)
    rot_x_90[1:3, 1:3] = [[0, -1], [1, 0]]
    for _ in range(20):
        position, quaternion = _random_pose(rng)
        pose = as_matrix(position, quaternion)
        got = as_matrix(*link_from_dh(position, quaternion, 0.2))
        np.testing.assert_allclose(got, pose @ _trans_x(0.1) @ rot_x_90, atol=1e-12)
        got = as_matrix(*link_from_tail_joint(position, quaternion, 0.2))
        np.testing.assert_allclose(got, pose @ _trans_x(0.1), atol=1e-12)
    position, quaternion = ground_pose(1.0, -2.0, math.radians(90.0))
    np.testing.assert_allclose(as_matrix(position, quaternion)[:3, :2],
                               [[0, -1], [1, 0], [0, 0]], atol=1e-12)
    assert quaternion_multiply((0, 0, 0, 1), quaternion) == pytest.approx(quaternion)


def _urdf_parser():
    """yourdfpy, imported by the tests that parse: it imports trimesh (1 s), which every
    collecting process (each lane and worker of scripts/test) would pay otherwise."""
    import yourdfpy

    return yourdfpy


def test_the_robot_state_publisher_stand_in_gives_the_urdfs_transforms():
    yourdfpy = _urdf_parser()
    rsp = _stand_in()
    text = robot_urdf()
    parsed = yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False)
    joints = rsp.parse_joints(text)
    assert {j.name for j in joints} == set(parsed.joint_map)
    rng = np.random.default_rng(5)
    for _ in range(5):
        cfg = {name: rng.uniform(-0.5, 0.5) for name in parsed.actuated_joint_names}
        parsed.update_cfg(cfg)
        for joint in joints:
            xyz, quat = rsp.joint_transform(joint, cfg.get(joint.name, 0.0))
            np.testing.assert_allclose(as_matrix(xyz, quat),
                                       parsed.get_transform(joint.child, joint.parent),
                                       atol=1e-12)
    # publish_frequency: slots a period apart (100 Hz jittered joint states -> 20 Hz exactly)
    rng = np.random.default_rng(11)
    stamps = np.arange(1000) * 0.01 + rng.uniform(-0.003, 0.003, 1000)
    due, published = -math.inf, []
    for stamp in stamps:
        slot = rsp.next_slot(due, stamp, 0.05)
        if slot is not None:
            due = slot
            published.append(stamp)
    assert len(published) == pytest.approx(200, abs=1)
    assert rsp.next_slot(due, stamps[-1] - 5.0, 0.05) == pytest.approx(stamps[-1] - 4.95)
    assert rsp.next_slot(due, stamps[-1] + 5.0, 0.05) == pytest.approx(stamps[-1] + 5.05)
    prismatic = rsp.Joint('p', 'prismatic', 'a', 'b', (1.0, 0.0, 0.0),
                          tuple(rsp.quaternion_rpy(0.0, 0.0, math.pi / 2)), (1.0, 0.0, 0.0))
    xyz, _ = rsp.joint_transform(prismatic, 0.5)
    np.testing.assert_allclose(xyz, [1.0, 0.5, 0.0], atol=1e-12)


def test_the_tree_walk_takes_static_edges_always_and_dynamic_ones_between_samples():
    tree = TfTree()
    tree.add('world', 'odom', 0, static=True)
    for ns in (100, 200, 300):
        tree.add('odom', 'link1', ns, static=False)
    tree.add('link1', 'link1_ir1', 0, static=True)
    tree.finish()
    assert tree.path('link1_ir1', 'odom', 150, 100) is None
    assert tree.path('link1_ir1', 'odom', 300, 100) is None
    assert 'no samples' in tree.path('link1_ir1', 'odom', 301, 100)     # extrapolation
    assert 'no samples' in tree.path('link1_ir1', 'odom', 150, 40)      # a hole
    assert 'unknown frame' in tree.path('camera', 'odom', 150, 100)
    assert tree.path('link1', 'world', 200, 1) is None
    assert tree.path('world', 'link1_ir1', 200, 1) is None     # down the tree
    tree.add('map', 'other', 0, static=True)
    assert 'not connected' in tree.path('other', 'odom', 200, 1)
    assert tree.span_ns() == (100, 300)
    with pytest.raises(ValueError, match='two parents'):
        tree.add('world', 'link1', 400, static=False)
    assert frame_pattern('link12_cell3') == 'link<k>_cell<j>'
    assert frame_pattern('plant/link2') == 'plant/link<k>'


def test_the_documented_tree_is_the_urdfs_and_the_nodes_rates():
    from fumsnake_dynamics.parameters import DYNAMICS_NODE
    from fumsnake_sim.parameters import PLANT

    rows = tf_rows()
    parsed = _urdf_parser().URDF.load(io.StringIO(robot_urdf()), build_scene_graph=False,
                                load_meshes=False)
    urdf_edges = {(frame_pattern(j.parent), frame_pattern(j.child), j.type == 'fixed')
                  for j in parsed.joint_map.values()}
    from_rsp = {(r.parent, r.child, r.topic == '/tf_static') for r in rows
                if r.child not in ('odom', 'link<k>') or r.parent not in ('world', 'odom')}
    from_rsp = {e for e in from_rsp if not e[1].startswith('plant/')}
    assert from_rsp == urdf_edges
    rates = {(r.parent, r.child): r.rate_hz for r in rows}
    assert rates[('odom', 'link<k>')] == DYNAMICS_NODE['odometry_rate_hz'].default
    assert rates[('world', 'plant/link<k>')] == PLANT['publish_rate_hz'].default
    default = _stand_in().DEFAULT_PUBLISH_FREQUENCY_HZ
    assert rates[('link<k>', 'ujoint<i>')] == rates[('ujoint<i>', 'link<k>_dh')] == default
    assert rates[('world', 'odom')] is None

"""The dynamics node's messages: filled from poses, reused, frames named."""

import math

import numpy as np
import pytest

from fumsnake_description.frames import link_from_dh
from fumsnake_dynamics.messages import WORLD_FRAME, ModelMessages


@pytest.fixture(scope='module')
def messages(paper_config, paper_model):
    return ModelMessages(paper_config, paper_model)


def stamp(sec):
    from builtin_interfaces.msg import Time

    return Time(sec=sec, nanosec=5)


def test_effort_is_reused_and_names_the_joints(messages, paper_config):
    first = messages.effort(stamp(1), np.arange(10.0))
    second = messages.effort(stamp(2), np.ones(10))
    assert first is second and list(second.name) == list(paper_config.joint_names)
    assert second.header.stamp.sec == 2 and list(second.effort) == [1.0] * 10


def test_residual_is_a_new_message(messages):
    a = messages.residual(stamp(3), np.full(10, 0.5))
    b = messages.residual(stamp(4), np.zeros(10))
    assert a is not b and a.header.stamp.sec == 3 and list(a.effort) == [0.5] * 10


def test_odometry_and_tf_name_their_frames_and_carry_the_pose(messages, paper_config,
                                                              paper_model):
    half = math.sqrt(0.5)
    tail = np.array([1.0, 2.0, 0.1, 0.0, 0.0, half, half, 0.3, 0.0, 0.0, 0.0, 0.0, 0.5])
    odom, tf = messages.odometry(stamp(5), tail)
    link1 = paper_config.link_names[0]
    assert (odom.header.frame_id, odom.child_frame_id) == (WORLD_FRAME, f'{link1}_dh')
    p = odom.pose.pose.position
    assert (p.x, p.y, p.z) == (1.0, 2.0, 0.1) and odom.twist.twist.angular.z == 0.5
    t = tf.transforms[0]
    assert (t.header.frame_id, t.child_frame_id, t.header.stamp.sec) == (WORLD_FRAME, link1, 5)
    (px, py, pz), _ = link_from_dh((1.0, 2.0, 0.1), (0.0, 0.0, half, half),
                                   paper_model.length_m)
    tr = t.transform.translation
    assert (tr.x, tr.y, tr.z) == pytest.approx((px, py, pz))


def test_markers_one_cylinder_per_link(messages, paper_config):
    n = len(paper_config.link_names)
    links = np.zeros((n, 7))
    links[:, 0] = np.arange(n)
    links[:, 6] = 1.0
    out = messages.markers(stamp(6), links)
    assert [m.text for m in out.markers] == list(paper_config.link_names)
    assert [m.pose.position.x for m in out.markers] == list(np.arange(n, dtype=float))
    assert all(m.header.stamp.sec == 6 for m in out.markers)

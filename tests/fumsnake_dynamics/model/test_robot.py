"""The DH table (Table 1 for n links) and the link inertia."""

import math

import numpy as np
import pytest

from fumsnake_dynamics.model import GroundParams, SnakeModel, dh_table
from fumsnake_dynamics.model.kinematics import forward_kinematics

GROUND = GroundParams(800.0, 25.0, 0.3, 0.6, 9.81)


def test_dh_table_reproduces_table1_for_six_links():
    dh, prismatic = dh_table(6, 0.2)
    assert dh.shape == (17, 5)          # 16 joint frames and the head tip (row 17)
    assert prismatic.tolist() == [1, 1, 1] + [0] * 13
    half = math.pi / 2
    # rows of Table 1: (a_{i-1}, alpha_{i-1}, theta offset)
    table1 = [(0, 0, 0), (0, -half, -half), (0, -half, -half), (0, -half, 0), (0, half, half),
              (0, half, half)] + [(0.2, half, 0), (0, -half, 0)] * 5 + [(0.2, half, 0)]
    for row, (a, alpha, theta0) in zip(dh, table1, strict=True):
        assert row[0] == a
        assert row[1] == round(math.cos(alpha))  # exact 0 / 1 for multiples of 90 deg
        assert row[2] == round(math.sin(alpha))
        assert row[4] == theta0


@pytest.mark.parametrize('n_links', [2, 5, 6, 9])
def test_straight_pose_lies_along_x_with_h_axes_vertical(n_links):
    """At q = 0: link k's CG at ((k - 1/2) L, 0, 0); each joint<i>_h turns about world z
    (bends in the ground plane), each joint<i>_v about world y; VSOP slides along z, y, x."""
    model = SnakeModel.build(n_links=n_links, length_m=0.2, mass_kg=0.25, radius_m=0.02,
                             ground=GROUND)
    world = forward_kinematics(model, np.zeros(model.n_dof))
    for k, f in enumerate(model.link_frames):
        cg = world[f] @ np.array([0.1, 0.0, 0.0, 1.0])
        np.testing.assert_allclose(cg[:3], [(k + 0.5) * 0.2, 0.0, 0.0], atol=1e-15)
    axes = [world[j][:3, 2] for j in range(model.n_dof)]
    np.testing.assert_allclose(axes[:6], [[0, 0, 1], [0, 1, 0], [1, 0, 0], [0, 0, 1],
                                          [1, 0, 0], [0, 1, 0]], atol=1e-15)
    for i, name in enumerate(model.joint_names):
        expected = [0, 0, 1] if name.endswith('_h') else [0, 1, 0]
        np.testing.assert_allclose(axes[6 + i], expected, atol=1e-15)
        # joint<k>_h and joint<k>_v share the origin at the end of link k
        np.testing.assert_allclose(world[6 + i][:3, 3], [(i // 2 + 1) * 0.2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(world[-1][:3, 3], [n_links * 0.2, 0, 0], atol=1e-15)


def test_positive_h_bends_left_and_positive_v_lowers_the_head():
    model = SnakeModel.build(n_links=2, length_m=0.2, mass_kg=0.25, radius_m=0.02,
                             ground=GROUND)
    q = np.zeros(model.n_dof)
    q[6] = 0.3
    tip = forward_kinematics(model, q)[-1][:3, 3]
    assert tip[1] > 0.0 and tip[2] == pytest.approx(0.0, abs=1e-15)
    q[6], q[7] = 0.0, 0.3
    tip = forward_kinematics(model, q)[-1][:3, 3]
    assert tip[2] < 0.0 and tip[1] == pytest.approx(0.0, abs=1e-15)


def test_cylinder_inertia_and_config(paper_model, paper_config):
    m, r, length = 0.25, 0.02, 0.2
    np.testing.assert_allclose(paper_model.inertia_cg,
                               [m * r * r / 2, m * (3 * r * r + length * length) / 12,
                                m * (3 * r * r + length * length) / 12])
    assert paper_model.n_dof == 16
    assert paper_model.joint_names == paper_config.joint_names
    assert paper_model.ground.stiffness_n_m == 800.0


@pytest.mark.parametrize('kwargs, match', [
    ({'radius_m': 0.0}, 'radius_m'),
    ({'mass_kg': -1.0}, 'mass_kg'),
    ({'n_links': 1}, 'at least 2'),
])
def test_invalid_models_are_rejected(kwargs, match):
    args = dict(n_links=6, length_m=0.2, mass_kg=0.25, radius_m=0.02, ground=GROUND)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        SnakeModel.build(**args)


def test_ground_rejects_negative_constants():
    with pytest.raises(ValueError, match='stiffness'):
        GroundParams(-1.0, 25.0, 0.3, 0.6, 9.81)

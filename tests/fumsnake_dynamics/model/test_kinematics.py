"""Eqs. 1-4: the frame recursion against Jacobians, finite differences and MuJoCo."""

import mujoco
import numpy as np

from fumsnake_dynamics.model.kinematics import cg_jacobians, forward_kinematics, link_motion
from fumsnake_dynamics.model.mjcf import mjcf_string


def test_recursion_velocity_matches_jacobian(paper_model, random_state):
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, qd = random_state(paper_model, rng)
        motion = link_motion(paper_model, q, qd, np.zeros_like(q))
        jv, jw = cg_jacobians(paper_model, q)
        for k in range(paper_model.n_links):
            np.testing.assert_allclose(motion.velocity[k], jv[k] @ qd, atol=1e-12)
            np.testing.assert_allclose(motion.omega[k], jw[k] @ qd, atol=1e-12)


def test_recursion_acceleration_matches_finite_difference(paper_model, random_state):
    """Along q(t) = q0 + qd0 t + qdd0 t^2 / 2 the CG acceleration is d/dt of the velocity."""
    rng = np.random.default_rng(12)
    q0, qd0 = random_state(paper_model, rng)
    qdd0 = rng.normal(0.0, 1.0, paper_model.n_dof)
    h = 1e-5

    def at(t):
        q = q0 + qd0 * t + 0.5 * qdd0 * t * t
        return link_motion(paper_model, q, qd0 + qdd0 * t, qdd0)

    mid, plus, minus = at(0.0), at(h), at(-h)
    np.testing.assert_allclose(mid.acceleration, (plus.velocity - minus.velocity) / (2 * h),
                               atol=2e-7)
    np.testing.assert_allclose(mid.alpha, (plus.omega - minus.omega) / (2 * h), atol=2e-7)
    np.testing.assert_allclose(mid.velocity, (plus.cg - minus.cg) / (2 * h), atol=2e-7)


def test_frames_match_mujoco(paper_model, random_state):
    mj = mujoco.MjModel.from_xml_string(mjcf_string(paper_model))
    data = mujoco.MjData(mj)
    rng = np.random.default_rng(13)
    for _ in range(5):
        q, _ = random_state(paper_model, rng)
        data.qpos[:] = q
        mujoco.mj_kinematics(mj, data)
        world = forward_kinematics(paper_model, q)
        for k, f in enumerate(paper_model.link_frames):
            np.testing.assert_allclose(data.xpos[k + 1], world[f][:3, 3], atol=1e-12)
            np.testing.assert_allclose(data.xmat[k + 1].reshape(3, 3), world[f][:3, :3],
                                       atol=1e-12)

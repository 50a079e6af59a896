"""Eqs. 5-6: the ground's normal force and the anisotropic viscous friction."""

import numpy as np
import pytest

from fumsnake_dynamics.model import GroundParams
from fumsnake_dynamics.model.contact import friction_force, normal_force

GROUND = GroundParams(800.0, 25.0, 0.3, 0.6, 9.81)


def test_normal_force_is_the_spring_damper_below_ground_only():
    assert normal_force(GROUND, 0.001, -1.0) == 0.0
    assert normal_force(GROUND, 0.0, -1.0) == 0.0          # Eq. 5: z >= 0 -> 0
    assert normal_force(GROUND, -0.002, -0.01) == pytest.approx(800 * 0.002 + 25 * 0.01)
    assert normal_force(GROUND, -0.002, 0.0) == pytest.approx(1.6)


def test_rising_link_normal_force_clamped_or_literal():
    # z = -1 mm rising at 0.1 m/s: -k z - d z' = 0.8 - 2.5 < 0
    assert normal_force(GROUND, -0.001, 0.1) == 0.0
    literal = GroundParams(800.0, 25.0, 0.3, 0.6, 9.81, clamp_normal=False)
    assert normal_force(literal, -0.001, 0.1) == pytest.approx(-1.7)


def test_friction_along_and_across_a_horizontal_link():
    axis = np.array([1.0, 0.0, 0.0])
    along = friction_force(GROUND, 2.0, axis, np.array([0.5, 0.0, -0.3]))
    np.testing.assert_allclose(along, [-0.3 * 2.0 * 0.5, 0.0, 0.0])
    across = friction_force(GROUND, 2.0, axis, np.array([0.0, 0.5, 0.7]))
    np.testing.assert_allclose(across, [0.0, -0.6 * 2.0 * 0.5, 0.0])


def test_friction_is_planar_and_dissipative():
    rng = np.random.default_rng(21)
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        v = rng.normal(size=3)
        f = friction_force(GROUND, rng.uniform(0.0, 5.0), axis, v)
        assert f[2] == 0.0
        assert f @ v <= 1e-15


def test_compiled_contact_matches_reference(paper_dyn, paper_model, random_state):
    from fumsnake_dynamics.model import reference
    rng = np.random.default_rng(22)
    touching = 0
    for _ in range(20):
        q, qd = random_state(paper_model, rng, below_ground=True)
        fast = paper_dyn.terms(q, qd)
        ref = reference.terms(paper_model, q, qd)
        np.testing.assert_allclose(fast.contact, ref.contact, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast.F, ref.F, rtol=1e-11, atol=1e-11)
        touching += int(np.count_nonzero(ref.contact[:, 2]))
    assert touching > 20  # the states really exercise the contact

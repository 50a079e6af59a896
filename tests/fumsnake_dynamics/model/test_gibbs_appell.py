"""Eqs. 7-15: S of Eq. 8 differentiated numerically gives M and H; G from V; M is SPD."""

import numpy as np

from fumsnake_dynamics.model import reference


def test_dS_dqdd_is_M_qdd_plus_H(paper_model, random_state):
    """Gibbs-Appell: dS/dq'' = M q'' + H (gravity and ground enter through Gamma instead).

    S is quadratic in q'', so central differences are exact up to rounding.
    """
    model = paper_model.with_ground(enabled=False, gravity_m_s2=0.0)
    rng = np.random.default_rng(31)
    for _ in range(3):
        q, qd = random_state(model, rng)
        qdd = rng.normal(0.0, 2.0, model.n_dof)
        t = reference.terms(model, q, qd)
        h = 1e-3
        grad = np.empty(model.n_dof)
        for j in range(model.n_dof):
            e = np.zeros(model.n_dof)
            e[j] = h
            grad[j] = (reference.appell_function(model, q, qd, qdd + e)
                       - reference.appell_function(model, q, qd, qdd - e)) / (2 * h)
        np.testing.assert_allclose(grad, t.M @ qdd + t.H, rtol=1e-7, atol=1e-9)


def test_hessian_of_S_is_M(paper_model, random_state):
    model = paper_model.with_ground(enabled=False, gravity_m_s2=0.0)
    rng = np.random.default_rng(32)
    q, qd = random_state(model, rng)
    t = reference.terms(model, q, qd)
    s0 = reference.appell_function(model, q, qd, np.zeros(model.n_dof))
    h = 0.1
    hess = np.empty((model.n_dof, model.n_dof))
    for i in range(model.n_dof):
        for j in range(model.n_dof):
            ei = np.zeros(model.n_dof)
            ej = np.zeros(model.n_dof)
            ei[i] = h
            ej[j] = h
            hess[i, j] = (reference.appell_function(model, q, qd, ei + ej)
                          - reference.appell_function(model, q, qd, ei)
                          - reference.appell_function(model, q, qd, ej) + s0) / (h * h)
    np.testing.assert_allclose(hess, t.M, atol=1e-9 * np.abs(t.M).max())


def test_G_is_the_gradient_of_the_potential(paper_model, random_state):
    rng = np.random.default_rng(33)
    q, qd = random_state(paper_model, rng)
    g = reference.terms(paper_model, q, qd).G
    h = 1e-6
    grad = np.empty(paper_model.n_dof)
    for j in range(paper_model.n_dof):
        e = np.zeros(paper_model.n_dof)
        e[j] = h
        grad[j] = (reference.potential_energy(paper_model, q + e)
                   - reference.potential_energy(paper_model, q - e)) / (2 * h)
    np.testing.assert_allclose(grad, g, atol=1e-7)


def test_mass_matrix_is_symmetric_positive_definite(paper_model, random_state):
    rng = np.random.default_rng(34)
    for _ in range(10):
        q, qd = random_state(paper_model, rng)
        mass = reference.terms(paper_model, q, qd).M
        np.testing.assert_allclose(mass, mass.T, atol=1e-15)
        assert np.linalg.eigvalsh(mass).min() > 0.0


def test_kinetic_energy_is_half_qd_M_qd(paper_model, random_state):
    rng = np.random.default_rng(35)
    q, qd = random_state(paper_model, rng)
    mass = reference.terms(paper_model, q, qd).M
    assert reference.kinetic_energy(paper_model, q, qd) == __import__('pytest').approx(
        0.5 * qd @ mass @ qd, rel=1e-12)

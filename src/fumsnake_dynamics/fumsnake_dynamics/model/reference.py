"""Gibbs-Appell equations of Sect. 3.2, numpy reference: S (Eq. 8) and M, H, G, F (Eq. 15).

Written to be read beside the paper, not to be fast (hundreds of microseconds per call). The
compiled path (:mod:`fumsnake_dynamics.model.fast`) must agree with it; the tests check both, and
both against MuJoCo.

Gibbs-Appell (Eq. 7): ``dS/dq''_j = Gamma_j``. With Eq. 8 per link (in the link frame, where the
inertia ``I`` is constant)

    S_i = 1/2 m a_i . a_i + 1/2 alpha_i . I alpha_i + alpha_i . (omega_i x I omega_i),

and ``a_i = J_v q'' + (terms without q'')``, ``alpha_i = J_w q'' + (...)``, so

    dS/dq'' = sum_i  J_v^T m a_i + J_w^T (I alpha_i + omega_i x I omega_i)
            = M(q) q'' + H(q, q'),   M = sum_i m J_v^T J_v + J_w^T I J_w,

i.e. the Newton-Euler force and moment of each link projected on the joint axes. The
generalised forces are ``Gamma = -dV/dq + sum_i J_v^T F_i + tau`` (Eqs. 11-14), giving
``G = dV/dq = sum_i m g J_v[z]^T`` and ``F = -sum_i J_v^T F_i`` in Eq. 15.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fumsnake_dynamics.model.contact import contact_forces
from fumsnake_dynamics.model.kinematics import cg_jacobians, link_motion
from fumsnake_dynamics.model.robot import SnakeModel


class Terms(NamedTuple):
    """The terms of Eq. 15 at one state, plus the contact forces that made ``F``."""

    M: np.ndarray                # (n_dof, n_dof) kg, kg m, kg m^2
    H: np.ndarray                # (n_dof,) centrifugal and Coriolis
    G: np.ndarray                # (n_dof,) gravity
    F: np.ndarray                # (n_dof,) ground (normal + friction), Eq. 15's sign
    contact: np.ndarray          # (n_links, 3) ground force on each CG (world, N)


def appell_function(model: SnakeModel, q, qd, qdd) -> float:
    """Eq. 8 summed over the links (Eq. 11): the Gibbs-Appell function S (J/s^2 = W/s)."""
    motion = link_motion(model, q, qd, qdd)
    inertia = np.diag(model.inertia_cg)
    m = model.mass_kg
    s = 0.0
    for k in range(model.n_links):
        a = motion.acceleration_local[k]
        w = motion.omega_local[k]
        al = motion.alpha_local[k]
        h = inertia @ w
        s += 0.5 * m * (a @ a) + 0.5 * al @ (inertia @ al) + al @ np.cross(w, h)
    return float(s)


def potential_energy(model: SnakeModel, q, base=None) -> float:
    """V of Eq. 12 (J)."""
    motion = link_motion(model, q, np.zeros(model.n_dof), np.zeros(model.n_dof), base)
    return float(model.mass_kg * model.ground.gravity_m_s2 * motion.cg[:, 2].sum())


def kinetic_energy(model: SnakeModel, q, qd, base=None) -> float:
    """Translational plus rotational kinetic energy of the links (J)."""
    motion = link_motion(model, q, qd, np.zeros(model.n_dof), base)
    inertia = np.diag(model.inertia_cg)
    t = 0.0
    for k in range(model.n_links):
        w = motion.omega_local[k]
        t += 0.5 * model.mass_kg * motion.velocity[k] @ motion.velocity[k] + 0.5 * w @ inertia @ w
    return float(t)


def terms(model: SnakeModel, q, qd, base=None) -> Terms:
    """M, H, G, F of Eq. 15 from the link Jacobians and the Eq. 3-4 recursion."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    jv, jw = cg_jacobians(model, q, base)
    motion = link_motion(model, q, qd, np.zeros(model.n_dof), base)
    m = model.mass_kg
    inertia_local = np.diag(model.inertia_cg)
    nd = model.n_dof
    mass = np.zeros((nd, nd))
    h = np.zeros(nd)
    g = np.zeros(nd)
    gravity = model.ground.gravity_m_s2
    for k in range(model.n_links):
        rot = motion.rotation[k]
        inertia = rot @ inertia_local @ rot.T
        mass += m * jv[k].T @ jv[k] + jw[k].T @ inertia @ jw[k]
        w = motion.omega[k]
        moment = inertia @ motion.alpha[k] + np.cross(w, inertia @ w)
        h += m * jv[k].T @ motion.acceleration[k] + jw[k].T @ moment
        g += m * gravity * jv[k][2]
    forces = contact_forces(model.ground, motion.rotation, motion.cg, motion.velocity)
    f = np.zeros(nd)
    for k in range(model.n_links):
        f -= jv[k].T @ forces[k]
    return Terms(M=mass, H=h, G=g, F=f, contact=forces)

"""Kinematics of Sect. 2 (numpy reference): DH frames (Eqs. 1-2) and the recursion of Eqs. 3-4.

This is the readable reference implementation, written per frame as in the paper. The compiled
path (:mod:`fumsnake_dynamics.model.fast`) computes the same quantities in another formulation
(world-frame spatial vectors), and the tests check one against the other and against MuJoCo.

Eq. 4 as printed has two typos, corrected here to Craig's outward recursion (the paper's source):
``vel_{i+1} = R (vel_i + omega_i x P_{i+1})`` (the paper prints ``omega_i x alpha_i``) and
``acc_{i+1} = R (alpha_i x P_{i+1} + omega_i x (omega_i x P_{i+1}) + acc_i)`` (the paper prints
``alpha_i x a_{i+1}``), where ``P_{i+1}`` is frame ``i+1``'s origin in frame ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fumsnake_dynamics.model.robot import SnakeModel


def dh_transform(a: float, ca: float, sa: float, d: float, theta: float) -> np.ndarray:
    """Eq. 1: the 4x4 transform of frame i in frame i-1 (Craig's convention)."""
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def joint_transforms(model: SnakeModel, q: np.ndarray,
                     base: np.ndarray | None = None) -> list[np.ndarray]:
    """``^{i-1}_i T`` for every frame (the joints' frames, then the head tip).

    ``base``: the VSOP chart (:mod:`.chart`), a world-frame rotation applied after the slides.
    """
    out = []
    prismatic_rot = np.eye(3)
    for i, (a, ca, sa, d0, th0) in enumerate(model.dh):
        d, theta = d0, th0
        if i < model.n_dof:
            if model.prismatic[i]:
                d = d0 + q[i]
            else:
                theta = th0 + q[i]
        t = dh_transform(a, ca, sa, d, theta)
        if i < 3:
            prismatic_rot = prismatic_rot @ t[:3, :3]
        elif i == 3 and base is not None:
            chart = np.eye(4)
            chart[:3, :3] = prismatic_rot.T @ np.asarray(base, dtype=float) @ prismatic_rot
            t = chart @ t
        out.append(t)
    return out


def forward_kinematics(model: SnakeModel, q: np.ndarray,
                       base: np.ndarray | None = None) -> np.ndarray:
    """Eq. 2: world transforms ``^0_i T`` of every frame, shape ``(n_dof + 1, 4, 4)``."""
    transforms = joint_transforms(model, np.asarray(q, dtype=float), base)
    world = np.empty((len(transforms), 4, 4))
    current = np.eye(4)
    for i, t in enumerate(transforms):
        current = current @ t
        world[i] = current
    return world


@dataclass(frozen=True)
class LinkMotion:
    """Per-link world-frame kinematics at the CG (arrays have one row per link)."""

    rotation: np.ndarray          # (n, 3, 3) link frame in world
    cg: np.ndarray                # (n, 3) CG position, m
    velocity: np.ndarray          # (n, 3) CG velocity, m/s
    acceleration: np.ndarray      # (n, 3) CG acceleration, m/s^2
    omega: np.ndarray             # (n, 3) angular velocity, rad/s (world)
    alpha: np.ndarray             # (n, 3) angular acceleration, rad/s^2 (world)
    omega_local: np.ndarray       # (n, 3) the same in the link frame
    alpha_local: np.ndarray       # (n, 3)
    acceleration_local: np.ndarray  # (n, 3) CG acceleration in the link frame


def link_motion(model: SnakeModel, q, qd, qdd, base=None) -> LinkMotion:
    """Eqs. 3-4: outward recursion of angular/linear velocity and acceleration, frame by frame.

    Quantities of frame ``i`` are expressed in frame ``i`` (as in Craig), then rotated to world.
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    qdd = np.asarray(qdd, dtype=float)
    transforms = joint_transforms(model, q, base)
    z = np.array([0.0, 0.0, 1.0])
    omega = np.zeros(3)
    alpha = np.zeros(3)
    vel = np.zeros(3)
    acc = np.zeros(3)
    world = np.eye(4)
    frames = {}
    for i in range(model.n_dof):
        t = transforms[i]
        r_t = t[:3, :3].T  # ^{i+1}_i R
        p = t[:3, 3]       # origin of frame i+1 in frame i
        if model.prismatic[i]:
            # Eq. 3 (with the transport terms, zero here because the VSOP's prismatic frames
            # do not rotate: omega = alpha = 0 before the first revolute joint)
            new_omega = r_t @ omega
            new_alpha = r_t @ alpha
            new_vel = r_t @ (vel + np.cross(omega, p)) + qd[i] * z
            new_acc = (r_t @ (np.cross(alpha, p) + np.cross(omega, np.cross(omega, p)) + acc)
                       + 2.0 * np.cross(new_omega, qd[i] * z) + qdd[i] * z)
        else:
            # Eq. 4 (corrected, see the module docstring)
            new_omega = r_t @ omega + qd[i] * z
            new_alpha = r_t @ alpha + np.cross(r_t @ omega, qd[i] * z) + qdd[i] * z
            new_vel = r_t @ (vel + np.cross(omega, p))
            new_acc = r_t @ (np.cross(alpha, p) + np.cross(omega, np.cross(omega, p)) + acc)
        omega, alpha, vel, acc = new_omega, new_alpha, new_vel, new_acc
        world = world @ t
        frames[i] = (world.copy(), omega, alpha, vel, acc)
    n = model.n_links
    out = {key: np.empty((n, 3)) for key in ('cg', 'v', 'a', 'w', 'al', 'wl', 'all', 'al_cg')}
    rotation = np.empty((n, 3, 3))
    c_local = np.array([0.5 * model.length_m, 0.0, 0.0])
    for k, f in enumerate(model.link_frames):
        t_world, w, al, v, a = frames[int(f)]
        rot = t_world[:3, :3]
        v_cg = v + np.cross(w, c_local)
        a_cg = a + np.cross(al, c_local) + np.cross(w, np.cross(w, c_local))
        rotation[k] = rot
        out['cg'][k] = t_world[:3, 3] + rot @ c_local
        out['v'][k] = rot @ v_cg
        out['a'][k] = rot @ a_cg
        out['w'][k] = rot @ w
        out['al'][k] = rot @ al
        out['wl'][k] = w
        out['all'][k] = al
        out['al_cg'][k] = a_cg
    return LinkMotion(rotation=rotation, cg=out['cg'], velocity=out['v'],
                      acceleration=out['a'], omega=out['w'], alpha=out['al'],
                      omega_local=out['wl'], alpha_local=out['all'],
                      acceleration_local=out['al_cg'])


def cg_jacobians(model: SnakeModel, q, base=None) -> tuple[np.ndarray, np.ndarray]:
    """Geometric CG Jacobians of every link: linear and angular, each ``(n, 3, n_dof)``.

    Column ``j`` of a link's Jacobian is ``z_j x (p_cg - o_j)`` (revolute) or ``z_j``
    (prismatic) for every joint ``j`` inboard of the link, zero otherwise.
    """
    world = forward_kinematics(model, q, base)
    n, nd = model.n_links, model.n_dof
    jv = np.zeros((n, 3, nd))
    jw = np.zeros((n, 3, nd))
    c_local = np.array([0.5 * model.length_m, 0.0, 0.0, 1.0])
    for k, f in enumerate(model.link_frames):
        cg = (world[f] @ c_local)[:3]
        for j in range(int(f) + 1):
            axis = world[j][:3, 2]
            if model.prismatic[j]:
                jv[k, :, j] = axis
            else:
                jv[k, :, j] = np.cross(axis, cg - world[j][:3, 3])
                jw[k, :, j] = axis
    return jv, jw

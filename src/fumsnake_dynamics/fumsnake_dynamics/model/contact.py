"""Ground contact of Sect. 3.1 (numpy reference): Eq. 5 normal force, Eq. 6 viscous friction.

Readings of the paper made here (documented in docs/dynamics.md):

- Eq. 5 acts at each link's CG when ``z_cg < 0``: ``N = -k z - d z'``. The literal formula lets
  N go negative (the damper pulling the link down while it rises). With ``clamp_normal`` (the
  default) N is clipped at zero: the ground cannot pull, and Eq. 6 with N < 0 would push the link
  along its velocity (friction feeding energy in).
- Eq. 6 friction is a ground-plane force from the in-plane CG velocity ``P v`` (``P`` removes the
  vertical component, which belongs to the damper of Eq. 5). It splits that velocity along and
  across the link: ``F = -N P (C_t e e^T + C_n (I - e e^T)) P v``, ``e`` the link axis. For a
  horizontal link this is exactly Eq. 6 with the tangential/normal split in the ground plane; for
  a tilted link it blends smoothly towards isotropic ``C_n`` (vertical link), never singular, and
  always dissipative (the matrix is symmetric positive semi-definite).
- Beyond the paper (``GroundParams.friction``): a regularised Coulomb term with the same split,
  ``F = -N P (mu_t e e^T + mu_n (I - e e^T)) P v / sqrt(|P v|^2 + eps^2)``, i.e. ``mu N`` in
  the direction opposite to the sliding once ``|P v| >> eps``, fading linearly to zero below
  ``eps`` (smooth, so the integrator and the identification's Jacobian see no switch);
  ``both`` sums the two laws. Also dissipative.
"""

from __future__ import annotations

import numpy as np

from fumsnake_dynamics.model.robot import GroundParams


def normal_force(ground: GroundParams, z_m: float, vz_m_s: float) -> float:
    """Eq. 5: the ground's vertical force on a CG at height ``z_m`` moving at ``vz_m_s`` (N)."""
    if not ground.enabled or z_m >= 0.0:
        return 0.0
    n = -ground.stiffness_n_m * z_m - ground.damping_n_s_m * vz_m_s
    return max(n, 0.0) if ground.clamp_normal else n


def friction_force(ground: GroundParams, normal_n: float, axis: np.ndarray,
                   velocity: np.ndarray) -> np.ndarray:
    """Eq. 6 (viscous) and/or the regularised Coulomb term: anisotropic friction on a link
    (world frame, N); zero z component."""
    if normal_n == 0.0:
        return np.zeros(3)
    e = np.asarray(axis, dtype=float)
    v_plane = np.array([velocity[0], velocity[1], 0.0])
    v_t = e * (e @ v_plane)
    v_n = v_plane - v_t
    c_t, c_n = ground.viscous
    force = -normal_n * (c_t * v_t + c_n * v_n)
    mu_t, mu_n = ground.coulomb
    if mu_t or mu_n:
        scale = 1.0 / np.sqrt(v_plane @ v_plane + ground.coulomb_regularisation_m_s ** 2)
        force -= normal_n * scale * (mu_t * v_t + mu_n * v_n)
    force[2] = 0.0
    return force


def contact_forces(ground: GroundParams, rotation: np.ndarray, cg: np.ndarray,
                   velocity: np.ndarray) -> np.ndarray:
    """Eqs. 5-6 for every link: the resultant force ``F_i`` at each CG, shape ``(n, 3)``."""
    forces = np.zeros((len(cg), 3))
    for k in range(len(cg)):
        n = normal_force(ground, cg[k, 2], velocity[k, 2])
        forces[k] = friction_force(ground, n, rotation[k][:, 0], velocity[k])
        forces[k, 2] = n
    return forces

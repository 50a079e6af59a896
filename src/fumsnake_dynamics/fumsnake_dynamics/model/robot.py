"""The model's parameters: the DH table of Table 1 generalised to n links, link inertia, ground.

Generalised coordinates, in the paper's order (Table 1, Fig. 1b), for a robot of ``n`` links:

======  =========  ==========================================================================
index   paper      meaning
======  =========  ==========================================================================
0       q(1)       VSOP prismatic along world z (m)  (row 1: alpha_0 = 0, d_1 = q1)
1       q(2)       VSOP prismatic along world y (m)  (row 2: alpha_1 = -90, theta_2 = -90)
2       q(3)       VSOP prismatic along world x (m)  (row 3)
3       q(4)       VSOP revolute about world z (yaw of the tail link, rad)
4       q(5)       VSOP revolute about the yawed x axis (roll of the tail link, rad)
5       q(6)       VSOP revolute about the rolled y axis (pitch of the tail link, rad)
6+2k    q(7+2k)    joint<k+1>_h: a = L, alpha = +90 (bends in the ground plane when straight)
7+2k    q(8+2k)    joint<k+1>_v: a = 0, alpha = -90 (bends out of the ground plane)
======  =========  ==========================================================================

Frames follow Craig's (modified) DH convention of Eq. 1:
``T = Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Rot_z(theta_i) Trans_z(d_i)``. Link ``k`` (1 = tail)
is rigidly attached to frame ``6 + 2(k-1)`` of the paper (0-based frame index ``5 + 2(k-1)``),
lies along that frame's x axis from its origin to ``x = L``, and has its CG at ``x = L / 2``. At
q = 0 the robot lies straight along world +x with the tail at the origin.

This module never imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from fumsnake_description.robot_config import (
    DEFAULT_COULOMB_COEFFICIENT,
    DEFAULT_COULOMB_REGULARISATION_M_S,
    DEFAULT_FRICTION_LAW,
    FRICTION_LAWS,
)

VSOP_NAMES = ('vsop_z', 'vsop_y', 'vsop_x', 'vsop_yaw', 'vsop_roll', 'vsop_pitch')
VSOP_UNITS = ('m', 'm', 'm', 'rad', 'rad', 'rad')
N_VSOP = 6

_HALF_PI = math.pi / 2.0


def _exact_cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin with exact 0 / +-1 at multiples of 90 degrees (the DH table's constants)."""
    c, s = math.cos(angle), math.sin(angle)
    return (round(c) if abs(c - round(c)) < 1e-12 else c,
            round(s) if abs(s - round(s)) < 1e-12 else s)


def dh_table(n_links: int, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Table 1 generalised to ``n_links``.

    Returns:
        ``(dh, prismatic)``: ``dh`` has one row per frame (``6 + 2(n-1)`` joint frames and the
        head tip frame) with columns ``a_{i-1}, cos(alpha_{i-1}), sin(alpha_{i-1}), d_i
        (constant part), theta_i (constant part)``; ``prismatic[j]`` is 1 for a prismatic
        joint ``j`` (its variable is ``d``), 0 for a revolute one (its variable adds to theta).
    """
    if n_links < 2:
        raise ValueError(f'a snake needs at least 2 links, got {n_links}')
    rows = [
        # a,        alpha,      d, theta0,     prismatic   (Table 1, rows 1-6)
        (0.0, 0.0, 0.0, 0.0, 1),
        (0.0, -_HALF_PI, 0.0, -_HALF_PI, 1),
        (0.0, -_HALF_PI, 0.0, -_HALF_PI, 1),
        (0.0, -_HALF_PI, 0.0, 0.0, 0),
        (0.0, _HALF_PI, 0.0, _HALF_PI, 0),
        (0.0, _HALF_PI, 0.0, _HALF_PI, 0),
    ]
    for _ in range(n_links - 1):
        rows.append((length_m, _HALF_PI, 0.0, 0.0, 0))   # joint<k>_h (rows 7, 9, ...)
        rows.append((0.0, -_HALF_PI, 0.0, 0.0, 0))       # joint<k>_v (rows 8, 10, ...)
    rows.append((length_m, _HALF_PI, 0.0, 0.0, 0))       # head tip frame (row 17), no joint
    dh = np.empty((len(rows), 5))
    prismatic = np.zeros(len(rows) - 1, dtype=np.int64)
    for i, (a, alpha, d, theta0, prism) in enumerate(rows):
        ca, sa = _exact_cos_sin(alpha)
        dh[i] = (a, ca, sa, d, theta0)
        if i < len(rows) - 1:
            prismatic[i] = prism
    return dh, prismatic


@dataclass(frozen=True)
class GroundParams:
    """Eq. 5-6 constants and gravity (SI). ``enabled=False`` removes contact and friction.

    ``friction`` selects the friction law (:data:`FRICTION_LAWS`): the paper's viscous Eq. 6
    (``C N v``), a regularised Coulomb term ``mu N v / sqrt(|v|^2 + eps^2)`` with the same
    along / across split, or both summed. The coefficients of the law not selected are ignored.
    """

    stiffness_n_m: float
    damping_n_s_m: float
    friction_tangential_s_m: float
    friction_normal_s_m: float
    gravity_m_s2: float
    enabled: bool = True
    clamp_normal: bool = True  # N >= 0: the ground pushes, never pulls (see docs/dynamics.md)
    friction: str = DEFAULT_FRICTION_LAW
    coulomb_tangential: float = DEFAULT_COULOMB_COEFFICIENT
    coulomb_normal: float = DEFAULT_COULOMB_COEFFICIENT
    coulomb_regularisation_m_s: float = DEFAULT_COULOMB_REGULARISATION_M_S

    def __post_init__(self):
        for name in ('stiffness_n_m', 'damping_n_s_m', 'friction_tangential_s_m',
                     'friction_normal_s_m', 'gravity_m_s2', 'coulomb_tangential',
                     'coulomb_normal'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value}')
        if self.friction not in FRICTION_LAWS:
            raise ValueError(f'friction must be one of {FRICTION_LAWS}, got {self.friction!r}')
        eps = self.coulomb_regularisation_m_s
        if not (math.isfinite(eps) and eps > 0.0):
            raise ValueError(f'coulomb_regularisation_m_s must be finite and > 0, got {eps}')

    @property
    def viscous(self) -> tuple[float, float]:
        """``(C_t, C_n)`` in effect (s/m): zero unless the law includes the viscous term."""
        if self.friction == 'coulomb':
            return 0.0, 0.0
        return self.friction_tangential_s_m, self.friction_normal_s_m

    @property
    def coulomb(self) -> tuple[float, float]:
        """``(mu_t, mu_n)`` in effect: zero unless the law includes the Coulomb term."""
        if self.friction == 'viscous':
            return 0.0, 0.0
        return self.coulomb_tangential, self.coulomb_normal


@dataclass(frozen=True)
class SnakeModel:
    """Everything the equations of motion need, in SI units. Build with :meth:`from_config`."""

    n_links: int
    length_m: float
    mass_kg: float
    radius_m: float
    ground: GroundParams
    joint_names: tuple[str, ...]
    dh: np.ndarray = field(repr=False, compare=False)
    prismatic: np.ndarray = field(repr=False, compare=False)

    @classmethod
    def build(cls, *, n_links: int, length_m: float, mass_kg: float, radius_m: float,
              ground: GroundParams, joint_names: tuple[str, ...] | None = None) -> SnakeModel:
        for name, value in (('length_m', length_m), ('mass_kg', mass_kg)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value}')
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise ValueError(f'radius_m must be > 0 (a zero axial inertia makes the straight '
                             f'chain singular), got {radius_m}')
        if joint_names is None:
            joint_names = tuple(f'joint{i}_{ax}' for i in range(1, n_links) for ax in 'hv')
        if len(joint_names) != 2 * (n_links - 1):
            raise ValueError(f'{n_links} links need {2 * (n_links - 1)} joint names, '
                             f'got {len(joint_names)}')
        dh, prismatic = dh_table(n_links, length_m)
        dh.setflags(write=False)
        prismatic.setflags(write=False)
        return cls(n_links=n_links, length_m=length_m, mass_kg=mass_kg, radius_m=radius_m,
                   ground=ground, joint_names=tuple(joint_names), dh=dh, prismatic=prismatic)

    @classmethod
    def from_config(cls, config, *, contact: bool = True, clamp_normal: bool = True,
                    gravity: bool = True) -> SnakeModel:
        """From a :class:`fumsnake_description.robot_config.RobotConfig`."""
        g = config.ground
        ground = GroundParams(
            stiffness_n_m=g.stiffness_n_m, damping_n_s_m=g.damping_n_s_m,
            friction_tangential_s_m=g.friction_tangential_s_m,
            friction_normal_s_m=g.friction_normal_s_m,
            gravity_m_s2=g.gravity_m_s2 if gravity else 0.0,
            enabled=contact, clamp_normal=clamp_normal, friction=g.friction,
            coulomb_tangential=g.coulomb_tangential, coulomb_normal=g.coulomb_normal,
            coulomb_regularisation_m_s=g.coulomb_regularisation_m_s)
        return cls.build(n_links=config.links.count, length_m=config.links.length_m,
                         mass_kg=config.links.mass_kg, radius_m=config.links.radius_m,
                         ground=ground, joint_names=config.joint_names)

    def with_ground(self, **changes) -> SnakeModel:
        """A copy with some ground fields changed (e.g. ``enabled=False``, ``gravity_m_s2=0``)."""
        fields_ = {f: getattr(self.ground, f) for f in self.ground.__dataclass_fields__}
        fields_.update(changes)
        return SnakeModel.build(n_links=self.n_links, length_m=self.length_m,
                                mass_kg=self.mass_kg, radius_m=self.radius_m,
                                ground=GroundParams(**fields_), joint_names=self.joint_names)

    @property
    def n_dof(self) -> int:
        return N_VSOP + self.n_joints

    @property
    def n_joints(self) -> int:
        return 2 * (self.n_links - 1)

    @property
    def link_frames(self) -> np.ndarray:
        """0-based frame index of each link (paper frames 6, 8, ..., 6 + 2(n-1))."""
        return np.arange(self.n_links, dtype=np.int64) * 2 + 5

    @property
    def inertia_cg(self) -> np.ndarray:
        """Principal inertia of a link about its CG in its own frame (solid cylinder along x)."""
        m, r, length = self.mass_kg, self.radius_m, self.length_m
        axial = 0.5 * m * r * r
        transverse = m * (3.0 * r * r + length * length) / 12.0
        return np.array([axial, transverse, transverse])

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return VSOP_NAMES + self.joint_names

"""An MJCF (MuJoCo) description of the same multibody, for cross-checks and benchmarks.

Built from the DH frames at q = 0 only: every DH joint becomes a MuJoCo joint about (or along) its
frame's z axis, the VSOP's six joints and each universal joint's two joints in the body they
move, in DH order, so MuJoCo's ``qpos`` / ``qvel`` equal ``q`` / ``q'`` here. MuJoCo then composes
the motion itself (a product of exponentials), independently of the DH recursion. Contact is
disabled; gravity is the model's. The inertia is given explicitly (no geoms are needed).

This module only writes text; it does not import mujoco.
"""

from __future__ import annotations

import numpy as np

from fumsnake_dynamics.model.kinematics import forward_kinematics
from fumsnake_dynamics.model.robot import N_VSOP, VSOP_NAMES, SnakeModel


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    m = np.asarray(rot, dtype=float)
    trace = np.trace(m)
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        quat = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        quat = [0.0, 0.0, 0.0, 0.0]
        quat[0] = (m[k, j] - m[j, k]) / s
        quat[1 + i] = 0.25 * s
        quat[1 + j] = (m[j, i] + m[i, j]) / s
        quat[1 + k] = (m[k, i] + m[i, k]) / s
    quat = np.array(quat)
    return quat / np.linalg.norm(quat)


def _fmt(values) -> str:
    return ' '.join(repr(float(v)) for v in values)


def mjcf_string(model: SnakeModel) -> str:
    """The MJCF text of ``model`` (one body per link, joints in DH order)."""
    world = forward_kinematics(model, np.zeros(model.n_dof))
    names = model.coordinate_names
    inertia = model.inertia_cg
    lines = [
        f'<mujoco model="fumsnake_{model.n_links}_links">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option gravity="0 0 {-model.ground.gravity_m_s2!r}" timestep="0.001">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <worldbody>',
    ]
    parent = np.eye(4)
    indent = '    '
    for k, frame in enumerate(model.link_frames):
        body = world[frame]
        rel = np.linalg.solve(parent, body)
        lines.append(f'{indent}<body name="link{k + 1}" pos="{_fmt(rel[:3, 3])}" '
                     f'quat="{_fmt(rotation_to_quaternion(rel[:3, :3]))}">')
        first = 0 if k == 0 else N_VSOP + 2 * (k - 1)
        for j in range(first, int(frame) + 1):
            axis = body[:3, :3].T @ world[j][:3, 2]
            anchor = body[:3, :3].T @ (world[j][:3, 3] - body[:3, 3])
            kind = 'slide' if model.prismatic[j] else 'hinge'
            lines.append(f'{indent}  <joint name="{names[j]}" type="{kind}" '
                         f'pos="{_fmt(anchor)}" axis="{_fmt(axis)}" limited="false"/>')
        lines.append(f'{indent}  <inertial pos="{model.length_m / 2!r} 0 0" '
                     f'mass="{model.mass_kg!r}" diaginertia="{_fmt(inertia)}"/>')
        parent = body
        indent += '  '
    for _ in range(model.n_links):
        indent = indent[:-2]
        lines.append(f'{indent}</body>')
    lines += ['  </worldbody>', '</mujoco>', '']
    return '\n'.join(lines)


__all__ = ['VSOP_NAMES', 'mjcf_string', 'rotation_to_quaternion']

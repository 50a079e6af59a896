"""Where the modelled body is: link poses and the tail link's motion (pure: no rclpy).

World frame = the model's ground frame (``odom``: x, y on the ground, z up, REP-103). Link ``k``
(1 = tail) lies along its frame's x axis from its origin (the joint at its tail end) to
``x = length``; ``link1``'s frame is the virtual base (the tail link carried by the VSOP).

:func:`body_pose` and :class:`TailPose` are the numpy versions; :class:`CompiledPoses` computes
what the node publishes (odometry, link markers) in compiled code into kept arrays, checked
against them by the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from numba import njit
import numpy as np

from fumsnake_dynamics.model import fast
from fumsnake_dynamics.model.chart import angular_velocity, rotation_zxy
from fumsnake_dynamics.model.kinematics import forward_kinematics
from fumsnake_dynamics.model.robot import SnakeModel


def quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix (w >= 0)."""
    m = np.asarray(rot, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                      (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0.0 else -q


#: Rotation taking a cylinder's z axis (rviz/Foxglove CYLINDER) onto a link's x axis.
_Z_TO_X = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class BodyPose:
    """The body at one state, in the world (odom) frame."""

    link_rotations: np.ndarray     # (n_links, 3, 3)
    link_origins: np.ndarray       # (n_links, 3) m: the joint at each link's tail end
    link_centres: np.ndarray       # (n_links, 3) m: each link's CG
    tail_linear_velocity: np.ndarray   # (3,) m/s of link1's origin, world frame
    tail_angular_velocity: np.ndarray  # (3,) rad/s of link1, world frame

    def cylinder_orientations(self) -> np.ndarray:
        """Quaternions (x, y, z, w) of cylinders whose z axis lies along each link."""
        return np.array([quaternion(r @ _Z_TO_X) for r in self.link_rotations])

    def tail_twist_in_link1(self) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) velocity of link1 expressed in link1's frame (nav_msgs/Odometry
        puts the twist in ``child_frame_id``)."""
        r = self.link_rotations[0]
        return r.T @ self.tail_linear_velocity, r.T @ self.tail_angular_velocity


def body_pose(model: SnakeModel, q: np.ndarray, qd: np.ndarray,
              base: np.ndarray | None = None) -> BodyPose:
    """Link poses and the tail's motion at ``(q, qd)`` (VSOP chart ``base``, None = paper's)."""
    world = forward_kinematics(model, q, base)[model.link_frames]
    rot = world[:, :3, :3].copy()
    origins = world[:, :3, 3].copy()
    centres = origins + 0.5 * model.length_m * rot[:, :, 0]
    chart = np.eye(3) if base is None else np.asarray(base, dtype=float)
    linear = np.array([qd[2], qd[1], qd[0]])   # VSOP slides: q1 along z, q2 along y, q3 along x
    angular = angular_velocity(chart, q[3:6], qd[3:6])
    return BodyPose(rot, origins, centres, linear, angular)


class TailPose:
    """The tail link's (``link1``, the virtual base's) pose and twist, cheaply: without the
    whole chain's kinematics (``R = B Rz(q4) Rx(q5) Ry(q6) R(0)``, origin = the VSOP slides)."""

    def __init__(self, model: SnakeModel):
        zero = np.zeros(model.n_dof)
        self._r0 = forward_kinematics(model, zero)[model.link_frames[0], :3, :3].copy()

    def __call__(self, q, qd, base=None) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
        """``(position, rotation, linear, angular)``; velocities in link1's frame."""
        chart = np.eye(3) if base is None else np.asarray(base, dtype=float)
        rot = chart @ rotation_zxy(q[3], q[4], q[5]) @ self._r0
        position = np.array([q[2], q[1], q[0]])
        linear = np.array([qd[2], qd[1], qd[0]])
        angular = angular_velocity(chart, q[3:6], qd[3:6])
        return position, rot, rot.T @ linear, rot.T @ angular


@njit(cache=True)
def _quaternion_into(m, out, at):
    """:func:`quaternion` of the 3x3 ``m`` into ``out[at:at + 4]``."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x = (m[2, 1] - m[1, 2]) / s
        y = (m[0, 2] - m[2, 0]) / s
        z = (m[1, 0] - m[0, 1]) / s
        w = 0.25 * s
    else:
        i = 0
        if m[1, 1] > m[i, i]:
            i = 1
        if m[2, 2] > m[i, i]:
            i = 2
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = np.empty(3)
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        x, y, z = v[0], v[1], v[2]
        w = (m[k, j] - m[j, k]) / s
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        norm = -norm
    out[at] = x / norm
    out[at + 1] = y / norm
    out[at + 2] = z / norm
    out[at + 3] = w / norm


@njit(cache=True)
def _matmul3(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True)
def _tail_into(q, qd, base, r0, work, out):
    """:class:`TailPose` into ``out`` (13,): position, quaternion (x, y, z, w), linear and
    angular velocity in link1's frame. ``work``: (3, 3, 3) scratch."""
    cz, sz = math.cos(q[3]), math.sin(q[3])
    cx, sx = math.cos(q[4]), math.sin(q[4])
    cy, sy = math.cos(q[5]), math.sin(q[5])
    a, b, m = work[0], work[1], work[2]
    # Rz(yaw) Rx(roll) Ry(pitch)
    a[0, 0], a[0, 1], a[0, 2] = cz * cy - sz * sx * sy, -sz * cx, cz * sy + sz * sx * cy
    a[1, 0], a[1, 1], a[1, 2] = sz * cy + cz * sx * sy, cz * cx, sz * sy - cz * sx * cy
    a[2, 0], a[2, 1], a[2, 2] = -cx * sy, sx, cx * cy
    _matmul3(base, a, b)
    _matmul3(b, r0, m)
    out[0], out[1], out[2] = q[2], q[1], q[0]
    _quaternion_into(m, out, 3)
    # world angular velocity: base (z qd4 + Rz e_x qd5 + Rz Rx e_y qd6)
    lx = cz * qd[4] - sz * cx * qd[5]
    ly = sz * qd[4] + cz * cx * qd[5]
    lz = qd[3] + sx * qd[5]
    wx = base[0, 0] * lx + base[0, 1] * ly + base[0, 2] * lz
    wy = base[1, 0] * lx + base[1, 1] * ly + base[1, 2] * lz
    wz = base[2, 0] * lx + base[2, 1] * ly + base[2, 2] * lz
    vx, vy, vz = qd[2], qd[1], qd[0]
    for i in range(3):   # R^T v, R^T w
        out[7 + i] = m[0, i] * vx + m[1, i] * vy + m[2, i] * vz
        out[10 + i] = m[0, i] * wx + m[1, i] * wy + m[2, i] * wz


@njit(cache=True)
def _links_into(dh, prism, link_frames, q, base, half_length, rot, pos, work, out):
    """Every link's CG and the quaternion of a cylinder along it into ``out`` (n_links, 7)."""
    fast.frames(dh, prism, q, rot, pos, base)
    for k in range(link_frames.shape[0]):
        f = link_frames[k]
        for i in range(3):
            out[k, i] = pos[f, i] + half_length * rot[f, i, 0]
            # R @ _Z_TO_X: columns (-R e_z, R e_y, R e_x)
            work[i, 0] = -rot[f, i, 2]
            work[i, 1] = rot[f, i, 1]
            work[i, 2] = rot[f, i, 0]
        _quaternion_into(work, out[k], 3)


class CompiledPoses:
    """The node's poses in compiled code, into arrays kept between calls (read them before the
    next call). Same results as :class:`TailPose` and :func:`body_pose` (tested)."""

    def __init__(self, model: SnakeModel):
        self._identity = np.eye(3)
        self._r0 = np.ascontiguousarray(TailPose(model)._r0)
        self._dh = np.ascontiguousarray(model.dh)
        self._prism = np.ascontiguousarray(model.prismatic)
        self._lf = np.ascontiguousarray(model.link_frames)
        self._half_length = 0.5 * model.length_m
        self._rot = np.zeros((model.dh.shape[0], 3, 3))
        self._pos = np.zeros((model.dh.shape[0], 3))
        self._work = np.zeros((3, 3, 3))
        self.tail_out = np.zeros(13)
        self.links_out = np.zeros((model.n_links, 7))

    def tail(self, q: np.ndarray, qd: np.ndarray, base=None) -> np.ndarray:
        """link1's pose and twist: ``[x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz]``,
        the velocities in link1's frame (as :class:`TailPose`)."""
        _tail_into(q, qd, self._identity if base is None else base, self._r0, self._work,
                   self.tail_out)
        return self.tail_out

    def links(self, q: np.ndarray, base=None) -> np.ndarray:
        """``(n_links, 7)``: each link's CG and its cylinder quaternion (x, y, z, w), as
        ``body_pose(...).link_centres`` and ``.cylinder_orientations()``."""
        _links_into(self._dh, self._prism, self._lf, q,
                    self._identity if base is None else base, self._half_length, self._rot,
                    self._pos, self._work[0], self.links_out)
        return self.links_out

"""Where the modelled body is: link poses and the tail link's motion (pure: no rclpy).

World frame = the model's ground frame (``odom``: x, y on the ground, z up, REP-103). Link ``k``
(1 = tail) lies along its frame's x axis from its origin (the joint at its tail end) to
``x = length``; ``link1``'s frame is the virtual base (the tail link carried by the VSOP).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

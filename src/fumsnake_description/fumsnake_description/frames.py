"""TF frames of the stack: names and the fixed offsets between the link frames (pure: no rclpy).

The robot description's frames (:mod:`fumsnake_description.urdf`): ``link<k>`` is the REP-103
body frame at link ``k``'s centre; the dynamics model computes the DH frame ``link<k>_dh`` (origin
at the tail-end joint, y down, z left at the zero pose) and the plant (MuJoCo) a REP-103 frame at
the tail-end joint. Both are ``link<k>`` moved back by half a link; the DH one also turned by
-90° about x:

- ``link<k>`` = ``link<k>_dh`` · Trans_x(L/2) · Rot_x(+90°)      (:func:`link_from_dh`)
- ``link<k>`` = ``tail-end joint frame`` · Trans_x(L/2)          (:func:`link_from_tail_joint`)

TF trees: the robot's ``odom → link1`` (dynamics_node, from the model's odometry) with
``link1 → ...`` (robot_state_publisher, from the URDF and ``/joint_states``); the simulated
robot's ground truth (the plant node) ``world → plant/link<k>`` and the static ``world → odom``
at the start pose, where the model's odometry starts.

Quaternions are (x, y, z, w), as in geometry_msgs.
"""

from __future__ import annotations

import math

import numpy as np

ODOM_FRAME = 'odom'
WORLD_FRAME = 'world'
#: Prefix of the plant's ground-truth frames (``plant/link1`` ...).
PLANT_PREFIX = 'plant/'

_S = math.sqrt(0.5)
#: Rot_x(+90°) as a quaternion (x, y, z, w).
ROT_X_90 = (_S, 0.0, 0.0, _S)


def quaternion_multiply(a, b) -> tuple[float, float, float, float]:
    """``a ⊗ b`` (rotate by ``b`` in ``a``'s frame), both (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def x_axis(q) -> tuple[float, float, float]:
    """The x axis of the frame of quaternion ``q`` (x, y, z, w): the rotation matrix's column 0."""
    x, y, z, w = q
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * w), 2.0 * (x * z - y * w))


def link_from_tail_joint(position, quaternion, length_m: float):
    """``link<k>`` (position, quaternion) from the REP-103 frame at its tail-end joint."""
    ax = x_axis(quaternion)
    half = 0.5 * length_m
    return (tuple(float(p + half * a) for p, a in zip(position, ax, strict=True)),
            tuple(float(v) for v in quaternion))


def link_from_dh(position, quaternion, length_m: float):
    """``link<k>`` (position, quaternion) from the dynamics model's DH frame ``link<k>_dh``."""
    centre, _ = link_from_tail_joint(position, quaternion, length_m)   # DH x = link x
    return centre, quaternion_multiply(quaternion, ROT_X_90)


def ground_pose(x_m: float, y_m: float, yaw_rad: float):
    """(position, quaternion) of a frame on the ground at (x, y), turned by ``yaw`` about z."""
    return (float(x_m), float(y_m), 0.0), (0.0, 0.0, math.sin(yaw_rad / 2),
                                          math.cos(yaw_rad / 2))


def plant_frame(link: str) -> str:
    """The plant's ground-truth frame of a robot link (``plant/link1``)."""
    return PLANT_PREFIX + link


def as_matrix(position, quaternion) -> np.ndarray:
    """4x4 homogeneous transform of (position, quaternion x, y, z, w)."""
    x, y, z, w = quaternion
    t = np.eye(4)
    t[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    t[:3, 3] = position
    return t

"""VSOP charts: keep the orientation coordinates away from their gimbal lock.

The paper's VSOP orientation (q4, q5, q6) is a product of rotations about the world z, x and y
axes, ``R_tail = Rz(q4) Rx(q5) Ry(q6) R_tail(0)``, singular at roll ``q5 = +/-90 deg``, where the
VSOP block of M loses rank. A *chart* is a constant rotation ``B`` inserted between the VSOP's
slides and its hinges: ``R_tail = B Rz(q4) Rx(q5) Ry(q6) R_tail(0)``; ``B = I`` is the paper's
VSOP. The physics does not depend on the chart (ground and gravity are world-fixed; the slides
stay along world z, y, x); only the meaning of (q4, q5, q6) does. When the roll exceeds a
threshold the integrator re-charts: ``B' = B Rz Rx Ry``, angles 0, rates from the same angular
velocity, so the orientation coordinates never approach the singularity.

Outputs (CSV, look-ahead) are converted back to the paper's chart (``B = I``) with
:func:`paper_angles`, which is well defined except exactly at roll = +/-90 deg.
"""

from __future__ import annotations

import math

import numpy as np

#: Re-chart when |roll| exceeds this (rad). The paper's sidewinding case stays below 55 deg.
DEFAULT_RECHART_ROLL_RAD = math.radians(60.0)


def rotation_zxy(yaw: float, roll: float, pitch: float) -> np.ndarray:
    """``Rz(yaw) Rx(roll) Ry(pitch)``."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cx, sx = math.cos(roll), math.sin(roll)
    cy, sy = math.cos(pitch), math.sin(pitch)
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return rz @ rx @ ry


def angles_zxy(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_zxy` (roll in [-90, 90] deg)."""
    roll = math.asin(max(-1.0, min(1.0, rot[2, 1])))
    pitch = math.atan2(-rot[2, 0], rot[2, 2])
    yaw = math.atan2(-rot[0, 1], rot[1, 1])
    return np.array([yaw, roll, pitch])


def angular_velocity(base: np.ndarray, angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """World angular velocity of the tail link from the VSOP angles and their rates."""
    yaw, roll, _ = angles
    rz = rotation_zxy(yaw, 0.0, 0.0)
    rzx = rotation_zxy(yaw, roll, 0.0)
    local = (np.array([0.0, 0.0, 1.0]) * rates[0] + rz[:, 0] * rates[1]
             + rzx[:, 1] * rates[2])
    return base @ local


def rechart(base: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same physical VSOP state in the chart centred on the current orientation.

    Args:
        base: the current chart.
        y: VSOP state ``(q_vsop, q'_vsop)`` in that chart (12,).

    Returns:
        ``(new_base, new_y)`` with the new angles zero.
    """
    angles, rates = y[3:6], y[9:12]
    new_base = base @ rotation_zxy(*angles)
    omega = new_base.T @ angular_velocity(base, angles, rates)
    new_y = y.copy()
    new_y[3:6] = 0.0
    new_y[9:12] = (omega[2], omega[0], omega[1])  # about z, x, y of the new chart
    return new_base, new_y


def paper_angles(base: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The orientation angles in the paper's chart (``B = I``)."""
    if np.array_equal(base, np.eye(3)):
        return np.asarray(angles, dtype=float).copy()
    return angles_zxy(base @ rotation_zxy(*angles))

"""The paper's Eq. 20 travelling waves, with exact first and second time derivatives.

For a robot with ``n`` universal joints (``i = 1 .. n``, 1 at the tail) the relative joint angles
are

    phi_h^i(t) = alpha_h sin(omega_h t + (i - 1) beta_h) + gamma_h
    phi_v^i(t) = alpha_v sin(omega_v t + (i - 1) beta_v + delta) + gamma_v

``delta`` (``phase_hv_rad``) is this stack's one addition: the phase of the vertical wave relative
to the horizontal one. The paper's Eq. 20 has none, so ``delta = 0`` reproduces it exactly; the
rolling gait needs ``delta = 90 deg``.

Joint vectors are in the paper's DH order, interleaved per universal joint:
``[h1, v1, h2, v2, ..., hn, vn]``. Angles in rad, rates in rad/s, accelerations in rad/s^2.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import NamedTuple

import numpy as np

from fumsnake_gait.gait.errors import InvalidGaitParameters


@dataclass(frozen=True)
class GaitParams:
    """Parameters of Eq. 20 for both axes (SI units)."""

    amplitude_h_rad: float
    omega_h_rad_s: float
    phase_h_rad: float
    offset_h_rad: float
    amplitude_v_rad: float
    omega_v_rad_s: float
    phase_v_rad: float
    offset_v_rad: float
    phase_hv_rad: float = 0.0

    @classmethod
    def from_degrees(cls, **values_deg: float) -> GaitParams:
        """Build from ``amplitude_h_deg=...``, ``omega_h_deg_s=...`` etc. (the node's names)."""
        converted = {}
        for key, value in values_deg.items():
            if key.endswith('_deg'):
                converted[key[:-4] + '_rad'] = math.radians(value)
            elif key.endswith('_deg_s'):
                converted[key[:-6] + '_rad_s'] = math.radians(value)
            else:
                raise TypeError(f'unexpected gait parameter {key!r}')
        return cls(**converted)

    def to_degrees(self) -> dict[str, float]:
        """The inverse of :meth:`from_degrees`."""
        out = {}
        for f in fields(self):
            value = math.degrees(getattr(self, f.name))
            if f.name.endswith('_rad_s'):
                out[f.name[:-6] + '_deg_s'] = value
            else:
                out[f.name[:-4] + '_deg'] = value
        return out


class Sample(NamedTuple):
    """Joint positions (rad), velocities (rad/s) and accelerations (rad/s^2), DH order."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def validate_params(params: GaitParams, *, joint_limit_rad: float,
                    max_speed_rad_s: float) -> None:
    """Reject a parameter set the robot cannot follow.

    Raises:
        InvalidGaitParameters: a value is not finite, an amplitude is negative, amplitude plus
            offset of an axis exceeds the joint limit, or the wave's peak speed ``|alpha omega|``
            exceeds the servo's no-load speed.
    """
    for f in fields(params):
        value = getattr(params, f.name)
        if not math.isfinite(value):
            raise InvalidGaitParameters(f'{_deg_name(f.name)} must be finite, got {value}')
    for axis in ('h', 'v'):
        amplitude = getattr(params, f'amplitude_{axis}_rad')
        offset = getattr(params, f'offset_{axis}_rad')
        omega = getattr(params, f'omega_{axis}_rad_s')
        if amplitude < 0.0:
            raise InvalidGaitParameters(
                f'amplitude_{axis}_deg must be >= 0, got {math.degrees(amplitude):.6g}')
        reach = amplitude + abs(offset)
        if reach > joint_limit_rad * (1.0 + 1e-12):
            raise InvalidGaitParameters(
                f'amplitude_{axis}_deg + |offset_{axis}_deg| = {math.degrees(reach):.6g} deg '
                f'exceeds the joint limit of {math.degrees(joint_limit_rad):.6g} deg')
        speed = amplitude * abs(omega)
        if speed > max_speed_rad_s:
            raise InvalidGaitParameters(
                f'peak joint speed amplitude_{axis} * omega_{axis} = {speed:.4g} rad/s exceeds '
                f'the servo no-load speed of {max_speed_rad_s:.4g} rad/s')


def _deg_name(rad_name: str) -> str:
    if rad_name.endswith('_rad_s'):
        return rad_name[:-6] + '_deg_s'
    return rad_name[:-4] + '_deg'


def eq20(params: GaitParams, n_universal_joints: int, t_s: float, *,
         theta_h0_rad: float = 0.0, theta_v0_rad: float = 0.0, t0_s: float = 0.0) -> Sample:
    """Evaluate Eq. 20 and its exact derivatives at time ``t_s``.

    The wave's running phase is ``theta(t) = theta0 + omega (t - t0)``; with the defaults this is
    ``omega t`` exactly as in the paper. Offsets (``theta0``, ``t0``) let a parameter change keep
    the wave's phase continuous.
    """
    i = np.arange(n_universal_joints, dtype=float)
    dt = t_s - t0_s
    arg_h = theta_h0_rad + params.omega_h_rad_s * dt + i * params.phase_h_rad
    arg_v = (theta_v0_rad + params.omega_v_rad_s * dt + i * params.phase_v_rad
             + params.phase_hv_rad)
    n = 2 * n_universal_joints
    q = np.empty(n)
    qd = np.empty(n)
    qdd = np.empty(n)
    a_h, w_h = params.amplitude_h_rad, params.omega_h_rad_s
    a_v, w_v = params.amplitude_v_rad, params.omega_v_rad_s
    sin_h, cos_h = np.sin(arg_h), np.cos(arg_h)
    sin_v, cos_v = np.sin(arg_v), np.cos(arg_v)
    q[0::2] = a_h * sin_h + params.offset_h_rad
    q[1::2] = a_v * sin_v + params.offset_v_rad
    qd[0::2] = a_h * w_h * cos_h
    qd[1::2] = a_v * w_v * cos_v
    qdd[0::2] = -a_h * w_h * w_h * sin_h
    qdd[1::2] = -a_v * w_v * w_v * sin_v
    return Sample(q, qd, qdd)

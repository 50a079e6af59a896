"""External loads for the mock servos when no dynamics prediction is available. Pure."""

from __future__ import annotations

import math

from fumsnake_description.robot_config import RobotConfig
from fumsnake_driver import rx64


def gravity_joint_torques(config: RobotConfig,
                          positions_rad: dict[str, float]) -> dict[str, float]:
    """A gravity-only estimate of the torque each joint must exert (N·m), snake on flat ground.

    Horizontal joints bend in the ground plane: gravity does no work on them (0). A vertical
    joint that lifts by ``q`` carries one neighbouring link whose far end still rests on the
    ground: half the link's weight at half its length, ``m g L/4 cos q``, directed to lift
    (sign of ``q``; zero at ``q = 0``, where the ground carries the link). Crude on purpose: it
    stands in until the dynamics node publishes ``/fumsnake/predicted_effort``.
    """
    links = config.links
    weight_moment = links.mass_kg * config.ground.gravity_m_s2 * links.length_m / 4.0
    out = {}
    for name in config.joint_names:
        q = positions_rad.get(name, 0.0)
        if name.endswith('_v') and q != 0.0:
            out[name] = math.copysign(weight_moment * math.cos(q), q)
        else:
            out[name] = 0.0
    return out


def servo_torques(config: RobotConfig, positions_reg: dict[int, float],
                  effort_nm: dict[str, float] | None) -> tuple[dict[int, float], str]:
    """External torque on each servo (servo frame, by ID) and where it comes from.

    ``positions_reg``: each servo's present position register (by ID). ``effort_nm``: the
    latest fresh ``predicted_effort`` by joint, or None: then the gravity-only estimate of
    :func:`gravity_joint_torques` at the servos' positions. Returns ``(torques, source)`` with
    source ``'predicted_effort'`` or ``'gravity'``.
    """
    by_id = {s.id: s for s in config.servos}
    if effort_nm is not None:
        joint_torques, source = effort_nm, 'predicted_effort'
    else:
        positions = {}
        for servo_id, register in positions_reg.items():
            spec = by_id.get(servo_id)
            if spec is not None:
                angle = (register - rx64.POSITION_CENTRE) * rx64.POSITION_UNIT_RAD
                positions[spec.joint] = spec.sign * (angle - spec.zero_offset_rad)
        joint_torques, source = gravity_joint_torques(config, positions), 'gravity'
    torques = {}
    for servo_id in positions_reg:
        spec = by_id.get(servo_id)
        if spec is not None and spec.joint in joint_torques:
            torques[servo_id] = spec.sign * joint_torques[spec.joint]
    return torques, source

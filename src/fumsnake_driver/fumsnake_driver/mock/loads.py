"""External loads for the mock servos when no dynamics prediction is available. Pure."""

from __future__ import annotations

import math

from fumsnake_description.robot_config import RobotConfig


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

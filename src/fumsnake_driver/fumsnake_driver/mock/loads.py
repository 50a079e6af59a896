"""External loads for the mock servos of a bus without a plant (a crude stand-in). Pure.

With the simulated robot's plant (``mock_bus`` parameter ``plant_port``) the servos' loads are
physics (:mod:`fumsnake_driver.mock.plant_link`); without it, each servo feels the gravity-only
estimate below. Nothing here reads the stack's own outputs.
"""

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
    (sign of ``q``; zero at ``q = 0``, where the ground carries the link). Crude on purpose: a
    load that follows the pose, for driver tests without the plant.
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


def servo_torques(config: RobotConfig, positions_reg: dict[int, float]) -> dict[int, float]:
    """External torque on each servo (servo frame, by ID) of a mock bus without a plant: the
    gravity-only estimate of :func:`gravity_joint_torques` at the servos' positions.

    ``positions_reg``: each servo's present position register (by ID); servos the robot config
    does not list get nothing.
    """
    by_id = {s.id: s for s in config.servos}
    positions = {}
    for servo_id, register in positions_reg.items():
        spec = by_id.get(servo_id)
        if spec is not None:
            mapping = rx64.JointMapping.of(spec, config.joint_limit_rad)
            positions[spec.joint] = mapping.to_joint(register)
    joint_torques = gravity_joint_torques(config, positions)
    return {servo_id: by_id[servo_id].sign * joint_torques[by_id[servo_id].joint]
            for servo_id in positions_reg if servo_id in by_id}

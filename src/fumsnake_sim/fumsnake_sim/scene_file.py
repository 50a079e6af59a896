"""What the plant reads besides the robot config: the scene's bodies and the sensor mounts.

The scene file (``config/sim_scene.yaml``) is shared with the mock link boards, which read its
noise and fault entries; the plant reads its ``world:`` section (:func:`~fumsnake_sim.world
.parse_world`). The IR rangers' and load cells' mounts come from the link-board calibration
(``link_sensors.yaml``), so the plant's rays start where the boards' sensors sit.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import RobotConfig, read_yaml, resolve_config_path
from fumsnake_sim.errors import SimConfigError
from fumsnake_sim.world import SensorMounts, World, parse_world

_LOG = logging.getLogger('fumsnake_sim.scene_file')


def load_world(path: str | Path | None) -> World:
    """The ``world:`` section of a scene file ('' or None: an empty floor)."""
    if not path:
        return World()
    resolved = resolve_config_path(path)
    return parse_world(read_yaml(resolved, SimConfigError),
                       source=str(resolved))


def load_mounts(robot: RobotConfig, sensors_config: str | Path | None
                ) -> tuple[SensorMounts, float]:
    """The sensor mounts and the IR rangers' reach from the link-board calibration.

    With ``sensors_config`` '' the default calibration is used if it fits the robot (its mounts
    lie on the robot's shell); a robot it does not fit gets no sensors (logged). A calibration
    named explicitly must fit.
    """
    from fumsnake_sensors.calibration import load_link_sensors_config
    try:
        config = load_link_sensors_config(sensors_config or '', robot)
    except ConfigError as exc:
        if sensors_config:
            raise
        _LOG.warning('no link-board sensors in the plant: the default calibration does not fit '
                     'robot %r (%s)', robot.name, exc)
        return SensorMounts(), math.inf
    mounts = SensorMounts(ir=tuple((m.position_m, m.direction) for m in config.ir_sensors),
                          cells=tuple(m.position_m for m in config.cells))
    return mounts, config.ir_max_range_m


def load_world_and_mounts(robot: RobotConfig, scene: str | Path | None,
                          sensors_config: str | Path | None
                          ) -> tuple[World, SensorMounts, float]:
    world = load_world(scene)
    mounts, ir_max = load_mounts(robot, sensors_config)
    return world, mounts, ir_max

"""The plant node's parameter schema (pure: :mod:`fumsnake_nodekit.param_schema`)."""

from __future__ import annotations

from fumsnake_nodekit.param_schema import Schema, Spec, non_empty
from fumsnake_nodekit.plant_port import default_port_path
from fumsnake_sim.plant_process import PLANT_NICE, PlantSpec

PLANT = Schema('plant', (
    Spec('robot_config', 'str', '', "robot file (`''` = fumsnake5.yaml); needs its `sim:` "
         'section'),
    Spec('sensors_config', 'str', '', 'link-board calibration for the IR and load-cell mounts '
         "(`''` = link_sensors.yaml, or none if it does not fit the robot)"),
    Spec('scene', 'str', '', 'scene file whose `world:` section lists the bodies on the floor '
         "and the start pose (`''` = an empty floor)"),
    Spec('port', 'str', str(default_port_path()), 'port file shared with the mocks (give it to '
         'mock_bus and mock_link_boards as `plant_port`)', check=non_empty('port')),
    Spec('real_time_factor', 'float', 1.0, 'simulated seconds per wall-clock second',
         range='[0.05, 4]'),
    Spec('publish_rate_hz', 'float', 25.0, 'rate of the ground-truth topics', unit='Hz',
         range='[1, 500]'),
    Spec('frame_id', 'str', 'world', "frame of the ground truth (the plant's floor, REP-103)"),
    Spec('nice', 'int', PLANT_NICE, "niceness of the plant's stepping thread (the world runs on "
         'time on a busy host; below 0 needs CAP_SYS_NICE, else a warning)',
         range='[-20, 19]'),
), summary="The simulated robot's physics: one MuJoCo world behind the mock servo bus and link "
           'boards, and its ground truth.', package='fumsnake_sim')


class PlantSettings(PLANT.settings_type('PlantSettings')):
    """The plant node's parameters, typed (:data:`PLANT`, one field each)."""

    def spec(self) -> PlantSpec:
        """What the plant process is started with."""
        return PlantSpec(robot_config=self.robot_config, port_path=self.port, scene=self.scene,
                         sensors_config=self.sensors_config,
                         real_time_factor=self.real_time_factor, nice=self.nice)

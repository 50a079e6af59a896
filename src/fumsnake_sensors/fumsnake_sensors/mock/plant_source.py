"""The mock boards' readings from the simulated robot's plant instead of a scripted scene.

With ``mock_link_boards`` parameter ``plant_port``, every board reports what the plant's world
does to its link (:mod:`fumsnake_nodekit.plant_port`): the load cells see the contacts on
the link's shell, resolved into the cells exactly as for a scripted contact (the lever rule
between the two cell rings on the contact's position along the link, each cell the force's
component along its direction, never negative: a cell is only pushed), and the IR rangers the
distance along their beams into the world (the plant casts the rays). The scene file still
gives the noise, the seed and the board faults (silences, corrupted frames, line noise); its
scripted contacts and obstacles do not apply (the plant's bodies replace them). Pure: no rclpy.
"""

from __future__ import annotations

import math

import numpy as np

from fumsnake_nodekit.plant_port import PlantPort
from fumsnake_sensors.calibration import LinkSensorsConfig
from fumsnake_sensors.errors import SensorsConfigError
from fumsnake_sensors.mock.scripted_scene import Scene, SceneBoards


class PlantBoards(SceneBoards):
    """:class:`SceneBoards` whose forces and ranges come from the plant's port."""

    def __init__(self, config: LinkSensorsConfig, scene: Scene, port: PlantPort,
                 link_names: tuple[str, ...]):
        super().__init__(config, scene)
        if port.shape.n_links != len(link_names):
            raise SensorsConfigError(f'the plant has {port.shape.n_links} links, the robot '
                                     f'config {len(link_names)}: they need the same robot',
                                     source=str(port.path))
        if port.shape.n_ir not in (0, len(config.ir_sensors)):
            raise SensorsConfigError(f'the plant casts {port.shape.n_ir} IR rays per link, the '
                                     f'calibration has {len(config.ir_sensors)} rangers',
                                     source=str(port.path))
        self.port = port
        self._row = {name: k for k, name in enumerate(link_names)}

    def cell_forces_n(self, link: str, t: float) -> np.ndarray:
        """The eight cell forces (N) of the contacts on ``link``'s shell now."""
        k = self._row[link]
        port = self.port
        forces = np.zeros(len(self._dirs))
        for j in range(int(port.n_contacts[k])):
            point, force = port.contacts[k, j, :3], port.contacts[k, j, 3:]
            weights = self._station_weights(float(point[0]))
            forces += weights[self._station_of] * np.maximum(0.0, self._dirs @ force)
        return forces

    def ir_ranges_m(self, link: str, t: float) -> list[float | None]:
        """Distance along each beam to the world (None: nothing in reach)."""
        if not self.port.shape.n_ir:
            return [None] * len(self.config.ir_sensors)
        row = self.port.ir_range_m[self._row[link]]
        return [None if not math.isfinite(d) else float(d) for d in row]

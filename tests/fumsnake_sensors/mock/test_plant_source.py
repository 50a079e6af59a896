"""mock.plant_source: the mock boards' readings from the plant's port (contacts, IR ranges)."""

import math

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.plant_port import PlantPort, PortShape
from fumsnake_sensors.calibration import WrenchModel, load_link_sensors_config
from fumsnake_sensors.errors import SensorsConfigError
from fumsnake_sensors.mock.plant_source import PlantBoards
from fumsnake_sensors.mock.scripted_scene import Scene

ROBOT = load_robot_config('fumsnake5.yaml')
CONFIG = load_link_sensors_config('', ROBOT)


@pytest.fixture
def port(tmp_path):
    p = PlantPort.create(tmp_path / 'port', PortShape(8, 5, 8))
    yield p
    p.close()


def test_contacts_through_the_cells_give_back_the_radial_force_and_its_moment(port):
    # link3: two contacts under the shell (the weight), one pushing from the left side
    contacts = [((-0.03, 0.0, -0.07), (0.0, 0.4, 4.0)),
                ((0.03, 0.0, -0.07), (0.0, -0.2, 3.5)),
                ((0.01, 0.07, 0.0), (0.0, -2.0, 0.0))]
    for j, (point, force) in enumerate(contacts):
        port.contacts[2, j, :3], port.contacts[2, j, 3:] = point, force
    port.n_contacts[2] = len(contacts)
    boards = PlantBoards(CONFIG, Scene(), port, ROBOT.link_names)
    board = CONFIG.boards[2]
    cells, _, status = boards.raw_readings(board, 0.0)
    assert status == 0
    model = WrenchModel(CONFIG, board)
    wrench = model.wrench(model.cell_forces_n(cells))
    force = np.sum([f for _, f in contacts], axis=0)
    # radial cells: y and z are seen, x (along the link) is not; counts quantise to ~0.01 N
    assert wrench[1:3] == pytest.approx(force[1:3], abs=0.05)
    assert wrench[0] == 0.0
    # each cell ring takes its share by the lever rule: the moment about y (from z forces at
    # +-x) comes back too
    moment_y = sum(-p[0] * f[2] + p[2] * f[0] for p, f in contacts)
    assert wrench[4] == pytest.approx(moment_y, abs=0.01)
    # the other links have nothing on them
    cells, _, _ = boards.raw_readings(CONFIG.boards[0], 0.0)
    assert model.wrench(WrenchModel(CONFIG, CONFIG.boards[0]).cell_forces_n(cells)) == \
        pytest.approx(np.zeros(6), abs=0.02)


def test_ir_ranges_come_from_the_plants_rays(port):
    port.ir_range_m[4, :] = np.inf
    port.ir_range_m[4, 0] = 0.35
    port.ir_range_m[4, 3] = 0.0
    boards = PlantBoards(CONFIG, Scene(), port, ROBOT.link_names)
    ranges = boards.ir_ranges_m('link5', 0.0)
    assert ranges[0] == 0.35 and ranges[3] == 0.0
    assert ranges[1] is None
    _, ir, _ = boards.raw_readings(CONFIG.boards[4], 0.0)
    assert CONFIG.ir_range_m(ir[0]) == pytest.approx(0.35, abs=2e-3)   # 12-bit counts
    assert CONFIG.ir_range_m(ir[3]) == pytest.approx(CONFIG.ir_min_range_m)  # at the window
    assert math.isinf(CONFIG.ir_range_m(ir[1]))


def test_a_plant_of_another_robot_is_refused(tmp_path):
    other = PlantPort.create(tmp_path / 'other', PortShape(10, 6, 8))
    with pytest.raises(SensorsConfigError, match='6 links'):
        PlantBoards(CONFIG, Scene(), other, ROBOT.link_names)
    other.close()

"""Calibration: the config file against the robot, cell forces, wrench, IR curve."""

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors.calibration import (
    IrCurve,
    WrenchModel,
    load_link_sensors_config,
    parse_link_sensors_config,
    sensor_frames,
)
from fumsnake_sensors.errors import SensorsConfigError


@pytest.fixture(scope='module')
def robot():
    return load_robot_config('fumsnake5.yaml')


@pytest.fixture(scope='module')
def raw_yaml(repo_root):
    return yaml.safe_load((repo_root / 'config' / 'link_sensors.yaml').read_text())


def test_default_config_has_one_board_per_robot_link(robot):
    config = load_link_sensors_config('', robot)
    assert [b.link for b in config.boards] == list(robot.link_names)
    assert [b.address for b in config.boards] == list(range(1, robot.links.count + 1))
    assert len(config.cells) == 8 and len(config.ir_sensors) == 8
    for m in config.cells + config.ir_sensors:
        assert math.isclose(np.linalg.norm(m.direction), 1.0)
        assert math.hypot(m.position_m[1], m.position_m[2]) <= robot.links.radius_m + 1e-9
        assert abs(m.position_m[0]) <= robot.links.length_m / 2


def test_longer_robot_gets_default_boards_for_unlisted_links(raw_yaml, robot):
    robot6 = dataclasses.replace(robot, links=dataclasses.replace(robot.links, count=6))
    assert robot6.link_names[-1] == 'link6'
    config = parse_link_sensors_config(raw_yaml, robot6)
    assert config.boards[-1].link == 'link6' and config.boards[-1].address == 6
    assert config.boards[-1].gain_n_per_count == (0.01,) * 8


def test_mounting_that_does_not_fit_the_robot_is_rejected(raw_yaml):
    thin = load_robot_config('paper_sim.yaml')   # 0.02 m radius: the 0.07 m rings cannot fit
    with pytest.raises(SensorsConfigError, match='outside the link'):
        parse_link_sensors_config(raw_yaml, thin)


def _broken(raw, path, value):
    data = copy.deepcopy(raw)
    node = data['link_sensors']
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize('path, value, match', [
    (('cells', 0, 'direction'), [0, 0, 0], r'cells\[0\]\.direction'),
    (('cells',), [], 'exactly 8'),
    (('ir_curve', 'raw_counts'), [5, 4, 3, 2, 1, 0, -1], 'raw_counts'),
    (('ir_curve', 'range_m'), [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7], 'decreasing'),
    (('ir_max_range_m',), 0.05, 'ir_max_range_m'),
    (('ir_min_range_m',), float('nan'), 'finite'),
    (('boards', 'link9'), {'address': 9}, 'link9'),
    (('boards', 'link2', 'address'), 1, 'unique'),
    (('boards', 'link3', 'gain_n_per_count'), [0.01] * 7, r'link3\.gain_n_per_count'),
    (('ir_field_of_view_deg',), KeyError, 'ir_field_of_view_deg'),
])
def test_bad_config_names_the_key(raw_yaml, robot, path, value, match):
    with pytest.raises(SensorsConfigError, match=match):
        parse_link_sensors_config(_broken(raw_yaml, path, value), robot)


@pytest.mark.parametrize('path, key', [
    (('boards', 'link2', 'adress'), 'link_sensors.boards.link2'),
    (('cells', 3, 'dir'), 'link_sensors.cells[3]'),
    (('ir_curve', 'raw'), 'link_sensors.ir_curve'),
    (('default_calibration', 'gain'), 'link_sensors.default_calibration'),
    (('ir_max_range',), 'link_sensors'),
])
def test_unknown_key_is_rejected_naming_its_path(raw_yaml, robot, path, key):
    with pytest.raises(SensorsConfigError) as info:
        parse_link_sensors_config(_broken(raw_yaml, path, 1), robot, source='cal.yaml')
    assert info.value.key == key
    assert str(info.value) == f"cal.yaml: {key}: unknown key(s) ['{path[-1]}'] (a typo?)"
    data = copy.deepcopy(raw_yaml)
    data['link_sensor'] = {}
    with pytest.raises(SensorsConfigError, match=r"unknown key\(s\) \['link_sensor'\]"):
        parse_link_sensors_config(data, robot)


def test_board_entries_may_be_empty_and_get_the_defaults(raw_yaml, robot):
    data = copy.deepcopy(raw_yaml)
    data['link_sensors']['boards'] = {'link2': None, 'link4': {'address': 9}}
    config = parse_link_sensors_config(data, robot)
    assert [b.address for b in config.boards] == [1, 2, 3, 9, 5]
    assert all(b.gain_n_per_count == (0.01,) * 8 and b.offset_counts == (0.0,) * 8
               for b in config.boards)


def test_missing_file_is_a_config_error(robot, tmp_path):
    with pytest.raises(ConfigError, match='no such file'):
        load_link_sensors_config(str(tmp_path / 'nope.yaml'), robot)


def test_cell_forces_and_wrench_match_hand_computation(robot):
    config = load_link_sensors_config('', robot)
    board = config.boards[2]   # link3
    model = WrenchModel(config, board)
    rng = np.random.default_rng(3)
    raw = rng.integers(-3000, 3000, size=8)
    forces = model.cell_forces_n(raw)
    for k in range(8):
        expect = board.gain_n_per_count[k] * (raw[k] - board.offset_counts[k])
        assert forces[k] == pytest.approx(expect)
    w = model.wrench(forces)
    # independent: sum the force vectors and their moments one cell at a time
    f_sum = np.zeros(3)
    t_sum = np.zeros(3)
    for cell, f in zip(config.cells, forces, strict=True):
        vec = f * np.array(cell.direction)
        p = np.array(cell.position_m)
        f_sum += vec
        t_sum += [p[1] * vec[2] - p[2] * vec[1], p[2] * vec[0] - p[0] * vec[2],
                  p[0] * vec[1] - p[1] * vec[0]]
    np.testing.assert_allclose(w[:3], f_sum, atol=1e-12)
    np.testing.assert_allclose(w[3:], t_sum, atol=1e-12)


def test_side_push_on_the_configured_layout(robot):
    """Cells 1 and 5 sit on the left (+y) side: pushing them gives a force towards -y."""
    config = load_link_sensors_config('', robot)
    board = config.boards[0]
    model = WrenchModel(config, board)
    raw = np.array(board.offset_counts, dtype=float)
    raw[0] += 500.0 / board.gain_n_per_count[0] * 0.01     # cell1: 5 N
    raw[4] += 500.0 / board.gain_n_per_count[4] * 0.01     # cell5: 5 N
    w = model.wrench(model.cell_forces_n(raw))
    np.testing.assert_allclose(w, [0.0, -10.0, 0.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_ir_curve_interpolation_and_rep117(robot):
    config = load_link_sensors_config('', robot)
    curve = config.ir_curve
    assert config.ir_range_m(496) == pytest.approx(0.80)
    assert config.ir_range_m(2854) == pytest.approx(0.10)
    # halfway between the 0.40 m (931) and 0.30 m (1117) points
    assert config.ir_range_m(1024) == pytest.approx(0.35)
    assert config.ir_range_m(100) == math.inf      # nothing in range
    assert config.ir_range_m(4000) == -math.inf    # closer than the minimum
    for d in (0.12, 0.25, 0.55, 0.79):
        assert curve.to_metres(curve.to_raw(d)) == pytest.approx(d)


def test_ir_curve_rejects_bad_tables():
    with pytest.raises(ValueError):
        IrCurve((1.0,), (0.5,))
    with pytest.raises(ValueError):
        IrCurve((1.0, 2.0), (0.5, 0.5))


def _rotate(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_sensor_frames_point_x_along_each_sensor(robot):
    config = load_link_sensors_config('', robot)
    frames = sensor_frames(config)
    assert len(frames) == robot.links.count * 16
    by_child = {f.child: f for f in frames}
    assert by_child['link3_ir2'].parent == 'link3'
    for board in config.boards:
        for mount in config.ir_sensors + config.cells:
            f = by_child[f'{board.link}_{mount.name}']
            assert f.xyz_m == mount.position_m
            assert np.linalg.norm(f.quaternion_xyzw) == pytest.approx(1.0)
            np.testing.assert_allclose(_rotate(f.quaternion_xyzw, [1, 0, 0]), mount.direction,
                                       atol=1e-12)


@pytest.mark.parametrize('direction', [[0, 0, 1], [0, 0, -1], [-1, 0, 0], [1, 1, 1], [0, -1, 0]])
def test_frame_quaternion_for_any_direction(direction):
    from fumsnake_sensors.calibration import _quaternion_x_to

    q = _quaternion_x_to(direction)
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    np.testing.assert_allclose(_rotate(q, [1, 0, 0]), d, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q), 1.0)

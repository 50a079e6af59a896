"""The robot config loader: both shipped robots load; every bad file names its key and why."""

import copy
import math

import pytest
import yaml

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import (
    joint_names_for,
    load_robot_config,
    parse_robot_config,
    resolve_config_path,
)


def test_fumsnake5_is_eight_rx64_on_four_universal_joints():
    robot = load_robot_config('fumsnake5.yaml')
    assert robot.links.count == 5 and robot.n_universal_joints == 4
    assert robot.joint_names == ('joint1_h', 'joint1_v', 'joint2_h', 'joint2_v',
                                 'joint3_h', 'joint3_v', 'joint4_h', 'joint4_v')
    assert robot.servo_ids == tuple(range(1, 9))
    assert robot.links.length_m == 0.2
    assert robot.joint_limit_rad == pytest.approx(math.pi / 6)
    assert robot.servo_model.model_number == 64
    assert robot.servo_model.stall_torque_nm == 5.3
    # 5.3 N·m at 18.5 V scaled to the 14.8 V supply
    assert robot.servo_model.available_stall_torque_nm == pytest.approx(5.3 * 14.8 / 18.5)
    assert robot.servo_model.thermal_time_constant_s == 60.0
    assert robot.servo_for_joint('joint3_v').id == 6
    assert robot.link_names == ('link1', 'link2', 'link3', 'link4', 'link5')


def test_paper_sim_is_table2():
    robot = load_robot_config('paper_sim.yaml')
    assert robot.links.count == 6 and robot.n_joints == 10
    assert (robot.links.length_m, robot.links.mass_kg) == (0.2, 0.25)
    g = robot.ground
    assert (g.stiffness_n_m, g.damping_n_s_m) == (800.0, 25.0)
    assert (g.friction_tangential_s_m, g.friction_normal_s_m) == (0.3, 0.6)


def test_default_is_fumsnake5_and_paths_resolve(tmp_path):
    assert load_robot_config(None).name == 'fumsnake5'
    assert load_robot_config('').name == 'fumsnake5'
    path = resolve_config_path('paper_sim.yaml')
    assert load_robot_config(str(path)).name == 'paper_sim'


def test_more_modules_is_a_change_of_the_file_only():
    data = yaml.safe_load(resolve_config_path('fumsnake5.yaml').read_text())
    data['robot']['links']['count'] = 8
    data['robot']['servos'] = [
        {'id': 10 + i, 'joint': name, 'sign': -1 if i % 3 else 1, 'zero_offset_deg': 1.5}
        for i, name in enumerate(joint_names_for(8))]
    robot = parse_robot_config(data)
    assert robot.n_joints == 14 and robot.servo_ids[0] == 10
    assert robot.servos[1].sign == -1
    assert robot.servos[0].zero_offset_rad == pytest.approx(math.radians(1.5))


def _base():
    return yaml.safe_load(resolve_config_path('fumsnake5.yaml').read_text())


def _set(data, path, value):
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


_DELETE = object()


@pytest.mark.parametrize('path, value, key, why', [
    (('robot', 'links', 'count'), 1, 'robot.links.count', 'must be >= 2'),
    (('robot', 'links', 'length_m'), -0.2, 'robot.links.length_m', 'must be > 0'),
    (('robot', 'links', 'mass_kg'), 'heavy', 'robot.links.mass_kg', 'expected a number'),
    (('robot', 'links', 'radius_m'), 0.3, 'robot.links.radius_m', 'smaller than length_m'),
    (('robot', 'links', 'lenght_m'), 0.2, 'robot.links', "unknown key(s) ['lenght_m']"),
    (('robot', 'joint_limit_deg'), _DELETE, 'robot.joint_limit_deg', 'missing required key'),
    (('robot', 'joint_limit_deg'), float('nan'), 'robot.joint_limit_deg', 'must be finite'),
    (('robot', 'servos', 3, 'joint'), 'joint9_h', 'robot.servos[3].joint', 'unknown joint'),
    (('robot', 'servos', 3, 'id'), 1, 'robot.servos[3].id', 'already used by robot.servos[0]'),
    (('robot', 'servos', 3, 'id'), 254, 'robot.servos[3].id', 'must be <= 253'),
    (('robot', 'servos', 3, 'sign'), 0, 'robot.servos[3].sign', 'must be one of [-1, 1]'),
    (('robot', 'servos', 3, 'joint'), 'joint1_h', 'robot.servos[3].joint', 'already driven'),
    (('robot', 'servos'), [], 'robot.servos', 'expected a non-empty list'),
    (('robot', 'servo_model', 'thermal_time_constant_s'), 0.0,
     'robot.servo_model.thermal_time_constant_s', 'must be > 0'),
    (('robot', 'servo_model', 'thermal_time_constant_s'), _DELETE,
     'robot.servo_model.thermal_time_constant_s', 'missing required key'),
    (('robot', 'servo_model', 'peak_torque_fraction'), 0.1,
     'robot.servo_model.peak_torque_fraction', '>= continuous_torque_fraction'),
    (('robot', 'servo_model', 'continuous_rise_k'), 30.0,
     'robot.servo_model.continuous_rise_k', "the plant's servo (sim.servo) rises 24.6 K"),
    (('robot', 'servo_model', 'temperature_limit_c'), 20.0,
     'robot.servo_model.temperature_limit_c', 'must be above ambient_c'),
    (('robot', 'sim', 'servo', 'ambient_c'), 30.0, 'robot.sim.servo.ambient_c',
     'servo_model.ambient_c is 25 C'),
    (('robot', 'ground', 'stiffness_n_m'), -1.0, 'robot.ground.stiffness_n_m', 'must be >= 0'),
    (('robot', 'ground', 'damping_n_s_m'), True, 'robot.ground.damping_n_s_m',
     'expected a number'),
])
def test_bad_values_name_the_key_and_why(path, value, key, why):
    data = _set(copy.deepcopy(_base()), path, value)
    with pytest.raises(ConfigError) as info:
        parse_robot_config(data, source='robot.yaml')
    assert info.value.key == key
    assert why in str(info.value)
    assert str(info.value).startswith('robot.yaml: ' + key)


def test_a_joint_without_servo_is_named():
    data = _base()
    data['robot']['servos'] = data['robot']['servos'][:-1]
    with pytest.raises(ConfigError, match=r"no servo drives joint\(s\) \['joint4_v'\]"):
        parse_robot_config(data)


def test_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match='no such file'):
        load_robot_config(tmp_path / 'missing.yaml')
    with pytest.raises(ConfigError, match='not found in'):
        load_robot_config('no_such_robot.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('robot: [unclosed\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_robot_config(bad)
    empty = tmp_path / 'empty.yaml'
    empty.write_text('')
    with pytest.raises(ConfigError, match='expected a mapping'):
        load_robot_config(empty)


def test_the_winding_limits_heating_levels_and_defaults():
    """fumsnake5's RX-64: 80 °C alarm, 25 °C ambient, 24.6 K at the continuous rating (the
    plant's winding: 20 K/W x (0.848 N m / 2.04 N m/A)^2 x 7.12 ohm); a file without the keys
    gets the RX-64's values."""
    servo = load_robot_config('fumsnake5.yaml').servo_model
    assert (servo.temperature_limit_c, servo.ambient_c, servo.continuous_rise_k) == \
        (80.0, 25.0, 24.6)
    assert servo.heating_level_for(80.0) == pytest.approx(55.0 / 24.6)
    assert servo.heating_level_for(25.0) == 0.0
    data = _base()
    for key in ('temperature_limit_c', 'ambient_c', 'continuous_rise_k'):
        del data['robot']['servo_model'][key]
    assert parse_robot_config(data).servo_model == servo

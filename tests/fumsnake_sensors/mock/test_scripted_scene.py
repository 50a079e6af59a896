"""The mock boards' scene model: what the node's calibration recovers from its raw readings."""

import math

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors.calibration import WrenchModel, load_link_sensors_config
from fumsnake_sensors.errors import SensorsConfigError
from fumsnake_sensors.mock.scripted_scene import SceneBoards, parse_scene


@pytest.fixture(scope='module')
def config():
    return load_link_sensors_config('', load_robot_config(''))


SCENE = {'scene': {
    'contacts': [{'link': 'link2', 'force_n': [0.0, -12.0, 4.0], 'x_m': 0.02},
                 {'link': 'link4', 'force_n': [0.0, 6.0, -9.0], 'x_m': -0.05,
                  'start_s': 1.0, 'end_s': 2.0}],
    'obstacles': [{'link': 'link5', 'sensor': 'ir3', 'start_m': 0.7, 'end_m': 0.15,
                   'start_s': 1.0, 'duration_s': 2.0}],
    'silent': [{'link': 'link3', 'start_s': 5.0, 'end_s': 6.0}],
}}


def _wrench(config, model, link, t):
    board = next(b for b in config.boards if b.link == link)
    cells, ir, status = model.raw_readings(board, t)
    wm = WrenchModel(config, board)
    return wm.wrench(wm.cell_forces_n(cells)), ir, status


@pytest.mark.parametrize('link, t, force', [
    ('link2', 0.5, [0.0, -12.0, 4.0]),
    ('link4', 0.5, [0.0, 0.0, 0.0]),
    ('link4', 1.5, [0.0, 6.0, -9.0]),
    ('link4', 2.5, [0.0, 0.0, 0.0]),
    ('link1', 1.5, [0.0, 0.0, 0.0]),
])
def test_scripted_contact_is_recovered_with_lever_arm_torque(config, link, t, force):
    model = SceneBoards(config, parse_scene(SCENE, config))
    w, _, status = _wrench(config, model, link, t)
    x_m = {'link2': 0.02, 'link4': -0.05}.get(link, 0.0)
    expect_torque = np.cross([x_m, 0.0, 0.0], force)      # force applied on the link axis at x_m
    np.testing.assert_allclose(w[:3], force, atol=0.01)   # quantisation: 1 count ~ 0.01 N
    np.testing.assert_allclose(w[3:], expect_torque, atol=0.001)
    assert status == 0


def test_obstacle_approaches_linearly_then_holds(config):
    model = SceneBoards(config, parse_scene(SCENE, config))
    board = config.boards[4]
    ranges = []
    for t in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0):
        _, ir, _ = model.raw_readings(board, t)
        ranges.append([config.ir_range_m(v) for v in ir])
    ir3 = [r[2] for r in ranges]
    assert ir3[0] == math.inf                                  # before it appears
    expected = [0.7, 0.5625, 0.425, 0.2875, 0.15, 0.15]        # 0.7 → 0.15 m over 2 s
    assert ir3[1:] == pytest.approx(expected, abs=0.002)
    for r in ranges:
        assert all(v == math.inf for i, v in enumerate(r) if i != 2)


def test_silence_window(config):
    model = SceneBoards(config, parse_scene(SCENE, config))
    assert not model.silent('link3', 4.9)
    assert model.silent('link3', 5.5)
    assert not model.silent('link3', 6.0)
    assert not model.silent('link2', 5.5)


def test_noise_is_seeded_and_bounded(config):
    scene = {'scene': {'noise_counts': 2.0, 'seed': 4, 'contacts': SCENE['scene']['contacts']}}
    a = SceneBoards(config, parse_scene(scene, config))
    b = SceneBoards(config, parse_scene(scene, config))
    board = config.boards[1]
    ra = [a.raw_readings(board, 0.1) for _ in range(50)]
    assert ra == [b.raw_readings(board, 0.1) for _ in range(50)]
    forces = np.array([_wrench(config, a, 'link2', 0.1)[0][:3] for _ in range(200)])
    np.testing.assert_allclose(forces.mean(axis=0), [0.0, -12.0, 4.0], atol=0.02)


@pytest.mark.parametrize('scene, match', [
    ({'scene': {'contacts': [{'link': 'link9', 'force_n': [0, 0, 1]}]}}, 'link'),
    ({'scene': {'contacts': [{'link': 'link1', 'force_n': [0, 1]}]}}, 'force_n'),
    ({'scene': {'obstacles': [{'link': 'link1', 'sensor': 'ir9', 'start_m': 1,
                               'end_m': 0.2}]}}, 'sensor'),
    ({'scene': {'noise_counts': -1}}, 'noise_counts'),
    ({'other': 1}, 'scene'),
])
def test_bad_scene_is_rejected(config, scene, match):
    with pytest.raises(SensorsConfigError, match=match):
        parse_scene(scene, config)


@pytest.mark.parametrize('scene, key, unknown', [
    ({'obstacle': []}, 'scene', 'obstacle'),                        # for `obstacles:`
    ({'contacts': [{'link': 'link1', 'force_n': [0, 0, 1], 'strat_s': 1.0}]},
     'scene.contacts[0]', 'strat_s'),
    ({'obstacles': [{'link': 'link1', 'sensor': 'ir1', 'start_m': 0.5, 'end_m': 0.2,
                     'duration': 2.0}]}, 'scene.obstacles[0]', 'duration'),
    ({'silent': [{'link': 'link2', 'start_s': 1.0, 'until_s': 2.0}]}, 'scene.silent[0]',
     'until_s'),
    ({'corrupt': [{'link': 'link3', 'every_n': 2, 'bits': 1}]}, 'scene.corrupt[0]', 'bits'),
])
def test_unknown_key_is_rejected_naming_its_path(config, scene, key, unknown):
    with pytest.raises(SensorsConfigError) as info:
        parse_scene({'scene': scene}, config, source='scene.yaml')
    assert info.value.key == key
    assert str(info.value) == f"scene.yaml: {key}: unknown key(s) ['{unknown}'] (a typo?)"
    with pytest.raises(SensorsConfigError, match=r"unknown key\(s\) \['sceen'\]"):
        parse_scene({'scene': {}, 'sceen': scene}, config)


def test_defaults_and_the_plants_world_section(config):
    scene = parse_scene({'scene': {'world': {'bodies': 'not read here'},
                                   'silent': [{'link': 'link2'}],
                                   'contacts': [{'link': 'link1', 'force_n': [1, 2, 3]}],
                                   'corrupt': [{'link': 'link3', 'every_n': 4,
                                                'end_s': math.inf}]}}, config)
    assert scene.silent[0].start_s == 0.0 and scene.silent[0].end_s == math.inf
    assert scene.contacts[0].force_n == (1.0, 2.0, 3.0)
    assert (scene.noise_counts, scene.seed, scene.line_noise_bytes) == (0.0, 1, 0)
    assert parse_scene(None, config) == parse_scene({'scene': {}}, config)
    with pytest.raises(SensorsConfigError, match=r'scene\.contacts\[0\]\.end_s: must not be NaN'):
        parse_scene({'scene': {'contacts': [{'link': 'link1', 'force_n': [1, 2, 3],
                                             'end_s': math.nan}]}}, config)

"""camera_info: the head camera's calibration YAML loaded and validated, every error naming the
key."""

import copy

import pytest
import yaml

from fumsnake_sensors.camera_info import load_camera_info, parse_camera_info
from fumsnake_sensors.errors import SensorsConfigError


def test_camera_info_default_file():
    info = load_camera_info('')
    assert (info.image_width, info.image_height) == (640, 480)
    assert info.camera_name == 'head_camera'
    assert len(info.camera_matrix) == 9 and len(info.projection_matrix) == 12
    assert info.distortion_model == 'plumb_bob' and len(info.distortion_coefficients) == 5
    fx, cx = info.camera_matrix[0], info.camera_matrix[2]
    assert cx == info.image_width / 2
    assert fx == pytest.approx(320.0 / 0.57735, rel=1e-4)    # 60 deg horizontal field of view


@pytest.mark.parametrize('key, value, match', [
    ('image_width', 0, 'image_width'),
    ('camera_matrix', {'rows': 3, 'cols': 3, 'data': [1.0] * 8}, 'camera_matrix.data'),
    ('projection_matrix', {'rows': 3, 'cols': 3, 'data': [1.0] * 9}, 'projection_matrix'),
    ('distortion_model', '', 'distortion_model'),
    ('rectification_matrix', {'rows': 3, 'cols': 3, 'data': [float('nan')] * 9}, 'finite'),
])
def test_camera_info_errors(repo_root, key, value, match):
    data = yaml.safe_load((repo_root / 'config' / 'head_camera.yaml').read_text())
    data = copy.deepcopy(data)
    data[key] = value
    with pytest.raises(SensorsConfigError, match=match):
        parse_camera_info(data)


@pytest.mark.parametrize('path, key', [
    (('camera_matrix', 'type'), 'camera_matrix'),
    (('distortion_coefficients', 'model'), 'distortion_coefficients'),
    (('distortion_coefficents',), ''),                 # a typo of distortion_coefficients
])
def test_camera_info_unknown_key_is_rejected_naming_its_path(repo_root, path, key):
    data = yaml.safe_load((repo_root / 'config' / 'head_camera.yaml').read_text())
    node = data
    for name in path[:-1]:
        node = node[name]
    node[path[-1]] = 1
    with pytest.raises(SensorsConfigError) as info:
        parse_camera_info(data, source='cam.yaml')
    assert info.value.key == key
    where = f'cam.yaml: {key}' if key else 'cam.yaml'
    assert str(info.value) == f"{where}: unknown key(s) ['{path[-1]}'] (a typo?)"


def test_camera_info_distortion_of_any_length(repo_root):
    data = yaml.safe_load((repo_root / 'config' / 'head_camera.yaml').read_text())
    data['distortion_model'] = 'rational_polynomial'
    data['distortion_coefficients'] = {'rows': 1, 'cols': 8, 'data': [0.5] * 8}
    assert parse_camera_info(data).distortion_coefficients == (0.5,) * 8
    data['distortion_coefficients']['cols'] = 5
    with pytest.raises(SensorsConfigError, match=r'distortion_coefficients\.data: expected a '
                                                 'list of 5 numbers'):
        parse_camera_info(data)

"""Presets: the paper's values, and every preset runnable on both robots."""

import math

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_gait.gait import PRESETS, UnknownPreset, preset, preset_degrees, validate_params


def test_sidewinding_is_eq21():
    p = preset_degrees('sidewinding')
    assert p == {'amplitude_h_deg': 25.0, 'omega_h_deg_s': 110.0, 'phase_h_deg': -50.0,
                 'offset_h_deg': 0.0, 'amplitude_v_deg': 25.0, 'omega_v_deg_s': 110.0,
                 'phase_v_deg': -50.0, 'offset_v_deg': 0.0, 'phase_hv_deg': 0.0}


def test_planar_presets_use_one_axis():
    assert preset('lateral_undulation').amplitude_v_rad == 0.0
    assert preset('vertical_wave').amplitude_h_rad == 0.0
    assert preset('turning').offset_h_rad != 0.0
    assert preset('rolling').phase_h_rad == 0.0
    assert preset('rolling').phase_hv_rad == pytest.approx(math.pi / 2)


@pytest.mark.parametrize('config', ['fumsnake5.yaml', 'paper_sim.yaml'])
@pytest.mark.parametrize('name', sorted(PRESETS))
def test_every_preset_is_valid_on_every_robot(config, name):
    robot = load_robot_config(config)
    validate_params(preset(name), joint_limit_rad=robot.joint_limit_rad,
                    max_speed_rad_s=robot.servo_model.no_load_speed_rad_s)


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(UnknownPreset, match="unknown gait preset 'slither'.*sidewinding"):
        preset('slither')


def test_preset_values_are_copies():
    preset_degrees('sidewinding')['amplitude_h_deg'] = 99.0
    assert preset_degrees('sidewinding')['amplitude_h_deg'] == 25.0

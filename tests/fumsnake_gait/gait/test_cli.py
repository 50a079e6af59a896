"""gait.cli: the gait options of the offline commands."""

import argparse
import math

import pytest

from fumsnake_gait.gait.cli import add_gait_arguments, gait_from_args
from fumsnake_gait.gait.presets import PRESETS


def parse(*argv):
    parser = argparse.ArgumentParser()
    add_gait_arguments(parser)
    return gait_from_args(parser.parse_args(list(argv)))


def test_the_default_is_eq21_and_overrides_are_degrees():
    eq21 = parse()
    assert eq21.amplitude_h_rad == pytest.approx(math.radians(25.0))
    assert eq21.omega_v_rad_s == pytest.approx(math.radians(110.0))
    changed = parse('--gait', 'rolling', '--amplitude-v-deg', '12.5', '--phase-hv-deg', '45')
    assert changed.amplitude_v_rad == pytest.approx(math.radians(12.5))
    assert changed.phase_hv_rad == pytest.approx(math.radians(45.0))
    rolling = PRESETS['rolling']
    assert changed.omega_h_rad_s == pytest.approx(math.radians(rolling['omega_h_deg_s']))


def test_an_unknown_preset_is_refused_by_the_parser():
    parser = argparse.ArgumentParser()
    add_gait_arguments(parser)
    with pytest.raises(SystemExit):
        parser.parse_args(['--gait', 'hopping'])

"""The governor's loop closed offline on the plant (scripts/lib/governed_plant.py): the scenario
of docs/dynamics.md section 15, shortened. A payload of 1.5 kg per link sidewinding at 30 deg
trips the overheating alarm (80 C) at ~80 s with the plain gait; the governor, which sees the
servos' measured load beside the paper model's torques, keeps every winding below the limit
and the body moving."""

import dataclasses
import math
from pathlib import Path

import governed_plant
import pytest

from fumsnake_description.robot_config import load_robot_config, parse_robot_config, read_yaml
from fumsnake_dynamics.governor import GovernorSettings, default_budget
from fumsnake_gait.gait import preset

DURATION_S = 90.0


@pytest.fixture(scope='module')
def payload_robot():
    base = load_robot_config('fumsnake5.yaml')
    raw = read_yaml(Path(base.source))
    raw['robot']['links']['mass_kg'] = 1.5
    return parse_robot_config(raw, source='fumsnake5.yaml with 1.5 kg links')


@pytest.fixture(scope='module')
def request_30():
    return dataclasses.replace(preset('sidewinding'), amplitude_h_rad=math.radians(30.0),
                               amplitude_v_rad=math.radians(30.0))


def test_the_plain_gait_trips_and_the_governed_one_does_not(payload_robot, request_30):
    plain = governed_plant.run(payload_robot, request_30, DURATION_S, settings=None)
    assert plain.first_trip_s is not None and plain.first_trip_s < DURATION_S
    torque_fraction, heating_level = default_budget(payload_robot.servo_model)   # the stack's
    settings = GovernorSettings(torque_fraction=torque_fraction, heating_level=heating_level)
    governed = governed_plant.run(payload_robot, request_30, DURATION_S, settings=settings)
    assert governed.first_trip_s is None
    assert governed.temperature_c.max() < governed_plant.TEMPERATURE_LIMIT_C
    assert min(s for _, s in governed.scale) < 1.0           # it acted
    period = 2.0 * math.pi / request_30.omega_h_rad_s
    speed = governed_plant.speed_m_s(governed.t, governed.tail_xy, period, 3.0)
    plain_speed = governed_plant.speed_m_s(plain.t, plain.tail_xy, period, 3.0)
    assert 0.3 * plain_speed < speed < plain_speed

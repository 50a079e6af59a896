"""mock.loads: the external torque each emulated servo feels."""

import math

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.mock.loads import servo_torques

CONFIG = load_robot_config('fumsnake5.yaml')
POSITION_UNIT_RAD = math.radians(300.0) / 1023.0  # the RX-64's position register, here again


def register_of(spec, joint_rad: float) -> float:
    """Position register of a joint angle (servo angle = sign * joint + zero offset)."""
    return 512 + (spec.sign * joint_rad + spec.zero_offset_rad) / POSITION_UNIT_RAD


def test_gravity_estimate_at_the_servos_positions():
    angles = {s.joint: (0.3 if s.joint.endswith('_v') else 0.2) * (1 if s.id % 2 else -1)
              for s in CONFIG.servos}
    positions = {s.id: register_of(s, angles[s.joint]) for s in CONFIG.servos}
    torques = servo_torques(CONFIG, positions)
    m, g, length = CONFIG.links.mass_kg, CONFIG.ground.gravity_m_s2, CONFIG.links.length_m
    for s in CONFIG.servos:
        q = angles[s.joint]
        # half a link's weight at half its length lifted by a vertical joint, none on a
        # horizontal one; back to the servo frame with the joint's sign
        joint_nm = math.copysign(m * g * length / 4 * math.cos(q), q) \
            if s.joint.endswith('_v') else 0.0
        assert torques[s.id] == pytest.approx(s.sign * joint_nm, rel=1e-9, abs=1e-12), s.joint


def test_servos_the_robot_does_not_list_get_nothing():
    positions = {s.id: 512.0 for s in CONFIG.servos} | {99: 512.0}
    torques = servo_torques(CONFIG, positions)
    assert set(torques) == set(CONFIG.servo_ids)
    assert all(t == 0.0 for t in torques.values())   # straight: the ground carries every link

"""RX-64 units and conversions, checked against hand-computed register values."""

import math

import pytest

from fumsnake_driver import rx64
from fumsnake_driver.rx64 import JointMapping


def test_control_table_layout():
    covered = [a for a in range(50) if rx64.REGISTER_AT[a] is not None]
    assert covered == list(range(50))
    assert rx64.REGISTER_AT[31].name == 'Goal Position'
    assert rx64.REGISTER_AT[0].init == 64
    sizes = {r.address: r.size for r in rx64.CONTROL_TABLE}
    assert sizes[30] == sizes[32] == sizes[34] == sizes[36] == 2
    assert sum(r.size for r in rx64.CONTROL_TABLE) == 50


def test_the_mapping_of_a_configured_servo_is_the_e_manuals_formula():
    """JointMapping.of: the one register <-> joint conversion (the driver, the mock bus, the
    run's and the soak's goal summaries): servo angle = (register - 512) x 300/1023 deg, joint
    = sign x (servo angle - zero offset)."""
    from fumsnake_description.robot_config import load_robot_config

    robot = load_robot_config('fumsnake5.yaml')
    for servo in robot.servos:
        m = JointMapping.of(servo, robot.joint_limit_rad)
        assert m == JointMapping(servo.sign, servo.zero_offset_rad, robot.joint_limit_rad)
        for register in (410, 512, 600):
            expected = servo.sign * ((register - 512) * 300 / 1023
                                     - math.degrees(servo.zero_offset_rad))
            assert math.degrees(m.to_joint(register)) == pytest.approx(expected, abs=1e-12)

def test_limits_30_degrees_centre():
    m = JointMapping(1, 0.0, math.radians(30))
    # 30 deg / (300/1023 deg) = 102.3 units -> 512 +- 102
    assert m.register_limits == (410, 614)
    assert m.to_register(math.radians(45)) == (614, True)
    assert m.to_register(math.radians(-45)) == (410, True)
    assert m.to_register(0.0) == (512, False)
    assert math.degrees(m.to_joint(614)) == pytest.approx(102 * 300 / 1023)


def test_sign_and_zero_offset():
    m = JointMapping(-1, math.radians(10), math.radians(30))
    zero = 512 + 10 / (300 / 1023)  # 546.1
    assert m.register_limits == (math.ceil(zero - 102.3), math.floor(zero + 102.3))
    reg, clamped = m.to_register(math.radians(5))
    assert not clamped and reg == round(zero - 5 / (300 / 1023))
    assert m.to_joint(reg) == pytest.approx(math.radians(5), abs=rx64.POSITION_UNIT_RAD)
    assert m.speed_to_joint(100) == pytest.approx(-100 * 0.111 * 2 * math.pi / 60)
    assert m.speed_to_joint(100 | 0x400) == pytest.approx(100 * 0.111 * 2 * math.pi / 60)


def test_mapping_rejects_range_off_the_servo():
    with pytest.raises(ValueError, match='does not fit'):
        JointMapping(1, math.radians(140), math.radians(30))


def test_directional_and_effort():
    assert rx64.decode_directional(0x400 | 512) == -512
    assert rx64.encode_directional(-512) == 0x400 | 512
    assert rx64.encode_directional(5000) == 1023
    m = JointMapping(1, 0.0, 0.5)
    assert m.load_to_effort(1023, 4.24) == pytest.approx(4.24)
    assert m.load_to_effort(0x400 | 1023, 4.24) == pytest.approx(-4.24)


def test_speed_register():
    # 1 rad/s = 9.549 rpm = 86.03 units -> 87 (rounded up)
    assert rx64.speed_register(1.0) == 87
    assert rx64.speed_register(0.0) == 1  # never 0 (= full speed)
    assert rx64.speed_register(100.0) == 1023
    with pytest.raises(ValueError):
        rx64.speed_register(math.nan)


def test_baud_register():
    assert rx64.register_from_baud(1_000_000) == 1
    assert rx64.register_from_baud(57_600) == 34
    assert rx64.baud_from_register(254) == pytest.approx(7843.1, abs=0.1)
    with pytest.raises(ValueError):
        rx64.register_from_baud(3_000_000)

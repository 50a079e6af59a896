"""servo: the RX-64 firmware and motor law of the plant, against hand-computed cases."""

import math

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.plant_port import COMMAND_FIELDS, STATE_FIELDS
from fumsnake_sim.errors import SimConfigError
from fumsnake_sim.servo import ServoBank, ServoElectromechanics, factory_command

ROBOT = load_robot_config('fumsnake5.yaml')
EM = ServoElectromechanics.from_config(ROBOT)
UNIT = math.radians(300.0 / 1023.0)   # one position register unit, rad
C = {name: i for i, name in enumerate(COMMAND_FIELDS)}
S = {name: i for i, name in enumerate(STATE_FIELDS)}


def test_constants_follow_the_ratings():
    # 5.3 N m at 18.5 V, 64 rpm, 2.6 A; supply 14.8 V: torque and speed scale with voltage
    assert EM.stall_torque_nm == pytest.approx(5.3 * 14.8 / 18.5)
    assert EM.no_load_speed_rad_s == pytest.approx(64 * 14.8 / 18.5 * 2 * math.pi / 60)
    assert EM.torque_constant_nm_a == pytest.approx(5.3 / 2.6)
    assert EM.winding_resistance_ohm == pytest.approx(18.5 / 2.6)
    # at the rated stall current the winding dissipates V I = 18.5 V x 2.6 A
    assert EM.steady_rise_k(5.3) == pytest.approx(20.0 * 18.5 * 2.6)


def test_a_robot_without_a_sim_section_has_no_plant():
    robot = load_robot_config('fumsnake5.yaml')
    with pytest.raises(SimConfigError, match='no `sim:` section'):
        ServoElectromechanics.from_config(type(robot)(**{**vars(robot), 'sim': None}))


def bank(n=1, position=0.0):
    b = ServoBank(EM, np.full(n, position))
    b.command[:, C['torque_enabled']] = 1.0
    return b


def one_step(b, theta, omega=0.0, dt=1e-3):
    return float(b.torque(np.array([theta]), np.array([omega]), dt)[0])


def test_compliance_curve_margin_slope_punch_and_limit():
    """Output 0 inside the margin, at least punch outside it, linear over the slope, clipped
    at the Torque Limit (RX-64 e-Manual, compliance)."""
    stall = EM.stall_torque_nm
    margin, punch = UNIT, 32 / 1023      # factory margin 1, slope 32 units, punch 32

    def torque_at(error, limit=1.0):
        b = bank(position=error)          # setpoint at the shaft: then the goal is reached
        b.command[:, C['goal_rad']] = error
        b.command[:, C['torque_limit']] = limit
        b.torque(np.array([error]), np.array([0.0]), 1e-3)   # torque on: setpoint = shaft
        return one_step(b, 0.0)           # the shaft sits 'error' short of the setpoint

    assert torque_at(0.5 * margin) == 0.0
    assert torque_at(-0.5 * margin) == 0.0
    just_out = margin + 0.1 * UNIT
    assert torque_at(just_out) == pytest.approx(stall * punch)        # punch, not 0.1/32
    assert torque_at(-just_out) == pytest.approx(-stall * punch)
    mid = margin + 16 * UNIT
    assert torque_at(mid) == pytest.approx(stall * 16 / 32)
    assert torque_at(margin + 64 * UNIT) == pytest.approx(stall)      # clipped at 100 %
    assert torque_at(mid, limit=0.25) == pytest.approx(stall * 0.25 * 16 / 32)
    assert torque_at(margin + 64 * UNIT, limit=0.25) == pytest.approx(0.25 * stall)


def test_back_emf_takes_torque_away_with_speed():
    b = bank()
    b.command[:, C['goal_rad']] = 1.0
    b.torque(np.array([0.0]), np.array([0.0]), 1e-3)
    b.setpoint_rad[:] = 1.0                # far ahead of the shaft: full output
    half = 0.5 * EM.no_load_speed_rad_s
    assert one_step(b, 0.0, omega=half) == pytest.approx(0.5 * EM.stall_torque_nm)
    assert one_step(b, 0.0, omega=EM.no_load_speed_rad_s) == pytest.approx(0.0, abs=1e-12)


def test_setpoint_moves_at_moving_speed_capped_by_the_no_load_speed():
    for speed, expected in ((1.0, 1.0), (0.0, EM.no_load_speed_rad_s),
                            (50.0, EM.no_load_speed_rad_s)):
        b = bank()
        b.command[:, C['goal_rad']] = 2.0
        b.command[:, C['speed_rad_s']] = speed
        for _ in range(100):
            one_step(b, 0.0, dt=1e-3)
        assert b.setpoint_rad[0] == pytest.approx(expected * 0.1, rel=1e-9), speed


def test_torque_on_starts_the_setpoint_at_the_shaft():
    b = ServoBank(EM, np.array([0.0]))
    b.command[:, C['goal_rad']] = 0.5
    assert one_step(b, 0.3) == 0.0                    # torque off: no drive
    b.command[:, C['torque_enabled']] = 1.0
    one_step(b, 0.3, dt=1e-3)
    assert b.setpoint_rad[0] == pytest.approx(0.3 + EM.no_load_speed_rad_s * 1e-3)


def test_saturation_time_counts_only_while_the_limit_is_not_enough():
    b = bank()
    b.command[:, C['goal_rad']] = 1.0
    b.command[:, C['speed_rad_s']] = 0.0
    b.torque(np.array([0.0]), np.array([0.0]), 1e-3)
    for _ in range(199):
        one_step(b, 0.0)                          # jammed at 0, setpoint runs away
    assert b.saturated_s[0] == pytest.approx(0.2 - (32 * UNIT + UNIT) / EM.no_load_speed_rad_s,
                                             abs=2e-3)
    b.command[:, C['goal_rad']] = 0.0
    for _ in range(400):
        one_step(b, 0.0)
    assert b.saturated_s[0] == 0.0


def test_heating_is_first_order_toward_the_i2r_rise():
    b = bank()
    tau_th = ROBOT.servo_model.thermal_time_constant_s
    b.command[:, C['goal_rad']] = 10.0                # saturated at full output, shaft held
    theta = np.array([0.0])
    dt = 0.01
    for _ in range(round(tau_th / dt)):
        b.torque(theta, np.array([0.0]), dt)
    rise = EM.steady_rise_k(EM.stall_torque_nm)
    # one time constant at constant torque (after the setpoint's first few steps): 63 %
    assert b.temperature_c[0] - 25.0 == pytest.approx(rise * (1 - math.exp(-1)), rel=2e-3)


def test_factory_registers():
    cmd = factory_command(3, [0.1, 0.2, 0.3])
    assert cmd.shape == (3, len(COMMAND_FIELDS))
    assert np.all(cmd[:, C['torque_enabled']] == 0)
    assert np.allclose(cmd[:, C['goal_rad']], [0.1, 0.2, 0.3])
    assert np.all(cmd[:, C['cw_slope_rad']] == pytest.approx(32 * UNIT))
    assert np.all(cmd[:, C['torque_limit']] == 1.0)
    state = ServoBank(EM, np.zeros(3)).state
    assert state.shape == (3, len(STATE_FIELDS))
    assert np.all(state[:, S['temperature_c']] == ROBOT.sim.servo.ambient_c)

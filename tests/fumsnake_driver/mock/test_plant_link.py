"""mock.plant_link: the emulated servos' shafts are joints of the plant (fumsnake_sim).

The plant runs in this process (deterministic steps, no wall clock) behind a real port file; the
bus is spoken to in raw Protocol 1.0 bytes, as the driver would.
"""

import math

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver import rx64
from fumsnake_driver.mock.emulated_bus import Faults, MockBus
from fumsnake_driver.mock.emulated_servo import ServoPhysics
from fumsnake_driver.mock.serve_process import MockBusSpec, plant_link
from fumsnake_driver.protocol1 import ErrorBit, encode_read, encode_write, u16
from fumsnake_nodekit.plant_port import COMMAND_FIELDS
from fumsnake_sim.plant_process import PlantRunner, PlantSpec

ROBOT = load_robot_config('fumsnake5.yaml')
STALL_NM = ROBOT.servo_model.available_stall_torque_nm
HEAD_H = ROBOT.servo_for_joint('joint4_h').id        # turns the head in the ground plane
C = {name: i for i, name in enumerate(COMMAND_FIELDS)}


@pytest.fixture
def rig(tmp_path):
    runner = PlantRunner(PlantSpec(robot_config='fumsnake5.yaml',
                                   port_path=str(tmp_path / 'plant')))
    spec = MockBusSpec(config=ROBOT, servo_ids=ROBOT.servo_ids, link_path='',
                       wire_timing=False, plant_port=str(tmp_path / 'plant'),
                       physics=ServoPhysics(stall_torque_nm=STALL_NM, overload_trip_s=0.5))
    bus = MockBus(list(ROBOT.servo_ids), wire_timing=False, physics=spec.physics,
                  plant=plant_link(spec))
    clock = [1.0]

    def ask(data: bytes) -> bytes:
        return b''.join(r.data for r in bus.transact(data, clock[0]))

    def advance(seconds: float) -> None:
        runner.advance(round(seconds / runner.plant.dt_s))
        clock[0] += seconds

    yield runner, bus, ask, advance
    runner.close()


def read_u16(ask, servo_id: int, address: int) -> tuple[int, int]:
    """(error byte, value) of a 2-byte READ."""
    reply = ask(encode_read(servo_id, address, 2))
    return reply[4], reply[5] | (reply[6] << 8)


def present_angle_rad(ask, servo_id: int) -> float:
    return (read_u16(ask, servo_id, rx64.Addr.PRESENT_POSITION)[1] - 512) * rx64.POSITION_UNIT_RAD


def test_present_registers_are_the_plants_shaft(rig):
    runner, bus, ask, advance = rig
    plant = runner.plant
    row = ROBOT.joint_names.index('joint4_h')
    start = present_angle_rad(ask, HEAD_H)
    assert start == pytest.approx(plant.servo_angle()[row], abs=rx64.POSITION_UNIT_RAD)
    ask(encode_write(HEAD_H, rx64.Addr.TORQUE_ENABLE, b'\x01'))
    goal = round(512 + math.radians(20) / rx64.POSITION_UNIT_RAD)
    ask(encode_write(HEAD_H, rx64.Addr.GOAL_POSITION, u16(goal) + u16(100)))  # 100 = 1.16 rad/s
    assert runner.port.command[row, C['torque_enabled']] == 1.0
    assert runner.port.command[row, C['goal_rad']] == pytest.approx(
        (goal - 512) * rx64.POSITION_UNIT_RAD)
    assert runner.port.command[row, C['speed_rad_s']] == pytest.approx(
        100 * rx64.SPEED_UNIT_RAD_S)
    advance(1.0)
    angle = present_angle_rad(ask, HEAD_H)
    assert angle == pytest.approx(plant.servo_angle()[row], abs=rx64.POSITION_UNIT_RAD)
    assert angle == pytest.approx(math.radians(20), abs=math.radians(1.0))
    _, load = read_u16(ask, HEAD_H, rx64.Addr.PRESENT_LOAD)
    expected = plant.servo_state().torque_nm[row] / STALL_NM * 1023
    assert rx64.decode_directional(load) == pytest.approx(expected, abs=1.0)
    _, temperature = ask(encode_read(HEAD_H, rx64.Addr.PRESENT_TEMPERATURE, 1))[4:6]
    assert temperature == round(plant.servo_state().temperature_c[row])


def test_a_jammed_shaft_trips_overload_and_the_alarm_cuts_the_torque(rig):
    runner, bus, ask, advance = rig
    row = ROBOT.joint_names.index('joint4_h')
    ask(encode_write(HEAD_H, rx64.Addr.TORQUE_ENABLE, b'\x01'))
    bus.set_faults(Faults(stuck_ids=frozenset({HEAD_H})))
    goal = round(512 + math.radians(25) / rx64.POSITION_UNIT_RAD)
    ask(encode_write(HEAD_H, rx64.Addr.GOAL_POSITION, u16(goal)))
    assert runner.port.command[row, C['stuck']] == 1.0
    advance(0.3)
    error, load = read_u16(ask, HEAD_H, rx64.Addr.PRESENT_LOAD)
    assert not error & ErrorBit.OVERLOAD              # saturated, not yet for overload_trip_s
    assert rx64.decode_directional(load) == pytest.approx(1023, abs=1)   # full torque
    advance(0.5)
    error, limit = read_u16(ask, HEAD_H, rx64.Addr.TORQUE_LIMIT)
    assert error & ErrorBit.OVERLOAD
    assert limit == 0                                  # alarm shutdown (e-Manual RX-64)
    advance(0.05)
    assert runner.port.command[row, C['torque_limit']] == 0.0
    # no drive left (but the shorted motor's braking of the jam's micro-motion)
    assert abs(runner.plant.servo_state().torque_nm[row]) < 1e-3


def test_overload_fault_is_a_load_on_the_shaft(rig):
    runner, bus, ask, advance = rig
    row = ROBOT.joint_names.index('joint4_h')
    bus.set_faults(Faults(overload_ids=frozenset({HEAD_H})))
    ask(encode_read(HEAD_H, rx64.Addr.PRESENT_POSITION, 2))
    assert runner.port.command[row, C['external_torque_nm']] == pytest.approx(1.5 * STALL_NM)
    advance(0.5)                                       # torque off: pushed to the stop
    assert present_angle_rad(ask, HEAD_H) == pytest.approx(ROBOT.joint_limit_rad,
                                                           abs=math.radians(1.0))


def test_an_overload_alarm_clears_once_the_load_is_gone_so_the_servo_can_be_recovered(rig):
    """The soak's overloaded (and stuck) servos stayed in alarm shutdown: the bit was latched
    until a non-zero Torque Limit was written, and the driver writes it back only once the bit
    has stayed clear. Now: latched while the forced load is more than Max Torque holds."""
    runner, bus, ask, advance = rig
    ask(encode_write(HEAD_H, rx64.Addr.TORQUE_ENABLE, b'\x01'))
    bus.set_faults(Faults(overload_ids=frozenset({HEAD_H})))
    advance(1.0)
    error, limit = read_u16(ask, HEAD_H, rx64.Addr.TORQUE_LIMIT)
    assert error & ErrorBit.OVERLOAD and limit == 0         # tripped: alarm shutdown
    advance(0.5)
    error, limit = read_u16(ask, HEAD_H, rx64.Addr.TORQUE_LIMIT)
    assert error & ErrorBit.OVERLOAD and limit == 0         # latched while the load is there
    bus.set_faults(Faults())
    advance(0.05)
    error, limit = read_u16(ask, HEAD_H, rx64.Addr.TORQUE_LIMIT)
    assert not error & ErrorBit.OVERLOAD and limit == 0     # clear; the limit waits for the host
    ask(encode_write(HEAD_H, rx64.Addr.TORQUE_LIMIT, u16(1023)))
    advance(0.5)
    error, limit = read_u16(ask, HEAD_H, rx64.Addr.TORQUE_LIMIT)
    assert not error & ErrorBit.OVERLOAD and limit == 1023  # recovered: driving again


def test_overheating_trips_at_the_temperature_limit(rig):
    runner, bus, ask, advance = rig
    ask(encode_write(HEAD_H, rx64.Addr.TEMPERATURE_LIMIT, b'\x1e'))   # 30 degC
    ask(encode_write(HEAD_H, rx64.Addr.TORQUE_ENABLE, b'\x01'))
    bus.set_faults(Faults(stuck_ids=frozenset({HEAD_H})))
    goal = round(512 + math.radians(3) / rx64.POSITION_UNIT_RAD)   # a small, steady push
    ask(encode_write(HEAD_H, rx64.Addr.GOAL_POSITION, u16(goal)))
    seen = []
    for _ in range(60):
        advance(0.5)
        error, _ = read_u16(ask, HEAD_H, rx64.Addr.PRESENT_POSITION)
        _, temperature = ask(encode_read(HEAD_H, rx64.Addr.PRESENT_TEMPERATURE, 1))[4:6]
        seen.append((temperature, bool(error & ErrorBit.OVERHEATING)))
        if error & ErrorBit.OVERHEATING:
            break
    assert seen[-1][1], seen
    # the condition is the winding above the limit; the register shows whole degrees
    assert seen[-1][0] >= 30 and all(t <= 30 for t, _ in seen[:-1])
    assert read_u16(ask, HEAD_H, rx64.Addr.TORQUE_LIMIT)[1] == 0


def test_a_bus_that_goes_away_leaves_a_limp_body(rig):
    runner, bus, ask, advance = rig
    for servo_id in ROBOT.servo_ids:
        ask(encode_write(servo_id, rx64.Addr.TORQUE_ENABLE, b'\x01'))
    assert set(runner.port.command[:, C['torque_enabled']]) == {1.0}
    bus.plant.detach(ROBOT.servo_ids)
    assert set(runner.port.command[:, C['torque_enabled']]) == {0.0}

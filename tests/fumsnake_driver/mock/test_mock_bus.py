"""The emulated RX-64 bus answers raw Protocol 1.0 bytes as the servo does.

Every request and every expected reply is written out as bytes here (checksums computed by hand
or with the formula of the reference sheet), so the SDK's forgiving receiver cannot hide a bug.
"""

import math

import pytest

from fumsnake_driver import rx64
from fumsnake_driver.mock.emulated_bus import Faults, MockBus
from fumsnake_driver.mock.emulated_servo import ServoPhysics


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def pkt(*body: int) -> bytes:
    """A packet from ID, LEN, INST/ERR, params, with its checksum."""
    return b'\xff\xff' + bytes(body) + bytes(((~sum(body)) & 0xFF,))


@pytest.fixture
def bus():
    return MockBus([1, 2, 3], wire_timing=False)


def ask(bus, data: bytes, now_s: float = 1.0) -> bytes:
    return b''.join(r.data for r in bus.transact(data, now_s))


def test_ping_and_temperature_read_examples(bus):
    assert ask(bus, h('FF FF 01 02 01 FB')) == h('FF FF 01 02 00 FC')
    bus.servo(1).temperature_c = 32.0
    bus.servo(1).step(1e-6)
    bus.servo(1).temperature_c = 32.0
    bus.servo(1)._update_sensors(0.0, 0.0)
    assert ask(bus, h('FF FF 01 04 02 2B 01 CC')) == h('FF FF 01 03 00 20 DB')


def test_model_number_and_whole_table_read(bus):
    assert ask(bus, pkt(2, 4, 2, 0, 2)) == pkt(2, 4, 0, 64, 0)
    reply = ask(bus, pkt(2, 4, 2, 0, 50))
    assert len(reply) == 56 and reply[5:7] == b'\x40\x00' and reply[5 + 3] == 2


def test_silence_for_broadcast_and_absent_ids(bus):
    assert ask(bus, pkt(0xFE, 2, 1)) == b''          # broadcast PING
    assert ask(bus, pkt(9, 2, 1)) == b''             # no such servo
    assert ask(bus, pkt(0xFE, 4, 2, 36, 2)) == b''   # broadcast READ
    bus.set_faults(Faults(absent_ids=frozenset({2})))
    assert ask(bus, pkt(2, 2, 1)) == b''
    assert ask(bus, pkt(1, 2, 1)) == pkt(1, 2, 0)


def test_checksum_errors(bus):
    bad_ping = h('FF FF 01 02 01 FA')
    assert ask(bus, bad_ping) == b''                               # PING: no reply
    bad_write = bytearray(pkt(1, 4, 3, 25, 1))
    bad_write[-1] ^= 1
    assert ask(bus, bytes(bad_write)) == pkt(1, 2, 0x10)           # Checksum bit
    assert bus.servo(1).get(rx64.Addr.LED) == 0                    # not executed


def test_instruction_error_for_instructions_the_rx64_lacks(bus):
    assert ask(bus, pkt(1, 2, 0x92)) == pkt(1, 2, 0x40)            # BULK_READ
    assert ask(bus, pkt(1, 5, 0x82, 36, 2, 1)) == pkt(1, 2, 0x40)  # SYNC_READ
    assert ask(bus, pkt(1, 2, 0x05)) == pkt(1, 2, 0x40)            # ACTION with nothing pending


def test_range_errors_and_access_rights(bus):
    assert ask(bus, pkt(1, 4, 2, 45, 10)) == pkt(1, 2, 0x08)       # read past 49
    assert ask(bus, pkt(1, 5, 3, 36, 0, 1)) == pkt(1, 2, 0x08)     # Present Position is R
    assert ask(bus, pkt(1, 4, 3, 16, 3)) == pkt(1, 2, 0x08)        # SRL 3 out of range
    assert ask(bus, pkt(1, 5, 3, 30, 0x00, 0x04)) == pkt(1, 2, 0x08)  # goal 1024
    assert ask(bus, pkt(1, 4, 3, 0, 5)) == pkt(1, 2, 0x08)         # model number is R


def test_goal_outside_angle_limits_is_refused(bus):
    # CW limit 410, CCW limit 614 (both bytes of each in one packet)
    assert ask(bus, pkt(1, 7, 3, 6, 0x9A, 0x01, 0x66, 0x02)) == pkt(1, 2, 0)
    assert ask(bus, pkt(1, 5, 3, 30, 0x00, 0x02)) == pkt(1, 2, 0)  # 512: inside
    assert ask(bus, pkt(1, 5, 3, 30, 0x67, 0x02)) == pkt(1, 2, 0x02)  # 615: Angle Limit bit
    servo = bus.servo(1)
    assert servo.get(rx64.Addr.GOAL_POSITION) == 512               # unchanged
    truth = [(w.value, w.accepted) for w in bus.take_goal_writes()]
    assert truth == [(512, True), (615, False)]


def test_status_return_level(bus):
    # WRITE SRL := 1 is still answered (old level 2)
    assert ask(bus, pkt(1, 4, 3, 16, 1)) == pkt(1, 2, 0)
    assert ask(bus, pkt(1, 4, 3, 25, 1)) == b''                    # WRITE: silent at SRL 1
    assert bus.servo(1).get(rx64.Addr.LED) == 1                    # ... but applied
    assert ask(bus, pkt(1, 4, 2, 25, 1)) == pkt(1, 3, 0, 1)        # READ answered
    assert ask(bus, pkt(1, 4, 3, 16, 0)) == b''
    assert ask(bus, pkt(1, 4, 2, 25, 1)) == b''                    # READ silent at SRL 0
    assert ask(bus, pkt(1, 2, 1)) == pkt(1, 2, 0)                  # PING always answered


def test_reg_write_and_action(bus):
    assert ask(bus, pkt(1, 4, 4, 25, 1)) == pkt(1, 2, 0)
    assert bus.servo(1).get(rx64.Addr.LED) == 0
    assert ask(bus, pkt(1, 4, 2, 44, 1)) == pkt(1, 3, 0, 1)        # Registered = 1
    assert ask(bus, pkt(0xFE, 2, 5)) == b''                        # broadcast ACTION
    assert bus.servo(1).get(rx64.Addr.LED) == 1
    assert bus.servo(1).get(rx64.Addr.REGISTERED) == 0


def test_sync_write_example_and_garbage_before_header():
    bus = MockBus([0, 1], wire_timing=False)
    garbage = h('00 FF 17')
    example = h('FF FF FE 0E 83 1E 04 00 10 00 50 01 01 20 02 60 03 67')
    assert ask(bus, garbage + example) == b''                      # no status for SYNC_WRITE
    assert bus.servo(0).get(30) == 0x010 and bus.servo(0).get(32) == 0x150
    assert bus.servo(1).get(30) == 0x220 and bus.servo(1).get(32) == 0x360
    assert bus.stats.skipped_bytes == 3


def test_reset_restores_factory_id_and_baud(bus):
    assert ask(bus, pkt(3, 2, 6)) == pkt(3, 2, 0)                  # answered under the old ID
    servo = bus.servos[2]
    assert servo.id == 1 and servo.get(rx64.Addr.BAUD_RATE) == 34
    # now at 57 143 bps it no longer hears the 1 Mbps bus: only the original ID 1 answers
    assert ask(bus, pkt(1, 2, 1)) == pkt(1, 2, 0)
    assert ask(bus, pkt(3, 2, 1)) == b''


def test_lock_leaves_only_ram_24_to_35_writable(bus):
    assert ask(bus, pkt(1, 4, 3, 47, 1)) == pkt(1, 2, 0)
    assert ask(bus, pkt(1, 4, 3, 5, 0)) == pkt(1, 2, 0x08)         # EEPROM locked
    assert ask(bus, pkt(1, 4, 3, 25, 1)) == pkt(1, 2, 0)           # LED still writable
    assert ask(bus, pkt(1, 4, 3, 47, 0)) == pkt(1, 2, 0x08)        # Lock stays until power-off


def test_wire_timing_of_a_reply():
    bus = MockBus([1], wire_timing=True)
    bus.servo(1).table[rx64.Addr.RETURN_DELAY_TIME] = 10           # 20 us
    replies = bus.transact(pkt(1, 4, 2, 36, 2), now_s=5.0)
    # 8 bytes in + 20 us + 8 bytes out, 10 us per byte at 1 Mbps
    assert replies[0].due_s == pytest.approx(5.0 + 80e-6 + 20e-6 + 80e-6)
    # a SYNC_WRITE occupies the wire: the next reply waits for it
    sync = h('FF FF FE 0E 83 1E 04 00 10 00 50 01 01 20 02 60 03 67')
    replies = bus.transact(sync + pkt(1, 4, 2, 36, 2), now_s=6.0)
    assert replies[0].due_s == pytest.approx(6.0 + 180e-6 + 180e-6)
    bus.faults = Faults(extra_latency_s=0.003)
    replies = bus.transact(pkt(1, 2, 1), now_s=7.0)
    assert replies[0].due_s == pytest.approx(7.0 + 60e-6 + 0.003 + 20e-6 + 60e-6)


def test_drop_and_corrupt_faults_are_seeded():
    bus = MockBus([1], wire_timing=False, seed=1)
    bus.set_faults(Faults(drop_reply_rate=0.5))
    answers = [ask(bus, pkt(1, 2, 1)) for _ in range(200)]
    dropped = answers.count(b'')
    assert 70 < dropped < 130 and bus.stats.dropped_replies == dropped
    bus.set_faults(Faults(corrupt_checksum_rate=1.0))
    reply = ask(bus, pkt(1, 2, 1))
    assert reply[:5] == h('FF FF 01 02 00') and reply[5] != 0xFC


PHYSICS = ServoPhysics(stall_torque_nm=4.24, no_load_speed_rad_s=5.36, overload_trip_s=0.5)


def test_moves_at_the_moving_speed_capped_by_no_load_speed():
    bus = MockBus([1], wire_timing=False, physics=PHYSICS)
    ask(bus, pkt(1, 4, 3, 24, 1), now_s=0.0)                       # torque on
    ask(bus, pkt(1, 7, 3, 30, 0x66, 0x02, 100, 0), now_s=0.0)     # goal 614, speed 100 units
    bus.advance(0.25)
    speed = 100 * 0.111 * 2 * math.pi / 60                         # 1.162 rad/s
    expected = 512 + speed * 0.25 / math.radians(300 / 1023)       # 568.8
    assert bus.servo(1).position == pytest.approx(expected, rel=1e-6)
    present_speed = bus.servo(1).get(rx64.Addr.PRESENT_SPEED)
    assert present_speed == round(speed / rx64.SPEED_UNIT_RAD_S)   # CCW: bit 10 clear
    # Moving Speed 0 = full speed = the no-load speed
    ask(bus, pkt(1, 7, 3, 30, 0x00, 0x02, 0, 0), now_s=0.25)      # goal 512
    bus.advance(0.27)
    moved = expected - bus.servo(1).position
    assert moved == pytest.approx(5.36 * 0.02 / math.radians(300 / 1023), rel=1e-6)
    assert bus.servo(1).get(rx64.Addr.PRESENT_SPEED) & 0x400        # CW


def test_each_servo_is_integrated_to_the_moment_it_is_addressed():
    """A READ steps only the servo it asks (the bus's CPU per READ stays small); what the other
    servo reports when it is asked, or after a broadcast, is the same motion regardless."""
    bus = MockBus([1, 2], wire_timing=False, physics=PHYSICS)
    for servo_id in (1, 2):
        ask(bus, pkt(servo_id, 4, 3, 24, 1), now_s=0.0)                        # torque on
        ask(bus, pkt(servo_id, 7, 3, 30, 0x66, 0x02, 100, 0), now_s=0.0)       # goal 614
    speed = 100 * 0.111 * 2 * math.pi / 60                                      # rad/s
    units_per_s = speed / math.radians(300 / 1023)

    def present_position(servo_id, now_s):
        reply = ask(bus, pkt(servo_id, 4, 2, 36, 2), now_s=now_s)
        return reply[5] | reply[6] << 8

    for k in range(1, 51):                                   # servo 1 read every 5 ms
        t = 0.005 * k
        assert present_position(1, t) == round(512 + units_per_s * t)
    assert bus.servo(2).position == 512                      # not asked yet: not stepped
    assert present_position(2, 0.25) == round(512 + units_per_s * 0.25)
    ask(bus, pkt(0xFE, 4, 3, 25, 1), now_s=0.3)              # broadcast LED on: all stepped
    for servo_id in (1, 2):
        assert bus.servo(servo_id).position == pytest.approx(512 + units_per_s * 0.3, rel=1e-9)


def test_load_and_overload_alarm_shutdown_and_clearing():
    bus = MockBus([1], wire_timing=False, physics=PHYSICS)
    ask(bus, pkt(1, 4, 3, 24, 1), now_s=0.0)
    bus.set_external_torques({1: -2.12})                           # half the stall torque, CW
    bus.advance(0.1)
    assert bus.servo(1).get(rx64.Addr.PRESENT_LOAD) == 0x400 | round(1023 / 2)
    bus.set_external_torques({1: 6.0})                             # more than the servo has
    bus.advance(0.3)
    assert ask(bus, pkt(1, 2, 1), now_s=0.3) == pkt(1, 2, 0)       # not yet sustained
    bus.advance(0.75)
    assert bus.servo(1).get(rx64.Addr.TORQUE_LIMIT) == 0           # alarm shutdown acted
    assert ask(bus, pkt(1, 2, 1), now_s=0.75) == pkt(1, 2, 0x20)   # Overload bit in every status
    assert ask(bus, pkt(1, 4, 2, 36, 2), now_s=0.75)[4] == 0x20
    bus.set_external_torques({1: 1.0})                             # load gone
    bus.advance(0.8)
    assert ask(bus, pkt(1, 2, 1), now_s=0.8) == pkt(1, 2, 0)
    # recovery: Torque Limit := Max Torque; it holds again
    ask(bus, pkt(1, 5, 3, 34, 0xFF, 0x03), now_s=0.8)
    bus.advance(1.0)
    assert bus.servo(1).get(rx64.Addr.PRESENT_LOAD) == round(1.0 / 4.24 * 1023)


def test_conditions_overheating_and_voltage_in_every_status():
    bus = MockBus([1], wire_timing=False)
    bus.servo(1).supply_voltage_v = 20.0                           # above Max Voltage 19.0
    assert ask(bus, pkt(1, 2, 1)) == pkt(1, 2, 0x01)
    bus.servo(1).supply_voltage_v = 14.8
    ask(bus, pkt(1, 4, 3, 11, 20))                                 # Temperature Limit 20 C < 25
    assert ask(bus, pkt(1, 2, 1)) == pkt(1, 2, 0x04)


def test_stuck_servo_does_not_move():
    bus = MockBus([1], wire_timing=False, physics=PHYSICS)
    bus.set_faults(Faults(stuck_ids=frozenset({1})))
    ask(bus, pkt(1, 4, 3, 24, 1), now_s=0.0)
    ask(bus, pkt(1, 5, 3, 30, 0x66, 0x02), now_s=0.0)
    bus.advance(1.0)
    assert bus.servo(1).get(rx64.Addr.PRESENT_POSITION) == 512


def test_stuck_servo_drives_into_the_jam_over_its_compliance_slope():
    bus = MockBus([1], wire_timing=False, physics=PHYSICS)
    bus.set_faults(Faults(stuck_ids=frozenset({1})))
    ask(bus, pkt(1, 4, 3, 24, 1), now_s=0.0)                       # torque on
    ask(bus, pkt(1, 5, 3, 30, 528 & 0xFF, 528 >> 8), now_s=0.0)     # goal 16 units ahead
    bus.advance(0.1)  # (absolute times)
    load = bus.servo(1).get(rx64.Addr.PRESENT_LOAD)
    # 16 of the 32-unit compliance slope: half of the torque limit, CCW (bit 10 clear)
    assert load & 0x400 == 0
    assert load & 0x3FF == pytest.approx(1023 * 16 / 32, abs=2)
    ask(bus, pkt(1, 5, 3, 30, 0x66, 0x02), now_s=0.1)              # goal 614: far past the slope
    bus.advance(0.2)
    assert bus.servo(1).get(rx64.Addr.PRESENT_LOAD) & 0x3FF >= 1020
    assert bus.servo(1).get(rx64.Addr.PRESENT_POSITION) == 512     # and it still does not move

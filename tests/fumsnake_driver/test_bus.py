"""Rx64Bus: SDK and hot-path transactions against the mock on a pty, errors as exceptions."""

import time

import pytest

from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.errors import (
    CorruptReplyError,
    NoReplyError,
    PortError,
    ServoRejectedError,
)
from fumsnake_driver.mock.emulated_bus import Faults, MockBus
from fumsnake_driver.mock.pty_server import PtyServer
from fumsnake_driver.protocol1 import ErrorBit


@pytest.fixture
def rig(tmp_path):
    mock = MockBus([1, 2], wire_timing=True)
    server = PtyServer(mock, tmp_path / 'bus')
    server.start()
    # 50 ms beyond the wire time: with 5 ms, about 1 run in 10 of tests/fumsnake_description
    # followed by this file lost a reply to a late serving thread in this process (CI once; the
    # session-4 server too; cause not found: no leftover thread, no GC pause over 1 ms seen)
    bus = Rx64Bus(str(tmp_path / 'bus'), 1_000_000, reply_timeout_s=0.05)
    bus.open()
    try:
        yield mock, server, bus
    finally:
        bus.close()
        server.stop()


def test_ping_read_write_sync(rig):
    mock, _, bus = rig
    assert bus.ping(1) == 64
    status = bus.read_state(2, 34, 8)
    assert status.u16(0) == 1023 and status.u16(2) == 512 and status.error == 0
    bus.write(1, 25, b'\x01')
    assert bus.read_block(1, 25, 1).data == b'\x01'
    bus.sync_write(30, 4, {1: bytes((0x00, 0x02, 10, 0)), 2: bytes((0x10, 0x02, 20, 0))})
    assert bus.read_state(2, 30, 4).data == bytes((0x10, 0x02, 20, 0))
    with pytest.raises(ValueError):
        bus.sync_write(30, 4, {1: b'\x00'})


def test_errors_become_exceptions(rig):
    mock, _, bus = rig
    with pytest.raises(NoReplyError, match='servo 7'):
        bus.read_state(7, 36, 2)
    with pytest.raises(NoReplyError):
        bus.ping(7)
    with pytest.raises(ServoRejectedError) as info:
        bus.read_state(1, 45, 10)  # past address 49
    assert info.value.error & ErrorBit.RANGE
    with pytest.raises(ServoRejectedError, match='RANGE'):
        bus.write(1, 36, b'\x00\x00')  # read-only
    mock.set_faults(Faults(corrupt_checksum_rate=1.0))
    with pytest.raises(CorruptReplyError):
        bus.read_state(1, 36, 2)
    with pytest.raises(CorruptReplyError):
        bus.read_block(1, 36, 2)
    mock.set_faults(Faults())
    mock.servo(1).supply_voltage_v = 25.0  # a condition, not a refusal: returned, not raised
    status = bus.read_state(1, 36, 2)
    assert status.conditions == ErrorBit.INPUT_VOLTAGE


def test_vanished_port_is_a_port_error(rig):
    _, server, bus = rig
    server.set_present(False)
    for _ in range(5):  # whatever pyserial/termios raise inside, the caller sees PortError
        with pytest.raises(PortError):
            bus.read_state(1, 36, 2)
    bus.close()
    with pytest.raises(PortError, match='cannot open'):
        bus.open()


def test_split_read_and_deferred_sync_write(rig):
    mock, _, bus = rig
    bus.sync_write(30, 4, {1: bytes((0x20, 0x02, 10, 0))}, defer=True)
    time.sleep(0.02)
    assert mock.servo(1).get(30) != 0x220  # held back ...
    bus.send_read(1, 30, 4)  # ... and sent in front of the READ, in one write()
    time.sleep(0.005)  # work while the reply is on the wire
    assert bus.receive_read().data == bytes((0x20, 0x02, 10, 0))
    with pytest.raises(RuntimeError):
        bus.receive_read()
    bus.sync_write(30, 4, {2: bytes((0x30, 0x02, 0, 0))}, defer=True)
    bus.write(1, 25, b'\x01')  # any SDK transaction sends a deferred packet first
    assert bus.read_state(2, 30, 2).data == bytes((0x30, 0x02))


def test_pipelined_read_sends_the_next_request_before_decoding(rig):
    """receive_read(next_read) puts the next READ on the wire as soon as this status packet is
    in, also when this one fails, and the next receive_read gets the next servo's reply."""
    mock, _, bus = rig
    for servo_id, register in ((1, 300), (2, 700)):  # torque off: the servos stay there
        servo = mock.servo(servo_id)
        servo.position = float(register)
        servo._set(30, register)
        servo._set(36, register)
    reads_seen = lambda: mock.stats.per_instruction.get('READ', 0)  # noqa: E731
    before = reads_seen()
    bus.send_read(1, 36, 2)
    first = bus.receive_read((2, 36, 2))
    # the second request is on its way before the caller asks for its reply
    deadline = time.monotonic() + 1.0
    while reads_seen() < before + 2 and time.monotonic() < deadline:
        time.sleep(0.0005)
    assert reads_seen() == before + 2
    second = bus.receive_read()
    assert (first.servo_id, first.u16(0)) == (1, 300)
    assert (second.servo_id, second.u16(0)) == (2, 700)
    # a failed read still sends the next one, and its reply is not lost
    bus.send_read(7, 36, 2)  # absent
    with pytest.raises(NoReplyError):
        bus.receive_read((2, 36, 2))
    assert bus.receive_read().u16(0) == 700

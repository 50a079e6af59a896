"""Polls written to the link-board port: a complete write is never a lost bus (pyserial's
write_timeout raised after complete writes whose thread had been descheduled, and the soak saw
link_sensors_node reopen a healthy bus every few seconds)."""

import itertools
import os
import tty

import pytest
import serial
import serial.serialutil

from fumsnake_sensors.errors import LinkPortError
from fumsnake_sensors.port_io import write_all


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(master)
    name = os.ttyname(slave)
    os.close(slave)
    os.set_blocking(master, False)
    yield master, name
    try:
        os.close(master)
    except OSError:
        pass


def jumpy_clock(step_s):
    """A clock that advances ``step_s`` at every reading: a thread descheduled in between."""
    ticks = itertools.count()
    return lambda: next(ticks) * step_s


def test_pyserial_raises_after_a_complete_write_when_its_thread_was_late(pty_pair, monkeypatch):
    master, name = pty_pair
    port = serial.Serial(name, 115200, timeout=0, write_timeout=0.05)
    try:
        monkeypatch.setattr(serial.serialutil.Timeout, 'TIME', staticmethod(jumpy_clock(0.1)))
        with pytest.raises(serial.SerialTimeoutException):
            port.write(b'\xaa\x55poll')
        assert os.read(master, 64) == b'\xaa\x55poll'    # every byte went out all the same
    finally:
        monkeypatch.undo()
        port.close()


def test_write_all_takes_a_complete_write_for_a_success_however_late(pty_pair):
    master, name = pty_pair
    port = serial.Serial(name, 115200, timeout=0)
    try:
        write_all(port.fileno(), b'\xaa\x55poll', timeout_s=0.05, clock=jumpy_clock(0.1))
        assert os.read(master, 64) == b'\xaa\x55poll'
    finally:
        port.close()


def test_a_port_that_takes_nothing_is_lost(pty_pair):
    master, name = pty_pair
    port = serial.Serial(name, 115200, timeout=0)
    try:
        fd = port.fileno()
        with pytest.raises(LinkPortError, match='took no byte for 0.05 s'):
            for _ in range(100_000):     # nobody reads the master: the buffer fills
                write_all(fd, b'x' * 256, timeout_s=0.05)
    finally:
        port.close()


def test_an_unplugged_port_is_lost(pty_pair):
    master, name = pty_pair
    port = serial.Serial(name, 115200, timeout=0)
    try:
        os.close(master)                 # the adapter is gone: EIO
        with pytest.raises(LinkPortError, match='write failed'):
            write_all(port.fileno(), b'poll', timeout_s=0.05)
    finally:
        port.close()

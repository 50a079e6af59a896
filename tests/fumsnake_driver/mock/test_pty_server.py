"""The mock bus on a real pty: raw bytes through the symlink, the SDK, unplugging."""

import errno
import os
import select
import time

import dynamixel_sdk as sdk
import pytest

from fumsnake_driver.mock.emulated_bus import MockBus
from fumsnake_driver.mock.pty_server import PtyServer


@pytest.fixture
def server(tmp_path):
    link = tmp_path / 'bus'
    srv = PtyServer(MockBus([1, 2], wire_timing=True), link)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def read_reply(fd, n, timeout_s=0.5):
    out = b''
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.01)
        if ready:
            out += os.read(fd, 64)
    return out


def test_raw_bytes_through_the_symlink(server):
    fd = os.open(server.link_path, os.O_RDWR | os.O_NOCTTY)
    try:
        import tty
        tty.setraw(fd)
        os.write(fd, bytes.fromhex('FF FF 01 02 01 FB'))
        assert read_reply(fd, 6) == bytes.fromhex('FF FF 01 02 00 FC')
        os.write(fd, bytes.fromhex('FF FF FE 02 01 00'))          # broadcast PING: silence
        os.write(fd, bytes.fromhex('FF FF 07 02 01 F5'))          # absent ID: silence
        assert read_reply(fd, 1, timeout_s=0.1) == b''
        # the reply is not there before its wire time (6 + 6 bytes at 1 Mbps + 500 us delay)
        t0 = time.monotonic()
        os.write(fd, bytes.fromhex('FF FF 02 02 01 FA'))
        assert read_reply(fd, 6) == bytes.fromhex('FF FF 02 02 00 FB')
        assert time.monotonic() - t0 >= 120e-6 + 500e-6
    finally:
        os.close(fd)


def test_sdk_ping_read_write(server):
    port = sdk.PortHandler(str(server.link_path))
    assert port.openPort() and port.setBaudRate(1_000_000)
    ph = sdk.PacketHandler(1.0)
    try:
        assert ph.ping(port, 1) == (64, sdk.COMM_SUCCESS, 0)
        assert ph.ping(port, 5)[1] == sdk.COMM_RX_TIMEOUT
        assert ph.write2ByteTxRx(port, 2, 30, 600) == (sdk.COMM_SUCCESS, 0)
        assert ph.read2ByteTxRx(port, 2, 30) == (600, sdk.COMM_SUCCESS, 0)
    finally:
        port.closePort()


def test_unplug_and_replug(server):
    fd = os.open(server.link_path, os.O_RDWR | os.O_NOCTTY)
    first = os.readlink(server.link_path)
    server.set_present(False)
    assert not server.link_path.exists()
    with pytest.raises(OSError):
        os.write(fd, b'\xff\xff\x01\x02\x01\xfb')
        os.read(fd, 10)
    os.close(fd)
    server.set_present(True)
    assert server.link_path.is_symlink()
    fd = os.open(server.link_path, os.O_RDWR | os.O_NOCTTY)
    try:
        import tty
        tty.setraw(fd)
        os.write(fd, bytes.fromhex('FF FF 01 02 01 FB'))
        assert read_reply(fd, 6) == bytes.fromhex('FF FF 01 02 00 FC')
    finally:
        os.close(fd)
    assert first  # the old pty name was valid


def test_every_unplug_fails_the_next_write(server):
    """Once set_present(False) returns, the client's next write fails with EIO. (CI caught the
    old server letting about 1 unplug in 100 through: it closed the pty from the caller's thread
    while the serving thread sat in select() on it, which defers the hang-up.)"""
    ping = bytes.fromhex('FF FF 01 02 01 FB')
    for cycle in range(300):
        fd = os.open(server.link_path, os.O_RDWR | os.O_NOCTTY)
        try:
            time.sleep(0.001 * (cycle % 4))  # the serving thread in select(), or not
            server.set_present(False)
            with pytest.raises(OSError) as raised:
                os.write(fd, ping)
            assert raised.value.errno == errno.EIO, f'cycle {cycle}'
        finally:
            os.close(fd)
        server.set_present(True)
    assert server.errors == 0

"""MockBusProcess: the emulated servos in a child process, driven through its pipe."""

import os
import select
import time
import tty

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.mock.emulated_bus import Faults
from fumsnake_driver.mock.serve_process import MockBusProcess, MockBusSpec


def packet(*body: int) -> bytes:
    """A Protocol 1.0 packet, checksum computed here (not with the package's codec)."""
    return bytes((0xFF, 0xFF, *body, (~sum(body)) & 0xFF))


def transact(link, request: bytes, reply_len: int, timeout_s: float = 0.3) -> bytes:
    fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        os.write(fd, request)
        out = b''
        deadline = time.monotonic() + timeout_s
        while len(out) < reply_len and time.monotonic() < deadline:
            if select.select([fd], [], [], 0.01)[0]:
                out += os.read(fd, 64)
        return out
    finally:
        os.close(fd)


def wait_until(predicate, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def server(tmp_path):
    writes, exits = [], []
    spec = MockBusSpec(config=load_robot_config('fumsnake5.yaml'), servo_ids=(1, 2),
                       link_path=str(tmp_path / 'bus'), initial_positions={1: 500, 2: 520})
    proc = MockBusProcess(spec, Faults(), 14.8, True, on_goal_writes=writes.extend,
                          on_exit=exits.append)
    try:
        yield proc, tmp_path / 'bus', writes, exits
    finally:
        proc.stop()


def test_serves_raw_protocol_and_reports_goal_writes(server):
    proc, link, writes, exits = server
    assert proc.alive and link.is_symlink()
    assert transact(link, packet(1, 2, 0x01), 6) == packet(1, 2, 0x00)  # PING -> no error
    snap = proc.snapshot()
    assert snap['goal_position'] == {1: 500, 2: 520}
    assert snap['torque_enable'] == {1: 0, 2: 0}
    # WRITE Goal Position 0x0210 = 528 to servo 2: status with no error
    assert transact(link, packet(2, 5, 0x03, 30, 0x10, 0x02), 6) == packet(2, 2, 0x00)
    snap = proc.snapshot()  # the goal writes before a snapshot are delivered first
    assert snap['goal_position'][2] == 528
    assert [(w.servo_id, w.value, w.accepted) for w in writes] == [(2, 528, True)]
    assert wait_until(lambda: proc.status['stats'].get('replies', 0) >= 2)
    assert proc.status['pty'].startswith('/dev/pts/')
    assert not exits


def test_fault_switches_and_unplugging_reach_the_server(server):
    proc, link, _, _ = server
    proc.set_faults(Faults(absent_ids=frozenset({1})), 14.8)
    proc.snapshot()  # the pipe is in order: the faults are applied when this returns
    assert transact(link, packet(1, 2, 0x01), 6, timeout_s=0.1) == b''
    assert transact(link, packet(2, 2, 0x01), 6) == packet(2, 2, 0x00)
    proc.set_faults(Faults(), 3.0)  # below the RX-64's 6 V: Input Voltage error bit
    proc.snapshot()
    assert transact(link, packet(1, 2, 0x01), 6) == packet(1, 2, 0x01)
    proc.set_present(False)
    assert wait_until(lambda: not link.exists())
    proc.set_present(True)
    assert wait_until(link.is_symlink)


def test_stop_removes_the_link_and_a_bad_start_is_an_error(server, tmp_path):
    proc, link, _, exits = server
    proc.stop()
    assert not proc.alive and not link.exists()
    assert not exits  # a stop is not a crash
    spec = MockBusSpec(config=load_robot_config('fumsnake5.yaml'), servo_ids=(1,),
                       link_path=str(tmp_path / 'no_such_dir' / 'bus'))
    with pytest.raises(RuntimeError, match='mock bus server failed'):
        MockBusProcess(spec, Faults(), 14.8, True, on_goal_writes=print, on_exit=print)


def test_the_server_stays_in_the_session_of_its_node(tmp_path):
    """Launched with the driver, the two share one scheduling group (docs/driver.md); the
    niceness applies to the server's threads (5 here: raising it needs no privilege)."""
    spec = MockBusSpec(config=load_robot_config('fumsnake5.yaml'), servo_ids=(1,),
                       link_path=str(tmp_path / 'bus'), nice=5)
    proc = MockBusProcess(spec, Faults(), 14.8, True, on_goal_writes=print, on_exit=print)
    try:
        assert os.getsid(proc.pid) == os.getsid(0)
        assert os.getpriority(os.PRIO_PROCESS, proc.pid) == 5
    finally:
        proc.stop()


def test_the_node_waits_for_a_slow_server_start_as_long_as_for_the_plant(tmp_path, monkeypatch):
    """A busy host: the server's fresh interpreter took more than 5 s to start in the soak and
    mock_bus exited ("did not start within 5.0 s"); it gets the plant process's 120 s."""
    from fumsnake_driver.mock import serve_process
    from fumsnake_sim import plant_process

    asked = []

    def fake_start(self, main, args, *, start_timeout_s, **kwargs):
        asked.append(start_timeout_s)
        raise RuntimeError('not started in this test')

    monkeypatch.setattr(serve_process.ChildProcess, '__init__', fake_start)
    spec = MockBusSpec(config=load_robot_config('fumsnake5.yaml'), servo_ids=(1,),
                       link_path=str(tmp_path / 'bus'))
    with pytest.raises(RuntimeError, match='not started'):
        MockBusProcess(spec, Faults(), 14.8, True, on_goal_writes=list, on_exit=print)
    assert asked == [plant_process.REPLY_TIMEOUT_S]
    assert asked[0] >= 120.0

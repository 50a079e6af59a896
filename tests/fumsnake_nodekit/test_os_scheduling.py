"""os_scheduling: timer slack, per-thread niceness and CPU affinity, sleep_until (never early)."""

import ctypes
import os
from pathlib import Path
import subprocess
import sys
import threading
import time

import pytest

from fumsnake_driver.bus_process import BusLoopSettings
from fumsnake_nodekit.os_scheduling import (
    ANY_CPU,
    keep_threads_off_cpu,
    set_group_nice,
    set_thread_cpu,
    set_thread_nice,
    set_timer_slack,
    sleep_until,
)
from support.sched import autogroup_enabled


def in_thread(fn):
    out = []
    thread = threading.Thread(target=lambda: out.append(fn()))
    thread.start()
    thread.join()
    return out[0]


def timer_slack_ns() -> int:
    return ctypes.CDLL(None).prctl(30, 0, 0, 0, 0)  # PR_GET_TIMERSLACK of the calling thread


def test_timer_slack_is_set_for_the_calling_thread_only():
    before = timer_slack_ns()

    def body():
        assert set_timer_slack(1000)
        return timer_slack_ns()
    assert in_thread(body) == 1000
    assert timer_slack_ns() == before


def test_thread_nice_applies_to_the_calling_thread_only():
    def body():
        assert set_thread_nice(7)  # raising the niceness needs no privilege
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    assert in_thread(body) == 7
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before
    with pytest.raises(ValueError):
        set_thread_nice(20)
    with pytest.raises(ValueError, match='nice'):
        BusLoopSettings(port='/dev/null', baud=1_000_000, nice=-21)


def test_sleep_until_never_returns_early():
    def body():
        set_timer_slack(1000)
        lateness = []
        for k in range(200):
            deadline = time.monotonic() + (k % 10) * 50e-6
            sleep_until(deadline)
            lateness.append(time.monotonic() - deadline)
        return sorted(lateness)
    lateness = in_thread(body)
    assert lateness[0] >= 0.0
    assert lateness[100] < 0.001  # the median within a millisecond even on a busy CI


def cpus_of_thread() -> set[int]:
    return os.sched_getaffinity(threading.get_native_id())


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='needs two CPUs')
def test_thread_cpu_pins_the_calling_thread_only():
    cpus = sorted(os.sched_getaffinity(0))
    before = cpus_of_thread()

    def body():
        assert set_thread_cpu(cpus[-1])
        return cpus_of_thread()
    assert in_thread(body) == {cpus[-1]}
    assert cpus_of_thread() == before
    assert in_thread(lambda: (set_thread_cpu(ANY_CPU), cpus_of_thread())) == (True, before)
    assert in_thread(lambda: set_thread_cpu(4096)) is False  # no such CPU: refused, no pinning
    with pytest.raises(ValueError, match='cpu'):
        set_thread_cpu(-2)
    with pytest.raises(ValueError, match='cpu'):
        BusLoopSettings(port='/dev/null', baud=1_000_000, cpu=-5)


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='needs two CPUs')
def test_keep_threads_off_cpu_moves_every_other_thread():
    cpus = sorted(os.sched_getaffinity(0))
    target = cpus[-1]
    release = threading.Event()
    ids = []

    def worker():
        ids.append(threading.get_native_id())
        release.wait(5.0)
    workers = [threading.Thread(target=worker) for _ in range(2)]
    for w in workers:
        w.start()
    while len(ids) < 2:
        time.sleep(0.001)
    try:
        moved = keep_threads_off_cpu(target, except_ids=(ids[0],))
        assert moved >= 2  # this thread and the second worker, at least
        assert target not in cpus_of_thread()
        assert target not in os.sched_getaffinity(ids[1])
        assert os.sched_getaffinity(ids[0]) == set(cpus)  # the excepted one keeps its CPUs
        # a thread started now inherits the mask; it may still pin itself to the CPU
        assert in_thread(cpus_of_thread) == set(cpus) - {target}
        assert in_thread(lambda: (set_thread_cpu(target), cpus_of_thread())) == \
            (True, {target})
        assert keep_threads_off_cpu(ANY_CPU) == 0
    finally:
        release.set()
        for w in workers:
            w.join()
        for tid in os.listdir('/proc/self/task'):
            os.sched_setaffinity(int(tid), set(cpus))


@pytest.mark.skipif(not autogroup_enabled(), reason='needs Linux autogroup scheduling')
def test_group_nice_gives_the_process_a_session_and_autogroup_of_its_own():
    """Run in a child: it leaves this process's session and its autogroup gets the niceness
    (raising it needs no privilege)."""
    code = ('import os; from pathlib import Path; from fumsnake_nodekit.os_scheduling import '
            'set_group_nice; ok = set_group_nice(7); '
            "print(ok, os.getsid(0) == os.getpid(), Path('/proc/self/autogroup').read_text())")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=30, check=True, env=env).stdout.split()
    assert out[:2] == ['True', 'True'], out
    assert out[-2:] == ['nice', '7'], out  # "/autogroup-<n> nice 7"
    # this one untouched; it reads empty when this process sits in the kernel's root autogroup
    # (a session that never called setsid, as under some CI runners)
    assert Path('/proc/self/autogroup').read_text().split()[-2:] != ['nice', '7']
    with pytest.raises(ValueError):
        set_group_nice(25)

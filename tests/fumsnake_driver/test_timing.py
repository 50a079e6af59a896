"""timing: timer slack, per-thread niceness, sleep_until (never early)."""

import ctypes
import os
import threading
import time

import pytest

from fumsnake_driver.bus_process import BusLoopSettings
from fumsnake_driver.timing import set_thread_nice, set_timer_slack, sleep_until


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

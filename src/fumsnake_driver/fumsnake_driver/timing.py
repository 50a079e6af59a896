"""Precise timing for the threads that serve the bus (the driver's bus loop, the mock's
serving thread): timer slack, scheduling priority and a sleep to a deadline. Pure (no rclpy);
Linux-specific parts degrade to a no-op elsewhere.

Linux lets a thread's timers expire up to its *timer slack* late, 50 us by default. That slack
applies to ``time.sleep``, ``select`` timeouts and the timed wait with which a Python thread asks
for the GIL (``sys.setswitchinterval``), so with the default a thread that wakes for a status
packet could wait 50 us beyond the switch interval for the GIL, and a mock reply would leave up to
50 us after its wire time.
"""

from __future__ import annotations

import ctypes
import os
import threading
import time

#: A sleep of a thread with :data:`TIMER_SLACK_NS` ends up to about this late (the wake-up
#: latency, p90 on the 2-CPU development VM); :func:`sleep_until` spins the rest of a wait.
WAKE_MARGIN_S = 60e-6
#: Timer slack of the bus-serving threads, ns (Linux's default is 50 000).
TIMER_SLACK_NS = 1000
_PR_SET_TIMERSLACK = 29


def set_timer_slack(slack_ns: int) -> bool:
    """Set the calling thread's timer slack (Linux ``prctl``); False where that is unavailable."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def set_thread_nice(nice: int) -> bool:
    """Set the calling thread's niceness (Linux: per thread); False if not permitted.

    A lower niceness makes the scheduler run the thread ahead of normal work when it wakes;
    below the current value needs CAP_SYS_NICE (root, or ``ulimit -e`` / limits.conf).
    """
    if not -20 <= nice <= 19:
        raise ValueError(f'niceness must be -20..19, got {nice}')
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except (OSError, AttributeError):
        return False
    return True


def sleep_until(deadline_s: float) -> None:
    """Sleep to a monotonic deadline: a real sleep (CPU and GIL free) to WAKE_MARGIN_S before
    it, then spin the rest for microsecond accuracy."""
    remaining = deadline_s - time.monotonic()
    if remaining > WAKE_MARGIN_S:
        time.sleep(remaining - WAKE_MARGIN_S)
    while time.monotonic() < deadline_s:
        pass

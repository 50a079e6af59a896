"""OS scheduling for the threads that serve the bus (the driver's bus loop, the mock's
serving thread): timer slack, scheduling priority, CPU affinity and a sleep to a deadline. Pure
(no rclpy); Linux-specific parts degrade to a no-op elsewhere.

Linux lets a thread's timers expire up to its *timer slack* late, 50 us by default. That slack
applies to ``time.sleep``, ``select`` timeouts and the timed wait with which a Python thread asks
for the GIL (``sys.setswitchinterval``), so with the default a thread that wakes for a status
packet could wait 50 us beyond the switch interval for the GIL, and a mock reply would leave up to
50 us after its wire time.
"""

from __future__ import annotations

from collections.abc import Iterable
import ctypes
import os
from pathlib import Path
import threading
import time

#: A sleep of a thread with :data:`TIMER_SLACK_NS` ends up to about this late (the wake-up
#: latency, p90 on the 2-CPU development VM); :func:`sleep_until` spins the rest of a wait.
WAKE_MARGIN_S = 60e-6
#: Timer slack of the bus-serving threads, ns (Linux's default is 50 000).
TIMER_SLACK_NS = 1000
_PR_SET_TIMERSLACK = 29
#: GIL switch interval of the processes with a bus-serving thread (Python's default is 5 ms), s.
#: A bus thread that wakes for a status packet (or to send a reply) while another thread runs
#: Python waits this long for the GIL (rclpy's executor spends ~0.5 ms of Python on each 100 Hz
#: command): 200 us put a p90 of ~250 us on the driver's reply pick-up, 20 us ~150 us (with the
#: default timer slack).
GIL_SWITCH_INTERVAL_S = 20e-6
#: A ``cpu`` setting that leaves the thread wherever the scheduler puts it.
ANY_CPU = -1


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


def set_group_nice(nice: int) -> bool:
    """Give the calling process a scheduling group of its own at ``nice`` (Linux autogroup).

    With ``kernel.sched_autogroup_enabled`` (the default of many distributions' kernels) the
    scheduler shares the CPU between sessions first and between the threads of a session
    second: a thread's own niceness then counts only against threads of its session, and a bus
    thread at -10 waits like any other behind a busy process of another session. This makes the
    calling process the leader of a new session (it leaves its parent's process group: the
    caller must not rely on the group's signals) and sets that session's autogroup niceness.
    Nothing happens (True) where autogroup is off: the threads' niceness works as it is.

    Returns False when the system refuses (below 0 needs CAP_SYS_NICE) or has no autogroup.
    """
    if not -20 <= nice <= 19:
        raise ValueError(f'niceness must be -20..19, got {nice}')
    try:
        if Path('/proc/sys/kernel/sched_autogroup_enabled').read_text().strip() != '1':
            return True
    except OSError:
        return False
    try:
        os.setsid()
    except OSError:
        pass  # already a session leader
    try:
        Path('/proc/self/autogroup').write_text(str(nice))
    except OSError:
        return False
    return True


def allowed_cpus() -> list[int]:
    """The CPUs the calling thread may run on ([] where the platform cannot tell)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        return []


def check_cpu(cpu: int) -> None:
    """Raise ValueError unless ``cpu`` is a CPU index or :data:`ANY_CPU`."""
    if cpu < ANY_CPU:
        raise ValueError(f'cpu must be a CPU index >= 0 or {ANY_CPU} (any), got {cpu}')


def set_thread_cpu(cpu: int) -> bool:
    """Pin the calling thread (Linux: affinity is per thread) to one CPU.

    Two threads that hand a packet back and forth (a bus loop and the device answering it) wake
    each other twice per transaction; when they sit on different CPUs each wake-up is an
    inter-processor interrupt, which in a virtual machine costs tens of microseconds. On the
    robot, pinning the bus loop keeps it on a CPU of its own choosing.

    The CPU may be one the thread is not on now (a process kept off it with
    :func:`keep_threads_off_cpu` still starts a child there), if the system allows it.

    Returns True when pinned (or ``cpu`` is :data:`ANY_CPU`), False when the system refuses that
    CPU (it does not exist, or is outside the process's cpuset) or has no CPU affinity.

    Raises:
        ValueError: ``cpu`` is below :data:`ANY_CPU`.
    """
    check_cpu(cpu)
    if cpu == ANY_CPU:
        return True
    try:
        os.sched_setaffinity(threading.get_native_id(), {cpu})
    except (OSError, AttributeError, OverflowError):
        return False
    return True


def keep_threads_off_cpu(cpu: int, *, except_ids: Iterable[int] = ()) -> int:
    """Move every thread of this process (but ``except_ids``, native thread IDs) off ``cpu``.

    What a pinned bus thread needs besides its own CPU: the rest of its process (the ROS
    executor, DDS threads, the pipe to the node) not woken onto that CPU, where it would take
    the CPU from the bus thread for a whole scheduler slice when a status packet is due. Threads
    started later inherit the mask of the thread that starts them. Nothing happens when
    ``cpu`` is :data:`ANY_CPU` or is the only CPU the process has.

    Returns how many threads were moved (0 where the platform has no CPU affinity).
    """
    check_cpu(cpu)
    others = set(allowed_cpus()) - {cpu}
    if cpu == ANY_CPU or not others:
        return 0
    keep = set(except_ids)
    moved = 0
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return 0
    for tid in tids:
        if tid in keep:
            continue
        try:
            os.sched_setaffinity(tid, others)
            moved += 1
        except OSError:  # the thread ended meanwhile
            pass
    return moved


def sleep_until(deadline_s: float) -> None:
    """Sleep to a monotonic deadline: a real sleep (CPU and GIL free) to WAKE_MARGIN_S before
    it, then spin the rest for microsecond accuracy."""
    remaining = deadline_s - time.monotonic()
    if remaining > WAKE_MARGIN_S:
        time.sleep(remaining - WAKE_MARGIN_S)
    while time.monotonic() < deadline_s:
        pass

"""What the kernel's scheduler offers the tests that check niceness and sessions."""

AUTOGROUP_SWITCH = '/proc/sys/kernel/sched_autogroup_enabled'


def autogroup_enabled() -> bool:
    """Linux autogroup scheduling is on: a session's threads share one group, whose niceness
    ``/proc/<pid>/autogroup`` shows."""
    try:
        with open(AUTOGROUP_SWITCH) as f:
            return f.read().strip() == '1'
    except OSError:
        return False

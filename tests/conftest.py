"""Shared fixtures: sources importable without install, ROS discovery kept local (a domain per
xdist worker), one colcon build per test session."""

import fcntl
import functools
import gc
import os
from pathlib import Path
import re
import sys

import pytest

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
sys.path.insert(0, str(TESTS.parent / 'scripts' / 'lib'))  # recorder, workspace
sys.path.insert(0, str(TESTS.parent / 'scripts'))  # sim

from support import ros_env  # noqa: E402
from support.workspace import SRC, Install, colcon_build, warm_up  # noqa: E402

#: The install a caller built for this session (scripts/test: one build and warm-up, handed to
#: every worker and phase); without it the session builds its own.
INSTALL_VARIABLE = 'FUMSNAKE_TEST_INSTALL'

ros_env.apply_for_worker(os.environ.get('PYTEST_XDIST_WORKER'))
for package_dir in sorted(SRC.iterdir()):
    if (package_dir / 'package.xml').is_file():
        sys.path.insert(0, str(package_dir))


#: What makes a test module's tests depend on the machine's time: processes, threads, sockets,
#: ROS (executors, timers, discovery), sleeps. scripts/test runs such tests (marker
#: ``realtime``, given here) at the normal priority and never beside the stack tests; the
#: others are pure (inputs in, numbers out) and run at the lowest priority beside them.
REALTIME_SOURCE = re.compile(r'\b(rclpy|subprocess|multiprocessing|threading|socket|'
                             r'NodeProcess|PtyServer|RtspServer)\b|time\.sleep\(')


@functools.cache
def _uses_real_time(path: Path) -> bool:
    return bool(REALTIME_SOURCE.search(path.read_text()))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if not item.get_closest_marker('stack') and _uses_real_time(Path(item.path)):
            item.add_marker(pytest.mark.realtime)


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory) -> Install:
    """The whole repository built with colcon once per test session, as on the robot, its
    compiled kernels warmed: the install of ``FUMSNAKE_TEST_INSTALL`` when the caller made it
    (scripts/test), else one build that every xdist worker of the session shares."""
    given = os.environ.get(INSTALL_VARIABLE)
    if given:
        install = Install(Path(given))
        assert (install.package_prefix('fumsnake_description') / 'share').is_dir(), \
            f'{INSTALL_VARIABLE}={given}: no colcon install there'
        return install
    # the workers' base folders share a parent: the first one there builds, the others wait
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get('PYTEST_XDIST_WORKER'):
        shared = shared.parent
    base = shared / 'colcon_ws'
    with open(shared / 'colcon_ws.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        install = Install(base / 'install')
        if not (install.package_prefix('fumsnake_description') / 'share').is_dir():
            install = Install(colcon_build(base))
        warm_up(install)
    return install


@pytest.fixture(scope='session')
def default_run(colcon_install, tmp_path_factory) -> tuple[Path, str]:
    """The README's run command, once per session (tests/support/sim_runs.py): the run folder
    and what it printed."""
    from support.sim_runs import DEFAULT_ARGS, DEFAULT_RUN_S, run_sim

    return run_sim(colcon_install, tmp_path_factory.mktemp('default_run'), *DEFAULT_ARGS,
                   duration_s=DEFAULT_RUN_S)


def pytest_unconfigure(config):
    """The session's cached bags (support.bags: every message of a run deserialised, millions
    of objects) leave the garbage collector's final passes: the stack lane's pytest took 8.5 s
    to exit after its summary (3.2 s with one run's bag), 0.1 s frozen."""
    gc.freeze()

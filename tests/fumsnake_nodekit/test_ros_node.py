"""ros_node.run_node: the shared Jazzy main() — start-up errors, clean stops, real errors.

Runs in a subprocess each: run_node owns rclpy's default context (init, spin, shutdown), which the
other in-process tests of this session leave to their own contexts.
"""

import signal
import subprocess
import sys
import textwrap
import time

import pytest

from support.workspace import SRC

PRELUDE = textwrap.dedent(f"""
    import sys
    sys.path[:0] = [{str(SRC / 'fumsnake_nodekit')!r}, {str(SRC / 'fumsnake_description')!r}]
    import rclpy
    from rclpy.node import Node
    from fumsnake_description.errors import ConfigError
    from fumsnake_nodekit.ros_node import run_node
""")


#: run_node spins in rclpy.spin (the default) or in an executor of the node's choosing
EXECUTORS = {'rclpy.spin': 'None',
             'EventsExecutor': 'rclpy.experimental.EventsExecutor'}


def run_script(body: str, executor: str = 'None') -> subprocess.CompletedProcess:
    source = PRELUDE + 'import rclpy.experimental\n' + \
        textwrap.dedent(body).replace('EXECUTOR', executor)
    return subprocess.run([sys.executable, '-c', source], capture_output=True, text=True,
                          timeout=60)


#: When a signal's shutdown reaches the context, relative to the error rclpy raises inside spin
SHUTDOWN_ORDERS = {
    # the context is already down, take_message raises (under load,
    # ros/joint_state_publisher#117)
    'shutdown first': 'rclpy.shutdown()',
    # the error comes first, the shutdown 0.1 s later (seen once in CI: the dynamics node on
    # the simulation's Ctrl-C)
    'error first': 'threading.Timer(0.1, rclpy.shutdown).start()',
}


@pytest.mark.parametrize('shutdown', SHUTDOWN_ORDERS.values(), ids=SHUTDOWN_ORDERS)
@pytest.mark.parametrize('executor', EXECUTORS.values(), ids=EXECUTORS)
def test_an_error_raised_as_a_signal_shuts_the_context_down_is_a_clean_stop(executor, shutdown):
    result = run_script(f"""
        import threading
        class Racing(Node):
            def __init__(self):
                super().__init__('racing')
                self.create_timer(0.01, self.tick)
            def tick(self):
                {shutdown}
                raise RuntimeError("Unable to convert call argument '0' to Python object")
        sys.exit(run_node(Racing, [], executor_factory=EXECUTOR))
    """, executor)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize('executor', EXECUTORS.values(), ids=EXECUTORS)
def test_an_error_in_a_callback_of_a_running_node_keeps_its_traceback(executor):
    result = run_script("""
        class Broken(Node):
            def __init__(self):
                super().__init__('broken')
                self.create_timer(0.01, self.tick)
            def tick(self):
                raise RuntimeError('the model diverged')
        sys.exit(run_node(Broken, [], executor_factory=EXECUTOR))
    """, executor)
    assert result.returncode == 1
    assert 'Traceback' in result.stderr and 'the model diverged' in result.stderr


def test_a_bad_configuration_at_start_up_is_one_clear_error_and_exit_code_2():
    result = run_script("""
        def BadRobot():
            raise ConfigError("links.count: must be at least 2, got 1")
        sys.exit(run_node(BadRobot, []))
    """)
    assert result.returncode == 2
    assert 'cannot start: links.count: must be at least 2' in result.stderr
    assert 'Traceback' not in result.stderr


def test_a_node_that_hangs_on_sigint_writes_its_stacks_before_it_is_killed(colcon_install,
                                                                           tmp_path):
    """NodeProcess.stop (scripts/lib/workspace.py): a node still running ``timeout_s`` after
    SIGINT gets SIGUSR1 (run_node registered faulthandler: every thread's stack to stderr, its
    log) and then SIGKILL; the log says where it hung."""
    from support.workspace import REPO
    sys.path.insert(0, str(REPO / 'scripts' / 'lib'))
    from workspace import NodeProcess
    script = tmp_path / 'hanging_node.py'
    script.write_text(PRELUDE + textwrap.dedent("""
        import threading, time
        class Hanging(Node):
            def __init__(self):
                super().__init__('hanging_node')
                self.create_timer(0.05, lambda: print('spinning', flush=True))
            def destroy_node(self):
                threading.Event().wait()   # a stop that never ends
        sys.exit(run_node(Hanging, []))
    """))
    node = NodeProcess(colcon_install, '', 'hanging_node', command=[sys.executable, script],
                       log_dir=tmp_path)
    deadline = time.monotonic() + 30.0
    while 'spinning' not in node.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert 'spinning' in node.output(), node.output()
    assert node.stop(timeout_s=1.0) == -signal.SIGKILL
    log = node.output()
    assert 'most recent call first' in log, log
    assert 'in destroy_node' in log, log


class _FrozenClock:
    """An rclpy-like clock stopped at 100.2 s."""

    def now(self):
        from rclpy.time import Time
        return Time(seconds=100, nanoseconds=200_000_000)


@pytest.mark.parametrize('age_s, sec, nanosec', [
    (0.25, 99, 950_000_000),           # 100.2 s - 0.25 s
    (3e-3, 100, 197_000_000),
    (0.0, 100, 200_000_000),
    (-0.5, 100, 200_000_000),          # a clock step: never a stamp in the future
    (float('nan'), 100, 200_000_000),
])
def test_stamp_before_now_is_the_time_of_the_measurement(age_s, sec, nanosec):
    from fumsnake_nodekit.ros_node import stamp_before_now
    stamp = stamp_before_now(_FrozenClock(), age_s)
    assert (stamp.sec, stamp.nanosec) == (sec, nanosec)


def test_a_node_whose_construction_fails_is_destroyed_before_the_error_goes_on():
    """fumsnake_nodekit.ros_node.destroyed_if_init_fails: the half-built node's rcl
    node is gone when the error arrives (a collector freeing it after its context was shut
    down hung a test worker in Fast DDS); a destroy_node of its own that needs what was not
    built does not hide the construction's error."""
    from rclpy._rclpy_pybind11 import InvalidHandle
    from rclpy.node import Node

    from fumsnake_nodekit.ros_node import destroyed_if_init_fails
    from support.rclpy_helpers import ros_context

    built = []

    class Failing(Node):
        @destroyed_if_init_fails
        def __init__(self, **node_kwargs):
            super().__init__('failing_node', **node_kwargs)
            built.append(self)
            raise ValueError('rate_hz must be positive')

        def destroy_node(self):
            self.port.close()   # never opened: AttributeError
            super().destroy_node()

    class Plain(Node):   # the same without the decorator: still alive after the error
        def __init__(self, **node_kwargs):
            super().__init__('plain_node', **node_kwargs)
            built.append(self)
            raise ValueError('rate_hz must be positive')

    with ros_context() as ctx:
        with pytest.raises(ValueError, match='rate_hz must be positive'):
            Failing(context=ctx)
        with pytest.raises(InvalidHandle):
            built[0].get_name()
        with pytest.raises(ValueError):
            Plain(context=ctx)
        assert built[1].get_name() == 'plain_node'
        Node.destroy_node(built[1])

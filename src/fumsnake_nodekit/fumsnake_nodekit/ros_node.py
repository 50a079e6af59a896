"""Small pieces every fumsnake node shares: the Jazzy ``main()`` (:func:`run_node`),
diagnostics, the streams' QoS and measurement stamps. The filter on who may publish joint
commands is :mod:`fumsnake_nodekit.ros_command_sources`.

This is ROS adapter code (it imports rclpy); the pure cores of the packages never import it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import faulthandler
import functools
import logging
import math
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import rclpy
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from fumsnake_description import topics
from fumsnake_description.errors import ConfigError
from fumsnake_nodekit.levels import Level, as_level


def destroyed_if_init_fails(init):
    """Decorates a node's ``__init__``: a node whose construction raises (a bad parameter, a
    missing config) is destroyed before the error goes on. Else the half-built node keeps its
    rcl node until the garbage collector finds it, perhaps after its context was shut down,
    and Fast DDS then spins for ever destroying its participant: a test worker hung so, at
    100 % of two cores, parsing a YAML file when the collector freed the node a bad-parameter
    case before had left (ci62). Built in-process (tests, composition) the next node's
    construction must not pay for the last one's failure."""

    @functools.wraps(init)
    def wrapper(self, *args, **kwargs):
        try:
            init(self, *args, **kwargs)
        except BaseException:
            if getattr(self, '_Node__node', None) is not None:   # rclpy's Node.__init__ ran
                try:
                    self.destroy_node()   # the node's own, which may need what was not built
                except Exception:   # the construction's error is the one to raise
                    Node.destroy_node(self)
            raise

    return wrapper


#: QoS of every command and state stream: reliable, volatile, keep-last 100 (what
#: ``ros2 bag record`` and ``ros2 topic echo`` match). The depth is a second of a 100 Hz stream:
#: a reliable reader that falls behind for a moment (a recorder on a loaded board, a base
#: station over Wi-Fi) catches up instead of losing messages; a live reader sees no delay.
STREAM_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_TOPIC = topics.DIAGNOSTICS
#: Longest wait of an executor spun by :func:`run_node` with ``executor_factory`` (s): the
#: latency of a Ctrl-C / SIGTERM stop.
SPIN_POLL_S = 0.1
#: How long an error raised inside spin waits for a signal's shutdown to reach the context
#: before it counts as a real error (s).
SHUTDOWN_GRACE_S = 0.5


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None, *,
             executor_factory: Callable[[], Executor] | None = None) -> int:
    """Jazzy ``main()``: init, spin until Ctrl-C / SIGTERM, destroy the node, shut down.

    ``executor_factory``: the executor to spin in (called after init, e.g. rclpy's
    ``EventsExecutor``), spun with a bounded wait (:data:`SPIN_POLL_S`); default: ``rclpy.spin``
    with rclpy's global SingleThreadedExecutor.

    A :class:`ConfigError` or ``ValueError`` raised while the node is constructed (bad robot file,
    invalid parameter overrides) is printed as one clear error and the exit code is 2. Errors
    raised later, inside callbacks, are not start-up errors: they propagate with their traceback.

    SIGUSR1 writes every thread's Python stack to stderr (``kill -USR1 <pid>``): where a node
    that does not stop, or stops answering, is stuck (the stack's scripts send it before they
    kill a node that did not exit on SIGINT).
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        try:
            node = node_factory()
        except (ConfigError, ValueError) as exc:
            name = getattr(node_factory, '__name__', 'node')
            logging.getLogger(name).error('%s: cannot start: %s', name, exc)
            print(f'[FATAL] {name}: cannot start: {exc}', file=sys.stderr)
            return 2
        if executor_factory is None:
            rclpy.spin(node)
        else:
            _spin_polling(node, executor_factory())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy's RCLError is a RuntimeError. When a signal shuts the context down while the
        # executor is publishing or taking a message, rclpy raises from inside spin (an RCLError
        # from publish, "Unable to convert call argument" from take_message; seen under load,
        # ros/joint_state_publisher#117): that is a clean stop. The signal's shutdown can reach
        # the context a moment after the error (seen once in CI: the dynamics node exited 1 on
        # a Ctrl-C), so it gets SHUTDOWN_GRACE_S to arrive. With the context still up after
        # that, the error is real and keeps its traceback.
        if not _context_goes_down(SHUTDOWN_GRACE_S):
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _context_goes_down(grace_s: float) -> bool:
    """True if rclpy's default context is shut down, or is within ``grace_s``."""
    deadline = time.monotonic() + grace_s
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def _spin_polling(node: Node, executor: Executor) -> None:
    """Spin until the context is shut down, never waiting longer than :data:`SPIN_POLL_S`:
    rclpy's EventsExecutor does not wake from an unbounded wait when a signal shuts the
    context down (measured, rclpy 7.1.6), a bounded one sees it."""
    executor.add_node(node)
    try:
        while executor.context.ok():
            executor.spin_once(timeout_sec=SPIN_POLL_S)
    finally:
        executor.remove_node(node)


def key_values(values: Mapping[str, object]) -> list[KeyValue]:
    """Diagnostic key-values; floats with 6 significant digits."""
    out = []
    for key, value in values.items():
        if isinstance(value, float):
            text = f'{value:.6g}'
        else:
            text = str(value)
        out.append(KeyValue(key=str(key), value=text))
    return out


def make_status(name: str, *, hardware_id: str, level: Level | int | bytes, message: str,
                values: Mapping[str, object] | None = None) -> DiagnosticStatus:
    """One DiagnosticStatus. ``level``: a :class:`~fumsnake_nodekit.levels.Level` (or its
    int, or a message's byte as read back); converted to the message's byte here, the only
    place."""
    return DiagnosticStatus(level=bytes([as_level(level)]), name=name, message=message,
                            hardware_id=hardware_id, values=key_values(values or {}))


class DiagnosticsPublisher:
    """Publishes a node's DiagnosticStatus list on ``/diagnostics`` with a stamped header."""

    def __init__(self, node: Node):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)

    def publish(self, statuses: Iterable[DiagnosticStatus]) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = list(statuses)
        self._pub.publish(msg)


def stamp_before_now(clock, age_s: float):
    """The header stamp (``builtin_interfaces/Time``) of a measurement taken ``age_s`` seconds
    ago on ``clock`` (an rclpy Clock): a header says when the data was measured, not when it
    was published. The age comes from the monotonic clock of the process that measured; a
    negative or non-finite age counts as 0 (never a stamp in the future)."""
    age_ns = round(age_s * 1e9) if math.isfinite(age_s) and age_s > 0 else 0
    return (clock.now() - Duration(nanoseconds=age_ns)).to_msg()


def require_finite(name: str, value: float) -> float:
    """Raise ValueError naming the parameter when ``value`` is NaN or infinite."""
    if not math.isfinite(value):
        raise ValueError(f'{name} must be a finite number, got {value}')
    return value

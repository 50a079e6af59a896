"""Small pieces every fumsnake node shares: the Jazzy ``main()``, diagnostics and parameters,
and the filter on who may publish joint commands (:class:`CommandSourceFilter`).

This is ROS adapter code (it imports rclpy); the pure cores of the packages never import it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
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
from rclpy.qos import QoSCompatibility, QoSProfile, ReliabilityPolicy, qos_check_compatible

from fumsnake_description.checks import require_positive
from fumsnake_description.command_sources import (
    UNKNOWN_NODE,
    UNNAMED,
    CommandPublisher,
    CommandSources,
    PublicationRate,
    full_node_name,
    message_gid,
    only_discovery,
)
from fumsnake_description.errors import ConfigError
from fumsnake_description.levels import Level, as_level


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
DIAGNOSTICS_TOPIC = '/diagnostics'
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
    """One DiagnosticStatus. ``level``: a :class:`~fumsnake_description.levels.Level` (or its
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


# -- who may command (the decisions: fumsnake_description.command_sources) ----------------
#: The command topic's publishers are looked up again at least this often (s) ...
SOURCES_REFRESH_S = 0.5
#: ... and at most this often while one of them is not yet identified in the ROS graph (s).
SOURCES_RETRY_S = 0.02
#: Period of the check that unsubscribes while a publisher is refused and subscribes again
#: once it is gone (s): a refused flood reaches the node for this long at most.
SOURCES_POLL_S = 0.1
#: After a flood (commands published faster than max_command_rate_hz) every command is
#: refused, and the node unsubscribed, for this long (s); then it listens again.
FLOOD_PAUSE_S = 1.0
#: Commands refused only because discovery has not named their publisher yet (a node just
#: started, or this one) are WARN for this long from the first of them (s), ERROR after it:
#: on a loaded two-core robot the nine nodes of the stack start together and a publisher
#: can be matched before the graph lists it (one command refused at 4.2 s into a healthy
#: simulated run); a publisher unnamed for longer is not a start any more.
DISCOVERY_GRACE_S = 5.0


class CommandSourceFilter:
    """The ROS side of :class:`~fumsnake_description.command_sources.CommandSources` for one
    subscription: which node may command, and (``max_rate_hz``) at what rate.

    It stops accidents (a stray ``ros2 topic pub``, a second gait node, a replayed bag), not
    an attacker: node names are chosen by whoever starts a node. SROS2 is the way to keep
    others out on the robot. Use: :meth:`attach` a function that creates the subscription
    (its callback taking ``(msg, info)`` where the executor can pass the MessageInfo), and
    call :meth:`refusal` first in the callback. All calls from the node's executor thread.

    Cost per message: the matched-publisher count and the graph's node list (~5 µs each) and
    a few comparisons; the topic's publishers (~0.2 ms) are read when either changes, every
    SOURCES_REFRESH_S, and every SOURCES_RETRY_S while a matched publisher is not yet named.
    rclpy's own take and executor cost ~1 ms per message on the development VM, so a flood
    would still keep the executor and the DDS threads busy (measured: scripts/bench_guard.py).
    With ``pause=True`` the filter destroys the subscription while every command is refused
    (a refused publisher on the topic, or, with ``max_rate_hz`` and MessageInfo, commands
    published faster than that: a flood, for FLOOD_PAUSE_S), so no sample reaches the
    process, and creates it again once that is over, checked every SOURCES_POLL_S.
    """

    def __init__(self, node: Node, topic: str, qos: QoSProfile, allowed: Sequence[str], *,
                 max_rate_hz: float | None = None):
        if max_rate_hz is not None:
            require_positive('max_command_rate_hz', max_rate_hz)
        self.node = node
        self.topic = topic
        self.qos = qos
        self.sources = CommandSources(allowed)
        self.max_rate_hz = max_rate_hz
        self.subscription = None
        self.refused = 0
        self.last_refused = ''
        self.per_message = False
        self.floods = 0
        self._rate = PublicationRate()
        self._flood = ''
        self._flood_until_s = 0.0
        self._refused_reported = 0
        self._next_refresh_s = 0.0
        self._nodes: list = []
        self._subscribe: Callable[[], object] | None = None
        self._on_block: Callable[[str], None] | None = None
        self._on_clear: Callable[[], None] | None = None
        #: Unsubscribed while every command is refused (``pause``).
        self.paused = False
        self.pauses = 0
        #: When commands began to be refused only for want of discovery (None: they are not).
        self._discovering_since_s: float | None = None

    def attach(self, subscribe: Callable[[], object], *, pause: bool = False,
               on_block: Callable[[str], None] | None = None,
               on_clear: Callable[[], None] | None = None) -> None:
        """``subscribe()`` creates the subscription (now, and again after a pause).
        ``pause``: unsubscribe while every command is refused; ``on_block(reason)`` is called
        when that starts (the node holds), ``on_clear()`` when it ends."""
        self._subscribe = subscribe
        self._on_block, self._on_clear = on_block, on_clear
        self.subscription = subscribe()
        self.refresh()
        if pause:
            self.node.create_timer(SOURCES_POLL_S, self._poll)

    def blocking(self, now_s: float | None = None) -> str:
        """Why every command is refused now ('' when none is)."""
        now_s = time.monotonic() if now_s is None else now_s
        if now_s < self._flood_until_s:
            return self._flood
        return ', '.join(self.sources.blocking)

    def _poll(self) -> None:
        """Unsubscribe while every command is refused; subscribe again when that ends."""
        now_s = time.monotonic()
        if self.paused:
            self.refresh(now_s)
            if not self.blocking(now_s):
                self.paused = False
                self._rate.clear()
                self.subscription = self._subscribe()
                self.refresh(now_s)
                if self._on_clear is not None:
                    self._on_clear()
            return
        if now_s >= self._next_refresh_s:
            self.refresh(now_s)
        reason = self.blocking(now_s)
        if reason:
            self.paused = True
            self.pauses += 1
            self.node.destroy_subscription(self.subscription)
            self.subscription = None
            if self._on_block is not None:
                self._on_block(reason)

    def refresh(self, now_s: float | None = None) -> None:
        """Read the topic's publishers from the graph (~0.2 ms)."""
        now_s = time.monotonic() if now_s is None else now_s
        matched = 0 if self.subscription is None else self.subscription.get_publisher_count()
        self._nodes = self.node.get_node_names_and_namespaces()
        publishers = []
        for info in self.node.get_publishers_info_by_topic(self.topic):
            compatibility, _ = qos_check_compatible(info.qos_profile, self.qos)
            name = (full_node_name(info.node_namespace, info.node_name)
                    if info.node_name and info.node_name != UNKNOWN_NODE else '')
            publishers.append(CommandPublisher(node=name, gid=bytes(info.endpoint_gid),
                                               reaches=compatibility != QoSCompatibility.ERROR))
        self.sources.update(publishers, matched)
        self._next_refresh_s = now_s + (SOURCES_REFRESH_S if self.sources.settled
                                        else SOURCES_RETRY_S)

    def refusal(self, info=None) -> tuple[str, bool] | None:
        """None: the message may command. Else ``(reason, topic_wide)`` (counted): see
        :meth:`CommandSources.judge`; or a flood (topic-wide). ``info``: the message's
        MessageInfo (a subscription callback taking two arguments gets it; rclpy 7.1's
        EventsExecutor cannot pass it), or None (the sender and the rate are not known)."""
        now_s = time.monotonic()
        verdict = self._judge(info, now_s)
        if verdict is not None:
            self.refused += 1
            self.last_refused = verdict[0]
            if only_discovery(verdict[0]):
                if self._discovering_since_s is None:
                    self._discovering_since_s = now_s
            else:
                self._discovering_since_s = None
        return verdict

    def _judge(self, info, now_s: float) -> tuple[str, bool] | None:
        if self.subscription is None:  # taken just before the pause
            return self.blocking(now_s) or self.last_refused, True
        # the graph is read again when it may have changed: a publisher matched or gone, a
        # node come or gone (a publisher replaced by another keeps the count), or periodically
        if (now_s >= self._next_refresh_s
                or self.subscription.get_publisher_count() != self.sources.matched
                or self.node.get_node_names_and_namespaces() != self._nodes):
            self.refresh(now_s)
        gid = message_gid(info)
        self.per_message = self.sources.knows(gid)
        verdict = self.sources.judge(gid)
        if verdict is not None:
            return verdict
        if now_s < self._flood_until_s:
            return self._flood, True
        if self.max_rate_hz is not None and isinstance(info, Mapping):
            sequence, source_ns = (info.get('publication_sequence_number'),
                                   info.get('source_timestamp'))
            if sequence is not None and source_ns is not None:
                self._rate.add(sequence, source_ns)
                rate = self._rate.rate_hz()
                if rate > self.max_rate_hz:
                    self.floods += 1
                    self._flood_until_s = now_s + FLOOD_PAUSE_S
                    self._flood = (f'a flood of ~{rate:.0f} commands/s (above '
                                   f'max_command_rate_hz {self.max_rate_hz:g})')
                    self._rate.clear()
                    return self._flood, True
        return None

    def status(self, node_name: str) -> DiagnosticStatus:
        """``<node>: command sources``: ERROR while commands are or were refused since the
        last status (WARN for the first :data:`DISCOVERY_GRACE_S` of refusals only for want
        of discovery), WARN with more than one publisher on the topic, else OK."""
        now_s = time.monotonic()
        self.refresh(now_s)
        sources = self.sources
        names = [p.node or UNNAMED for p in sources.publishers]
        refused_now = self.refused - self._refused_reported
        self._refused_reported = self.refused
        blocking = self.blocking(now_s)
        reason = blocking or (self.last_refused if refused_now else '')
        if not reason or not only_discovery(reason):
            self._discovering_since_s = None   # nothing refused, or refused for a real reason
        elif self._discovering_since_s is None:
            self._discovering_since_s = now_s
        discovering_s = None if self._discovering_since_s is None else \
            now_s - self._discovering_since_s
        if discovering_s is not None and discovering_s < DISCOVERY_GRACE_S:
            level = Level.WARN
            message = (f'waiting for discovery to name the publisher on {self.topic} '
                       f'({discovering_s:.1f} s; {refused_now} commands refused meanwhile)')
        elif blocking:
            level = Level.ERROR
            message = f'refusing every command on {self.topic}: {blocking}'
            if sources.blocking:
                message += f' (not in allowed_command_sources {list(sources.allowed)})'
            if self.paused:
                message += '; unsubscribed meanwhile'
        elif refused_now:
            level = Level.ERROR
            message = f'refused {refused_now} commands: {self.last_refused}'
        elif len(names) > 1:
            level = Level.WARN
            message = f'{len(names)} publishers on {self.topic}: {", ".join(names)}'
        else:
            level = Level.OK
            message = f'commanded by {names[0]}' if names else f'no publisher on {self.topic}'
        values = {'allowed': ', '.join(sources.allowed), 'publishers': ', '.join(names),
                  'publisher_count': len(names), 'matched_publishers': sources.matched,
                  'refused_commands': self.refused, 'last_refused_source': self.last_refused,
                  'subscribed': not self.paused, 'pauses': self.pauses, 'floods': self.floods,
                  'attribution': 'per message' if self.per_message else 'topic-wide'}
        return make_status(f'{node_name}: command sources', hardware_id=self.topic,
                           level=level, message=message, values=values)

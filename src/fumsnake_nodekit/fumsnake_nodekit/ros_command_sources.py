"""Who may publish joint commands, the ROS side (:class:`CommandSourceFilter`): the decisions
are :mod:`fumsnake_nodekit.command_sources`; this module reads the ROS graph for them and
unsubscribes while every command is refused.

This is ROS adapter code (it imports rclpy); the pure cores of the packages never import it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import time

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSCompatibility, QoSProfile, qos_check_compatible

from fumsnake_nodekit.checks import require_positive
from fumsnake_nodekit.command_sources import (
    UNKNOWN_NODE,
    UNNAMED,
    CommandPublisher,
    CommandSources,
    PublicationRate,
    full_node_name,
    message_gid,
    only_discovery,
)
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.ros_node import make_status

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
    """The ROS side of :class:`~fumsnake_nodekit.command_sources.CommandSources` for one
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

"""Who may command the joints: the decisions of the command-source filter, from what the ROS
graph shows (the node adapter, ``ros_command_sources.CommandSourceFilter``, reads the graph).
No ROS.

A node's ``allowed_command_sources`` names the nodes whose joint commands it takes. rclpy 7.1
does not tell the sender of a message, so one publisher on the topic that is not allowed makes
every command suspect (:class:`CommandSources`); the rate the commands are published at is
estimated from DDS's per-writer sequence numbers (:class:`PublicationRate`). This stops
accidents, not an attacker (docs/driver.md).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import statistics

#: The nodes allowed to publish joint commands unless a node's ``allowed_command_sources``
#: parameter says otherwise: the gait node.
DEFAULT_COMMAND_SOURCES = ('gait_node',)
#: In ``allowed_command_sources``: every publisher may command (the filter is off).
ANY_SOURCE = '*'
#: How the ROS graph names a node whose name discovery has not delivered yet (rmw_fastrtps).
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
#: How such a publisher is reported (its node's name arrives a moment after its endpoint).
UNNAMED = '(a node not yet named by discovery)'
#: The reason given for a matched publisher the graph does not list yet.
NOT_IN_GRAPH = 'publisher(s) not yet in the ROS graph'


def only_discovery(reason: str) -> bool:
    """Whether a refusal's ``reason`` (:meth:`CommandSources.judge`'s source, or its
    ``blocking`` joined by ', ') is only that discovery has not named a publisher yet."""
    parts = [part.strip() for part in reason.split(', ') if part.strip()]
    return bool(parts) and all(part == UNNAMED or part.endswith(NOT_IN_GRAPH) for part in parts)


def check_sources(names: Sequence[str]) -> tuple[str, ...]:
    """Validate an ``allowed_command_sources`` value: ``['*']``, or node names, each either
    ``name`` (that node name in any namespace) or ``/namespace/name`` (exactly that node).

    Raises:
        ValueError: empty list (it would refuse every command), an empty or malformed name,
            ``'*'`` next to names.
    """
    names = tuple(names)
    if not names:
        raise ValueError("allowed_command_sources is empty: every command would be refused "
                         "(['*'] accepts any source)")
    if ANY_SOURCE in names and len(names) > 1:
        raise ValueError(f"allowed_command_sources: '*' stands alone, got {list(names)}")
    for name in names:
        if name == ANY_SOURCE:
            continue
        parts = name[1:].split('/') if name.startswith('/') else [name]
        if not all(part and part.replace('_', 'a').isalnum() and not part[0].isdigit()
                   for part in parts):
            raise ValueError(f'allowed_command_sources: {name!r} is not a node name '
                             "('name' or '/namespace/name')")
    return names


def full_node_name(namespace: str, name: str) -> str:
    """``/namespace/name`` of a node (``/name`` in the root namespace)."""
    return f'{namespace.rstrip("/")}/{name}'


@dataclass(frozen=True)
class CommandPublisher:
    """One publisher endpoint on the command topic, as the ROS graph shows it."""

    node: str          #: fully qualified node name ('' while discovery has not named it)
    gid: bytes         #: the endpoint's GID
    reaches: bool      #: its QoS lets it deliver to this node's subscription


class CommandSources:
    """Which commands to admit, given the topic's publishers (pure logic: the caller reads
    the ROS graph). Without the sender of each message (rclpy 7.1 has no ``publisher_gid``
    in its MessageInfo), one publisher that is not allowed, or one the subscription is
    matched with but the graph does not name yet, makes every command on the topic suspect:
    all are refused until it is gone. With a sender's GID that the graph knows, only that
    sender's commands are judged."""

    def __init__(self, allowed: Sequence[str]):
        self.allowed = check_sources(allowed)
        self._any = self.allowed == (ANY_SOURCE,)
        self._full = {a for a in self.allowed if a.startswith('/')}
        self._bare = {a for a in self.allowed if not a.startswith('/')}
        self.publishers: tuple[CommandPublisher, ...] = ()
        self.matched = 0
        self._by_gid: dict[bytes, CommandPublisher] = {}
        #: What makes every command suspect now (node names; empty: nothing).
        self.blocking: tuple[str, ...] = ()

    def allows(self, node: str) -> bool:
        """Whether ``node`` (fully qualified) may command."""
        if self._any:
            return True
        if not node or node.endswith('/' + UNKNOWN_NODE):
            return False
        return node in self._full or node.rsplit('/', 1)[-1] in self._bare

    def update(self, publishers: Sequence[CommandPublisher], matched: int) -> None:
        """The topic's publishers from the graph, and how many the subscription is matched
        with (DDS: a sample can only come from a matched one)."""
        self.publishers = tuple(publishers)
        self.matched = matched
        self._by_gid = {p.gid: p for p in self.publishers}
        if self._any:
            self.blocking = ()
            return
        blocking = [p.node or UNNAMED for p in self.publishers
                    if p.reaches and not self.allows(p.node)]
        unidentified = matched - sum(p.reaches for p in self.publishers)
        if unidentified > 0:
            blocking.append(f'{unidentified} {NOT_IN_GRAPH}')
        self.blocking = tuple(blocking)

    def knows(self, gid: bytes | None) -> bool:
        """Whether ``gid`` is one of the topic's publishers in the graph."""
        return gid is not None and gid in self._by_gid

    @property
    def settled(self) -> bool:
        """Every matched publisher is named in the graph."""
        return self.matched <= sum(p.reaches for p in self.publishers)

    def judge(self, gid: bytes | None) -> tuple[str, bool] | None:
        """None: admit the command. Else ``(source, topic_wide)``: refused because of
        ``source``; ``topic_wide`` when the sender is not known, so every command is refused
        while ``source`` is there."""
        if gid is not None:
            sender = self._by_gid.get(gid)
            if sender is not None:
                return None if self.allows(sender.node) else (sender.node or UNNAMED, False)
        if self.blocking:
            return ', '.join(self.blocking), True
        return None


def message_gid(info) -> bytes | None:
    """The sender's GID from a subscription's MessageInfo, where rclpy provides it (newer
    than 7.1: ``publisher_gid``); None here."""
    gid = info.get('publisher_gid') if isinstance(info, Mapping) else None
    if isinstance(gid, Mapping):
        gid = gid.get('data')
    if gid is None:
        return None
    try:
        return bytes(gid)
    except (TypeError, ValueError):
        return None


class PublicationRate:
    """The rate at which the commands are published, not taken: from DDS's per-writer
    publication sequence number and source timestamp of each message taken (a writer's
    sequence number counts the messages the reader dropped too; rclpy's take is capped at
    ~1 000 a second here). Without the sender of each message, each one is paired with the
    LAG before it and the slowest positive rate kept (a pair from two writers gives a
    meaningless one, mostly huge or negative); the estimate is the median of the last WINDOW.
    Pure logic."""

    WINDOW = 32
    LAG = 4

    def __init__(self):
        self._recent: deque[tuple[int, int]] = deque(maxlen=self.LAG)
        self._rates: deque[float] = deque(maxlen=self.WINDOW)

    def add(self, sequence: int, source_ns: int) -> None:
        rates = [(sequence - seq) / ((source_ns - ns) * 1e-9) for seq, ns in self._recent
                 if sequence > seq and source_ns > ns]
        if rates:
            self._rates.append(min(rates))
        self._recent.append((sequence, source_ns))

    def rate_hz(self) -> float:
        """Median of the recent estimates (0 until WINDOW of them are in)."""
        if len(self._rates) < self.WINDOW:
            return 0.0
        return statistics.median(self._rates)

    def clear(self) -> None:
        self._recent.clear()
        self._rates.clear()

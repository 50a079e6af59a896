"""Each recorded bag of a test session read once: its messages as stored (raw CDR) and as
rosbags deserialises them, and the analysis' own reading (``read_run``), cached by the bag's
folder. The tests read bags with rosbags, not through the analysis under test, except where
they check the analysis."""

from __future__ import annotations

from dataclasses import dataclass
import functools
from pathlib import Path


@dataclass(frozen=True)
class Message:
    topic: str
    msgtype: str
    receive_ns: int
    raw: bytes
    msg: object

    @property
    def stamp_ns(self) -> int | None:
        """The header stamp (a MarkerArray's: its first marker's), None without one."""
        header = getattr(self.msg, 'header', None)
        if header is None and getattr(self.msg, 'markers', None):
            header = self.msg.markers[0].header
        if header is None:
            return None
        return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@dataclass(frozen=True)
class Bag:
    start_ns: int
    messages: tuple[Message, ...]
    topics: frozenset[str]

    def of(self, *topics: str) -> list[Message]:
        """The messages of ``topics``, in the bag's order."""
        wanted = set(topics)
        return [m for m in self.messages if m.topic in wanted]


@functools.cache
def read_bag(folder: Path) -> Bag:
    """Every message of the bag in ``folder`` (rosbags' Jazzy type store)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    messages = []
    with Reader(folder) as reader:
        start_ns = reader.start_time
        for conn, receive_ns, raw in reader.messages():
            messages.append(Message(conn.topic, conn.msgtype, receive_ns, bytes(raw),
                                    typestore.deserialize_cdr(raw, conn.msgtype)))
    return Bag(start_ns, tuple(messages), frozenset(m.topic for m in messages))


@functools.cache
def read_run(folder: Path):
    """The analysis' reading of the bag (fumsnake_runs.bag.read_run)."""
    from fumsnake_runs.bag import read_run as analysis_read_run

    return analysis_read_run(Path(folder))

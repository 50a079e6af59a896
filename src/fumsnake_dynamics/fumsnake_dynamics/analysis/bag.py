"""Read a rosbag2 (MCAP or sqlite3) of the stack into plain numpy series.

Uses the pure-Python ``rosbags`` library, so it runs wherever Python does (the robot, a base
station, CI) without a ROS installation. Times are seconds relative to the bag's first message
(``t0_ns``), which keeps float64 at sub-microsecond resolution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

COMMAND_TOPIC = '/fumsnake/joint_commands'
JOINT_STATES_TOPIC = '/joint_states'
PREDICTED_TOPIC = '/fumsnake/predicted_effort'
DIAGNOSTICS_TOPIC = '/diagnostics'


class BagError(RuntimeError):
    """The bag cannot be read, or lacks what an analysis needs."""


@dataclass
class TopicStats:
    msgtype: str
    receive_s: list = field(default_factory=list)   # receive time of every message

    @property
    def count(self) -> int:
        return len(self.receive_s)


@dataclass
class JointSeries:
    """Joint-space samples: ``t`` (K,), ``names`` (J,), arrays (K, J); NaN where absent."""

    t: np.ndarray
    names: tuple
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass
class DiagnosticSample:
    t: float
    name: str
    level: int
    message: str
    values: dict


@dataclass
class Run:
    """Everything the analysis needs from one bag."""

    path: Path
    t0_ns: int
    duration_s: float
    topics: dict                         # topic -> TopicStats
    commands: JointSeries | None
    joint_states: JointSeries | None
    predicted: JointSeries | None
    diagnostics: list                    # [DiagnosticSample]


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _JointAccumulator:
    def __init__(self):
        self.t, self.names, self.rows = [], None, []

    def add(self, t_s, names, position, velocity, effort):
        names = tuple(names)
        if self.names is None:
            self.names = names
        index = {n: i for i, n in enumerate(names)}
        row = np.full((3, len(self.names)), np.nan)
        for j, name in enumerate(self.names):
            i = index.get(name)
            if i is None:
                continue
            for k, values in enumerate((position, velocity, effort)):
                if i < len(values):
                    row[k, j] = values[i]
        self.t.append(t_s)
        self.rows.append(row)

    def series(self):
        if not self.t:
            return None
        order = np.argsort(self.t, kind='stable')
        data = np.array(self.rows)[order]
        return JointSeries(np.array(self.t)[order], self.names, data[:, 0], data[:, 1],
                           data[:, 2])


def read_run(path: str | Path) -> Run:
    """Read the topics of one run.

    Raises:
        BagError: the path is not a readable rosbag2.
    """
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    topics: dict[str, TopicStats] = {}
    commands, states, predicted = _JointAccumulator(), _JointAccumulator(), _JointAccumulator()
    diagnostics = []
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError) as exc:
        raise BagError(f'{path}: not a readable rosbag2 ({exc})') from exc
    try:
        t0_ns = reader.start_time
        for connection, receive_ns, raw in reader.messages():
            stats = topics.setdefault(connection.topic, TopicStats(connection.msgtype))
            stats.receive_s.append((receive_ns - t0_ns) * 1e-9)
            topic = connection.topic
            if topic not in (COMMAND_TOPIC, JOINT_STATES_TOPIC, PREDICTED_TOPIC,
                             DIAGNOSTICS_TOPIC):
                continue
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            t_s = (_stamp_ns(msg.header) - t0_ns) * 1e-9
            if topic == COMMAND_TOPIC and msg.points:
                point = msg.points[0]
                commands.add(t_s, msg.joint_names, point.positions, point.velocities, [])
            elif topic == JOINT_STATES_TOPIC:
                states.add(t_s, msg.name, msg.position, msg.velocity, msg.effort)
            elif topic == PREDICTED_TOPIC:
                predicted.add(t_s, msg.name, msg.position, msg.velocity, msg.effort)
            elif topic == DIAGNOSTICS_TOPIC:
                for status in msg.status:
                    diagnostics.append(DiagnosticSample(
                        t_s, status.name, int(status.level), status.message,
                        {kv.key: kv.value for kv in status.values}))
        duration_s = (reader.end_time - t0_ns) * 1e-9
    finally:
        reader.close()
    for stats in topics.values():
        stats.receive_s.sort()
    return Run(path, t0_ns, duration_s, topics, commands.series(), states.series(),
               predicted.series(), diagnostics)

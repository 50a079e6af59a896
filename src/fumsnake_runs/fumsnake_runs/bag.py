"""Read a rosbag2 (MCAP or sqlite3) of the stack into plain numpy series.

MCAP bags are read record by record with every chunk checked
(:class:`~fumsnake_runs.bag_scan.BagScan`), so a bag whose recorder died, or whose
file is damaged, is read up to and around the damage; sqlite3 and file-compressed bags are read
with the pure-Python ``rosbags`` library. Runs wherever Python does (the robot, a base station,
CI) without a ROS installation. Times are seconds relative to the bag's first message
(``t0_ns``), which keeps float64 at sub-microsecond resolution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fumsnake_description import topics
from fumsnake_runs.bag_scan import BagScan, needs_rosbags
from fumsnake_runs.errors import BagError, DamagedBag, UnreadableBag
from fumsnake_runs.losses import Loss, Recovery

__all__ = ['BagError', 'DamagedBag', 'DiagnosticSample', 'JointSeries', 'Run', 'TopicStats',
           'UnreadableBag', 'WrenchSeries', 'read_run']

COMMAND_TOPIC = topics.JOINT_COMMANDS
JOINT_STATES_TOPIC = topics.JOINT_STATES
PREDICTED_TOPIC = topics.PREDICTED_EFFORT
DIAGNOSTICS_TOPIC = topics.DIAGNOSTICS
#: The simulated robot's ground truth (fumsnake_sim plant node), and the model's odometry.
PLANT_JOINTS_TOPIC = topics.PLANT_JOINT_STATES
PLANT_ODOMETRY_TOPIC = topics.PLANT_ODOMETRY
MODEL_ODOMETRY_TOPIC = topics.MODEL_ODOMETRY
#: Per-link contact wrenches: the load cells' (``/fumsnake/<link>/contact_wrench``, link frame)
#: and the plant's truth (``/fumsnake/plant/<link>/contact_wrench``).
WRENCH_SUFFIX = '/contact_wrench'
_READ = (COMMAND_TOPIC, JOINT_STATES_TOPIC, PREDICTED_TOPIC, DIAGNOSTICS_TOPIC,
         PLANT_JOINTS_TOPIC, PLANT_ODOMETRY_TOPIC, MODEL_ODOMETRY_TOPIC)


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
    acceleration: np.ndarray | None = None   # commands only (the trajectory point's)


@dataclass
class DiagnosticSample:
    t: float
    name: str
    level: int
    message: str
    values: dict


@dataclass
class PoseSeries:
    """Planar poses of one frame: ``t`` (K,), ``xy`` (K, 2) m, ``yaw`` (K,) rad."""

    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray


@dataclass
class WrenchSeries:
    """WrenchStamped samples of one topic: ``t`` (K,), ``force`` / ``torque`` (K, 3) in the
    message's frame (``frame_id``)."""

    t: np.ndarray
    frame_id: str
    force: np.ndarray
    torque: np.ndarray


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
    recovery: Recovery | None = None     # what of the bag was read and what was lost
    plant_joints: JointSeries | None = None     # the plant's truth (simulated robot only)
    plant_odometry: PoseSeries | None = None    # link1 in the plant's world
    model_odometry: PoseSeries | None = None    # link1 in the model's odom frame
    wrenches: dict = field(default_factory=dict)  # topic -> WrenchSeries (contact wrenches)


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _JointAccumulator:
    def __init__(self):
        self.t_ns, self.names, self.rows = [], None, []

    def add(self, t_ns, names, position, velocity, effort, acceleration=()):
        names = tuple(names)
        if self.names is None:
            self.names = names
        index = {n: i for i, n in enumerate(names)}
        row = np.full((4, len(self.names)), np.nan)
        for j, name in enumerate(self.names):
            i = index.get(name)
            if i is None:
                continue
            for k, values in enumerate((position, velocity, effort, acceleration)):
                if i < len(values):
                    row[k, j] = values[i]
        self.t_ns.append(t_ns)
        self.rows.append(row)

    def series(self, t0_ns: int):
        if not self.t_ns:
            return None
        t = (np.array(self.t_ns, dtype=np.int64) - t0_ns) * 1e-9
        order = np.argsort(t, kind='stable')
        data = np.array(self.rows)[order]
        acceleration = data[:, 3] if np.any(np.isfinite(data[:, 3])) else None
        return JointSeries(t[order], self.names, data[:, 0], data[:, 1], data[:, 2],
                           acceleration)


class _WrenchAccumulator:
    def __init__(self):
        self.rows, self.frame_id = [], ''

    def add(self, t_ns, msg):
        self.frame_id = msg.header.frame_id
        f, m = msg.wrench.force, msg.wrench.torque
        self.rows.append((t_ns, f.x, f.y, f.z, m.x, m.y, m.z))

    def series(self, t0_ns: int) -> WrenchSeries:
        rows = np.array(sorted(self.rows), dtype=float).reshape(-1, 7)
        return WrenchSeries((rows[:, 0] - t0_ns) * 1e-9, self.frame_id, rows[:, 1:4],
                            rows[:, 4:7])


class _PoseAccumulator:
    def __init__(self):
        self.rows = []

    def add(self, t_ns, pose):
        q = pose.orientation
        yaw = np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        self.rows.append((t_ns, pose.position.x, pose.position.y, yaw))

    def series(self, t0_ns: int) -> PoseSeries | None:
        if not self.rows:
            return None
        rows = np.array(sorted(self.rows), dtype=float)
        return PoseSeries((rows[:, 0] - t0_ns) * 1e-9, rows[:, 1:3], rows[:, 3])


class _RunAccumulator:
    """The messages of one run, as they are read (any order), in nanoseconds."""

    def __init__(self):
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.receive_ns: dict[str, tuple[str, list]] = {}
        self.commands, self.states = _JointAccumulator(), _JointAccumulator()
        self.predicted, self.plant_joints = _JointAccumulator(), _JointAccumulator()
        self.plant_odometry, self.model_odometry = _PoseAccumulator(), _PoseAccumulator()
        self.diagnostics: list[tuple[int, object]] = []
        self.wrenches: dict[str, _WrenchAccumulator] = {}
        self.undecodable: dict[str, int] = {}

    def add(self, topic: str, msgtype: str, receive_ns: int, raw: bytes) -> None:
        from rosbags.serde import SerdeError

        self.receive_ns.setdefault(topic, (msgtype, []))[1].append(receive_ns)
        if topic not in _READ and not topic.endswith(WRENCH_SUFFIX):
            return
        try:
            msg = self.typestore.deserialize_cdr(raw, msgtype)
        except (SerdeError, KeyError):  # damaged bytes, or a type rosbags does not know
            self.undecodable[topic] = self.undecodable.get(topic, 0) + 1
            return
        t_ns = _stamp_ns(msg.header)
        if topic == COMMAND_TOPIC and msg.points:
            point = msg.points[0]
            self.commands.add(t_ns, msg.joint_names, point.positions, point.velocities, [],
                              point.accelerations)
        elif topic == JOINT_STATES_TOPIC:
            self.states.add(t_ns, msg.name, msg.position, msg.velocity, msg.effort)
        elif topic == PREDICTED_TOPIC:
            self.predicted.add(t_ns, msg.name, msg.position, msg.velocity, msg.effort)
        elif topic == PLANT_JOINTS_TOPIC:
            self.plant_joints.add(t_ns, msg.name, msg.position, msg.velocity, msg.effort)
        elif topic == PLANT_ODOMETRY_TOPIC:
            self.plant_odometry.add(t_ns, msg.pose.pose)
        elif topic == MODEL_ODOMETRY_TOPIC:
            self.model_odometry.add(t_ns, msg.pose.pose)
        elif topic == DIAGNOSTICS_TOPIC:
            for status in msg.status:
                self.diagnostics.append((t_ns, status))
        elif topic.endswith(WRENCH_SUFFIX) and msgtype == 'geometry_msgs/msg/WrenchStamped':
            self.wrenches.setdefault(topic, _WrenchAccumulator()).add(t_ns, msg)

    def run(self, path: Path, recovery: Recovery) -> Run:
        starts = [min(times) for _, times in self.receive_ns.values() if times]
        ends = [max(times) for _, times in self.receive_ns.values() if times]
        t0_ns = min(starts) if starts else 0
        topics = {}
        for topic, (msgtype, times) in self.receive_ns.items():
            stats = TopicStats(msgtype)
            stats.receive_s = sorted((t - t0_ns) * 1e-9 for t in times)
            topics[topic] = stats
        diagnostics = [DiagnosticSample((t_ns - t0_ns) * 1e-9, status.name, int(status.level),
                                        status.message,
                                        {kv.key: kv.value for kv in status.values})
                       for t_ns, status in self.diagnostics]
        duration_s = (max(ends) - t0_ns) * 1e-9 if ends else 0.0
        return Run(path, t0_ns, duration_s, topics, self.commands.series(t0_ns),
                   self.states.series(t0_ns), self.predicted.series(t0_ns), diagnostics,
                   recovery, plant_joints=self.plant_joints.series(t0_ns),
                   plant_odometry=self.plant_odometry.series(t0_ns),
                   model_odometry=self.model_odometry.series(t0_ns),
                   wrenches={topic: acc.series(t0_ns) for topic, acc in self.wrenches.items()})


def read_run(path: str | Path, *, partial: bool = False) -> Run:
    """Read the topics of one run.

    Args:
        path: the bag folder (or one of its ``.mcap`` files).
        partial: accept a bag that is not complete (its recorder died, or part of it is
            damaged): return everything readable, ``Run.recovery`` saying what was lost.

    Raises:
        UnreadableBag: not a rosbag2, or not one message of it can be read.
        DamagedBag: (unless ``partial``) the bag is not complete; its ``recovery`` says why.
    """
    path = Path(path)
    run = _RunAccumulator()
    if needs_rosbags(path):
        recovery = _read_with_rosbags(path, run)
    else:
        bag = BagScan(path)
        for channel, receive_ns, raw in bag.messages():
            run.add(channel.topic, channel.msgtype, receive_ns, raw)
        recovery = bag.recovery
    recovery.undecodable = dict(run.undecodable)
    if not recovery.complete:
        if not recovery.message_count:
            raise UnreadableBag(f'{path}: not a readable rosbag2: not one message could be '
                                f'read ({"; ".join(recovery.problems())})')
        if not partial:
            raise DamagedBag(recovery.error_line(), recovery)
    return run.run(path, recovery)


def _read_with_rosbags(path: Path, run: _RunAccumulator) -> Recovery:
    """sqlite3 and file-compressed bags: rosbags reads them (no record-level checks)."""
    from rosbags.rosbag2 import Reader, ReaderError

    recovery = Recovery(path, checked=False)
    try:
        with Reader(path) as reader:
            for connection, receive_ns, raw in reader.messages():
                recovery.note(connection.topic, connection.msgtype, receive_ns)
                run.add(connection.topic, connection.msgtype, receive_ns, raw)
    except (ReaderError, OSError) as exc:
        if not recovery.message_count:
            raise UnreadableBag(f'{path}: not a readable rosbag2 ({exc})') from exc
        recovery.closed = False
        recovery.losses.append(Loss(path.name, 0, 0, 'unreadable rest',
                                    f'rosbags stopped reading: {exc}'))
    return recovery

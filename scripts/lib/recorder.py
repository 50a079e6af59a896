"""A ``ros2 bag record -a`` stand-in for machines without rosbag2: every topic to an MCAP bag.

On the robot, ``ros2 bag record`` records the same topics (standard types, stamped headers,
reliable/volatile QoS). Here rosbag2 is not installable, so this recorder subscribes with
``raw=True`` (the CDR bytes, never deserialised) to every topic it discovers and writes them as
a standard rosbag2 bag (MCAP storage ``<bag>_0.mcap``, metadata.yaml), readable by
``ros2 bag``, rosbags, Foxglove and the ``mcap`` library
(:mod:`fumsnake_runs.bag_writer`).

Subscriptions match the publishers' QoS (reliable unless a publisher is best-effort;
transient-local when every publisher is), as ``ros2 bag record`` does, and the publishers'
QoS profiles go into the bag as ``offered_qos_profiles``.

Everything that touches the bag happens on one writer thread, in the order it was queued: the
executor thread only queues a new topic (before subscribing to it) and each received message
with its receive time (DDS's reception timestamp), so it never waits on the disk and never
writes into a chunk the writer thread is filling. Each message callback also takes what else its
subscription holds (up to ``DRAIN_MAX``): rclpy's executor takes one message per subscription
per wait, and a 100 Hz stream must not fall behind when the host lets it wait less often.
The writer thread closes the open chunk at least every ``chunk_period_s``
(and at 1 MiB), flushed and fsynced: a recorder that dies (SIGKILL, power loss) loses at most
that last chunk and what was still queued, and the rest is read back by
``ros2 run fumsnake_dynamics analyze`` / ``reindex`` (fumsnake_runs' commands; the bag is written
with ``fumsnake_runs.bag_writer``).
"""

from __future__ import annotations

import importlib
from pathlib import Path
import queue
import threading
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Longest time a received message waits in the open chunk before it is on disk (s).
CHUNK_PERIOD_S = 0.5
#: Messages taken from one subscription per callback beyond the executor's one (a flood on one
#: topic cannot hold the others up for longer than this many).
DRAIN_MAX = 200


class RecordingError(RuntimeError):
    """Writing the bag failed (the disk); the bag is left as a crash would leave it."""


def message_class(type_name: str):
    """'sensor_msgs/msg/JointState' -> the Python class."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def offered_qos(profile) -> dict:
    """One publisher's QoS as rosbag2 (v9) writes it in ``offered_qos_profiles``."""
    return {'history': profile.history.name.lower(), 'depth': int(profile.depth),
            'reliability': profile.reliability.name.lower(),
            'durability': profile.durability.name.lower(),
            'deadline': _duration(profile.deadline), 'lifespan': _duration(profile.lifespan),
            'liveliness': profile.liveliness.name.lower(),
            'liveliness_lease_duration': _duration(profile.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions)}


class BagRecorder:
    """Records every topic (or ``topics``) seen by ``node`` into an MCAP rosbag2 at ``path``."""

    def __init__(self, node: Node, path: Path, *, topics: list[str] | None = None,
                 discovery_period_s: float = 0.25, chunk_period_s: float = CHUNK_PERIOD_S):
        from rosbags.typesys import Stores, get_typestore

        from fumsnake_runs.bag_writer import BagWriter

        self._node = node
        self.path = Path(path)
        self._only = set(topics) if topics else None
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._chunk_period_s = chunk_period_s
        # created here, used only by the writer thread from now on
        self._writer = BagWriter(self.path)
        self._subscriptions = {}
        self.counts: dict[str, int] = {}
        self.skipped_types: dict[str, str] = {}
        self.failure: OSError | None = None
        self._closed = False          # set by the writer thread once the bag is closed
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write_loop, name='bag-writer', daemon=True)
        self._thread.start()
        self._timer = node.create_timer(discovery_period_s, self.discover)
        self.discover()

    def discover(self) -> None:
        """Subscribe to topics that appeared since the last call."""
        from fumsnake_runs.bag_writer import TopicInfo

        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._subscriptions or (self._only and topic not in self._only):
                continue
            if len(types) != 1:
                self.skipped_types[topic] = f'several types {types}'
                continue
            type_name = types[0]
            if type_name not in self._typestore.types:
                self.skipped_types[topic] = f'{type_name} unknown to the typestore'
                continue
            try:
                msg_type = message_class(type_name)
            except (ImportError, AttributeError) as exc:
                self.skipped_types[topic] = f'cannot import {type_name}: {exc}'
                continue
            publishers = self._node.get_publishers_info_by_topic(topic)
            info = TopicInfo(topic, type_name, self._typestore.hash_rihs01(type_name),
                             tuple(offered_qos(p.qos_profile) for p in publishers))
            msgdef, _ = self._typestore.generate_msgdef(type_name, ros_version=2)
            self.counts[topic] = 0
            self._queue.put(('topic', info, msgdef))   # queued before any of its messages
            self._subscriptions[topic] = self._node.create_subscription(
                msg_type, topic, self._callback(topic), self._qos_for(publishers), raw=True)

    @staticmethod
    def _qos_for(publishers) -> QoSProfile:
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                       for p in publishers)
        latched = bool(publishers) and all(
            p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _callback(self, topic: str):
        def on_message(data: bytes, info: dict) -> None:
            self._queue_message(topic, data, info)
            # and whatever else this topic holds: the executor takes one message per
            # subscription each time it waits, and with ~80 subscriptions a busy host waits
            # less often than the 100 Hz streams publish (they fell seconds behind)
            subscription = self._subscriptions[topic]
            for _ in range(DRAIN_MAX):
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, True)
                if taken is None:
                    break
                self._queue_message(topic, *taken)
        return on_message

    def _queue_message(self, topic: str, data: bytes, info: dict) -> None:
        # the bag's receive time: when DDS received it (not when the executor got round to it)
        received_ns = info.get('received_timestamp') or self._node.get_clock().now().nanoseconds
        self._queue.put(('message', topic, received_ns, data))

    def _write_loop(self) -> None:
        """The only code that touches the bag: topics, messages and chunk closes, in order."""
        channels: dict[str, int] = {}
        chunk_opened = None          # monotonic time of the open chunk's first message
        while True:
            timeout = None if chunk_opened is None else max(
                0.0, chunk_opened + self._chunk_period_s - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = ()
            if self.failure is None:
                try:
                    if item and item[0] == 'topic':
                        _, info, msgdef = item
                        channels[info.name] = self._writer.add_topic(info, msgdef)
                    elif item and item[0] == 'message':
                        _, topic, stamp_ns, data = item
                        self._writer.write(channels[topic], stamp_ns, data)
                        self.counts[topic] += 1
                        if chunk_opened is None:
                            chunk_opened = time.monotonic()
                    if not self._writer.pending:
                        chunk_opened = None   # written (by size), or nothing open
                    elif (chunk_opened is not None
                          and time.monotonic() - chunk_opened >= self._chunk_period_s):
                        self._writer.close_chunk()
                        chunk_opened = None
                    if item is None:
                        self._writer.close()
                        self._closed = True
                except OSError as exc:
                    self.failure = exc   # stop writing; the bag stays as a crash leaves it
                    chunk_opened = None
            if item is None:
                return

    def close(self) -> dict[str, int]:
        """Stop recording, flush and close the bag; returns the message count per topic.

        Raises:
            RecordingError: writing the bag failed on the way; it is left unclosed (what was
                written before is read back by ``analyze`` / ``reindex``); ``counts`` says what
                was written.
        """
        self._timer.cancel()
        for subscription in self._subscriptions.values():
            self._node.destroy_subscription(subscription)
        self._subscriptions.clear()
        self._queue.put(None)
        self._thread.join()
        if self.failure is not None:
            raise RecordingError(f'{self.path}: writing the bag failed ({self.failure}); it was '
                                 'left unclosed') from self.failure
        if not self._closed:
            raise RecordingError(f'{self.path}: the writer thread died (its traceback is on '
                                 'stderr); the bag was left unclosed')
        return dict(self.counts)

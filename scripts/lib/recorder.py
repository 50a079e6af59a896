"""A ``ros2 bag record -a`` stand-in for machines without rosbag2: every topic to an MCAP bag.

On the robot, ``ros2 bag record`` records the same topics (standard types, stamped headers,
reliable/volatile QoS). Here rosbag2 is not installable, so this recorder subscribes with
``raw=True`` (the CDR bytes, never deserialised) to every topic it discovers and writes them with
the pure-Python ``rosbags`` library as a standard rosbag2 bag (MCAP storage, metadata.yaml),
readable by ``ros2 bag``, rosbags, Foxglove and the ``mcap`` library.

Subscriptions match the publishers' QoS (reliable unless a publisher is best-effort;
transient-local when every publisher is), as ``ros2 bag record`` does. Messages are stamped with
their receive time and handed to a writer thread, so the executor never waits on the disk.
"""

from __future__ import annotations

import importlib
from pathlib import Path
import queue
import threading

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def message_class(type_name: str):
    """'sensor_msgs/msg/JointState' -> the Python class."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class BagRecorder:
    """Records every topic (or ``topics``) seen by ``node`` into an MCAP rosbag2 at ``path``."""

    def __init__(self, node: Node, path: Path, *, topics: list[str] | None = None,
                 discovery_period_s: float = 0.25):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self._node = node
        self.path = Path(path)
        self._only = set(topics) if topics else None
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self._subscriptions = {}
        self.counts: dict[str, int] = {}
        self.skipped_types: dict[str, str] = {}
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._write_loop, name='bag-writer', daemon=True)
        self._thread.start()
        self._timer = node.create_timer(discovery_period_s, self.discover)
        self.discover()

    def discover(self) -> None:
        """Subscribe to topics that appeared since the last call."""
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
            self._connections[topic] = self._writer.add_connection(
                topic, type_name, typestore=self._typestore)
            self.counts[topic] = 0
            self._subscriptions[topic] = self._node.create_subscription(
                msg_type, topic, self._callback(topic), self._qos_for(topic), raw=True)

    def _qos_for(self, topic: str) -> QoSProfile:
        publishers = self._node.get_publishers_info_by_topic(topic)
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                       for p in publishers)
        latched = bool(publishers) and all(
            p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _callback(self, topic: str):
        def on_message(data: bytes) -> None:
            self._queue.put((topic, self._node.get_clock().now().nanoseconds, data))
        return on_message

    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            topic, stamp_ns, data = item
            self._writer.write(self._connections[topic], stamp_ns, data)
            self.counts[topic] += 1

    def close(self) -> dict[str, int]:
        """Stop recording, flush and close the bag; returns the message count per topic."""
        self._timer.cancel()
        for subscription in self._subscriptions.values():
            self._node.destroy_subscription(subscription)
        self._subscriptions.clear()
        self._queue.put(None)
        self._thread.join()
        self._writer.close()
        return dict(self.counts)

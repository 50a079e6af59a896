"""A stand-in for the parts of rclpy's Node the recorder uses, over a topic graph a test controls.

Tests add topics to ``topics`` and call the subscription callbacks in ``callbacks`` themselves
(as the executor would), so the recorder's threads can be driven without DDS.
"""

from __future__ import annotations

import threading

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


class _Publisher:
    """What get_publishers_info_by_topic returns: one reliable, volatile publisher."""

    def __init__(self):
        self.qos_profile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                      durability=DurabilityPolicy.VOLATILE)


class _Clock:
    def __init__(self):
        self._ns = 1_700_000_000 * 10**9
        self._lock = threading.Lock()

    def now(self):
        with self._lock:
            self._ns += 1000
            return type('Time', (), {'nanoseconds': self._ns})()


class _Handle:
    """A subscription's handle with nothing more to take (the test hands every message in)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def take_message(self, msg_type, raw):
        return None


class _Subscription:
    def __init__(self, topic, msg_type):
        self.topic, self.msg_type, self.handle = topic, msg_type, _Handle()


class GraphNode:
    """The parts of rclpy's Node the recorder uses, over a topic graph the test controls."""

    def __init__(self):
        self.topics: dict[str, list[str]] = {}
        self.callbacks: dict[str, object] = {}
        self._clock = _Clock()

    def get_topic_names_and_types(self):
        return [(name, list(types)) for name, types in list(self.topics.items())]

    def get_publishers_info_by_topic(self, topic):
        return [_Publisher()]

    def create_subscription(self, msg_type, topic, callback, qos, *, raw=False):
        assert raw
        # called as the executor calls a callback that takes the message info too
        self.callbacks[topic] = lambda data: callback(
            data, {'received_timestamp': self._clock.now().nanoseconds})
        return _Subscription(topic, msg_type)

    def destroy_subscription(self, subscription):
        self.callbacks.pop(subscription.topic, None)

    def create_timer(self, period_s, callback):
        return type('Timer', (), {'cancel': lambda self: None})()

    def get_clock(self):
        return self._clock

"""In-process ROS helpers: a private rclpy Context, an executor, a probe node."""

from __future__ import annotations

import contextlib
import gc
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


@contextlib.contextmanager
def ros_context(args: list[str] | None = None):
    """A fresh rclpy Context (own domain from the environment), shut down afterwards;
    ``args``: its command line (e.g. ``['--ros-args', '--params-file', path]``), which every
    node built in it reads as ``ros2 run`` gives it."""
    context = Context()
    rclpy.init(context=context, args=args)
    try:
        yield context
    finally:
        # nodes no longer referenced (a construction that failed, a test that failed before
        # its destroy_node) freed while their context lives: freed after its shutdown, Fast
        # DDS spins for ever destroying the participant (ci62)
        gc.collect()
        rclpy.try_shutdown(context=context)


class Spinner:
    """Spins nodes of one context in a background thread.

    ``executor_class``: called with ``context=``; e.g. rclpy's experimental EventsExecutor.
    """

    def __init__(self, context: Context, *nodes: Node, executor_class=SingleThreadedExecutor):
        self.executor = executor_class(context=context)
        for node in nodes:
            self.executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown()


class Collector:
    """Subscribes to a topic and keeps every message with its receive time.

    Its queue is the stack's stream queue (100, reliable: ros_node.STREAM_QOS): with 10,
    a probe whose spinning thread waited 0.3 s on a loaded host lost 9 camera frames of its
    own, and the test counted them against the node (ci61)."""

    def __init__(self, node: Node, msg_type, topic: str, qos=100):
        self.messages: list = []
        self.receive_times: list[float] = []
        self._lock = threading.Lock()
        self.sub = node.create_subscription(msg_type, topic, self._on_msg, qos)

    def _on_msg(self, msg):
        with self._lock:
            self.messages.append(msg)
            self.receive_times.append(time.monotonic())

    def snapshot(self) -> list:
        with self._lock:
            return list(self.messages)

    def wait_for(self, count: int, timeout_s: float) -> list:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if len(self.messages) >= count:
                break
            time.sleep(0.01)
        return self.snapshot()

"""The ROS skeleton both sensor nodes share: parameters, reader thread, diagnostics, main.

ROS adapter code (imports rclpy). A :class:`ReaderNode` reads its parameters once into a frozen
dataclass (its schema's :meth:`~fumsnake_nodekit.param_schema.Schema.settings_type`,
rebuilt on every accepted set), runs its hardware I/O in one
:class:`~fumsnake_sensors.reconnecting_reader.ReconnectingReader` (back-off, lost-port
handling, open and loss counters) and publishes what :meth:`ReaderNode.statuses` returns on
``/diagnostics`` at ``diagnostics_rate_hz``; the executor never waits on the I/O.
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import ClassVar

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node

from fumsnake_nodekit.param_schema import Schema, print_help_if_asked
from fumsnake_nodekit.ros_node import (
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    run_node,
)
from fumsnake_nodekit.ros_schema import NodeParameters
from fumsnake_nodekit.startup import Startup
from fumsnake_sensors.reconnect_backoff import ReconnectBackoff
from fumsnake_sensors.reconnecting_reader import ReaderStatus, ReconnectingReader


class ReaderNode(Node):
    """Parameters in :attr:`params`; reader thread and diagnostics timer: :meth:`start_reader`.

    A subclass sets itself up, calls :meth:`start_reader` last, and implements
    :meth:`statuses` (and :meth:`wake_reader` when its reads can block)."""

    #: How long shutdown waits for the reader thread, s.
    READER_JOIN_S: ClassVar[float] = 2.0

    @destroyed_if_init_fails
    def __init__(self, name: str, params_type: type, **node_kwargs):
        super().__init__(name, **node_kwargs)
        self._params_type = params_type
        self._schema_params = NodeParameters(self, params_type.SCHEMA)
        self.params = params_type.from_values(self._schema_params.declare())
        self._diag = DiagnosticsPublisher(self)
        self._tick_s = time.monotonic()
        #: the node's start: its hardware connecting (fumsnake_nodekit.startup)
        self.startup = Startup(self._tick_s, self.params.startup_timeout_s)
        self._reader: ReconnectingReader | None = None

    def start_reader(self, session: Callable[[ReconnectingReader], None], *,
                     errors: tuple[type[BaseException], ...], label: str, hardware: str,
                     thread_name: str, idle_state: str = 'not connected yet') -> None:
        """Once the node is set up: accept parameter sets, start the reader thread (arguments:
        :class:`~fumsnake_sensors.reconnecting_reader.ReconnectingReader`) and the diagnostics
        timer."""
        self._schema_params.guard(apply=self._on_set)
        p = self.params
        self._reader = ReconnectingReader(
            session, errors=errors, label=label, hardware=hardware,
            backoff=ReconnectBackoff(p.reconnect_min_s, p.reconnect_max_s),
            logger=self.get_logger(), thread_name=thread_name, alive=self.context.ok,
            idle_state=idle_state)
        self._reader.start()
        self.create_timer(1.0 / p.diagnostics_rate_hz, self._on_diagnostics_timer)

    def _on_set(self, changes: dict, values: dict) -> None:
        self.params = self._params_type.from_values(values)

    def _on_diagnostics_timer(self) -> None:
        now_s = time.monotonic()
        dt_s = max(1e-6, now_s - self._tick_s)
        self._tick_s = now_s
        self._diag.publish(self.statuses(now_s, dt_s, self._reader.status()))

    def statuses(self, now_s: float, dt_s: float,
                 link: ReaderStatus) -> list[DiagnosticStatus]:
        """The node's statuses for the period of ``dt_s`` ending at monotonic ``now_s``."""
        raise NotImplementedError

    def wake_reader(self) -> None:
        """Unblock a read of the reader thread at shutdown (default: its reads time out)."""

    def destroy_node(self):
        if self._reader is not None:
            self._reader.shut_down(self.READER_JOIN_S, wake=self.wake_reader)
        super().destroy_node()


def node_main(node_type: Callable[[], Node], schema: Schema, args=None) -> int:
    """``--help`` from the schema without starting ROS, else run the node."""
    if print_help_if_asked(schema, args):
        return 0
    return run_node(node_type, args)

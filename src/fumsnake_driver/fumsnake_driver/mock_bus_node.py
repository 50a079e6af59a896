"""``mock_bus``: eight (or any number of) emulated RX-64s on a pseudo-terminal, as a ROS 2 node.

The emulated servos run in a child process (:mod:`fumsnake_driver.mock.serve_process`), which
creates a pty, links it at ``port`` and serves Protocol 1.0 on it from a thread (see
:mod:`fumsnake_driver.mock.pty_server`): their timing shares no GIL with the node's executor and
DDS. The node is the ROS adapter. With ``plant_port`` the servos' shafts are joints of the
simulated robot's plant (``fumsnake_sim``: their position, speed, load and temperature are its
physics); without it each servo runs its own first-order physics under a gravity-only load.
Nothing here reads the stack's own outputs. Fault switches are parameters that may be changed at
runtime; ground truth (every goal register value written) goes to a JSON-lines file and the
``~/ground_truth`` service. See docs/driver.md.
"""

from __future__ import annotations

import json
import sys
import threading

from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.mock.emulated_bus import Faults
from fumsnake_driver.mock.emulated_servo import ServoPhysics
from fumsnake_driver.mock.ground_truth import GoalFile, GoalTally
from fumsnake_driver.mock.serve_process import MockBusProcess, MockBusSpec
from fumsnake_driver.parameters import MOCK_BUS, MockBusSettings
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.os_scheduling import GIL_SWITCH_INTERVAL_S, keep_threads_off_cpu
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.plant_port import wait_and_attach
from fumsnake_nodekit.ros_node import (
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
)
from fumsnake_nodekit.ros_schema import NodeParameters

NODE_NAME = MOCK_BUS.node
#: The plant's last step older than this: the servo states are stale (ERROR), s.
PLANT_STALE_S = 0.5


class MockBusNode(Node):
    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self._schema_params = NodeParameters(self, MOCK_BUS)
        self.settings = v = MockBusSettings.from_values(self._schema_params.declare())
        self.config = load_robot_config(v.robot_config or None)
        model = self.config.servo_model
        physics = ServoPhysics(stall_torque_nm=model.available_stall_torque_nm,
                               no_load_speed_rad_s=model.no_load_speed_rad_s,
                               supply_voltage_v=model.supply_voltage_v,
                               overload_trip_s=v.overload_trip_s)
        self._truth = GoalTally.of_robot(self.config)  # registers -> joint angles: rx64
        # each servo at its joint's zero
        initial = {sid: round(self._truth.mappings[sid].register_float(0.0))
                   for sid in v.servo_ids if sid in self._truth.mappings}
        spec = MockBusSpec(config=self.config, servo_ids=tuple(v.servo_ids), link_path=v.port,
                           baud=v.baud, wire_timing=v.wire_timing, physics=physics,
                           seed=v.seed, initial_positions=initial, plant_port=v.plant_port,
                           nice=v.serve_nice, cpu=v.serve_cpu)
        self._truth_lock = threading.Lock()
        self._truth_file = GoalFile(v.ground_truth_path) if v.ground_truth_path else None
        self.link_path = v.port
        # the serving thread has its CPU to itself: none of this process's threads (executor,
        # DDS, the receiver started below) is woken onto it; the server still pins itself there
        keep_threads_off_cpu(spec.cpu)
        if spec.plant_port:  # the plant may still be starting (a launch starts nodes together)
            wait_and_attach(spec.plant_port).close()
        self.server = MockBusProcess(spec, self._faults_from(v), v.supply_voltage_v,
                                     v.port_present,
                                     on_goal_writes=self._take_goal_writes,
                                     on_exit=self._on_server_exit)
        self._schema_params.guard(apply=self._on_set_parameters)

        self.create_service(Trigger, '~/ground_truth', self._on_ground_truth)
        self.diagnostics = DiagnosticsPublisher(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'mock RX-64 bus, IDs {v.servo_ids}, on {v.port} -> '
                               f'{self.server.status["pty"]} (wire timing '
                               f'{"on" if v.wire_timing else "off"}; served from '
                               f'process {self.server.pid})')

    # -- faults --------------------------------------------------------------------------------
    @staticmethod
    def _faults_from(v: MockBusSettings) -> Faults:
        return Faults(absent_ids=frozenset(v.absent_ids), drop_reply_rate=v.drop_reply_rate,
                      corrupt_checksum_rate=v.corrupt_checksum_rate,
                      extra_latency_s=v.extra_latency_s, stuck_ids=frozenset(v.stuck_ids),
                      overload_ids=frozenset(v.overload_ids))

    def _on_set_parameters(self, changes: dict, values: dict) -> None:
        new = MockBusSettings.from_values(values)
        faults = self._faults_from(new)
        present_changed = new.port_present != self.settings.port_present
        self.settings = new
        self.server.set_faults(faults, new.supply_voltage_v)
        if present_changed:
            self.server.set_present(new.port_present)
        self.get_logger().info(f'faults now {faults}, port_present={new.port_present}')

    # -- ground truth --------------------------------------------------------------------------
    def _take_goal_writes(self, writes) -> None:
        """A batch of goal writes from the server (receiver thread)."""
        with self._truth_lock:
            self._truth.add(writes)
            if self._truth_file is not None and not self._truth_file.closed:
                self._truth_file.write(writes)

    def _on_server_exit(self, text: str) -> None:
        self.get_logger().error(f'{text}: the emulated servos are gone')

    def ground_truth(self) -> dict:
        """Every goal write so far and the servos' registers now. Raises TimeoutError."""
        registers = self.server.snapshot()  # delivers the goal writes before it first
        status = self.server.status
        with self._truth_lock:
            return self._ground_truth(registers, status)

    def _ground_truth(self, registers: dict, status: dict) -> dict:
        return {**self._truth.summary(),
                **registers,
                'load_source': status['load_source'],
                'stats': status['stats']}

    def _on_ground_truth(self, request, response):
        try:
            response.message = json.dumps(self.ground_truth())
            response.success = True
        except TimeoutError as exc:
            response.success = False
            response.message = str(exc)
        return response

    def _publish_diagnostics(self) -> None:
        status = self.server.status
        stats = status['stats']
        level = Level.OK if status['present'] else Level.WARN
        if status['thread_errors'] or not self.server.alive:
            level = Level.ERROR
        message = ('serving' if status['present'] else 'adapter unplugged (port_present=false)')
        plant_age = status.get('plant_age_s')
        if plant_age is not None and plant_age > PLANT_STALE_S:
            level = Level.ERROR
            message = f'the plant has not stepped for {plant_age:.1f} s: servo states are stale'
        if not self.server.alive:
            message = self.server.exit_text or 'mock bus server not running'
        with self._truth_lock:
            values = {'port': self.link_path, 'pty': status['pty'],
                      'packets': stats.get('packets', 0), 'replies': stats.get('replies', 0),
                      'dropped_replies': stats.get('dropped_replies', 0),
                      'corrupted_replies': stats.get('corrupted_replies', 0),
                      'skipped_bytes': stats.get('skipped_bytes', 0),
                      'goal_writes': self._truth.writes, 'refused_goals': self._truth.refused,
                      'load_source': status['load_source'],
                      'plant_age_s': -1.0 if plant_age is None else plant_age,
                      'max_abs_goal_deg': self._truth.largest_abs_goal_deg,
                      'thread_errors': status['thread_errors'],
                      'last_thread_error': status['last_thread_error']}
        self.diagnostics.publish([make_status(f'{NODE_NAME}: bus', hardware_id=self.link_path,
                                              level=level, message=message, values=values)])

    def destroy_node(self):
        self.server.stop()  # delivers the last goal writes
        with self._truth_lock:
            if self._truth_file is not None:
                self._truth_file.close()
        super().destroy_node()


def main(args=None) -> int:
    if print_help_if_asked(MOCK_BUS, args):
        return 0
    # The bus thread wakes for every status packet (~0.3 ms apart); with the default 5 ms GIL
    # switch interval it could wait that long behind an executor callback. The EventsExecutor
    # holds the GIL for a fraction of the default executor's time per timer or message.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    return run_node(MockBusNode, args, executor_factory=EventsExecutor)


if __name__ == '__main__':
    raise SystemExit(main())

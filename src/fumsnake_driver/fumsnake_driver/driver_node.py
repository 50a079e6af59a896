"""``driver_node``: the RX-64 servo driver as a ROS 2 node (thin adapter over Controller).

The bus loop (:class:`~fumsnake_driver.controller.Controller` and its port) runs in a child
process (:mod:`fumsnake_driver.bus_process`), so no executor callback ever delays a status
packet; a receiver thread publishes its samples on ``/joint_states``. The executor only moves
messages (commands in, diagnostics out) and answers the services. Commands are taken only from
the nodes ``allowed_command_sources`` names (:class:`CommandSourceFilter`); the goal guard in
the controller holds every goal sent to the servo's speed and an acceleration limit. See
docs/driver.md.
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from fumsnake_description import topics
from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.bus_process import BusProcess
from fumsnake_driver.errors import CommandRejectedError
from fumsnake_driver.health import HealthGrader
from fumsnake_driver.parameters import DRIVER_NODE, DriverNodeSettings
from fumsnake_nodekit.os_scheduling import GIL_SWITCH_INTERVAL_S, keep_threads_off_cpu
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.ros_command_sources import CommandSourceFilter
from fumsnake_nodekit.ros_node import (
    STREAM_QOS,
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
    stamp_before_now,
)
from fumsnake_nodekit.ros_schema import NodeParameters

NODE_NAME = DRIVER_NODE.node
COMMAND_TOPIC = topics.JOINT_COMMANDS
JOINT_STATES_TOPIC = topics.JOINT_STATES

class DriverNode(Node):
    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        parameters = NodeParameters(self, DRIVER_NODE)
        values = parameters.declare()
        parameters.guard()   # every parameter is read-only
        node = DriverNodeSettings.from_values(values)
        self.config = load_robot_config(node.robot_config or None)
        self.port = node.port
        loop = node.bus_loop()
        self._last_logged_error = ''
        self.sources = CommandSourceFilter(self, COMMAND_TOPIC, STREAM_QOS,
                                           node.allowed_command_sources,
                                           max_rate_hz=node.max_command_rate_hz)
        self._refusing = ''
        self._grader = HealthGrader(NODE_NAME, self.port)

        self.joint_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, STREAM_QOS)
        self.diagnostics = DiagnosticsPublisher(self)
        # the bus loop has its CPU to itself: none of this process's threads (executor, DDS,
        # the receiver started below) is woken onto it; the loop's process still starts there
        keep_threads_off_cpu(loop.cpu)
        self.bus = BusProcess(self.config, node.controller(), loop,
                              on_sample=self._publish_joint_state, on_event=self._on_bus_event)
        # unsubscribed while a refused publisher is on the topic: a flood of its commands
        # never reaches this process (bench_guard.py)
        self.sources.attach(lambda: self.create_subscription(
            JointTrajectory, COMMAND_TOPIC, self._on_command, STREAM_QOS),
            pause=True, on_block=self._on_sources_blocked, on_clear=self._on_sources_clear)
        self.create_service(Trigger, '~/estop', self._on_estop)
        self.create_service(SetBool, '~/torque_enable', self._on_torque_enable)
        self.create_timer(1.0 / node.diagnostics_rate_hz, self._publish_diagnostics)
        # a jam found or cleared is published at once, on the executor (the receiver thread
        # only triggers it)
        self._jam_report = self.create_guard_condition(self._publish_diagnostics)
        self.get_logger().info(f'driving {len(self.config.servos)} servos on {self.port} '
                               f'at {node.baud} bps')

    # -- bus process (receiver thread) ---------------------------------------------------------
    def _on_bus_event(self, kind: str, text: str) -> None:
        if kind == 'error':
            if text and text != self._last_logged_error:
                self.get_logger().error(f'servo bus {self.port}: {text}; retrying')
            self._last_logged_error = text
        elif kind == 'warning':
            self.get_logger().warning(text)
        elif kind == 'jam':
            if text:
                self.get_logger().error(f'jammed: {text}: every servo holds; the jammed one is '
                                        'relaxed at its shaft and retried (docs/driver.md)')
            else:
                self.get_logger().info('jam cleared: the servos follow the commands again')
            self._jam_report.trigger()
        else:  # 'failed' (a cycle raised) or 'exited' (the bus process died, restarted)
            self.get_logger().error(f'bus cycle failed: {text}')

    def _publish_joint_state(self, sample) -> None:
        if not self.context.ok():
            return  # shutting down
        msg = JointState()
        # measured when its cycle began (the READs follow within ~3 ms), not when published
        msg.header.stamp = stamp_before_now(self.get_clock(),
                                            time.monotonic() - sample.stamp_s)
        msg.name = list(sample.names)
        msg.position = list(sample.positions)
        msg.velocity = list(sample.velocities)
        msg.effort = list(sample.efforts)
        self.joint_pub.publish(msg)

    # -- executor callbacks --------------------------------------------------------------------
    def _on_sources_blocked(self, source: str) -> None:
        """Every command is refused (a publisher not allowed is on the topic): hold now."""
        if not self._refusing:
            self.bus.hold()
        if source != self._refusing:
            self.get_logger().error(
                f'refusing joint commands: {source} publishes on {COMMAND_TOPIC} and is not '
                f'in allowed_command_sources {list(self.sources.sources.allowed)}; every '
                'command is refused while it is there (unsubscribed), the servos hold')
        self._refusing = source

    def _on_sources_clear(self) -> None:
        self.get_logger().info(f'commands accepted again: no publisher on {COMMAND_TOPIC} is '
                               'refused any more')
        self._refusing = ''

    def _on_command(self, msg: JointTrajectory, info) -> None:
        refusal = self.sources.refusal(info)
        if refusal is not None:
            source, topic_wide = refusal
            if topic_wide:  # the sender is not known: hold until it is gone
                self._on_sources_blocked(source)
            else:  # the sender is known: only its commands are refused
                self.get_logger().error(
                    f'refusing joint commands from {source}: not in allowed_command_sources '
                    f'{list(self.sources.sources.allowed)}', throttle_duration_sec=1.0)
            return
        if self._refusing:
            self._on_sources_clear()
        if len(msg.points) != 1:
            self.bus.reject('points')
            self.get_logger().warning(f'command rejected: {len(msg.points)} points, expected 1',
                                      throttle_duration_sec=1.0)
            return
        point = msg.points[0]
        try:
            self.bus.submit_command(msg.joint_names, point.positions, point.velocities,
                                    time.monotonic())
        except CommandRejectedError as exc:
            self.get_logger().warning(f'command rejected: {exc}', throttle_duration_sec=1.0)

    def _on_estop(self, request, response):
        self.bus.request_torque(False)
        applied = self.bus.wait_applied(0.2)
        response.success = applied
        response.message = ('torque off on every servo (broadcast)' if applied else
                            'bus not connected: torque stays off when it reconnects')
        self.get_logger().warning(f'estop: {response.message}')
        return response

    def _on_torque_enable(self, request, response):
        self.bus.request_torque(bool(request.data))
        applied = self.bus.wait_applied(0.2)
        state = 'on' if request.data else 'off'
        response.success = applied
        response.message = (f'torque {state}' if applied else
                            f'bus not connected: torque {state} is applied when it reconnects')
        return response

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        graded = self._grader.grade(self.bus.health(now), failures=self.bus.failures,
                                    last_failure=self.bus.last_failure,
                                    startup=self.bus.startup, now_s=now)
        statuses = [make_status(g.name, hardware_id=g.hardware_id, level=g.level,
                                message=g.message, values=g.values) for g in graded]
        statuses.append(self.sources.status(NODE_NAME))
        self.diagnostics.publish(statuses)

    def destroy_node(self):
        self.bus.stop()  # the bus loop torques off and closes the port
        super().destroy_node()


def main(args=None) -> int:
    if print_help_if_asked(DRIVER_NODE, args):
        return 0
    # The receiver thread publishes /joint_states next to the executor thread.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    return run_node(DriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

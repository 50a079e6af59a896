"""``ros2 run fumsnake_gait gait_node``: publishes the gait as joint commands.

A thin ROS adapter over :mod:`fumsnake_gait.gait`: it declares and validates parameters, runs a
timer at ``rate_hz`` that samples the generator with the node's clock and publishes
``trajectory_msgs/JointTrajectory`` on ``/fumsnake/joint_commands``, offers ``~/start`` and
``~/stop`` (``std_srvs/Trigger``) and reports on ``/diagnostics``.

Gait parameters may change while it runs. Setting ``gait`` to a preset loads every wave parameter
of that preset except those set in the same call. A set that would exceed the joint limit (or is
NaN, or names an unknown preset) is rejected with the reason and the running gait is untouched.
"""

from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fumsnake_description import topics
from fumsnake_description.robot_config import load_robot_config
from fumsnake_gait.gait import (
    PARAMETER_NAMES,
    GaitGenerator,
    GeneratorSettings,
    apply_changes,
    params_from_values,
    preset_degrees,
)
from fumsnake_gait.parameters import GAIT_NODE, NODE, GaitNodeSettings
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.ros_node import (
    STREAM_QOS,
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
)
from fumsnake_nodekit.ros_schema import NodeParameters

NODE_NAME = GAIT_NODE.node
COMMAND_TOPIC = topics.JOINT_COMMANDS
DIAGNOSTICS_PERIOD_S = 1.0
#: For this long after its first command a publishing rate under half of ``rate_hz`` is WARN,
#: not ERROR: the stack's other nodes start on the same CPUs (seven of them on a loaded 2-core
#: host took up to 14 s), s.
START_GRACE_S = 5.0


class GaitNode(Node):
    """ROS adapter for :class:`~fumsnake_gait.gait.GaitGenerator`."""

    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self._schema_params = NodeParameters(self, GAIT_NODE)
        values = self._schema_params.declare(NODE.names)
        self.settings = GaitNodeSettings.from_values(values)
        # the wave parameters default to the chosen preset's
        values = self._schema_params.declare(defaults=preset_degrees(self.settings.gait))

        self._epoch_ns = self.get_clock().now().nanoseconds
        self.robot = load_robot_config(self.settings.robot_config)
        self.joint_names = list(self.robot.joint_names)
        self.generator = GaitGenerator(
            GeneratorSettings(
                n_universal_joints=self.robot.n_universal_joints,
                joint_limit_rad=self.robot.joint_limit_rad,
                max_speed_rad_s=self.robot.servo_model.no_load_speed_rad_s,
                ramp_s=self.settings.ramp_s, blend_s=self.settings.blend_s),
            params_from_values(values))

        self.rejected_count = 0
        self.last_rejection = ''
        self.published_count = 0
        self._first_command_s = math.inf
        self._window_start = time.monotonic()
        self._window_count = 0
        self._achieved_rate_hz = 0.0
        self._last_clamp_total = 0
        self._pending_preset_sync: list[Parameter] = []

        self.publisher = self.create_publisher(JointTrajectory, COMMAND_TOPIC, STREAM_QOS)
        self.diagnostics = DiagnosticsPublisher(self)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self._schema_params.guard(check=self._validate_parameters, apply=self._apply_parameters,
                               on_reject=self._rejected)
        self.timer = self.create_timer(1.0 / self.settings.rate_hz, self._publish_command)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

        if self.settings.autostart:
            self.generator.start(self._now_s())
        self.get_logger().info(
            f'{self.robot.name}: {len(self.joint_names)} joints, gait {self.settings.gait!r} at '
            f'{self.settings.rate_hz:g} Hz on {COMMAND_TOPIC}'
            + ('' if self.settings.autostart else ' (waiting for ~/start)'))

    # -- time and messages ------------------------------------------------------------------
    def _now_s(self) -> float:
        return self._gait_time_s(self.get_clock().now())

    def _gait_time_s(self, stamp) -> float:
        """Seconds since the node started: float64 keeps sub-microsecond resolution here,
        where seconds since 1970 would only resolve 0.24 us."""
        return (stamp.nanoseconds - self._epoch_ns) * 1e-9

    def _publish_command(self):
        now = self.get_clock().now()
        command = self.generator.command(self._gait_time_s(now))
        msg = JointTrajectory()
        msg.header.stamp = now.to_msg()
        msg.joint_names = self.joint_names
        point = JointTrajectoryPoint()
        point.positions = command.sample.q.tolist()
        point.velocities = command.sample.qd.tolist()
        point.accelerations = command.sample.qdd.tolist()
        point.time_from_start = Duration(sec=0, nanosec=0)
        msg.points = [point]
        self.publisher.publish(msg)
        if self.published_count == 0:
            # the rate counts from the first command, not from the node's start (its timer
            # begins after the set-up, which on a loaded host took seconds: "0.5 Hz", ERROR)
            self._first_command_s = time.monotonic()
            self._window_start, self._window_count = self._first_command_s, 0
        self.published_count += 1
        self._window_count += 1

    def _publish_diagnostics(self):
        now_wall = time.monotonic()
        elapsed = now_wall - self._window_start
        if elapsed > 0:
            self._achieved_rate_hz = self._window_count / elapsed
        self._window_start, self._window_count = now_wall, 0
        clamps = self.generator.clamp_count
        new_clamps = clamps - self._last_clamp_total
        self._last_clamp_total = clamps
        state = self.generator.state(self._now_s())
        level, message = Level.OK, state.value
        if new_clamps:
            level, message = Level.WARN, f'{state.value}; {new_clamps} joint positions clamped'
        if self._achieved_rate_hz < 0.5 * self.settings.rate_hz and self.published_count > 0:
            # the first seconds of commands share the CPU with every node starting around
            # this one: a low rate there is WARN, not yet ERROR
            starting = now_wall - self._first_command_s < START_GRACE_S
            level = Level.WARN if starting else Level.ERROR
            message = (f'{state.value}; publishing at {self._achieved_rate_hz:.1f} Hz'
                       + (' (starting up)' if starting else ''))
        values = {'state': state.value, 'gait': self.get_parameter('gait').value,
                  'rate_hz': self.settings.rate_hz, 'achieved_rate_hz': self._achieved_rate_hz,
                  'published': self.published_count, 'clamped_positions_total': clamps,
                  'rejected_parameter_sets': self.rejected_count,
                  'last_rejection': self.last_rejection}
        values.update({name: self.get_parameter(name).value for name in PARAMETER_NAMES})
        self.diagnostics.publish([make_status(f'{NODE_NAME}: gait', hardware_id=self.robot.name,
                                              level=level, message=message, values=values)])

    # -- services ---------------------------------------------------------------------------
    def _on_start(self, request, response):
        response.success = self.generator.start(self._now_s())
        ramp_s = self.generator.settings.ramp_s
        response.message = f'ramping in over {ramp_s:.3g} s' if response.success \
            else 'already walking'
        return response

    def _on_stop(self, request, response):
        response.success = self.generator.stop(self._now_s())
        ramp_s = self.generator.settings.ramp_s
        response.message = f'ramping down to the straight pose over {ramp_s:.3g} s' \
            if response.success else 'already stopped'
        return response

    # -- parameters -------------------------------------------------------------------------
    def _candidate(self, changes: dict, values: dict):
        """Settings and wave parameters after a set the schema accepted (``values``), as
        :func:`~fumsnake_gait.gait.apply_changes` has it (a new preset loads its wave parameters
        but those set in the same call).

        Raises:
            GaitError: (a ValueError) naming the offending value.
        """
        settings = GaitNodeSettings.from_values(values)
        waves = apply_changes({**values, 'gait': self.settings.gait}, changes)
        params = params_from_values(waves)
        self.generator.validate(params)
        return settings, waves, params

    def _validate_parameters(self, changes: dict, values: dict) -> None:
        self._candidate(changes, values)

    def _rejected(self, reason: str) -> None:
        self.rejected_count += 1
        self.last_rejection = reason
        self.get_logger().warning(f'parameter set rejected, gait unchanged: {reason}')

    def _apply_parameters(self, changes: dict, values: dict) -> None:
        settings, values, params = self._candidate(changes, values)
        now_s = self._now_s()
        rate_changed = settings.rate_hz != self.settings.rate_hz
        self.settings = settings
        self.generator.with_settings(ramp_s=settings.ramp_s, blend_s=settings.blend_s)
        self.generator.set_params(params, now_s)
        if rate_changed:
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(1.0 / settings.rate_hz, self._publish_command)
        # A preset change updated wave parameters the caller did not name: make the parameter
        # server show them (a one-shot timer, since we are inside the set-parameters call).
        stale = [Parameter(name, Parameter.Type.DOUBLE, float(values[name]))
                 for name in PARAMETER_NAMES
                 if float(self.get_parameter(name).value) != float(values[name])]
        if stale:
            self._pending_preset_sync = stale
            self._sync_timer = self.create_timer(0.0, self._sync_preset_parameters)

    def _sync_preset_parameters(self):
        self._sync_timer.cancel()
        self.destroy_timer(self._sync_timer)
        pending, self._pending_preset_sync = self._pending_preset_sync, []
        self.set_parameters(pending)


def main(args=None):
    if print_help_if_asked(GAIT_NODE, args):
        return 0
    return run_node(GaitNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

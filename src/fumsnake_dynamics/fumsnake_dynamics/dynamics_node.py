"""``ros2 run fumsnake_dynamics dynamics_node``: live torque prediction and over-current risk.

A thin ROS adapter over the pure pieces: :mod:`.tracking` (the model in lock-step with the
commands), :mod:`.lookahead` (the gait node followed, the look-ahead planned), :mod:`.monitor`
(over-current, unexpected load), :mod:`.status` (diagnostics graded), :mod:`.body` and
:mod:`.messages` (odometry, markers) and :mod:`.worker` (settling and look-ahead off the
executor; results back as an executor task). ``main()`` spins in rclpy's EventsExecutor (a third
of the default executor's CPU per message). See docs/dynamics.md ("The dynamics node").
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from fumsnake_description import topics
from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.body import CompiledPoses
from fumsnake_dynamics.gait_follower import (
    MIRROR_TOL_RAD,
    GaitFollower,
    LookAheadRequest,
    run_lookahead,
)
from fumsnake_dynamics.governing import GovernorLink, parameter_defaults
from fumsnake_dynamics.governor import default_budget
from fumsnake_dynamics.messages import ModelMessages
from fumsnake_dynamics.model import Dynamics, SnakeModel
from fumsnake_dynamics.monitor import (
    OverCurrentMonitor,
    PendingMeasurements,
    PredictionHistory,
    UnexpectedLoadDetector,
    in_joint_order,
)
from fumsnake_dynamics.parameters import DYNAMICS_NODE, DYNAMICS_NODE_ALL
from fumsnake_dynamics.settings import DynamicsNodeSettings
from fumsnake_dynamics.status import joint_reports, model_report
from fumsnake_dynamics.tracking import (
    BadCommand,
    CommandTracker,
    Outcome,
    named_command,
    settled_start,
)
from fumsnake_dynamics.worker import Worker
from fumsnake_gait.gait import FOLLOWED
from fumsnake_nodekit.pacing import RateGate
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.ros_command_sources import CommandSourceFilter
from fumsnake_nodekit.ros_node import (
    STREAM_QOS,
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
)
from fumsnake_nodekit.ros_schema import NodeParameters

NODE_NAME = 'dynamics_node'
COMMAND_TOPIC = topics.JOINT_COMMANDS
JOINT_STATES_TOPIC = topics.JOINT_STATES
PREDICTED_EFFORT_TOPIC = topics.PREDICTED_EFFORT
RESIDUAL_TOPIC = topics.EFFORT_RESIDUAL
ODOMETRY_TOPIC = topics.MODEL_ODOMETRY
MARKERS_TOPIC = topics.MODEL_MARKERS
DIAGNOSTICS_PERIOD_S = 1.0


class DynamicsNode(Node):
    """ROS adapter: commands in, predictions, odometry, markers, residuals and risk out."""

    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self._schema_params = NodeParameters(self, DYNAMICS_NODE)
        self.robot = load_robot_config(
            self._schema_params.declare(('robot_config',))['robot_config'])
        servo = self.robot.servo_model
        self.settings = s = DynamicsNodeSettings(**self._schema_params.declare(defaults={
            'continuous_torque_fraction': servo.continuous_torque_fraction,
            'peak_torque_fraction': servo.peak_torque_fraction}))
        self._schema_params.guard()   # every parameter is read-only (the governor's aside)
        # commands only from these nodes, as driver_node takes them (the model describes the
        # motion the servos were commanded)
        self.sources = CommandSourceFilter(self, COMMAND_TOPIC, STREAM_QOS,
                                           s.allowed_command_sources)
        self.thresholds = s.thresholds(servo)
        self.joint_names = list(self.robot.joint_names)
        self.model = SnakeModel.from_config(self.robot)
        zeros = np.zeros(self.model.n_dof)
        self.dyn = Dynamics(self.model)
        self.dyn.terms(zeros, zeros)  # load code
        self.tracker = CommandTracker(self.dyn, max_gap_s=s.max_command_gap_s)
        self.monitor = OverCurrentMonitor(self.joint_names, self.thresholds)
        self.detector = UnexpectedLoadDetector(self.joint_names,
                                               threshold_nm=s.residual_threshold_nm,
                                               hold_s=s.residual_hold_s)
        self._poses = CompiledPoses(self.model)
        self._poses.tail(zeros, zeros)  # load code
        self._poses.links(zeros)
        self._messages = ModelMessages(self.robot, self.model)
        self._servo_of = {spec.joint: spec.id for spec in self.robot.servos}
        self._epoch_ns: int | None = None
        self._predictions = PredictionHistory()
        self._measured = PendingMeasurements(self._predictions)
        self._marker_gate = RateGate(s.marker_rate_hz)
        self._odometry_gate = RateGate(s.odometry_rate_hz)
        self.commands = self.stepped = self.joint_state_problems = 0
        self.step_time_s = 0.0

        # the gait node followed through its parameters; settling and look-ahead on the worker
        self._gait_node = s.gait_node_name
        self.follower = GaitFollower(self.robot.n_universal_joints, periods=s.lookahead_periods)
        self._fetching = False
        self.worker = Worker(lambda: Dynamics(self.model), wake=self._hand_back)

        # Output publishers without QoS-event handlers: each handler is one more entity in every
        # wait of rclpy's default executor (measured: a third of the node's CPU at 100 Hz); a
        # subscriber with an incompatible QoS still gets the warning on its side.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        def publisher(kind, topic):
            return self.create_publisher(kind, topic, STREAM_QOS, event_callbacks=quiet)
        self.effort_pub = publisher(JointState, PREDICTED_EFFORT_TOPIC)
        self.residual_pub = publisher(JointState, RESIDUAL_TOPIC)
        self.odom_pub = publisher(Odometry, ODOMETRY_TOPIC)
        self.tf_pub = publisher(TFMessage, topics.TF)
        self.marker_pub = publisher(MarkerArray, MARKERS_TOPIC)
        self.diagnostics = DiagnosticsPublisher(self)
        self.sources.attach(lambda: self.create_subscription(
            JointTrajectory, COMMAND_TOPIC, self._on_command, STREAM_QOS))
        quiet_sub = {'event_callbacks': SubscriptionEventCallbacks(use_default_callbacks=False)}
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_joint_states,
                                 STREAM_QOS)
        self.create_subscription(ParameterEvent, topics.PARAMETER_EVENTS, self._on_parameter_event,
                                 qos_profile_parameter_events, **quiet_sub)
        self._get_params = self.create_client(GetParameters, f'{self._gait_node}/get_parameters')
        # peaks: the node's ERROR threshold (default: the servo's peak rating); heating: the
        # winding's temperature limit less a margin (governor.default_budget)
        _, heating_level = default_budget(self.robot.servo_model)
        self.governing = GovernorLink(self, gait_node=self._gait_node, defaults=parameter_defaults(
            torque_fraction=s.peak_torque_fraction, heating_level=heating_level,
            residual_margin_nm=s.residual_threshold_nm))
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_timer)
        self.get_logger().info(
            f'{self.robot.name}: {len(self.joint_names)} joints; torque WARN above '
            f'{self.thresholds.continuous_torque_nm:.3g} N m, ERROR above '
            f'{self.thresholds.peak_torque_nm:.3g} N m; watching {self._gait_node}')

    def _t(self, stamp) -> float:
        """Seconds since the first stamp seen (float64 keeps ns resolution near the epoch)."""
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if self._epoch_ns is None:
            self._epoch_ns = ns
        return (ns - self._epoch_ns) * 1e-9

    # -- commands -----------------------------------------------------------------------------
    def _on_command(self, msg: JointTrajectory) -> None:
        # (no MessageInfo: rclpy 7.1's EventsExecutor cannot pass it, SystemError)
        if self.sources.refusal(None) is not None:
            return  # counted and reported by the filter
        self.commands += 1
        try:
            command = named_command(self.joint_names, msg.joint_names, msg.points,
                                    self._t(msg.header.stamp), stamp=msg.header.stamp)
        except BadCommand as exc:
            self.tracker.reject(str(exc))
            self.get_logger().warning(f'command rejected: {exc}', throttle_duration_sec=1.0)
            return
        self._feed(command)

    def _feed(self, command) -> None:
        try:
            began = time.perf_counter()
            outcome, result = self.tracker.on_command(command)
        except BadCommand as exc:
            self.get_logger().warning(f'command rejected: {exc}', throttle_duration_sec=1.0)
            return
        if outcome is Outcome.SETTLE:
            if self.tracker.last_problem:
                self.get_logger().warning(self.tracker.last_problem,
                                          throttle_duration_sec=1.0)
            self.worker.submit(settled_start, command, self.settings.settle_s,
                               on_result=self._settled, on_error=lambda e:
                               self.tracker.settle_failed(self._failed('settling', e)))
        elif outcome is Outcome.STEPPED:
            self.step_time_s = time.perf_counter() - began
            self._publish_step(command, result.tau, result.peak_abs_nm,
                               self.tracker.interval_s(command.t_s))

    def _publish_step(self, command, tau, peak, dt_s) -> None:
        stamp, state = command.stamp, self.tracker.state
        self.stepped += 1
        self.monitor.update(tau, dt_s, peak_nm=peak)
        self._predictions.add(command.t_s, tau)
        self._judge_measured()
        self.effort_pub.publish(self._messages.effort(stamp, tau))
        if self._odometry_gate.due(command.t_s):
            odometry, tf = self._messages.odometry(stamp, self._poses.tail(state.q, state.qd,
                                                                           state.base))
            self.odom_pub.publish(odometry)
            self.tf_pub.publish(tf)
        if self._marker_gate.due(command.t_s):
            self.marker_pub.publish(self._messages.markers(stamp, self._poses.links(
                state.q, state.base)))

    # -- worker: results back on the executor -------------------------------------------------
    def _hand_back(self) -> None:
        """Wake the executor to take the worker's results (thread-safe). A task of the executor
        instead of a guard condition: rclpy's EventsExecutor supports no guard conditions."""
        executor = self.executor
        if executor is not None:
            executor.create_task(self.worker.take_results)

    def _failed(self, job: str, exc: Exception) -> str:
        self.get_logger().error(f'{job} failed: {exc}')
        return str(exc)

    def _settled(self, result) -> None:
        command, state, tau = result
        if self.tracker.settling is not command:
            return  # superseded
        backlog = self.tracker.started(state)
        self._publish_step(command, tau, np.abs(tau), 0.0)
        for cmd in backlog:
            self._feed(cmd)
        self._submit_lookahead(self.follower.retry_waiting(self.tracker))

    def submit_governor_job(self, job, *args) -> None:
        """Run a governor search on the worker (its Dynamics); the result comes back to
        :meth:`GovernorLink.on_result`."""
        self.worker.submit(job, *args, on_result=lambda r: self.governing.on_result(*r),
                           on_error=lambda e: self.governing.on_failure(
                               self._failed('governor_job', e)))

    # -- gait parameters and look-ahead --------------------------------------------------------
    def _on_timer(self) -> None:
        self.worker.take_results()   # normally empty: each result wakes the executor itself
        self._fetch_gait_parameters()
        self._check_mirror()
        self._publish_diagnostics()

    def _check_mirror(self) -> None:
        """A look-ahead is judged only while its gait is the one the commands show. When the
        mirror stops matching them with no change pending (its fit fell in the gait node's
        start ramp; the gait stopped or started), the look-ahead is withdrawn (not judged, not
        a stale ERROR held for the whole run) and the mirror fitted again (at most once a
        second: GaitFollower.resync), with or without the governor."""
        state, mirror = self.tracker.state, self.follower.mirror
        if state is None or mirror is None:
            return
        if mirror.mismatch_rad(state.t_s, state.joints[0]) > MIRROR_TOL_RAD:
            self.monitor.clear_lookahead()
            self.resync_gait(state.t_s)

    def _fetch_gait_parameters(self) -> None:
        if self.follower.values is not None or self._fetching \
                or not self._get_params.service_is_ready():
            return
        self._fetching = True
        future = self._get_params.call_async(GetParameters.Request(names=list(FOLLOWED)))
        future.add_done_callback(self._on_gait_parameters)

    def _on_gait_parameters(self, future) -> None:
        self._fetching = False
        try:
            values = {name: parameter_value_to_python(v)
                      for name, v in zip(FOLLOWED, future.result().values, strict=True)}
            change = self.follower.take_values(values, self._t(self.get_clock().now().to_msg()))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            self.get_logger().warning(f'cannot read {self._gait_node} parameters: {exc}')
            return
        if change is not None:
            self._submit_lookahead(self.follower.plan(change, self.tracker))
            self.governing.gait_known(self.follower.values)

    def _on_parameter_event(self, msg: ParameterEvent) -> None:
        if msg.node != self._gait_node:
            return
        try:
            changes, change = self.follower.take_changes(
                {p.name: parameter_value_to_python(p.value)
                 for p in list(msg.new_parameters) + list(msg.changed_parameters)},
                self._t(msg.stamp))
        except (ValueError, KeyError) as exc:
            self.get_logger().warning(f'{self._gait_node} parameters not understood: {exc}')
            return
        judged = bool(changes) and self.governing.gait_changed(changes)
        if change is not None:
            request = self.follower.plan(change, self.tracker, hold=judged)
            if not judged:
                self._submit_lookahead(request)

    def resync_gait(self, t_s: float) -> None:
        """The gait mirror fitted again to the commands (GaitFollower.resync)."""
        self._submit_lookahead(self.follower.resync(t_s, self.tracker))

    def release_lookahead(self) -> None:
        """Submit the look-ahead held back while the governor judged a change."""
        self._submit_lookahead(self.follower.release())

    def _submit_lookahead(self, request: LookAheadRequest | None) -> None:
        if request is not None:
            self.worker.submit(run_lookahead, self.follower, request,
                               on_result=self._lookahead_done,
                               on_error=lambda e: self.follower.failed(
                                   self._failed('look-ahead', e)))

    def _lookahead_done(self, result) -> None:
        ahead = self.follower.finished(result, self.joint_names)
        if ahead is not None:
            self.monitor.set_lookahead(ahead.peak_abs_nm)
            self._publish_diagnostics(reset=False)

    # -- measured effort ----------------------------------------------------------------------
    def _on_joint_states(self, msg: JointState) -> None:
        if not self._predictions:
            return
        if len(msg.effort) != len(msg.name):
            self.joint_state_problems += 1
            return
        t = self._t(msg.header.stamp)
        self._measured.add(t, in_joint_order(self.joint_names, msg.name, msg.effort),
                           msg.header.stamp)
        self._judge_measured()

    def _judge_measured(self) -> None:
        """The residual of each measured effort the predictions now reach, against the
        prediction for its own stamp (``PendingMeasurements``: the executor may take a joint
        state before the command of its time)."""
        for t, measured, predicted, stamp in self._measured.ready():
            residual = self.detector.update(t, measured, predicted)
            self.governing.measured_effort(t, measured, predicted)
            self.residual_pub.publish(self._messages.residual(stamp, residual))

    # -- diagnostics --------------------------------------------------------------------------
    def _publish_diagnostics(self, reset: bool = True) -> None:
        self.diagnostics.publish([self._model_status(), *self._joint_statuses(),
                                  self._governor_status(), self.sources.status(NODE_NAME)])
        if reset:
            self.monitor.reset_window()
            self.detector.reset_window()

    def _status(self, what: str, hardware_id: str, report) -> DiagnosticStatus:
        level, message, values = report
        return make_status(f'{NODE_NAME}: {what}', hardware_id=hardware_id, level=level,
                           message=message, values=values)

    def _joint_statuses(self) -> list[DiagnosticStatus]:
        reports = joint_reports(self.monitor.assess(), self.detector, self.thresholds,
                                self.follower.last.get('peak_times_s'))
        return [self._status(joint, f'servo {self._servo_of[joint]}' if joint in self._servo_of
                             else joint, report) for joint, report in reports]

    def _governor_status(self) -> DiagnosticStatus:
        return self._status('governor', self.robot.name, self.governing.status_values())

    def _model_status(self) -> DiagnosticStatus:
        return self._status('model', self.robot.name, model_report(
            self.tracker, self.follower, commands=self.commands, stepped=self.stepped,
            step_time_s=self.step_time_s, joint_state_problems=self.joint_state_problems,
            measurements_dropped=self._measured.dropped))

    def destroy_node(self):
        self.worker.shutdown()
        super().destroy_node()


def main(args=None):
    if print_help_if_asked(DYNAMICS_NODE_ALL, args):
        return 0
    return run_node(DynamicsNode, args, executor_factory=EventsExecutor)


if __name__ == '__main__':
    raise SystemExit(main())

"""``ros2 run fumsnake_dynamics dynamics_node``: live torque prediction and over-current risk.

A thin ROS adapter over the pure pieces: :mod:`.tracking` (the model in lock-step with
``/fumsnake/joint_commands``), :mod:`.lookahead` (what the gait node will command after a
parameter change), :mod:`.monitor` (over-current grading, unexpected load) and :mod:`.body`
(poses for odometry and markers). Settling and look-ahead run in one worker thread with its own
:class:`Dynamics` (the compiled integrator releases the GIL); results come back to the executor
as a task of the executor (:meth:`DynamicsNode._hand_back`). ``main()`` spins in rclpy's
EventsExecutor, which takes a third of the default executor's CPU per message and supports no
guard conditions. See docs/interfaces.md and docs/dynamics.md ("The dynamics node").
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import math
import queue
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TransformStamped, Vector3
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
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from fumsnake_description.frames import TF_TOPIC, link_from_dh
from fumsnake_description.node_support import (
    STREAM_QOS,
    CommandSourceFilter,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_description.param_schema import print_help_if_asked
from fumsnake_description.robot_config import load_robot_config
from fumsnake_description.ros_schema import NodeParameters
from fumsnake_dynamics.body import CompiledPoses
from fumsnake_dynamics.governing import GovernorLink, parameter_defaults
from fumsnake_dynamics.lookahead import (
    WATCHED,
    BlendedWaves,
    gait_values_after,
    params_from_values,
)
from fumsnake_dynamics.model import Dynamics, DynamicsError, SnakeModel
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.monitor import (  # levels: ints, the values of DiagnosticStatus
    ERROR,
    OK,
    WARN,
    OverCurrentMonitor,
    RiskThresholds,
    UnexpectedLoadDetector,
)
from fumsnake_dynamics.pacing import RateGate
from fumsnake_dynamics.parameters import DYNAMICS_NODE, DYNAMICS_NODE_ALL
from fumsnake_dynamics.tracking import (
    BadCommand,
    CommandTracker,
    Outcome,
    check_command,
    start_state,
)
from fumsnake_gait.parameters import GAIT_NODE

NODE_NAME = 'dynamics_node'
COMMAND_TOPIC = '/fumsnake/joint_commands'
JOINT_STATES_TOPIC = '/joint_states'
PREDICTED_EFFORT_TOPIC = '/fumsnake/predicted_effort'
RESIDUAL_TOPIC = '/fumsnake/effort_residual'
ODOMETRY_TOPIC = '/fumsnake/model/odometry'
MARKERS_TOPIC = '/fumsnake/model/markers'
WORLD_FRAME = 'odom'
DIAGNOSTICS_PERIOD_S = 1.0
#: gait_node's default blend and rate, used until its parameters are known (its own defaults).
GAIT_DEFAULTS = {name: GAIT_NODE[name].default for name in ('blend_s', 'rate_hz')}
#: The rebuilt gait must match the commands to this (rad), else its phase is fitted again.
MIRROR_TOL_RAD = 1e-3


@dataclass(frozen=True)
class DynamicsNodeSettings:
    """The node's parameters (:data:`~fumsnake_dynamics.parameters.DYNAMICS_NODE`), validated
    by the schema; the torque fractions default to the robot config's."""

    robot_config: str
    max_command_gap_s: float
    settle_s: float
    continuous_torque_fraction: float
    peak_torque_fraction: float
    thermal_warn: float
    thermal_error: float
    residual_threshold_nm: float
    residual_hold_s: float
    lookahead_periods: float
    gait_node: str
    allowed_command_sources: list
    marker_rate_hz: float
    odometry_rate_hz: float


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class DynamicsNode(Node):
    """ROS adapter: commands in, predictions, odometry, markers, residuals and risk out."""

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
        self.sources = CommandSourceFilter(
            self, COMMAND_TOPIC, STREAM_QOS,
            s.allowed_command_sources)
        available = servo.available_stall_torque_nm
        self.thresholds = RiskThresholds(
            available_torque_nm=available,
            continuous_torque_nm=s.continuous_torque_fraction * available,
            peak_torque_nm=s.peak_torque_fraction * available,
            thermal_time_constant_s=servo.thermal_time_constant_s,
            thermal_warn=s.thermal_warn, thermal_error=s.thermal_error)

        self.joint_names = list(self.robot.joint_names)
        self.model = SnakeModel.from_config(self.robot)
        self.dyn = Dynamics(self.model)
        self.dyn.terms(np.zeros(self.model.n_dof), np.zeros(self.model.n_dof))  # load code
        self.tracker = CommandTracker(self.dyn, max_gap_s=s.max_command_gap_s)
        self.monitor = OverCurrentMonitor(self.joint_names, self.thresholds)
        self.detector = UnexpectedLoadDetector(self.joint_names,
                                               threshold_nm=s.residual_threshold_nm,
                                               hold_s=s.residual_hold_s)
        self._poses = CompiledPoses(self.model)
        self._poses.tail(np.zeros(self.model.n_dof), np.zeros(self.model.n_dof))  # load code
        self._poses.links(np.zeros(self.model.n_dof))
        self._markers = self._link_markers()
        self._odom_msg = Odometry()
        self._odom_msg.header.frame_id = WORLD_FRAME
        # the pose is of the model's DH frame of the tail link, which TF has as link1_dh (a
        # fixed frame of link1): the message names the frame it describes
        self._odom_msg.child_frame_id = f'{self.robot.link_names[0]}_dh'
        # odom -> link1 on /tf with each odometry: link1 is the URDF's body frame at the tail
        # link's centre (the odometry's pose is of the model's DH frame link1_dh)
        self._tf_msg = TFMessage(transforms=[TransformStamped()])
        self._tf_msg.transforms[0].header.frame_id = WORLD_FRAME
        self._tf_msg.transforms[0].child_frame_id = self.robot.link_names[0]
        self._effort_msg = JointState(name=self.joint_names)
        self._servo_of = {spec.joint: spec.id for spec in self.robot.servos}
        self._epoch_ns: int | None = None
        self._predictions: deque[tuple[float, np.ndarray]] = deque(maxlen=200)
        self._marker_gate = RateGate(s.marker_rate_hz)
        self._odometry_gate = RateGate(s.odometry_rate_hz)
        self.commands = 0
        self.stepped = 0
        self.step_time_s = 0.0
        self.joint_state_problems = 0

        # gait node watching and look-ahead
        self._gait_node = s.gait_node if s.gait_node.startswith('/') else '/' + s.gait_node
        self.gait_values: dict | None = None
        self._fetching = False
        self._waiting_lookahead = None
        self._mirror: BlendedWaves | None = None   # what the gait node runs, rebuilt
        self.mirror_refits = 0
        self._lookahead_seq = 0
        self.lookaheads_superseded = 0
        self.lookahead_result = None    # the last LookAhead (t, tau, peaks), for inspection
        self.lookaheads = 0
        self.lookahead_failures = 0
        self.last_lookahead: dict = {}

        # worker: settling and look-ahead, its own Dynamics; results back as executor tasks
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix='dynamics_worker')
        self._worker_dyn = None
        self._results: queue.SimpleQueue = queue.SimpleQueue()

        # Output publishers without QoS-event handlers: each handler is one more entity in every
        # wait of rclpy's default executor (measured: a third of the node's CPU at 100 Hz); a
        # subscriber with an incompatible QoS still gets the warning on its side.
        quiet = {'event_callbacks': PublisherEventCallbacks(use_default_callbacks=False)}
        self.effort_pub = self.create_publisher(JointState, PREDICTED_EFFORT_TOPIC, STREAM_QOS,
                                                **quiet)
        self.residual_pub = self.create_publisher(JointState, RESIDUAL_TOPIC, STREAM_QOS,
                                                  **quiet)
        self.odom_pub = self.create_publisher(Odometry, ODOMETRY_TOPIC, STREAM_QOS, **quiet)
        self.tf_pub = self.create_publisher(TFMessage, TF_TOPIC, STREAM_QOS, **quiet)
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, STREAM_QOS, **quiet)
        self.diagnostics = DiagnosticsPublisher(self)
        self.sources.attach(lambda: self.create_subscription(
            JointTrajectory, COMMAND_TOPIC, self._on_command, STREAM_QOS))
        quiet_sub = {'event_callbacks': SubscriptionEventCallbacks(use_default_callbacks=False)}
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_joint_states,
                                 STREAM_QOS)
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_parameter_event,
                                 qos_profile_parameter_events, **quiet_sub)
        self._get_params = self.create_client(GetParameters,
                                              f'{self._gait_node}/get_parameters')
        self._deferred_lookahead = None
        self.governing = GovernorLink(self, gait_node=self._gait_node, defaults=parameter_defaults(
            torque_fraction=s.continuous_torque_fraction, heating_level=s.thermal_warn,
            residual_margin_nm=s.residual_threshold_nm))
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_timer)
        self.get_logger().info(
            f'{self.robot.name}: {len(self.joint_names)} joints; torque WARN above '
            f'{self.thresholds.continuous_torque_nm:.3g} N m, ERROR above '
            f'{self.thresholds.peak_torque_nm:.3g} N m; watching {self._gait_node}')

    # -- time ---------------------------------------------------------------------------------
    def _t(self, stamp) -> float:
        """Seconds since the first stamp seen (float64 keeps ns resolution near the epoch)."""
        ns = _stamp_ns(stamp)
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
            if len(msg.points) != 1:
                raise BadCommand(f'expected one trajectory point, got {len(msg.points)}')
            names = list(msg.joint_names)
            point = msg.points[0]
            if names == self.joint_names:      # the gait node's order: no reordering
                arrays = (point.positions, point.velocities, point.accelerations)
            else:
                if sorted(names) != sorted(self.joint_names):
                    raise BadCommand(f"joint names {names} are not the robot's "
                                     f'{self.joint_names}')
                order = [names.index(n) for n in self.joint_names]
                arrays = []
                for field in (point.positions, point.velocities, point.accelerations):
                    if len(field) != len(names):
                        raise BadCommand(f'expected {len(names)} positions, velocities and '
                                         f'accelerations, got {len(field)}')
                    arrays.append([field[i] for i in order])
            command = check_command(len(self.joint_names), self._t(msg.header.stamp), *arrays,
                                    stamp=msg.header.stamp)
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
            self._submit(self._settle_job, command)
        elif outcome is Outcome.STEPPED:
            self.step_time_s = time.perf_counter() - began
            self._publish_step(command, result.tau, result.peak_abs_nm,
                               command.t_s - self.tracker.history[-2][0].t_s
                               if len(self.tracker.history) > 1 else 0.0)

    def _publish_step(self, command, tau, peak, dt_s) -> None:
        stamp = command.stamp
        self.stepped += 1
        self.monitor.update(tau, dt_s, peak_nm=peak)
        self._predictions.append((command.t_s, tau))
        msg = self._effort_msg     # reused: publish() serialises it at once
        msg.header.stamp = stamp
        msg.effort = tau.tolist()
        self.effort_pub.publish(msg)
        state = self.tracker.state
        if self._odometry_gate.due(command.t_s):
            self._publish_odometry(stamp, state)
        if self._marker_gate.due(command.t_s):
            self._publish_markers(stamp, state)

    def _publish_odometry(self, stamp, state) -> None:
        x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz = self._poses.tail(
            state.q, state.qd, state.base).tolist()
        msg = self._odom_msg     # reused: publish() serialises it at once
        msg.header.stamp = stamp
        pose, twist = msg.pose.pose, msg.twist.twist
        p, o, v, w = pose.position, pose.orientation, twist.linear, twist.angular
        p.x, p.y, p.z = x, y, z
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        v.x, v.y, v.z = vx, vy, vz
        w.x, w.y, w.z = wx, wy, wz
        self.odom_pub.publish(msg)
        (px, py, pz), (rx, ry, rz, rw) = link_from_dh((x, y, z), (qx, qy, qz, qw),
                                                      self.model.length_m)
        tf = self._tf_msg.transforms[0]   # reused: publish() serialises it at once
        tf.header.stamp = stamp
        t, r = tf.transform.translation, tf.transform.rotation
        t.x, t.y, t.z = px, py, pz
        r.x, r.y, r.z, r.w = rx, ry, rz, rw
        self.tf_pub.publish(self._tf_msg)

    def _link_markers(self) -> MarkerArray:
        """The marker array, built once; each publish only updates stamps and poses."""
        out = MarkerArray()
        d = 2.0 * self.model.radius_m
        for k, name in enumerate(self.robot.link_names):
            m = Marker()
            m.header.frame_id = WORLD_FRAME
            m.ns = 'fumsnake_model_links'
            m.id = k
            m.type = Marker.CYLINDER
            m.action = Marker.ADD
            m.scale = Vector3(x=d, y=d, z=self.model.length_m)
            m.color = ColorRGBA(r=0.2, g=0.6 if k % 2 else 0.4, b=0.9, a=0.8)
            m.text = name
            out.markers.append(m)
        return out

    def _publish_markers(self, stamp, state) -> None:
        links = self._poses.links(state.q, state.base).tolist()
        for m, (x, y, z, qx, qy, qz, qw) in zip(self._markers.markers, links, strict=True):
            m.header.stamp = stamp
            p, o = m.pose.position, m.pose.orientation
            p.x, p.y, p.z = x, y, z
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
        self.marker_pub.publish(self._markers)

    # -- worker -------------------------------------------------------------------------------
    def _submit(self, job, *args) -> None:
        def run():
            try:
                if self._worker_dyn is None:
                    self._worker_dyn = Dynamics(self.model)
                self._results.put(job(*args))
            except Exception as exc:  # a worker thread's top level: handed back, logged
                self._results.put(('failed', job.__name__, exc))
            self._hand_back()
        self._pool.submit(run)

    def submit_governor_job(self, job, *args) -> None:
        """Run a governor search on the worker (its Dynamics); the result comes back to
        :meth:`GovernorLink.on_result`."""
        def governor_job():
            return job(self._worker_dyn, *args)
        self._submit(governor_job)

    @property
    def gait_mirror(self) -> BlendedWaves | None:
        """What the gait node runs, rebuilt from its parameters (None until known)."""
        return self._mirror

    def _hand_back(self) -> None:
        """Wake the executor to take the worker's results (thread-safe). A task of the executor
        instead of a guard condition: rclpy's EventsExecutor supports no guard conditions."""
        executor = self.executor
        if executor is not None:
            executor.create_task(self._on_worker_results)

    def _settle_job(self, command):
        state = start_state(self._worker_dyn, command, settle_s=self.settings.settle_s)
        tau = self._worker_dyn.mixed(state.q, state.qd, command.qdd, state.base).tau
        return ('settled', command, state, tau)

    def _lookahead_job(self, request):
        if request['seq'] != self._lookahead_seq:
            return ('superseded',)  # a newer change is queued: predict that one only
        began = time.perf_counter()
        state, source, duration = request['state'], request['source'], request['duration_s']
        ahead = sim.look_ahead(self._worker_dyn, state, source, duration_s=duration)
        return ('lookahead', request, ahead, time.perf_counter() - began)

    def _on_worker_results(self) -> None:
        while True:
            try:
                item = self._results.get_nowait()
            except queue.Empty:
                return
            kind = item[0]
            if kind == 'settled':
                _, command, state, tau = item
                if self.tracker.settling is not command:
                    continue  # superseded
                backlog = self.tracker.started(state)
                self._publish_step(command, tau, np.abs(tau), 0.0)
                for cmd in backlog:
                    self._feed(cmd)
                if self._waiting_lookahead is not None:
                    request, self._waiting_lookahead = self._waiting_lookahead, None
                    self._request_lookahead(*request)
            elif kind == 'lookahead':
                self._lookahead_done(*item[1:])
            elif kind == 'superseded':
                self.lookaheads_superseded += 1
            elif kind == 'governed':
                self.governing.on_result(*item[1:])
            else:
                _, job, exc = item
                self.get_logger().error(f'{job} failed: {exc}')
                if job == 'governor_job':
                    self.governing.on_failure(str(exc))
                elif job == '_settle_job':
                    self.tracker.settle_failed(str(exc))
                else:
                    self.lookahead_failures += 1
                    self.last_lookahead = {'error': str(exc)}

    # -- gait parameters and look-ahead --------------------------------------------------------
    def _on_timer(self) -> None:
        self._on_worker_results()   # normally empty: each result wakes the executor itself
        self._fetch_gait_parameters()
        self._publish_diagnostics()

    def _fetch_gait_parameters(self) -> None:
        if self.gait_values is not None or self._fetching:
            return
        if not self._get_params.service_is_ready():
            return
        self._fetching = True
        future = self._get_params.call_async(GetParameters.Request(names=list(WATCHED)))
        future.add_done_callback(self._on_gait_parameters)

    def _on_gait_parameters(self, future) -> None:
        self._fetching = False
        try:
            reply = future.result()
            values = {name: parameter_value_to_python(v)
                      for name, v in zip(WATCHED, reply.values, strict=True)}
            params = params_from_values(values)
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            self.get_logger().warning(f'cannot read {self._gait_node} parameters: {exc}')
            return
        for name, default in GAIT_DEFAULTS.items():
            if not isinstance(values.get(name), (int, float)):
                values[name] = default
        if self.gait_values is not None:
            return  # an event came first
        self.gait_values = values
        now = self._t(self.get_clock().now().to_msg())
        self._request_lookahead(params, params, now, float(values['blend_s']))
        self.governing.gait_known(values)

    def _on_parameter_event(self, msg: ParameterEvent) -> None:
        if msg.node != self._gait_node:
            return
        changes = {p.name: parameter_value_to_python(p.value)
                   for p in list(msg.new_parameters) + list(msg.changed_parameters)
                   if p.name in WATCHED}
        if not changes or self.gait_values is None:
            return
        try:
            old = params_from_values(self.gait_values)
            values = gait_values_after(self.gait_values, changes)
            new = params_from_values(values)
        except (ValueError, KeyError) as exc:
            self.get_logger().warning(f'{self._gait_node} parameters not understood: {exc}')
            return
        # the governor's own set, or the user's: a user's change is the new request, judged
        # (with the gait as it ran) before it is looked ahead at
        own = self.governing.own_change(changes)
        judged = not own and self.governing.judges_changes
        if not own:
            self.governing.user_changed(changes)
        self.gait_values = values
        if new != old:
            self._request_lookahead(old, new, self._t(msg.stamp), float(values['blend_s']),
                                    submit=not judged)

    def release_lookahead(self) -> None:
        """Submit the look-ahead held back while the governor judged a change."""
        if self._deferred_lookahead is not None:
            request, self._deferred_lookahead = self._deferred_lookahead, None
            self._submit(self._lookahead_job, request)

    def _request_lookahead(self, old, new, t_change_s: float, blend_s: float, *,
                           submit: bool = True) -> None:
        picked = self.tracker.state_before(t_change_s)
        if picked is None or self.tracker.state is None:
            self._waiting_lookahead = (old, new, t_change_s, blend_s)
            return
        state, command = picked
        n_uj = self.robot.n_universal_joints
        try:
            mirror = None
            if self._mirror is not None:
                mirror = self._mirror.then(new, t_change_s=t_change_s, blend_s=blend_s)
                if mirror.mismatch_rad(command.t_s, command.q) > MIRROR_TOL_RAD:
                    mirror = None  # the gait did something else (stop, start): fit again
            if mirror is None:
                self.mirror_refits += 1
                mirror = BlendedWaves.change(old, new, n_uj, t_fit_s=command.t_s,
                                             q_fit=command.q, qd_fit=command.qd,
                                             t_change_s=t_change_s, blend_s=blend_s)
            self._mirror = mirror
            joints = state.joints
            source = mirror.starting_at(state.t_s, joints[0], joints[1])
            duration = source.horizon_s(state.t_s, self.settings.lookahead_periods)
        except (DynamicsError, ValueError) as exc:
            self.lookahead_failures += 1
            self.last_lookahead = {'error': str(exc)}
            return
        self._lookahead_seq += 1
        request = {'state': state, 'source': source, 'duration_s': duration,
                   't_change_s': t_change_s, 'seq': self._lookahead_seq}
        self._deferred_lookahead = None if submit else request
        if submit:
            self._submit(self._lookahead_job, request)

    def _lookahead_done(self, request, ahead, compute_s) -> None:
        self.lookaheads += 1
        self.lookahead_result = ahead
        self.monitor.set_lookahead(ahead.peak_abs_nm)
        worst = int(np.argmax(ahead.peak_abs_nm))
        self.last_lookahead = {
            'computed_in_s': compute_s, 'horizon_s': float(ahead.t[-1] - ahead.t[0]),
            'from_t_s': float(ahead.t[0]), 'worst_joint': self.joint_names[worst],
            'peak_times_s': ahead.peak_time_s}
        self._publish_diagnostics(reset=False)

    # -- measured effort ----------------------------------------------------------------------
    def _on_joint_states(self, msg: JointState) -> None:
        if not self._predictions:
            return
        if len(msg.effort) != len(msg.name):
            self.joint_state_problems += 1
            return
        t = self._t(msg.header.stamp)
        predicted = self._predictions[-1][1]
        for t_p, tau in reversed(self._predictions):
            if t_p <= t:
                predicted = tau
                break
        measured = np.full(len(self.joint_names), np.nan)
        index = {n: i for i, n in enumerate(self.joint_names)}
        for name, effort in zip(msg.name, msg.effort, strict=True):
            if name in index and math.isfinite(effort):
                measured[index[name]] = effort
        residual = self.detector.update(t, measured, predicted)
        self.governing.measured_effort(t, measured, predicted)
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.name = self.joint_names
        out.effort = residual.tolist()
        self.residual_pub.publish(out)

    # -- diagnostics --------------------------------------------------------------------------
    def _publish_diagnostics(self, reset: bool = True) -> None:
        self.diagnostics.publish([self._model_status(), *self._joint_statuses(),
                                  self._governor_status(), self.sources.status(NODE_NAME)])
        if reset:
            self.monitor.reset_window()
            self.detector.reset_window()

    def _joint_statuses(self) -> list[DiagnosticStatus]:
        statuses = []
        flagged = self.detector.flagged_in_window()   # every flag since the last report
        for i, risk in enumerate(self.monitor.assess()):
            level, reasons = risk.level, list(risk.reasons)
            if flagged[i]:
                level = max(level, WARN)
                reasons.append('unexpected load: measured effort departs from the prediction')
            servo = self._servo_of.get(risk.joint)
            values = {
                'torque_nm': risk.torque_nm, 'peak_torque_nm': risk.peak_torque_nm,
                'torque_fraction': risk.torque_fraction, 'thermal_load': risk.thermal_load,
                'lookahead_peak_nm': risk.lookahead_peak_nm,
                'continuous_torque_nm': self.thresholds.continuous_torque_nm,
                'peak_torque_threshold_nm': self.thresholds.peak_torque_nm,
                'available_torque_nm': self.thresholds.available_torque_nm,
                'residual_nm': float(self.detector.residual_nm[i]),
                'unexpected_load': bool(flagged[i])}
            if 'peak_times_s' in self.last_lookahead:
                values['lookahead_peak_at_s'] = float(self.last_lookahead['peak_times_s'][i])
            statuses.append(make_status(
                f'{NODE_NAME}: {risk.joint}', level=bytes([level]),
                hardware_id=f'servo {servo}' if servo is not None else risk.joint,
                message='; '.join(reasons) or 'ok', values=values))
        return statuses

    def _governor_status(self) -> DiagnosticStatus:
        level, message, values = self.governing.status_values()
        return make_status(f'{NODE_NAME}: governor', hardware_id=self.robot.name,
                           level=bytes([level]), message=message, values=values)

    def _model_status(self) -> DiagnosticStatus:
        tr = self.tracker
        if tr.state is not None:
            phase = 'tracking'
        elif tr.settling is not None:
            phase = 'settling'
        else:
            phase = 'waiting for commands'
        level = OK
        message = phase
        if tr.last_problem:
            level, message = WARN, f'{phase}; last problem: {tr.last_problem}'
        if tr.model_failures:
            level = max(level, WARN)
        values = {'state': phase, 'commands': self.commands, 'stepped': self.stepped,
                  'rejected_commands': tr.rejected, 'gaps': tr.gaps,
                  'model_failures': tr.model_failures, 'last_problem': tr.last_problem,
                  'step_time_s': self.step_time_s, 'lookaheads': self.lookaheads,
                  'lookahead_failures': self.lookahead_failures,
                  'lookahead_gait_refits': self.mirror_refits,
                  'gait_parameters_known': self.gait_values is not None,
                  'joint_state_problems': self.joint_state_problems}
        for key in ('computed_in_s', 'horizon_s', 'worst_joint', 'error'):
            if key in self.last_lookahead:
                values[f'lookahead_{key}'] = self.last_lookahead[key]
        if tr.state is None and tr.settling is None and self.commands:
            level = max(level, ERROR if tr.model_failures else WARN)
        return make_status(f'{NODE_NAME}: model', hardware_id=self.robot.name,
                           level=bytes([level]),
                           message=message, values=values)

    def destroy_node(self):
        self._pool.shutdown(wait=True, cancel_futures=True)
        super().destroy_node()


def main(args=None):
    if print_help_if_asked(DYNAMICS_NODE_ALL, args):
        return 0
    return run_node(DynamicsNode, args, executor_factory=EventsExecutor)


if __name__ == '__main__':
    raise SystemExit(main())

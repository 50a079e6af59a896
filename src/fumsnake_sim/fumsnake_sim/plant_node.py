"""``plant``: the simulated robot's physics (MuJoCo) behind the mock hardware, as a ROS 2 node.

One world at one clock behind every mock: the plant process (:mod:`fumsnake_sim.plant_process`)
steps the robot, its servos, the floor and the scene's bodies in real time and shares them
through its port file (``port``, :mod:`fumsnake_nodekit.plant_port`) with ``mock_bus``
(servo state) and ``mock_link_boards`` (load cells, IR ranges), which take the same path as
their ``plant_port`` parameter. Nothing of the plant reads the stack's own outputs.

The node publishes the plant's ground truth, for tests, analysis and rviz (frame ``world``):
``/fumsnake/plant/joint_states`` (the joints' true angle, speed and the torque each servo
delivers), ``/fumsnake/plant/odometry`` (the tail link), ``/fumsnake/plant/link_poses`` and
``/fumsnake/plant/<link>/contact_wrench`` (every contact on the link's shell, about its
centre), and its health on ``/diagnostics``. Start it before the mocks.

TF: the ground truth as its own tree, ``world → plant/link<k>`` on ``/tf`` (every link's body
frame at its centre, as the URDF's ``link<k>``) with each sample, and the static
``world → odom`` (the start pose on the floor: where the model's odometry starts), so rviz
shows the true body next to the one the model computes (fumsnake_description.frames).
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import Pose, PoseArray, TransformStamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

from fumsnake_description import topics
from fumsnake_description.frames import (
    ODOM_FRAME,
    ground_pose,
    link_from_tail_joint,
    plant_frame,
)
from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.plant_port import PlantPort
from fumsnake_nodekit.ros_cdr import RawWrench
from fumsnake_nodekit.ros_node import (
    STREAM_QOS,
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
    stamp_before_now,
)
from fumsnake_nodekit.ros_schema import NodeParameters
from fumsnake_sim.parameters import PLANT, PlantSettings
from fumsnake_sim.plant_process import PlantProcess
from fumsnake_sim.scene_file import load_world

NAME = PLANT.node
TOPIC_PREFIX = topics.PLANT_PREFIX
#: The plant's clock is behind the wall clock by more than this: WARN on /diagnostics, s.
LAG_WARN_S = 0.05

class PlantNode(Node):
    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NAME, **node_kwargs)
        settings = PlantSettings.from_values(NodeParameters(self, PLANT).declare())
        self.robot = load_robot_config(settings.robot_config or None)
        self.frame_id = settings.frame_id
        self.spec = settings.spec()
        self.process = PlantProcess(self.spec, on_exit=self._on_exit)
        try:
            self.port = PlantPort.attach(settings.port)
        except Exception:
            self.process.stop()
            raise
        self.links = self.robot.link_names
        self.joints = self.robot.joint_names
        self.joint_pub = self.create_publisher(JointState, topics.PLANT_JOINT_STATES,
                                               STREAM_QOS)
        self.odom_pub = self.create_publisher(Odometry, topics.PLANT_ODOMETRY, STREAM_QOS)
        self.poses_pub = self.create_publisher(PoseArray, topics.PLANT_LINK_POSES,
                                               STREAM_QOS)
        self.wrench_pubs = [self.create_publisher(WrenchStamped,
                                                  topics.contact_wrench(link, TOPIC_PREFIX),
                                                  STREAM_QOS) for link in self.links]
        # fixed-layout messages: serialized once, stamp and values rewritten per sample
        self._raw_wrenches = [RawWrench(WrenchStamped(header=Header(frame_id=plant_frame(link))))
                              for link in self.links]
        self.tf_pub = self.create_publisher(TFMessage, topics.TF, STREAM_QOS)
        self._tf_msg = TFMessage(transforms=[
            _transform(self.frame_id, plant_frame(link)) for link in self.links])
        self._publish_odom_origin(load_world(settings.scene).start)
        self.diagnostics = DiagnosticsPublisher(self)
        self.create_timer(1.0 / settings.publish_rate_hz, self._publish_truth)
        self.create_timer(1.0, self._publish_diagnostics)
        self._last_status_wall = (time.monotonic(), 0.0)
        self.get_logger().info(
            f'plant of {self.robot.name}: {len(self.joints)} servos, {len(self.links)} links, '
            f'port {settings.port}, step {self.process.info["dt_s"] * 1e3:g} ms, real-time '
            f'factor {settings.real_time_factor:g} (process {self.process.pid})')

    def _publish_odom_origin(self, start) -> None:
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tf_static_pub = self.create_publisher(TFMessage, topics.TF_STATIC, latched)
        origin = _transform(self.frame_id, ODOM_FRAME)
        origin.header.stamp = self.get_clock().now().to_msg()
        _fill(origin, *ground_pose(start.x_m, start.y_m, math.radians(start.yaw_deg)))
        self.tf_static_pub.publish(TFMessage(transforms=[origin]))

    def _on_exit(self, text: str) -> None:
        self.get_logger().error(f'{text}: the simulated robot has no physics any more')

    # -- ground truth --------------------------------------------------------------------------
    def _publish_truth(self) -> None:
        port = self.port
        # the truth is written every 20 ms: stamped with when it was, not with the last step
        stamp = stamp_before_now(self.get_clock(), port.age_s(time.monotonic(), 'truth_wall_s'))
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = list(self.joints)
        joints.position = port.joint_position_rad.tolist()
        joints.velocity = port.joint_velocity_rad_s.tolist()
        joints.effort = port.joint_torque_nm.tolist()
        self.joint_pub.publish(joints)
        poses = PoseArray()
        poses.header.stamp = stamp
        poses.header.frame_id = self.frame_id
        pose_rows = port.link_pose.copy()
        poses.poses = [_pose(row) for row in pose_rows]
        self.poses_pub.publish(poses)
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = self.frame_id
        odom.child_frame_id = self.links[0]
        odom.pose.pose = poses.poses[0]
        twist = port.link_twist[0].copy()
        # nav_msgs/Odometry: the twist in the child frame
        rot = _rotation(pose_rows[0, 3:])
        linear, angular = rot.T @ twist[:3], rot.T @ twist[3:]
        odom.twist.twist.linear.x, odom.twist.twist.linear.y, odom.twist.twist.linear.z = \
            (float(v) for v in linear)
        odom.twist.twist.angular.x, odom.twist.twist.angular.y, odom.twist.twist.angular.z = \
            (float(v) for v in angular)
        self.odom_pub.publish(odom)
        length = self.robot.links.length_m
        for tf, row in zip(self._tf_msg.transforms, pose_rows, strict=True):
            tf.header.stamp = stamp
            w, x, y, z = (float(v) for v in row[3:])
            _fill(tf, *link_from_tail_joint(row[:3], (x, y, z, w), length))
        self.tf_pub.publish(self._tf_msg)
        wrenches = port.contact_wrench.tolist()
        for raw, pub, row in zip(self._raw_wrenches, self.wrench_pubs, wrenches, strict=True):
            pub.publish(raw.fill(stamp, row))

    # -- health --------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        status = self.process.status
        now = time.monotonic()
        lag = self.port.age_s(now)
        wall0, sim0 = self._last_status_wall
        sim = float(status.get('sim_time_s', 0.0))
        rtf = (sim - sim0) / (now - wall0) if now > wall0 and sim0 else float('nan')
        self._last_status_wall = (now, sim)
        weight = self.process.info['mass_kg'] * self.robot.ground.gravity_m_s2
        level, message = Level.OK, 'stepping'
        if not self.process.alive:
            level, message = Level.ERROR, self.process.exit_text or 'plant process not running'
        elif lag > LAG_WARN_S:
            level, message = Level.WARN, f'plant {lag:.2f} s behind the wall clock'
        values = {'sim_time_s': sim, 'real_time_factor': rtf,
                  'slipped_s': float(status.get('slipped_s', 0.0)),
                  'overruns': status.get('overruns', 0),
                  'step_cpu_s': float(status.get('step_cpu_s', 0.0)),
                  'servos_attached': status.get('attached', 0),
                  'contact_force_z_n': float(status.get('contact_force_z_n', math.nan)),
                  'weight_n': weight, 'port': str(self.port.path)}
        for servo_id, temperature, saturated in zip(
                (s.id for s in self.robot.servos), status.get('temperature_c', []),
                status.get('saturated_s', []), strict=False):
            values[f'servo{servo_id}_temperature_c'] = float(temperature)
            values[f'servo{servo_id}_saturated_s'] = float(saturated)
        self.diagnostics.publish([make_status(f'{NAME}: world', hardware_id=str(self.port.path),
                                              level=level, message=message, values=values)])

    def destroy_node(self):
        self.process.stop()
        self.port.close()
        super().destroy_node()


def _pose(row) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in row[:3])
    w, x, y, z = (float(v) for v in row[3:])
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = w, x, y, z
    return pose


def _transform(parent: str, child: str) -> TransformStamped:
    out = TransformStamped()
    out.header.frame_id = parent
    out.child_frame_id = child
    return out


def _fill(tf: TransformStamped, position, quaternion_xyzw) -> None:
    t, r = tf.transform.translation, tf.transform.rotation
    t.x, t.y, t.z = (float(v) for v in position)
    r.x, r.y, r.z, r.w = (float(v) for v in quaternion_xyzw)


def _rotation(quat_wxyz) -> np.ndarray:
    w, x, y, z = quat_wxyz
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def main(args=None):
    if print_help_if_asked(PLANT, args):
        return 0
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

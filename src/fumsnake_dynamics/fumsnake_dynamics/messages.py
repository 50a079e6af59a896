"""The dynamics node's outputs as messages: effort, odometry with its TF, link markers.

Message filling only (no rclpy, no decisions): each message is built once and updated in place
before each publish (``publish()`` serialises it at once, so reusing it is safe and saves the
allocations of a 100 Hz stream). Poses come from :class:`~fumsnake_dynamics.body.CompiledPoses`.
"""

from __future__ import annotations

from geometry_msgs.msg import TransformStamped, Vector3
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from fumsnake_description.frames import link_from_dh

WORLD_FRAME = 'odom'


class ModelMessages:
    """Reused messages of one robot (``robot``: its config, ``model``: its SnakeModel)."""

    def __init__(self, robot, model):
        self.joint_names = list(robot.joint_names)
        self.length_m = model.length_m
        self._effort = JointState(name=self.joint_names)
        self._odometry = Odometry()
        self._odometry.header.frame_id = WORLD_FRAME
        # the pose is of the model's DH frame of the tail link, which TF has as link1_dh (a
        # fixed frame of link1): the message names the frame it describes
        self._odometry.child_frame_id = f'{robot.link_names[0]}_dh'
        # odom -> link1 on /tf with each odometry: link1 is the URDF's body frame at the tail
        # link's centre (the odometry's pose is of the model's DH frame link1_dh)
        self._tf = TFMessage(transforms=[TransformStamped()])
        self._tf.transforms[0].header.frame_id = WORLD_FRAME
        self._tf.transforms[0].child_frame_id = robot.link_names[0]
        self._markers = MarkerArray()
        d = 2.0 * model.radius_m
        for k, name in enumerate(robot.link_names):
            m = Marker()
            m.header.frame_id = WORLD_FRAME
            m.ns = 'fumsnake_model_links'
            m.id = k
            m.type = Marker.CYLINDER
            m.action = Marker.ADD
            m.scale = Vector3(x=d, y=d, z=model.length_m)
            m.color = ColorRGBA(r=0.2, g=0.6 if k % 2 else 0.4, b=0.9, a=0.8)
            m.text = name
            self._markers.markers.append(m)

    def effort(self, stamp, tau) -> JointState:
        """Joint efforts (N·m, the robot's joint order) at ``stamp``."""
        msg = self._effort
        msg.header.stamp = stamp
        msg.effort = tau.tolist()
        return msg

    def residual(self, stamp, residual) -> JointState:
        """A new JointState of residual efforts (N·m) at ``stamp``."""
        return JointState(header=Header(stamp=stamp),
                          name=self.joint_names, effort=residual.tolist())

    def odometry(self, stamp, tail) -> tuple[Odometry, TFMessage]:
        """The tail link's DH frame (``tail``: position, quaternion xyzw, linear and angular
        velocity, world frame) as odometry, and odom -> link1 for TF."""
        x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz = tail.tolist()
        msg = self._odometry
        msg.header.stamp = stamp
        pose, twist = msg.pose.pose, msg.twist.twist
        p, o, v, w = pose.position, pose.orientation, twist.linear, twist.angular
        p.x, p.y, p.z = x, y, z
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        v.x, v.y, v.z = vx, vy, vz
        w.x, w.y, w.z = wx, wy, wz
        (px, py, pz), (rx, ry, rz, rw) = link_from_dh((x, y, z), (qx, qy, qz, qw),
                                                      self.length_m)
        tf = self._tf.transforms[0]
        tf.header.stamp = stamp
        t, r = tf.transform.translation, tf.transform.rotation
        t.x, t.y, t.z = px, py, pz
        r.x, r.y, r.z, r.w = rx, ry, rz, rw
        return msg, self._tf

    def markers(self, stamp, links) -> MarkerArray:
        """Every link's cylinder at its pose (``links``: one row of position and quaternion
        xyzw per link)."""
        for m, (x, y, z, qx, qy, qz, qw) in zip(self._markers.markers, links.tolist(),
                                                strict=True):
            m.header.stamp = stamp
            p, o = m.pose.position, m.pose.orientation
            p.x, p.y, p.z = x, y, z
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
        return self._markers

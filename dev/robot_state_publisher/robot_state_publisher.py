"""DEVELOPMENT MACHINES ONLY: a small Python stand-in for ROS 2 Jazzy's ``robot_state_publisher``
(which has no PyPI wheel), for the simulated robot (scripts/stack.py). The robot runs the real one
from apt (src/fumsnake_bringup/launch/robot.launch.py).

What it does, as the real one: reads the URDF from its ``robot_description`` parameter; publishes
it on ``/robot_description`` (std_msgs/String, reliable, transient local, depth 1); publishes the
fixed joints once on ``/tf_static`` (transient local); and for each ``/joint_states`` message
the transforms of the movable joints it names on ``/tf``, stamped with the message's stamp, at
most ``publish_frequency`` times a second. Revolute, continuous and prismatic joints; no
mimic joints, no ``frame_prefix`` (not needed here).

Usage: ``python robot_state_publisher.py --ros-args -p robot_description:="$(cat robot.urdf)"``
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import xml.etree.ElementTree as ET

import numpy as np

NODE_NAME = 'robot_state_publisher'
#: Jazzy's robot_state_publisher default: /tf at most this often per joint, Hz.
DEFAULT_PUBLISH_FREQUENCY_HZ = 20.0


@dataclass(frozen=True)
class Joint:
    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]   # the origin's rotation
    axis: tuple[float, float, float]


def quaternion_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(x, y, z, w) of ``Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's rpy)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def quaternion_multiply(a, b) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def rotate(q, v) -> np.ndarray:
    """Vector ``v`` rotated by the unit quaternion ``q`` (x, y, z, w)."""
    u, w = np.asarray(q[:3], dtype=float), float(q[3])
    v = np.asarray(v, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def parse_joints(urdf_text: str) -> list[Joint]:
    """Every joint of a URDF, in file order."""
    root = ET.fromstring(urdf_text)
    joints = []
    for element in root.findall('joint'):
        origin = element.find('origin')
        xyz = rpy = '0 0 0'
        if origin is not None:
            xyz, rpy = origin.get('xyz', '0 0 0'), origin.get('rpy', '0 0 0')
        axis = element.find('axis')
        joints.append(Joint(
            name=element.get('name'), type=element.get('type'),
            parent=element.find('parent').get('link'), child=element.find('child').get('link'),
            xyz=tuple(float(v) for v in xyz.split()),
            quaternion_xyzw=tuple(quaternion_rpy(*(float(v) for v in rpy.split()))),
            axis=tuple(float(v) for v in (axis.get('xyz') if axis is not None
                                          else '1 0 0').split())))
    return joints


def joint_transform(joint: Joint, position: float) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion x, y, z, w) of ``joint.child`` in ``joint.parent``."""
    xyz = np.asarray(joint.xyz, dtype=float)
    rot = np.asarray(joint.quaternion_xyzw, dtype=float)
    if joint.type in ('revolute', 'continuous'):
        axis = np.asarray(joint.axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        half = 0.5 * position
        turn = np.array([*(math.sin(half) * axis), math.cos(half)])
        return xyz, quaternion_multiply(rot, turn)
    if joint.type == 'prismatic':
        return xyz + rotate(rot, position * np.asarray(joint.axis, dtype=float)), rot
    return xyz, rot


def next_slot(due_s: float, stamp_s: float, period_s: float) -> float | None:
    """The next publish slot after a sample stamped ``stamp_s``, or None: not due yet.

    Slots lie a period apart, so a faster source is published at exactly 1 / ``period_s``
    (jitter never costs a sample); the first sample, one after a pause of more than a period or
    one stamped well before the slot (the source restarted) starts the schedule again.
    """
    if due_s - 2.0 * period_s <= stamp_s < due_s - 0.05 * period_s:
        return None
    on_time = due_s - 2.0 * period_s <= stamp_s <= due_s + period_s
    return (due_s if on_time else stamp_s) + period_s


def main(args=None) -> int:
    from geometry_msgs.msg import TransformStamped
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def transform(stamp, joint, position):
        xyz, quat = joint_transform(joint, position)
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = joint.parent
        t.child_frame_id = joint.child
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
            float(v) for v in xyz)
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = (float(v) for v in quat)
        return t

    class StatePublisher(Node):
        def __init__(self):
            super().__init__(NODE_NAME)
            description = self.declare_parameter('robot_description', '').value
            self.period_s = 1.0 / self.declare_parameter(
                'publish_frequency', DEFAULT_PUBLISH_FREQUENCY_HZ).value
            if not description:
                raise ValueError('robot_description is empty')
            joints = parse_joints(description)
            self.moving = {j.name: j for j in joints if j.type != 'fixed'}
            self.next_s: dict[str, float] = {}   # per joint: the next publish slot (stamps)
            self.create_publisher(String, '/robot_description', latched).publish(
                String(data=description))
            static = self.create_publisher(TFMessage, '/tf_static', latched)
            now = self.get_clock().now().to_msg()
            static.publish(TFMessage(transforms=[transform(now, j, 0.0)
                                                 for j in joints if j.type == 'fixed']))
            self.tf_pub = self.create_publisher(TFMessage, '/tf', QoSProfile(depth=100))
            self.create_subscription(JointState, '/joint_states', self.on_joint_states,
                                     QoSProfile(depth=100))
            self.get_logger().info(f'{len(self.moving)} movable and '
                                   f'{len(joints) - len(self.moving)} fixed joints')

        def on_joint_states(self, msg: JointState) -> None:
            stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            out = []
            for name, position in zip(msg.name, msg.position, strict=False):
                joint = self.moving.get(name)
                if joint is None:
                    continue
                due = next_slot(self.next_s.get(name, -math.inf), stamp_s, self.period_s)
                if due is None:
                    continue
                self.next_s[name] = due
                out.append(transform(msg.header.stamp, joint, position))
            if out:
                self.tf_pub.publish(TFMessage(transforms=out))

    # the stack's main loop (signals, a Ctrl-C during start-up): fumsnake_description is on the
    # path wherever this runs (scripts/stack.py starts it in the installed workspace's environment)
    from fumsnake_nodekit.ros_node import run_node
    return run_node(StatePublisher, args)


if __name__ == '__main__':
    sys.exit(main())

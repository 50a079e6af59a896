"""The rosbags-based recorder writes a standard rosbag2 (MCAP) bag of every topic."""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from recorder import BagRecorder
from support.rclpy_helpers import Spinner, ros_context


def test_records_every_topic_and_reads_back(tmp_path):
    from rosbags.rosbag2 import Reader

    bag = tmp_path / 'bag'
    with ros_context() as context:
        from rclpy.node import Node
        talker = Node('talker', context=context)
        recorder_node = Node('recorder', context=context)
        states = talker.create_publisher(JointState, '/joint_states', 10)
        diagnostics = talker.create_publisher(DiagnosticArray, '/diagnostics', 10)
        latched = talker.create_publisher(
            JointState, '/latched', QoSProfile(depth=1,
                                               durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(JointState(name=['once']))
        with Spinner(context, talker, recorder_node):
            recorder = BagRecorder(recorder_node, bag)
            time.sleep(1.0)  # discovery and matching
            for i in range(200):
                msg = JointState(name=['joint1_h'], position=[i * 0.01])
                msg.header.stamp = talker.get_clock().now().to_msg()
                states.publish(msg)
                if i % 20 == 0:
                    diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(name=str(i))]))
                time.sleep(0.002)
            time.sleep(0.5)
            counts = recorder.close()
        talker.destroy_node()
        recorder_node.destroy_node()
    assert counts['/joint_states'] == 200
    assert counts['/diagnostics'] == 10
    assert counts['/latched'] == 1
    assert (bag / 'metadata.yaml').is_file()
    assert list(bag.glob('*.mcap'))
    positions = []
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types['/joint_states'] == 'sensor_msgs/msg/JointState'
        assert types['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
        for connection, _, raw in reader.messages():
            if connection.topic == '/joint_states':
                positions.append(deserialize_message(raw, JointState).position[0])
    assert positions == [i * 0.01 for i in range(200)]  # all of them, in order, no gaps

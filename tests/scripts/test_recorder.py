"""The recorder writes a standard rosbag2 (MCAP) bag of every topic, a chunk at least every
half second, and says so when the disk fails it."""

import errno
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
import yaml

from fumsnake_runs.bag_scan import scan
from recorder import BagRecorder, RecordingError
from support.graph_node import GraphNode
from support.rclpy_helpers import Spinner, ros_context
from support.workspace import wait_for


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
    assert [p.name for p in bag.glob('*.mcap')] == ['bag_0.mcap']   # rosbag2's naming
    positions = []
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types['/joint_states'] == 'sensor_msgs/msg/JointState'
        assert types['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
        for connection, _, raw in reader.messages():
            if connection.topic == '/joint_states':
                positions.append(deserialize_message(raw, JointState).position[0])
    assert positions == [i * 0.01 for i in range(200)]  # all of them, in order, no gaps
    # metadata.yaml has the publishers' QoS (a latched topic replays latched) and type hashes
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert [q['durability'] for q in topics['/latched']['topic_metadata'][
        'offered_qos_profiles']] == ['transient_local']
    assert topics['/joint_states']['topic_metadata']['type_description_hash'].startswith(
        'RIHS01_')
    assert topics['/joint_states']['message_count'] == 200
    # the mcap library reads it too, checking every chunk's CRC
    with (bag / 'bag_0.mcap').open('rb') as stream:
        assert sum(1 for _, c, _ in make_reader(stream, validate_crcs=True).iter_messages()
                   if c.topic == '/joint_states') == 200


def _joint_state(i: int) -> bytes:
    return serialize_message(JointState(name=['joint1_h'], position=[float(i)]))


def test_a_slow_stream_reaches_the_disk_without_filling_a_chunk(tmp_path):
    """Ten small messages are far from 1 MiB: the chunk is closed by its age, so a reader of
    the live bag (the recorder neither closed nor stopped) sees all of them."""
    node = GraphNode()
    node.topics['/joint_states'] = ['sensor_msgs/msg/JointState']
    bag = tmp_path / 'bag'
    recorder = BagRecorder(node, bag, discovery_period_s=3600.0)
    for i in range(10):
        node.callbacks['/joint_states'](_joint_state(i))

    def on_disk() -> int:
        return scan(bag).message_count

    assert wait_for(lambda: on_disk() == 10, timeout_s=10.0), on_disk()
    live = scan(bag)
    assert not live.closed and not live.losses
    assert recorder.close() == {'/joint_states': 10}
    assert scan(bag).complete


def test_a_failing_disk_stops_the_writing_and_close_says_so(tmp_path, monkeypatch):
    from fumsnake_runs import bag_writer

    write = bag_writer.McapFileWriter.write
    calls = []

    def failing(self, *args):
        calls.append(1)
        if len(calls) > 5:
            raise OSError(errno.ENOSPC, 'No space left on device')
        write(self, *args)

    monkeypatch.setattr(bag_writer.McapFileWriter, 'write', failing)
    node = GraphNode()
    node.topics['/joint_states'] = ['sensor_msgs/msg/JointState']
    bag = tmp_path / 'bag'
    recorder = BagRecorder(node, bag, discovery_period_s=3600.0)
    for i in range(20):
        node.callbacks['/joint_states'](_joint_state(i))
    with pytest.raises(RecordingError, match='No space left on device'):
        recorder.close()
    assert recorder.counts == {'/joint_states': 5}   # what was written before the failure
    assert not (bag / 'metadata.yaml').exists()


def test_a_fast_stream_keeps_up_when_the_executor_waits_rarely(tmp_path):
    """On a busy host the recorder's executor gets to wait ~30 times a second; it takes one
    message per subscription per wait, so a 100 Hz stream fell seconds behind (the soak's link
    boards, 2-6 s) and what was still queued at the end was lost. Each callback now takes all its
    subscription holds, and the bag's receive time is when DDS received the message."""
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from rosbags.rosbag2 import Reader

    bag = tmp_path / 'bag'
    n, rate_hz = 300, 100.0
    with ros_context() as context:
        from rclpy.node import Node
        talker = Node('talker', context=context)
        recorder_node = Node('recorder', context=context)
        fast = talker.create_publisher(JointState, '/fast', 1000)
        slow = [talker.create_publisher(JointState, f'/slow{k}', 10) for k in range(10)]
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(recorder_node)
        stop = threading.Event()

        def busy_host_spin():
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.05)
                time.sleep(0.03)         # the CPU is the others'

        recorder = BagRecorder(recorder_node, bag)
        spinner = threading.Thread(target=busy_host_spin, daemon=True)
        spinner.start()
        assert wait_for(lambda: recorder.counts.keys() >= {'/fast', '/slow9'}, timeout_s=10.0)
        time.sleep(0.5)                   # matched
        start = time.monotonic()
        for i in range(n):
            msg = JointState(name=['joint1_h'], position=[float(i)])
            msg.header.stamp = talker.get_clock().now().to_msg()
            fast.publish(msg)
            if i % 20 == 0:
                for pub in slow:
                    pub.publish(JointState(name=['slow'], position=[float(i)]))
            time.sleep(max(0.0, start + (i + 1) / rate_hz - time.monotonic()))
        time.sleep(0.5)                   # a few of the executor's waits after the last one
        stop.set()
        spinner.join(timeout=5.0)
        counts = recorder.close()
        executor.shutdown()
        talker.destroy_node()
        recorder_node.destroy_node()
    assert counts['/fast'] == n, counts
    assert all(counts[f'/slow{k}'] == n // 20 for k in range(10)), counts
    lags, positions = [], []
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/fast']
        for _, receive_ns, raw in reader.messages(connections=conns):
            msg = deserialize_message(raw, JointState)
            positions.append(msg.position[0])
            lags.append((receive_ns - (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
                        * 1e-9)
    assert positions == [float(i) for i in range(n)]
    # received as published (loopback DDS): not when the executor got round to it
    assert max(lags) < 0.05, f'max {max(lags):.3f} s from stamp to receive time'

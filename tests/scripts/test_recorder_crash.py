"""A recorder killed mid-run (SIGKILL: no close, no metadata.yaml, no MCAP summary) loses at most
the last second of every stream (issue 17).

The recorder runs in a process of its own (tests/scripts/recorder_process.py, rclpy, the test's
ROS_DOMAIN_ID) next to publishers in this process at the stack's rates: 100 Hz joint states,
30 Hz 40-120 kB camera frames, 1 Hz diagnostics. Each message carries its sequence number and
its send time (header stamp). The camera drops out 2 s before the end (then only ~10 kB/s
flow: a recorder that closes chunks by size only would hold the last seconds in memory); then
the recorder gets SIGKILL. The bag is read back by the recovery scan and repaired by reindex,
and each stream is compared with what was sent.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CompressedImage, JointState

from fumsnake_runs.bag_scan import BagScan, scan
from fumsnake_runs.rewrite import rewrite_bag
from support.rclpy_helpers import ros_context

CHILD = Path(__file__).with_name('recorder_process.py')
RECORD_S = 4.0
#: The camera stops this long before the kill.
CAMERA_OFF_S = 2.0
CAMERA = '/fumsnake/head_camera/image_raw/compressed'
#: What a kill may cost a stream: the open chunk (closed every 0.5 s) and what was queued.
MAX_LOST_S = 1.0
STREAMS = {  # topic: (type, rate Hz)
    '/joint_states': (JointState, 100.0),
    CAMERA: (CompressedImage, 30.0),
    '/diagnostics': (DiagnosticArray, 1.0),
}


def build(msg_type, seq: int, stamp_ns: int, rng):
    if msg_type is JointState:
        msg = JointState(name=['joint1_h', 'joint1_v'], position=[float(seq), 0.0])
    elif msg_type is CompressedImage:
        msg = CompressedImage(format=f'jpeg {seq}', data=rng.integers(
            0, 256, int(rng.integers(40_000, 120_000)), dtype=np.uint8).tobytes())
    else:
        msg = DiagnosticArray(status=[DiagnosticStatus(name='test', message=str(seq))])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def sequence(msg_type, raw: bytes) -> tuple[int, int]:
    """(sequence number, stamp ns) of a recorded message."""
    msg = deserialize_message(raw, msg_type)
    stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    if msg_type is JointState:
        return int(msg.position[0]), stamp_ns
    if msg_type is CompressedImage:
        return int(msg.format.split()[1]), stamp_ns
    return int(msg.status[0].message), stamp_ns


class Streams:
    """One thread per stream, publishing at its rate; remembers (seq, stamp) of each send."""

    def __init__(self, node):
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers = {t: node.create_publisher(m, t, qos) for t, (m, _) in STREAMS.items()}
        self.sent: dict[str, list[tuple[int, int]]] = {t: [] for t in STREAMS}
        self.stop = threading.Event()
        self.off = {t: threading.Event() for t in STREAMS}
        self.threads = [threading.Thread(target=self._run, args=(t, i), daemon=True)
                        for i, t in enumerate(STREAMS)]

    def _run(self, topic: str, seed: int):
        msg_type, rate = STREAMS[topic]
        rng = np.random.default_rng(seed)
        start = time.monotonic()
        seq = 0
        while not self.stop.is_set() and not self.off[topic].is_set():
            stamp_ns = time.time_ns()
            self.publishers[topic].publish(build(msg_type, seq, stamp_ns, rng))
            self.sent[topic].append((seq, stamp_ns))
            seq += 1
            time.sleep(max(0.0, start + seq / rate - time.monotonic()))

    def __enter__(self):
        for thread in self.threads:
            thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        for thread in self.threads:
            thread.join(timeout=5)


@pytest.fixture(scope='module')
def killed_run(tmp_path_factory):
    """Record, SIGKILL the recorder; returns (bag, what was sent, ready time, kill time)."""
    bag = tmp_path_factory.mktemp('crash') / 'bag'
    with ros_context() as context:
        from rclpy.node import Node
        node = Node('crash_publishers', context=context)
        with Streams(node) as streams:
            child = subprocess.Popen([sys.executable, str(CHILD), str(bag), *STREAMS],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=dict(os.environ), start_new_session=True)
            try:
                line = child.stdout.readline()   # 'ready': every stream reaches the writer
                assert line.strip() == 'ready', child.stderr.read()[-3000:]
                ready_ns = time.time_ns()
                time.sleep(RECORD_S - CAMERA_OFF_S)
                streams.off[CAMERA].set()
                time.sleep(CAMERA_OFF_S)
                kill_ns = time.time_ns()
                os.kill(child.pid, signal.SIGKILL)
                assert child.wait(timeout=10) == -signal.SIGKILL
            finally:
                if child.poll() is None:
                    os.kill(child.pid, signal.SIGKILL)
                    child.wait()
            time.sleep(0.2)
        node.destroy_node()
    return bag, streams.sent, ready_ns, kill_ns


def test_the_killed_recorder_left_a_bag_without_index_and_metadata(killed_run):
    bag, _, _, _ = killed_run
    assert not (bag / 'metadata.yaml').exists()
    [mcap] = bag.glob('*.mcap')
    assert mcap.read_bytes()[-8:] != b'\x89MCAP0\r\n'   # no footer


def test_every_stream_is_recovered_whole_up_to_at_most_the_last_second(killed_run):
    bag, sent, ready_ns, kill_ns = killed_run
    recovery_scan = BagScan(bag)
    recorded: dict[str, list[tuple[int, int]]] = {t: [] for t in STREAMS}
    for channel, _, raw in recovery_scan.messages():
        recorded[channel.topic].append(sequence(STREAMS[channel.topic][0], raw))
    assert not recovery_scan.recovery.closed
    assert all(loss.what.startswith('incomplete') for loss in recovery_scan.recovery.losses)
    lost_tail_s = {}
    for topic, got in recorded.items():
        assert got, topic
        sent_stamps = dict(sent[topic])
        seqs = [seq for seq, _ in got]
        # every recorded message was sent, once, with its own stamp; no hole between the
        # first and the last one recovered
        assert all(sent_stamps[seq] == stamp for seq, stamp in got), topic
        assert seqs == list(range(seqs[0], seqs[-1] + 1)), topic
        # everything sent after the recorder was ready and up to a second before the kill
        must = [seq for seq, stamp in sent[topic] if ready_ns <= stamp <= kill_ns - 10**9]
        assert must and seqs[0] <= must[0] and seqs[-1] >= must[-1], topic
        lost_tail_s[topic] = (kill_ns - got[-1][1]) * 1e-9
    print(f'\nlost at the kill (s since the last recovered message): {lost_tail_s}')
    for topic, (_, rate) in STREAMS.items():
        if topic != CAMERA:
            assert lost_tail_s[topic] < MAX_LOST_S + 1.0 / rate, topic
    assert recorded[CAMERA][-1] == sent[CAMERA][-1]   # it stopped long before: all of it


def test_reindex_makes_the_killed_bag_a_standard_one(killed_run, tmp_path):
    import shutil

    from rosbags.rosbag2 import Reader

    bag, _, _, _ = killed_run
    copy = tmp_path / 'bag'
    shutil.copytree(bag, copy)
    before = scan(copy)
    rewrite_bag(copy)
    assert scan(copy).complete
    with Reader(copy) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for connection, _, raw in reader.messages():
            sequence(STREAMS[connection.topic][0], raw)   # rclpy deserialises every one
    assert counts == {t.topic: t.count for t in before.topics.values()}
    [mcap] = copy.glob('*.mcap')
    with mcap.open('rb') as stream:
        assert sum(1 for _ in make_reader(stream, validate_crcs=True).iter_messages()) == \
            before.message_count

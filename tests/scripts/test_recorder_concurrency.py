"""Regression (issue 17): topics that appear while a large stream is being written.

The recorder's executor thread discovers topics while its writer thread writes messages. Before
the fix, ``discover()`` wrote the new topic's schema and channel records into the chunk the
writer thread was filling (or closing), and a bag read back as ``Chunk size mismatch``. Here
the ROS graph is a stand-in (a node whose topics the test adds, and whose subscription
callbacks the test calls, as the executor would), so the test needs no DDS and drives both
threads hard: a 150-400 kB stream from one thread, 300 topics appearing from another. Python
switches threads every 5 ms by default; the test switches every 10 us, so the interleavings
the race needs happen in every run instead of once in a long recording.
"""

import sys
import threading

from mcap.reader import make_reader
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage
from std_msgs.msg import String

from recorder import BagRecorder
from support.graph_node import GraphNode

STREAM = '/fumsnake/head_camera/image_raw/compressed'
FRAMES = 400
LATE_TOPICS = 300


def frame(i: int, rng) -> bytes:
    size = int(rng.integers(150_000, 400_000))
    data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
    return serialize_message(CompressedImage(format=f'jpeg {i}', data=data))


def test_topics_appearing_while_a_large_stream_is_written_are_all_readable(tmp_path):
    rng = np.random.default_rng(17)
    frames = [frame(i, rng) for i in range(FRAMES)]
    node = GraphNode()
    node.topics[STREAM] = ['sensor_msgs/msg/CompressedImage']
    bag = tmp_path / 'bag'
    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)
    try:
        recorder = BagRecorder(node, bag, discovery_period_s=3600.0)  # the test discovers
        stream = node.callbacks[STREAM]

        def camera():
            for data in frames:
                stream(data)

        thread = threading.Thread(target=camera)
        thread.start()
        for k in range(LATE_TOPICS):
            topic = f'/late_{k}'
            node.topics[topic] = ['std_msgs/msg/String']
            recorder.discover()
            node.callbacks[topic](serialize_message(String(data=topic)))
        thread.join()
        counts = recorder.close()
    finally:
        sys.setswitchinterval(switch)
    expected = {STREAM: FRAMES, **{f'/late_{k}': 1 for k in range(LATE_TOPICS)}}
    assert counts == expected

    from rosbags.rosbag2 import Reader
    received: dict[str, list[bytes]] = {}
    with Reader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == expected
        for connection, _, raw in reader.messages():
            received.setdefault(connection.topic, []).append(bytes(raw))
    assert received[STREAM] == frames  # every frame, intact, in order
    for k in range(LATE_TOPICS):
        [raw] = received[f'/late_{k}']
        assert deserialize_message(raw, String).data == f'/late_{k}'

    # the mcap library reads it too, checking every chunk's CRC
    [path] = bag.glob('*.mcap')
    with path.open('rb') as stream_file:
        topics = [channel.topic for _, channel, _ in
                  make_reader(stream_file, validate_crcs=True).iter_messages()]
    assert sorted(topics) == sorted(t for t, n in expected.items() for _ in range(n))

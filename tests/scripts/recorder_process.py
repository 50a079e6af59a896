"""The recorder in a process of its own, for tests that kill it.

Usage: ``recorder_process.py BAG TOPIC...``.
Records the given topics into BAG (spinning its own executor, as scripts/stack.py does) until it
is stopped or killed; prints ``ready`` once a message of every topic has reached the writer.
"""

from pathlib import Path
import sys

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO / 'scripts' / 'lib'), str(REPO / 'src' / 'fumsnake_runs')]

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from recorder import BagRecorder  # noqa: E402


def main() -> None:
    bag, topics = Path(sys.argv[1]), sys.argv[2:]
    rclpy.init()
    node = Node('recorder_process')
    recorder = BagRecorder(node, bag, topics=topics, discovery_period_s=0.1)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    ready = False
    try:
        while True:
            executor.spin_once(timeout_sec=0.05)
            if not ready and all(recorder.counts.get(t, 0) > 0 for t in topics):
                print('ready', flush=True)
                ready = True
    except KeyboardInterrupt:
        recorder.close()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

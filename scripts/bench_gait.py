"""Benchmark: gait_node publish-period jitter at 100 Hz.

Starts the installed gait_node (colcon build into .ws/), records the header stamps of
/fumsnake/joint_commands for ``--seconds`` and prints the jitter |period - 1/rate| (p50, p99,
max) beside the target (p99 <= 2 ms). The stamp is taken when the timer fires, so this is the
publisher's period jitter; receive-side jitter (including DDS) is shown for information.

Usage: .venv/bin/python scripts/bench_gait.py [--seconds 20] [--rate-hz 100]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from bench_table import Row, report
import ros_env
from workspace import REPO, Install, NodeProcess, colcon_build, use_sources

TARGET_P99_MS = 2.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--rate-hz', type=float, default=100.0)
    args = parser.parse_args(argv)
    ros_env.apply()
    use_sources()

    import numpy as np
    import rclpy
    from trajectory_msgs.msg import JointTrajectory

    from fumsnake_description import topics

    install = Install(colcon_build(REPO / '.ws'))
    with tempfile.TemporaryDirectory() as logs:
        node = NodeProcess(install, 'fumsnake_gait', 'gait_node', log_dir=Path(logs),
                           params={'rate_hz': args.rate_hz})
        rclpy.init()
        probe = rclpy.create_node('bench_gait_probe')
        stamps, arrivals = [], []

        def on_msg(msg):
            arrivals.append(time.monotonic())
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

        probe.create_subscription(JointTrajectory, topics.JOINT_COMMANDS, on_msg, 100)
        try:
            deadline = time.monotonic() + 30.0
            while not stamps and time.monotonic() < deadline:
                rclpy.spin_once(probe, timeout_sec=0.1)
            stamps.clear()
            arrivals.clear()
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                rclpy.spin_once(probe, timeout_sec=0.05)
        finally:
            probe.destroy_node()
            rclpy.try_shutdown()
            node.stop()
    period = 1.0 / args.rate_hz
    publish = np.abs(np.diff(stamps) - period) * 1e3
    receive = np.abs(np.diff(arrivals) - period) * 1e3
    p50, p99, worst = np.percentile(publish, 50), np.percentile(publish, 99), publish.max()
    rows = [
        Row.check('messages', f'{len(stamps)} in {args.seconds:g} s',
                  f'{args.rate_hz * args.seconds:.0f}', None),
        Row.check('achieved rate (Hz)', f'{(len(stamps) - 1) / (stamps[-1] - stamps[0]):.2f}',
                  f'{args.rate_hz:g}', None),
        Row.check('publish jitter p50 (ms)', f'{p50:.3f}', '', None),
        Row.check('publish jitter p99 (ms)', f'{p99:.3f}', f'<= {TARGET_P99_MS}',
                  p99 <= TARGET_P99_MS),
        Row.check('publish jitter max (ms)', f'{worst:.3f}', '', None),
        Row.check('receive jitter p99 (ms, info)', f'{np.percentile(receive, 99):.3f}', '',
                  None),
    ]
    report(rows, title='gait_node publish-period jitter')
    return 0 if p99 <= TARGET_P99_MS else 1


if __name__ == '__main__':
    sys.exit(main())

"""The simulated robot: build, start the installed nodes, show a live status line, stop cleanly.

Run through ``scripts/run_sim`` (which sets up the venv and the local-only ROS discovery).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import sys
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from workspace import REPO, Install, NodeProcess, colcon_build


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=0.0,
                        help='stop after this many seconds (default: run until Ctrl-C)')
    parser.add_argument('--config', default='fumsnake5.yaml', help='robot config file or name')
    parser.add_argument('--gait', default='sidewinding', help='gait preset')
    parser.add_argument('--out', type=Path, default=REPO / 'runs',
                        help='folder for logs of the run (default: %(default)s)')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        print('sim: ROS_AUTOMATIC_DISCOVERY_RANGE must be LOCALHOST (use scripts/run_sim)',
              file=sys.stderr)
        return 2
    run_dir = args.out / time.strftime('%Y%m%d-%H%M%S')
    run_dir.mkdir(parents=True, exist_ok=True)
    print(f'sim: building the workspace (colcon) into {REPO / ".ws"} ...', file=sys.stderr)
    install = Install(colcon_build(REPO / '.ws'))
    common = {'robot_config': args.config}
    nodes = [
        NodeProcess(install, 'fumsnake_gait', 'gait_node', log_dir=run_dir,
                    params={**common, 'gait': args.gait}),
    ]
    print(f'sim: started {", ".join(Path(n.argv[0]).name for n in nodes)}; '
          f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")}; logs in {run_dir}', file=sys.stderr)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        return monitor(nodes, args.duration, stop)
    finally:
        for node in nodes:
            node.stop()
        print('\nsim: stopped', file=sys.stderr)


def monitor(nodes, duration_s: float, stop: threading.Event) -> int:
    """Subscribe to the stack's topics and print one status line a second."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from trajectory_msgs.msg import JointTrajectory

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node('sim_monitor')
    state = {'commands': 0, 'last': None, 'diag': {}}

    def on_command(msg):
        state['commands'] += 1
        state['last'] = msg

    def on_diagnostics(msg):
        for status in msg.status:
            state['diag'][status.name] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(JointTrajectory, '/fumsnake/joint_commands', on_command, 10)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    next_print, last_count = start + 1.0, 0
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if duration_s and now - start >= duration_s:
                break
            if now >= next_print:
                rate = state['commands'] - last_count
                last_count, next_print = state['commands'], now + 1.0
                print('\r' + status_line(state, rate, now - start), end='', flush=True)
            dead = [n for n in nodes if not n.alive()]
            if dead:
                print(f'\nsim: {Path(dead[0].argv[0]).name} exited:\n{dead[0].output()}',
                      file=sys.stderr)
                return 1
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def status_line(state, command_rate_hz: int, elapsed_s: float) -> str:
    gait = state['diag'].get('gait_node: gait', {})
    last = state['last']
    peak = max((abs(p) for p in last.points[0].positions), default=0.0) if last else 0.0
    return (f't={elapsed_s:6.1f}s | gait {gait.get("gait", "?")} ({gait.get("state", "?")}) | '
            f'commands {command_rate_hz:3d} Hz | max |q| {peak * 57.29578:5.1f} deg | '
            f'clamps {gait.get("clamped_positions_total", "?")}')


if __name__ == '__main__':
    sys.exit(main())

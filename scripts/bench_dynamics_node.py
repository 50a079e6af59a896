#!/usr/bin/env python3
"""Benchmark of the dynamics node (config/paper_sim.yaml, Eq. 21 commands).

Prints, as a table (figure | measured | target | pass/fail):
- the CPU share of a dynamics_node process fed 100 Hz joint commands (user + system time of the
  process over a window after it settled, from /proc/<pid>/stat), next to the share of a bare
  rclpy node (one subscription, one publisher) fed the same stream, spun by rclpy's default
  SingleThreadedExecutor and by the EventsExecutor dynamics_node spins in; and the share once
  more with a subscriber on each of the node's outputs, whose received rates are printed (the
  outputs are published at their documented rates while measured);
- the look-ahead time (the node's path: the rebuilt gait as :class:`BlendedWaves`, vectorised
  Eq. 20, RK4 at 1 ms) for one gait period and for the node's horizon after a change (rest of
  the 1 s blend + one period), against the generator-copy path of the model library.

Usage: .venv/bin/python scripts/bench_dynamics_node.py [--seconds S] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
from bench_table import Row, report
import ros_env
from workspace import use_sources

ros_env.apply()
PATHS = use_sources()

import numpy as np  # noqa: E402

from fumsnake_description import topics  # noqa: E402
from fumsnake_description.robot_config import load_robot_config  # noqa: E402
from fumsnake_dynamics.gait_follower import BlendedWaves  # noqa: E402
from fumsnake_dynamics.model import Dynamics, SnakeModel  # noqa: E402
from fumsnake_dynamics.model import simulation as sim  # noqa: E402
from fumsnake_dynamics.model.trajectory import Eq20Trajectory, GeneratorTrajectory  # noqa: E402
from fumsnake_gait.gait import (  # noqa: E402
    GaitGenerator,
    GaitParams,
    GeneratorSettings,
    preset,
    preset_degrees,
)

CLK_TCK = os.sysconf('SC_CLK_TCK')
#: The reference: an rclpy node doing the least a node can with the same stream (one
#: subscription, one JointState published per command): rclpy's own share.
BARE_NODE = """
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from fumsnake_description.topics import JOINT_COMMANDS
from fumsnake_nodekit.ros_node import STREAM_QOS, run_node
EXECUTOR = None
if {events}:
    from rclpy.experimental import EventsExecutor as EXECUTOR
class BareNode(Node):
    def __init__(self):
        super().__init__('bench_bare_node')
        self.pub = self.create_publisher(JointState, '/bench/bare', STREAM_QOS)
        self.create_subscription(JointTrajectory, JOINT_COMMANDS, self.cb,
                                 STREAM_QOS)
    def cb(self, msg):
        self.pub.publish(JointState(header=msg.header, name=msg.joint_names,
                                    effort=msg.points[0].positions))
raise SystemExit(run_node(BareNode, executor_factory=EXECUTOR))
"""


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK   # utime, stime


#: The dynamics node's outputs, listened to in the ``listen`` run: (topic, type module, type).
OUTPUTS = ((topics.PREDICTED_EFFORT, 'sensor_msgs.msg', 'JointState'),
           (topics.MODEL_ODOMETRY, 'nav_msgs.msg', 'Odometry'),
           (topics.MODEL_MARKERS, 'visualization_msgs.msg', 'MarkerArray'),
           (topics.DIAGNOSTICS, 'diagnostic_msgs.msg', 'DiagnosticArray'))


def bench_cpu(seconds: float, argv: list[str], *, listen: bool = False
              ) -> tuple[float, int, dict[str, float]]:
    """CPU share of a node process at 100 Hz commands; (share, commands sent, rates).

    ``listen``: subscribe to the dynamics node's outputs (:data:`OUTPUTS`) as rviz, a recorder
    and the mock bus would, and return each one's received rate over the window (Hz).
    """
    import importlib
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fumsnake_nodekit.ros_node import STREAM_QOS

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(PATHS))
    proc = subprocess.Popen([sys.executable, *argv], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    rclpy.init()
    node = Node('bench_dynamics_node_commands')
    pub = node.create_publisher(JointTrajectory, topics.JOINT_COMMANDS, STREAM_QOS)
    config = load_robot_config('paper_sim.yaml')
    source = Eq20Trajectory(preset('sidewinding'), config.n_universal_joints)
    names = list(config.joint_names)
    received = {topic: [] for topic, _, _ in OUTPUTS} if listen else {}
    executor = SingleThreadedExecutor()
    stop = threading.Event()
    for topic, module, type_name in OUTPUTS if listen else ():
        msg_type = getattr(importlib.import_module(module), type_name)
        node.create_subscription(msg_type, topic,
                                 lambda _msg, seen=received[topic]: seen.append(time.monotonic()),
                                 STREAM_QOS if topic != topics.DIAGNOSTICS else 10)
    executor.add_node(node)

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        t0 = time.monotonic()
        start_cpu = None
        k = 0
        warmup_s = 3.0
        while True:
            now = time.monotonic()
            elapsed = now - t0
            if start_cpu is None and elapsed >= warmup_s:
                start_cpu, start_wall = cpu_seconds(proc.pid), now
            if elapsed >= warmup_s + seconds:
                break
            q, qd, qdd = (x[0] for x in source.sample(np.array([elapsed])))
            msg = JointTrajectory()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.joint_names = names
            msg.points = [JointTrajectoryPoint(positions=q.tolist(), velocities=qd.tolist(),
                                               accelerations=qdd.tolist())]
            pub.publish(msg)
            k += 1
            time.sleep(max(0.0, t0 + k * 0.01 - time.monotonic()))
        end_wall = time.monotonic()
        share = (cpu_seconds(proc.pid) - start_cpu) / (end_wall - start_wall)
        time.sleep(0.2)  # the last messages in flight
        rates = {topic: sum(start_wall <= t < end_wall for t in seen) / (end_wall - start_wall)
                 for topic, seen in received.items()}
    finally:
        os.killpg(proc.pid, 2)
        out, _ = proc.communicate(timeout=10)
        stop.set()
        spinner.join(timeout=5)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    if proc.returncode != 0:
        raise RuntimeError(f'dynamics_node exited {proc.returncode}:\n{out}')
    return share, k, rates


def bench_lookahead(repeat: int) -> dict:
    config = load_robot_config('paper_sim.yaml')
    model = SnakeModel.from_config(config)
    dyn = Dynamics(model)
    n_uj = config.n_universal_joints
    old = preset('sidewinding')
    new = GaitParams.from_degrees(**{**preset_degrees('sidewinding'), 'amplitude_h_deg': 30.0,
                                     'amplitude_v_deg': 30.0})
    q0, qd0, qdd0 = (x[0] for x in Eq20Trajectory(old, n_uj).sample(np.array([0.0])))
    state = sim.settle(dyn, q0).state
    state = sim.impulsive_joint_velocity(dyn, state, qd0)
    state = sim.ModelState(state.t_s, state.q, state.qd, qdd0, state.base)
    mirror = BlendedWaves.change(old, new, n_uj, t_fit_s=0.0, q_fit=q0, qd_fit=qd0,
                                 t_change_s=0.0, blend_s=1.0).starting_at(0.0, q0, qd0)
    period = mirror.period_s
    horizon = mirror.horizon_s(0.0, 1.0)
    gen = GaitGenerator(GeneratorSettings(n_universal_joints=n_uj,
                                          joint_limit_rad=config.joint_limit_rad,
                                          max_speed_rad_s=6.0), old)
    out = {}
    for name, source, duration in (('period', mirror, period), ('horizon', mirror, horizon),
                                   ('generator', GeneratorTrajectory(gen), period)):
        times = []
        for _ in range(repeat):
            began = time.perf_counter()
            if name == 'generator':
                straight = sim.settle(dyn, np.zeros(model.n_joints)).state
                began = time.perf_counter()
                sim.look_ahead(dyn, straight, source, duration_s=duration)
            else:
                sim.look_ahead(dyn, state, source, duration_s=duration)
            times.append(time.perf_counter() - began)
        out[name] = (float(np.median(times)), float(np.max(times)), duration)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='CPU window, s')
    parser.add_argument('--repeat', type=int, default=7, help='look-ahead repetitions')
    args = parser.parse_args(argv)
    ahead = bench_lookahead(args.repeat)
    node_argv = ['-m', 'fumsnake_dynamics.dynamics_node', '--ros-args', '-p',
                 'robot_config:=paper_sim.yaml', '-p',
                 'allowed_command_sources:=[bench_dynamics_node_commands]']
    share, sent, _ = bench_cpu(args.seconds, node_argv)
    heard, _, rates = bench_cpu(args.seconds, node_argv, listen=True)
    bare, _, _ = bench_cpu(args.seconds, ['-c', BARE_NODE.replace('{events}', 'False')])
    bare_events, _, _ = bench_cpu(args.seconds, ['-c', BARE_NODE.replace('{events}', 'True')])
    rows = [
        ('CPU share of dynamics_node at 100 Hz commands (one core = 100 %)', f'{share:.1%}',
         '<= 10 %', share <= 0.10),
        ('  reference: bare rclpy node, 1 subscription + 1 publisher', f'{bare:.1%}', '', None),
        ('  reference: the same bare node in the EventsExecutor (as dynamics_node)',
         f'{bare_events:.1%}', '', None),
        ('commands sent in the run', f'{sent}', '', None),
        ('  the same with a subscriber on each output (rates received below)', f'{heard:.1%}',
         '', None),
    ]
    rows += [(f'    {topic}', f'{rate:.1f} Hz', '', None) for topic, rate in rates.items()]
    rows += [
    ]
    for key, label in (('period', 'look-ahead, one gait period'),
                       ('horizon', 'look-ahead, node horizon (blend 1 s + one period)'),
                       ('generator', 'look-ahead, one period, GaitGenerator copy (library)')):
        median, worst, duration = ahead[key]
        target = '<= 50 ms' if key == 'period' else ''
        rows.append((f'{label} ({duration:.2f} s)',
                     f'{median * 1e3:.1f} ms (max {worst * 1e3:.1f})', target,
                     median <= 0.05 if key == 'period' else None))
    report((Row.check(*r) for r in rows),
           title=f'dynamics_node benchmark: paper_sim, {os.cpu_count()} CPUs')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

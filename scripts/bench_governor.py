#!/usr/bin/env python3
"""Benchmark of the torque governor (config/paper_sim.yaml, gait_node and dynamics_node as the
robot runs them: two processes, the governor in the dynamics node).

Prints, as a table (figure | measured | target | pass/fail):
- the look-ahead-to-applied latency: from a user's parameter change of the gait node (its
  ``/parameter_events`` stamp) to the first command the gait node publishes after it took the
  governor's scaled amplitudes (the stamp of the first ``/fumsnake/joint_commands`` message
  after the governor's own parameter event), over ``--repeat`` risky requests, each after a
  gentle one; target <= 0.3 s;
- the dynamics node's CPU share at 100 Hz commands with the governor judging every second
  while it governs, next to the same node with ``governor_enabled:=false``: the difference is
  the governor's share.

Usage: .venv/bin/python scripts/bench_governor.py [--repeat N] [--seconds S]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import threading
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

CLK_TCK = os.sysconf('SC_CLK_TCK')
BUDGET_NM = 0.7      # the model's peaks on paper_sim: 0.55 N m at 20 deg, 0.86 at 30 deg / 200
GENTLE = {'amplitude_h_deg': 20.0, 'amplitude_v_deg': 20.0, 'omega_h_deg_s': 110.0,
          'omega_v_deg_s': 110.0}
RISKY = {'amplitude_h_deg': 30.0, 'amplitude_v_deg': 30.0, 'omega_h_deg_s': 200.0,
         'omega_v_deg_s': 200.0}


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK   # utime, stime


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Stack:
    """gait_node and dynamics_node as processes, and a probe node of this process."""

    def __init__(self, *, governor: bool):
        from rcl_interfaces.msg import ParameterEvent
        from rcl_interfaces.srv import SetParametersAtomically
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import qos_profile_parameter_events
        from trajectory_msgs.msg import JointTrajectory

        from fumsnake_nodekit.ros_node import STREAM_QOS

        available = load_robot_config('paper_sim.yaml').servo_model.available_stall_torque_nm
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(PATHS))
        gentle = [f'{k}:={v}' for k, v in GENTLE.items()]
        self.procs = [
            subprocess.Popen(
                [sys.executable, '-m', 'fumsnake_gait.gait_node', '--ros-args', '-p',
                 'robot_config:=paper_sim.yaml', '-p', 'ramp_s:=0.5',
                 *[a for g in gentle for a in ('-p', g)]],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True),
            subprocess.Popen(
                [sys.executable, '-m', 'fumsnake_dynamics.dynamics_node', '--ros-args', '-p',
                 'robot_config:=paper_sim.yaml', '-p',
                 f'governor_torque_fraction:={BUDGET_NM / available}', '-p',
                 f'governor_enabled:={"true" if governor else "false"}'],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True)]
        self.dynamics_pid = self.procs[1].pid
        rclpy.init()
        self.node = Node('bench_governor_probe')
        self.events: list[tuple[int, dict]] = []     # (stamp ns, changed values) of gait_node
        self.commands: list[int] = []                 # command stamps, ns
        self.lock = threading.Lock()
        self.node.create_subscription(ParameterEvent, topics.PARAMETER_EVENTS, self._on_event,
                                      qos_profile_parameter_events)
        self.node.create_subscription(JointTrajectory, topics.JOINT_COMMANDS,
                                      self._on_command, STREAM_QOS)
        self.set_client = self.node.create_client(SetParametersAtomically,
                                                  '/gait_node/set_parameters_atomically')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.spinner = threading.Thread(target=self._spin, daemon=True)
        self.spinner.start()

    def _spin(self):
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_event(self, msg):
        if msg.node != '/gait_node':
            return
        from rclpy.parameter import parameter_value_to_python
        values = {p.name: parameter_value_to_python(p.value) for p in msg.changed_parameters}
        with self.lock:
            self.events.append((ns(msg.stamp), values))

    def _on_command(self, msg):
        with self.lock:
            self.commands.append(ns(msg.header.stamp))

    def set_gait(self, values: dict) -> None:
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter
        request = SetParametersAtomically.Request(parameters=[
            Parameter(k, Parameter.Type.DOUBLE, float(v)).to_parameter_msg()
            for k, v in values.items()])
        future = self.set_client.call_async(request)
        deadline = time.monotonic() + 5.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        if not future.done() or not future.result().result.successful:
            raise RuntimeError(f'gait_node did not take {values}')

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.set_client.service_is_ready() and len(self.commands) > 100:
                time.sleep(4.0)        # the dynamics node settled and read the gait
                return
            time.sleep(0.1)
        raise RuntimeError('the stack did not start')

    def close(self) -> list[str]:
        import rclpy
        outs = []
        for proc in self.procs:
            os.killpg(proc.pid, 2)
        for proc in self.procs:
            out, _ = proc.communicate(timeout=15)
            outs.append(out)
        self.stop.set()
        self.spinner.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown()
        return outs


def bench_latency(repeat: int) -> list[float]:
    stack = Stack(governor=True)
    latencies = []
    try:
        stack.wait_ready()
        for _ in range(repeat):
            stack.set_gait(GENTLE)
            time.sleep(3.0)
            with stack.lock:
                n_events = len(stack.events)
            stack.set_gait(RISKY)
            deadline = time.monotonic() + 5.0
            governed = None
            while time.monotonic() < deadline and governed is None:
                time.sleep(0.02)
                with stack.lock:
                    events = stack.events[n_events:]
                user = next(((t, v) for t, v in events if 'omega_h_deg_s' in v), None)
                own = [(t, v) for t, v in events
                       if set(v) == {'amplitude_h_deg', 'amplitude_v_deg'}
                       and v['amplitude_h_deg'] < RISKY['amplitude_h_deg']]
                if user and own:
                    governed = (user[0], own[0][0])
            if governed is None:
                raise RuntimeError('the governor did not act on the risky request')
            time.sleep(0.1)
            with stack.lock:
                after = [t for t in stack.commands if t > governed[1]]
            latencies.append((after[0] - governed[0]) * 1e-9)
            time.sleep(2.0)
    finally:
        stack.close()
    return latencies


def bench_cpu(seconds: float, *, governor: bool) -> tuple[float, float]:
    """(CPU share of the dynamics node, governor scale seen) with the risky gait running."""
    stack = Stack(governor=governor)
    try:
        stack.wait_ready()
        stack.set_gait(RISKY)
        time.sleep(4.0)                # the governed blend is over
        start_cpu, start = cpu_seconds(stack.dynamics_pid), time.monotonic()
        time.sleep(seconds)
        share = (cpu_seconds(stack.dynamics_pid) - start_cpu) / (time.monotonic() - start)
        with stack.lock:
            amplitudes = [v['amplitude_h_deg'] for _, v in stack.events
                          if 'amplitude_h_deg' in v]
        scale = amplitudes[-1] / RISKY['amplitude_h_deg']
    finally:
        stack.close()
    return share, scale


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5, help='risky requests')
    parser.add_argument('--seconds', type=float, default=10.0, help='CPU window, s')
    args = parser.parse_args(argv)
    latencies = bench_latency(args.repeat)
    on, scale = bench_cpu(args.seconds, governor=True)
    off, _ = bench_cpu(args.seconds, governor=False)
    worst = max(latencies)
    rows = [
        ('governor latency: user change -> first governed command, median',
         f'{np.median(latencies) * 1e3:.0f} ms', '', None),
        (f'governor latency, worst of {len(latencies)}', f'{worst * 1e3:.0f} ms', '<= 300 ms',
         worst <= 0.3),
        (f'CPU share of dynamics_node, governor on (governing at {scale:.2f}), 100 Hz',
         f'{on:.1%}', '', None),
        ('CPU share of dynamics_node, governor_enabled:=false', f'{off:.1%}', '', None),
        ("  the governor's share (difference)", f'{on - off:+.1%}', '<= 5 %', on - off <= 0.05),
    ]
    report((Row.check(*r) for r in rows),
           title=f'governor benchmark: paper_sim, budget {BUDGET_NM} N m, {os.cpu_count()} CPUs')
    print('latencies, ms: ' + ', '.join(f'{x * 1e3:.0f}' for x in latencies))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

#!/usr/bin/env python3
"""Benchmark: driver_node beside a flood of joint commands from a second publisher.

Builds the workspace with colcon into a temporary folder and starts mock_bus (wire timing on),
driver_node (flat out, ``loop_rate_hz:=0``, so any CPU the flood takes from the bus loop shows in
its cycle rate) and gait_node (100 Hz sidewinding). Three phases of ``--seconds`` each:

- baseline: the gait only;
- refused flood: a second process publishes JointTrajectory as fast as it can as node
  ``rogue_flooder`` (not allowed: every command is refused, the servos hold);
- admitted flood: the same as a second ``gait_node`` (allowed by name: every command is
  validated, sent to the bus loop and approached under the goal guard); a third of them NaN
  or misnamed (rejected per kind).

Per phase: the bus loop's cycle rate (its counter on /diagnostics over wall time), the rate of
/joint_states and /diagnostics at a probe, the driver's CPU (process and bus loop), the flood's
rate as sent and as handled by the driver, and the round trip of ``~/torque_enable`` (true:
the servos stay on; it waits for the bus loop's acknowledgement) called every 0.25 s: its
median is graded, its maximum shown (on a shared machine the baseline's alone reaches 0.2 s).

Usage: .venv/bin/python scripts/bench_guard.py [--seconds 8]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'tests'))
sys.path.insert(0, str(REPO / 'scripts' / 'lib'))
from bench_table import Row, report  # noqa: E402
import ros_env  # noqa: E402
from workspace import use_sources  # noqa: E402

SOURCES = use_sources()

ros_env.apply()

from fumsnake_description import topics  # noqa: E402
from support.workspace import Install, NodeProcess, colcon_build, wait_for  # noqa: E402

CLK_TCK = os.sysconf('SC_CLK_TCK')
#: The flooder: publishes as fast as it can until SIGINT, then prints how many it sent.
FLOODER = """
import math, signal, sys, time
import rclpy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from fumsnake_description.robot_config import load_robot_config
from fumsnake_description.topics import JOINT_COMMANDS
from fumsnake_nodekit.ros_node import STREAM_QOS
names = list(load_robot_config('fumsnake5.yaml').joint_names)
rclpy.init()
node = rclpy.create_node(sys.argv[1])
pub = node.create_publisher(JointTrajectory, JOINT_COMMANDS, STREAM_QOS)
msgs = []
for k in range(6):
    q = [math.radians(45.0 if k % 2 else -60.0)] * 8
    n = list(names)
    if k == 3:
        q[0] = math.nan
    if k == 5:
        n[3] = 'joint9_v'
    msgs.append(JointTrajectory(joint_names=n, points=[JointTrajectoryPoint(positions=q)]))
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
time.sleep(0.5)  # discovered (a refused flooder finds no subscriber: the driver left)
sent, t0 = 0, time.monotonic()
while not stop:
    pub.publish(msgs[sent % 6])
    sent += 1
print(sent, time.monotonic() - t0, flush=True)
"""


def tree_cpu_s(pid: int) -> float:
    """CPU seconds of a process and its children (the driver's bus loop)."""
    total = 0.0
    pids = [pid]
    try:
        children = Path(f'/proc/{pid}/task/{pid}/children').read_text().split()
        pids += [int(c) for c in children]
    except OSError:
        pass
    for p in pids:
        try:
            fields = Path(f'/proc/{p}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / CLK_TCK
    return total


def run_phase(install, probe, driver, seconds: float, flooder: str | None, env) -> dict:
    from std_srvs.srv import SetBool

    flood = None
    if flooder is not None:
        flood = subprocess.Popen([sys.executable, '-c', FLOODER, flooder], env=env,
                                 stdout=subprocess.PIPE, text=True, start_new_session=True)
        time.sleep(2.0)  # discovered, flooding
    else:
        time.sleep(1.0)
    bus0 = probe.bus()
    joints0, diag0 = len(probe.joints.messages), len(probe.diag.messages)
    t0, cpu0 = time.monotonic(), tree_cpu_s(driver.proc.pid)
    latencies = []
    while time.monotonic() - t0 < seconds:
        start = time.monotonic()
        future = probe.torque.call_async(SetBool.Request(data=True))
        wait_for(future.done, 5.0, period_s=0.001)
        latencies.append(time.monotonic() - start if future.done() else 5.0)
        time.sleep(max(0.0, 0.25 - (time.monotonic() - start)))
    elapsed = time.monotonic() - t0
    cpu = (tree_cpu_s(driver.proc.pid) - cpu0) / elapsed
    joints, diag = len(probe.joints.messages) - joints0, len(probe.diag.messages) - diag0
    n = len(probe.diag.messages)
    wait_for(lambda: len(probe.diag.messages) > n + 1, 3.0)
    bus1, t1 = probe.bus(), time.monotonic()
    sent = None
    if flood is not None:
        os.killpg(flood.pid, signal.SIGINT)
        out, _ = flood.communicate(timeout=10)
        count, duration = out.split()
        sent = int(count) / float(duration)
    delta = {k: int(bus1[k]) - int(bus0[k]) for k in bus0 if bus0[k].lstrip('-').isdigit()}
    handled = (delta['refused_commands'] if flooder == 'rogue_flooder' else
               delta['commands'] + delta['rejected_commands'])
    return {'cycle_hz': delta['cycles'] / (t1 - t0 + 0.0), 'joint_states_hz': joints / elapsed,
            'diagnostics_hz': diag / elapsed, 'cpu': cpu, 'sent_hz': sent,
            'handled_hz': handled / (t1 - t0), 'torque_p50_s': statistics.median(latencies),
            'torque_max_s': max(latencies), 'delta': delta}


class Probe:
    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_srvs.srv import SetBool

        from support.rclpy_helpers import Collector
        self.joints = Collector(node, JointState, topics.JOINT_STATES)
        self.diag = Collector(node, DiagnosticArray, topics.DIAGNOSTICS, 50)
        self.torque = node.create_client(SetBool, '/driver_node/torque_enable')

    def bus(self) -> dict:
        """The values of the latest 'driver_node: bus' and 'command sources' statuses."""
        out = {}
        for array in reversed(self.diag.snapshot()):
            for s in array.status:
                if s.name in ('driver_node: bus', 'driver_node: command sources'):
                    for kv in s.values:
                        out.setdefault(kv.key, kv.value)
            if 'cycles' in out and 'refused_commands' in out:
                return out
        raise RuntimeError('no driver_node status yet')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=8.0, help='window per phase, s')
    args = parser.parse_args()
    import rclpy

    from support.rclpy_helpers import Spinner, ros_context
    with tempfile.TemporaryDirectory(prefix='bench_guard_') as tmp:
        tmp = Path(tmp)
        print('building the workspace (colcon) ...', flush=True)
        (tmp / 'ws').mkdir()
        install = Install(colcon_build(tmp / 'ws'))
        env = install.env({'PYTHONPATH': os.pathsep.join(
            [*SOURCES, os.environ.get('PYTHONPATH', '')])})
        port = str(tmp / 'servo_bus')
        procs = [NodeProcess(install, 'fumsnake_driver', 'mock_bus', log_dir=tmp,
                             params={'port': port, 'wire_timing': True})]
        driver = NodeProcess(install, 'fumsnake_driver', 'driver_node', log_dir=tmp,
                             params={'port': port, 'loop_rate_hz': 0.0,
                                     'diagnostics_rate_hz': 4.0})
        procs += [driver, NodeProcess(install, 'fumsnake_gait', 'gait_node', log_dir=tmp)]
        results = {}
        try:
            with ros_context() as context:
                node = rclpy.create_node('bench_guard_probe', context=context)
                probe = Probe(node)
                with Spinner(context, node):
                    if not wait_for(lambda: len(probe.joints.messages) > 100, 30.0):
                        raise SystemExit(driver.output()[-3000:])
                    time.sleep(2.0)
                    for phase, flooder in (('baseline', None), ('refused flood', 'rogue_flooder'),
                                           ('admitted flood', 'gait_node')):
                        print(f'phase: {phase} ...', flush=True)
                        results[phase] = run_phase(install, probe, driver, args.seconds,
                                                   flooder, env)
                node.destroy_node()
        finally:
            codes = [p.stop() for p in procs]
        if codes != [0, 0, 0]:
            print('exit codes', codes, driver.output()[-3000:])
    base = results['baseline']
    rows = []
    for phase, r in results.items():
        rows += [
            (f'{phase}: bus loop cycle rate', f'{r["cycle_hz"]:.0f} Hz', '', None),
            (f'{phase}: /joint_states at the probe', f'{r["joint_states_hz"]:.0f} Hz', '', None),
            (f'{phase}: driver CPU (node + bus loop, one core = 100 %)', f'{r["cpu"]:.0%}', '',
             None),
            (f'{phase}: ~/torque_enable round trip p50 / max',
             f'{r["torque_p50_s"] * 1e3:.1f} / {r["torque_max_s"] * 1e3:.1f} ms', '', None),
        ]
        if r['sent_hz'] is not None:
            rows += [(f'{phase}: commands sent / handled by the driver',
                      f'{r["sent_hz"]:.0f} / {r["handled_hz"]:.0f} per s', '', None),
                     (f'{phase}: floods detected / unsubscribed (pauses)',
                      f'{r["delta"]["floods"]} / {r["delta"]["pauses"]}', '', None)]
    for phase in ('refused flood', 'admitted flood'):
        r = results[phase]
        ratio = r['cycle_hz'] / base['cycle_hz']
        rows += [
            (f'{phase}: cycle rate / baseline', f'{ratio:.0%}', '>= 90 %', ratio >= 0.9),
            (f'{phase}: ~/torque_enable median round trip', f'{r["torque_p50_s"] * 1e3:.0f} ms',
             '<= 100 ms', r['torque_p50_s'] <= 0.1),
            (f'{phase}: /diagnostics at the probe / baseline',
             f'{r["diagnostics_hz"] / base["diagnostics_hz"]:.0%}', '>= 80 %',
             r['diagnostics_hz'] >= 0.8 * base['diagnostics_hz']),
        ]
    report(Row.check(*r) for r in rows)
    print(f'load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs '
          '(the flooder itself takes most of a CPU)')
    return 0 if all(ok for *_, ok in rows if ok is not None) else 1


if __name__ == '__main__':
    raise SystemExit(main())

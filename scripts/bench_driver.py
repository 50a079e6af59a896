#!/usr/bin/env python3
"""Benchmark: driver_node against mock_bus (8 RX-64s, 1 Mbps, wire timing on), as processes.

Builds the workspace with colcon into a temporary folder, starts both installed executables, feeds
a 100 Hz sidewinding-like command stream and lets the driver cycle as fast as the bus allows
(``loop_rate_hz:=0``); then runs the same driver core (Controller + Rx64Bus) in this process
without a ROS executor against the same mock. Measures the full-state cycle rate (the driver's
cycle counter on /diagnostics over wall time), the driver process's CPU time per cycle
(/proc/<pid>/stat), and compares with the wire-time limit computed from the packet sizes. For
reference it first measures the same transactions between two minimal processes on a pty (the
ceiling this machine's pty and scheduler leave for any driver against the mock).

The target rows run the bus loop at ``bus_loop_nice:=0`` (:data:`PTY_BUS_LOOP_NICE`, why there);
the same pinned run at the node's default niceness is printed next to them.

Usage: .venv/bin/python scripts/bench_driver.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import tempfile
import threading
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

N_SERVOS = 8
BAUD = 1_000_000
#: Niceness of the bus loop against the mock. On a pty the request reaches the mock through a
#: kernel worker (nice 0) queued on the loop's CPU; a loop at the default -10 keeps that CPU for
#: its decoding first, so every request arrives late (~3 points of the wire limit, interleaved
#: runs in docs/driver.md). A USB adapter sends from the writing thread itself, with no worker in
#: the request's path: the robot keeps the default.
PTY_BUS_LOOP_NICE = 0


def wire_limit_hz(*, n_servos: int, baud: int, state_len: int, slow_len: int,
                  slow_period_s: float, return_delay_s: float) -> tuple[float, dict]:
    """The cycle rate the wire alone allows, from the packet sizes of one cycle."""
    from fumsnake_driver.protocol1 import wire_time_s
    sync_write = 8 + n_servos * (1 + 4)              # FF FF ID LEN INST addr L CHK + slices
    read_request = 8                                   # FF FF ID 04 02 addr len CHK
    read_reply = 6 + state_len
    per_cycle = sync_write + n_servos * (read_request + read_reply)
    t = wire_time_s(per_cycle, baud) + n_servos * return_delay_s
    # the slow round-robin adds one 2-byte read per slow_period_s / n_servos
    slow_bytes = 8 + 6 + slow_len
    slow_rate_hz = n_servos / slow_period_s
    # solve f * t + slow_rate * t_slow = 1 for f
    t_slow = wire_time_s(slow_bytes, baud) + return_delay_s
    f = (1.0 - slow_rate_hz * t_slow) / t
    return f, {'sync_write_bytes': sync_write, 'read_bytes': read_request + read_reply,
               'bytes_per_cycle': per_cycle, 'wire_s_per_cycle': t}


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    ticks = os.sysconf('SC_CLK_TCK')
    return (int(fields[11]) + int(fields[12])) / ticks  # utime + stime


def process_tree_cpu(pid: int) -> float:
    """CPU of the process and all its descendants (the venv python re-executes itself once;
    driver_node runs its bus loop in a child process)."""
    children: dict[int, list[int]] = {}
    for p in Path('/proc').iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(p.name))
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        todo.extend(children.get(p, ()))
        try:
            total += cpu_seconds(p)
        except OSError:
            pass
    return total


def bare_pty_ceiling_hz(n_servos: int, baud: int, seconds: float, cpu: int) -> float:
    """The cycle rate of the same transactions between two minimal processes on a pty.

    A forked child answers like the mock (it waits for each instruction's and reply's wire
    time from when it sees the instruction, with the mock's sleep_until, then writes the
    reply) but does nothing else; the parent writes the cycle's SYNC_WRITE + first READ in one
    write(), then the other READs, and waits for each reply in select(). What this reaches is
    what any driver can reach against the mock on this machine: wire time plus the pty's and
    the scheduler's latencies, without the driver's and the mock's own work. ``cpu``: both
    sides pinned to it (-1: neither).
    """
    import select
    import tty

    from fumsnake_driver.protocol1 import wire_time_s
    from fumsnake_nodekit.os_scheduling import (
        TIMER_SLACK_NS,
        set_thread_cpu,
        set_timer_slack,
        sleep_until,
    )
    allowed = os.sched_getaffinity(0)
    master, slave = os.openpty()
    tty.setraw(slave)
    first, request, reply = bytes(8 + n_servos * 5 + 8), bytes(8), bytes(14)
    pid = os.fork()
    if pid == 0:  # the answering side
        try:
            os.close(slave)
            set_timer_slack(TIMER_SLACK_NS)
            set_thread_cpu(cpu)
            while True:
                select.select([master], [], [])
                now = time.monotonic()
                data = os.read(master, 256)
                if not data or data == b'q':
                    break
                sleep_until(now + wire_time_s(len(data) + len(reply), baud))
                os.write(master, reply)
        finally:
            os._exit(0)
    os.close(master)
    set_timer_slack(TIMER_SLACK_NS)
    set_thread_cpu(cpu)
    cycles, t0 = 0, time.monotonic()
    try:
        while time.monotonic() - t0 < seconds:
            for k in range(n_servos):
                os.write(slave, first if k == 0 else request)
                got = 0
                while got < len(reply):
                    select.select([slave], [], [])
                    got += len(os.read(slave, 256))
            cycles += 1
        return cycles / (time.monotonic() - t0)
    finally:
        os.write(slave, b'q')
        os.waitpid(pid, 0)
        os.close(slave)
        os.sched_setaffinity(0, allowed)


def measure_core(port: str, names, seconds: float, cpu: int) -> tuple[float, float]:
    """Cycle rate and CPU per cycle of Controller.cycle in a loop, with a 100 Hz command, in
    this thread (pinned to ``cpu`` for the measurement, as the node's bus loop would be)."""
    from fumsnake_description.robot_config import load_robot_config
    from fumsnake_driver.bus import Rx64Bus
    from fumsnake_driver.controller import Controller
    from fumsnake_driver.parameters import DriverSettings
    from fumsnake_nodekit.os_scheduling import set_thread_cpu
    config = load_robot_config('fumsnake5.yaml')
    ctrl = Controller(config, DriverSettings(loop_rate_hz=0.0), Rx64Bus(port, BAUD))
    allowed = os.sched_getaffinity(0)
    set_thread_cpu(cpu)
    try:
        assert wait_for(lambda: ctrl.cycle(time.monotonic()) or ctrl.connected, 10.0), \
            ctrl.last_error
        t0 = time.monotonic()
        end = t0 + seconds
        cycles, cpu0, next_command = 0, time.process_time(), 0.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_command:
                t = now - t0
                ctrl.submit_command(names, [0.4 * math.sin(2.0 * t + 0.8 * i)
                                            for i in range(len(names))],
                                    [0.8 * math.cos(2.0 * t + 0.8 * i)
                                     for i in range(len(names))], now)
                next_command = now + 0.01
            ctrl.cycle(now)
            cycles += 1
        elapsed = time.monotonic() - t0
        return cycles / elapsed, (time.process_time() - cpu0) / cycles * 1e3
    finally:
        ctrl.shutdown()
        os.sched_setaffinity(0, allowed)


def measure_node(install, tmp: Path, names, seconds: float, cpu: int, *,
                 bus_loop_nice: int | None = None, with_core: bool = True):
    """driver_node against mock_bus, both installed executables, with the driver's bus loop and
    the mock's serving thread pinned to ``cpu`` (-1: neither pinned), under a 100 Hz command
    stream; ``bus_loop_nice`` None = the node's default. Returns (cycle rate Hz, CPU ms per cycle
    of the driver's process tree, the bus's error counters, and the core's (rate, CPU ms)
    against the same mock, or None without ``with_core``)."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fumsnake_nodekit.os_scheduling import keep_threads_off_cpu
    from support.rclpy_helpers import Collector, Spinner, ros_context
    tag = ('pinned' if cpu >= 0 else 'unpinned') + \
        ('' if bus_loop_nice is None else f'_nice{bus_loop_nice}')
    (tmp / tag).mkdir()
    allowed = os.sched_getaffinity(0)
    keep_threads_off_cpu(cpu)  # the harness's own threads too (moved back for the core run)
    port = str(tmp / f'servo_bus_{tag}')
    mock = NodeProcess(install, 'fumsnake_driver', 'mock_bus', log_dir=tmp / tag,
                       params={'port': port, 'wire_timing': True, 'baud': BAUD,
                               'serve_cpu': cpu})
    driver_params = {'port': port, 'baud': BAUD, 'loop_rate_hz': 0.0, 'return_delay_us': 0,
                     'diagnostics_rate_hz': 2.0, 'bus_loop_cpu': cpu,
                     'allowed_command_sources': ['bench_driver_probe']}
    if bus_loop_nice is not None:
        driver_params['bus_loop_nice'] = bus_loop_nice
    driver = NodeProcess(install, 'fumsnake_driver', 'driver_node', log_dir=tmp / tag,
                         params=driver_params)
    try:
        with ros_context() as context:
            node = rclpy.create_node('bench_driver_probe', context=context)
            diag = Collector(node, DiagnosticArray, topics.DIAGNOSTICS)
            pub = node.create_publisher(JointTrajectory, topics.JOINT_COMMANDS, 10)
            stop = threading.Event()

            def command_stream():
                t0 = time.monotonic()
                while not stop.is_set():
                    t = time.monotonic() - t0
                    msg = JointTrajectory()
                    msg.joint_names = list(names)
                    point = JointTrajectoryPoint()
                    point.positions = [0.4 * math.sin(2.0 * t + 0.8 * i)
                                       for i in range(len(names))]
                    point.velocities = [0.8 * math.cos(2.0 * t + 0.8 * i)
                                        for i in range(len(names))]
                    msg.points = [point]
                    if not os.environ.get('BENCH_NO_COMMANDS'):
                        pub.publish(msg)
                    time.sleep(0.01)

            def bus_value(key):
                for array in reversed(diag.snapshot()):
                    for s in array.status:
                        if s.name == 'driver_node: bus':
                            return next(kv.value for kv in s.values if kv.key == key)
                return None

            feeder = threading.Thread(target=command_stream, daemon=True)
            with Spinner(context, node):
                feeder.start()
                if not wait_for(lambda: bus_value('state') == 'running', 30.0):
                    print(driver.output()[-3000:])
                    raise SystemExit('driver did not reach the running state')
                time.sleep(2.0)  # warm-up
                diag.messages.clear()
                assert wait_for(lambda: bus_value('cycles') is not None, 5.0)
                c0, w0 = int(bus_value('cycles')), time.monotonic()
                cpu0 = process_tree_cpu(driver.proc.pid)
                time.sleep(seconds)
                n = len(diag.messages)
                wait_for(lambda: len(diag.messages) > n, 2.0)
                c1, w1 = int(bus_value('cycles')), time.monotonic()
                cpu1 = process_tree_cpu(driver.proc.pid)
                errors = {k: bus_value(k) for k in ('port_errors', 'reconnects')}
                stop.set()
                feeder.join(timeout=2)
            node.destroy_node()
        driver.stop()
        for tid in os.listdir('/proc/self/task'):
            os.sched_setaffinity(int(tid), allowed)
        # the same driver core (Controller + Rx64Bus) in this process, without a ROS
        # executor competing for the GIL, against the same mock_bus process
        core = measure_core(port, names, seconds, cpu) if with_core else None
    finally:
        driver.stop()
        mock.stop()
    # the cycle counter on /diagnostics lags by up to one diagnostics period at each end:
    # both ends lag alike, so the rate over the window is unbiased
    rate = (c1 - c0) / (w1 - w0)
    return rate, (cpu1 - cpu0) / max(c1 - c0, 1) * 1e3, errors, core


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measurement window, s')
    parser.add_argument('--cpu', type=int, default=max(os.sched_getaffinity(0)),
                        help='CPU of the bus loop and the mock (default: the last one)')
    args = parser.parse_args()
    # first, before rclpy starts threads in this process (it forks)
    ceiling_seconds = min(args.seconds, 5.0)
    ceiling_pinned = bare_pty_ceiling_hz(N_SERVOS, BAUD, ceiling_seconds, args.cpu)
    ceiling = bare_pty_ceiling_hz(N_SERVOS, BAUD, ceiling_seconds, -1)

    from fumsnake_description.robot_config import load_robot_config
    from fumsnake_driver.bus import SLOW_LENGTH, STATE_LENGTH
    from fumsnake_driver.bus_process import BUS_LOOP_NICE
    from fumsnake_driver.parameters import DriverSettings

    names = load_robot_config('fumsnake5.yaml').joint_names
    slow_period_s = DriverSettings().slow_read_period_s
    with tempfile.TemporaryDirectory(prefix='bench_driver_') as tmp:
        tmp = Path(tmp)
        print('building the workspace (colcon) ...', flush=True)
        (tmp / 'ws').mkdir()
        install = Install(colcon_build(tmp / 'ws'))
        rate, cpu_ms, errors, (core_rate, core_cpu_ms) = measure_node(
            install, tmp, names, args.seconds, args.cpu, bus_loop_nice=PTY_BUS_LOOP_NICE)
        default_rate, default_cpu_ms, _, _ = measure_node(
            install, tmp, names, args.seconds, args.cpu, with_core=False)
        free_rate, free_cpu_ms, free_errors, (free_core_rate, _) = measure_node(
            install, tmp, names, args.seconds, -1)
    limit, parts = wire_limit_hz(n_servos=N_SERVOS, baud=BAUD, state_len=STATE_LENGTH,
                                 slow_len=SLOW_LENGTH, slow_period_s=slow_period_s,
                                 return_delay_s=0.0)
    ratio = rate / limit
    pin = f'CPU {args.cpu}'
    tuned = f'{pin}, nice {PTY_BUS_LOOP_NICE}'
    rows = [
        ('wire-time limit from packet sizes', f'{limit:.1f} Hz', '-', None),
        (f'driver_node ({tuned}): full-state cycle rate', f'{rate:.1f} Hz', '>= 100 Hz',
         rate >= 100),
        (f'driver_node ({tuned}): achieved / wire-time limit', f'{ratio * 100:.1f} %', '>= 70 %',
         ratio >= 0.7),
        (f'driver_node ({tuned}): CPU time per cycle', f'{cpu_ms:.3f} ms', '-', None),
        (f'driver core ({tuned}): achieved / wire-time limit', f'{core_rate / limit * 100:.1f} %',
         '-', None),
        (f'driver core ({tuned}): CPU time per cycle', f'{core_cpu_ms:.3f} ms', '-', None),
        (f'bare pty ceiling ({pin}) / wire-time limit', f'{ceiling_pinned / limit * 100:.1f} %',
         '-', None),
        (f'driver_node ({pin}, default nice {BUS_LOOP_NICE}): achieved / wire-time limit',
         f'{default_rate / limit * 100:.1f} %', '-', None),
        (f'driver_node ({pin}, default nice {BUS_LOOP_NICE}): CPU time per cycle',
         f'{default_cpu_ms:.3f} ms', '-', None),
        ('driver_node (not pinned): full-state cycle rate', f'{free_rate:.1f} Hz', '>= 100 Hz',
         free_rate >= 100),
        ('driver_node (not pinned): achieved / wire-time limit',
         f'{free_rate / limit * 100:.1f} %', '-', None),
        ('driver_node (not pinned): CPU time per cycle', f'{free_cpu_ms:.3f} ms', '-', None),
        ('driver core (not pinned): achieved / wire-time limit',
         f'{free_core_rate / limit * 100:.1f} %', '-', None),
        ('bare pty ceiling (not pinned) / wire-time limit', f'{ceiling / limit * 100:.1f} %',
         '-', None),
    ]
    print()
    print(f'cycle on the wire: SYNC_WRITE {parts["sync_write_bytes"]} B + {N_SERVOS} x READ '
          f'{parts["read_bytes"]} B = {parts["bytes_per_cycle"]} B = '
          f'{parts["wire_s_per_cycle"] * 1e3:.3f} ms at {BAUD} bps (return delay 0); '
          f'pinned: driver bus loop and mock serving thread on {pin}, bus_loop_nice '
          f'{PTY_BUS_LOOP_NICE} unless marked; not pinned: default nice; '
          f'bus errors {errors} / not pinned {free_errors}')
    report(Row.check(*r) for r in rows)
    print(f'load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs '
          '(other processes on the machine lower both ratios)')
    return 0 if rate >= 100 and ratio >= 0.7 and free_rate >= 100 else 1


if __name__ == '__main__':
    raise SystemExit(main())

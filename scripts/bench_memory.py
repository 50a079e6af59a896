"""Benchmark: resident memory of every node of the running simulated robot.

Starts the whole simulated robot exactly as scripts/run_sim does (no recording), lets it run
``--seconds`` (walking, every topic flowing), then reads each node process's resident set size
(VmRSS, including any child processes) and prints it. Target: the robot side (driver, link
sensors, camera, gait: what runs on the ARM board) under 400 MB in total.

Usage: .venv/bin/python scripts/bench_memory.py [--seconds 15]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from bench_table import Row, report
import ros_env
import stack
from workspace import REPO, Install, colcon_build, warm_up

TARGET_ROBOT_SIDE_MB = 400.0


def rss_mb(pid: int) -> float:
    """VmRSS of ``pid`` and its descendants, MB."""
    total_kb, stack = 0, [pid]
    while stack:
        p = stack.pop()
        try:
            status = Path(f'/proc/{p}/status').read_text()
            total_kb += int(next(line.split()[1] for line in status.splitlines()
                                 if line.startswith('VmRSS:')))
            children = Path(f'/proc/{p}/task/{p}/children').read_text().split()
            stack.extend(int(c) for c in children)
        except (FileNotFoundError, StopIteration, ProcessLookupError):
            continue
    return total_kb / 1024.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=15.0)
    args = parser.parse_args(argv)
    ros_env.apply()
    install = Install(colcon_build(REPO / '.ws'))
    install.use()      # stack.start_stack reads the installed robot config and plant port
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        (run_dir / 'logs').mkdir()
        sim_args = stack.parse_args(['--no-record'])
        warm_up(install, sim_args.config)
        nodes = stack.start_stack(install, sim_args, run_dir)
        try:
            time.sleep(args.seconds)
            dead = [n.name for n in nodes if not n.alive()]
            memory = {n.name: rss_mb(n.proc.pid) for n in nodes}
        finally:
            for node in reversed(nodes):
                node.stop()
    robot_side = sum(memory[name] for name in stack.ROBOT_SIDE)
    rows = []
    for name, mb in memory.items():
        side = 'robot side' if name in stack.ROBOT_SIDE else (
            'mock' if name.startswith('mock') else 'base station or robot')
        rows.append(Row.check(f'RSS {name} ({side})', f'{mb:7.1f} MB', '', None))
    ok = robot_side < TARGET_ROBOT_SIDE_MB and not dead
    rows.append(Row.check(f'RSS robot side ({", ".join(stack.ROBOT_SIDE)})',
                          f'{robot_side:7.1f} MB', f'< {TARGET_ROBOT_SIDE_MB:g} MB', ok))
    report(rows, title="resident memory of the simulated robot's nodes")
    if dead:
        print(f'nodes that died: {dead}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())

"""Runs every benchmark script, shows their output, then one table of every graded figure.

A graded figure is a table row whose last column is pass or fail (each benchmark prints its
own table: figure | measured | target | result). Exit status 1 if any figure fails.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import subprocess
import sys
import time

SCRIPTS = Path(__file__).resolve().parent
BENCHMARKS = ('bench_gait.py', 'bench_driver.py', 'bench_guard.py', 'bench_sensors.py',
              'bench_dynamics.py', 'bench_dynamics_node.py', 'bench_governor.py',
              'bench_memory.py', 'bench_plant.py', 'bench_identify.py', 'bench_soak.py')


def graded_rows(output: str):
    for line in output.splitlines():
        cells = [c.strip() for c in line.split('|')]
        if len(cells) >= 4 and cells[-1].lower() in ('pass', 'fail'):
            target = cells[-2]
            if target and target not in ('-', '(info)'):
                yield cells[0], cells[1], target, cells[-1].upper()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--only', nargs='*', default=None, help='benchmark scripts to run')
    args = parser.parse_args(argv)
    rows = []
    for name in args.only or BENCHMARKS:
        print(f'\n===== {name}', flush=True)
        start = time.monotonic()
        result = subprocess.run([sys.executable, str(SCRIPTS / name)], capture_output=True,
                                text=True, timeout=1500)
        print(result.stdout[-6000:])
        if result.returncode not in (0, 1):
            print(result.stderr[-3000:])
            rows.append((f'{name}: ran', f'exit {result.returncode}', 'exit 0/1', 'FAIL'))
        found = list(graded_rows(result.stdout))
        rows += [(f'{name[6:-3]}: {figure}', measured, target, verdict)
                 for figure, measured, target, verdict in found]
        print(f'({name}: {time.monotonic() - start:.0f} s)')
    width = max(len(r[0]) for r in rows)
    print('\n===== all benchmarks')
    print(f'{"figure":{width}} | {"measured":>24} | {"target":>22} | result')
    print('-' * (width + 60))
    for figure, measured, target, verdict in rows:
        print(f'{figure:{width}} | {measured:>24} | {target:>22} | {verdict}')
    failed = [r for r in rows if r[3] == 'FAIL']
    print(f'\n{len(rows) - len(failed)} passed, {len(failed)} failed')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())

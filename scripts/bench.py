"""Runs every benchmark script, shows their output, then one table of every graded figure.

A graded figure is a row of a benchmark's table (scripts/lib/bench_table.py: figure | measured
| target | result) with a target whose result is pass or fail; each benchmark hands its rows over
through a file (``$FUMSNAKE_BENCH_ROWS``), not through its printed text. Exit status 1 if any
figure fails.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from bench_table import ROWS_FILE_VARIABLE, Row, exit_code, format_table, read_rows

SCRIPTS = Path(__file__).resolve().parent
BENCHMARKS = ('bench_gait.py', 'bench_driver.py', 'bench_guard.py', 'bench_sensors.py',
              'bench_dynamics.py', 'bench_dynamics_node.py', 'bench_governor.py',
              'bench_memory.py', 'bench_plant.py', 'bench_identify.py', 'bench_soak.py')


def run_benchmark(name: str, rows_file: Path) -> tuple[subprocess.CompletedProcess, list[Row]]:
    """Run one benchmark script; its output and the rows it reported."""
    rows_file.unlink(missing_ok=True)
    env = dict(os.environ, **{ROWS_FILE_VARIABLE: str(rows_file)})
    result = subprocess.run([sys.executable, str(SCRIPTS / name)], capture_output=True,
                            text=True, timeout=1500, env=env)
    return result, read_rows(rows_file)


def crashed(result: subprocess.CompletedProcess, rows: list[Row]) -> bool:
    """Whether a benchmark ended without its verdict: an exit status other than 0 and 1, or 1
    (some figure failed) with no failed figure reported (a traceback exits 1 too)."""
    return result.returncode not in (0, 1) or (
        result.returncode == 1 and not any(r.result == 'fail' for r in rows))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--only', nargs='*', default=None, help='benchmark scripts to run')
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix='bench_rows_') as tmp:
        for name in args.only or BENCHMARKS:
            print(f'\n===== {name}', flush=True)
            start = time.monotonic()
            result, reported = run_benchmark(name, Path(tmp) / 'rows.jsonl')
            print(result.stdout[-6000:])
            if crashed(result, reported):
                print(result.stderr[-3000:])
                rows.append(Row(f'{name[6:-3]}: ran', f'exit {result.returncode}',
                                'exit 0, or 1 with a failed figure', 'fail'))
            rows += [Row(f'{name[6:-3]}: {r.figure}', r.measured, r.target, r.result)
                     for r in reported if r.graded]
            print(f'({name}: {time.monotonic() - start:.0f} s)')
    print(format_table(rows, title='\n===== all benchmarks'))
    failed = [r for r in rows if r.result == 'fail']
    print(f'\n{len(rows) - len(failed)} passed, {len(failed)} failed')
    return exit_code(rows)


if __name__ == '__main__':
    sys.exit(main())

"""Benchmark: the 10-minute soak (scripts/soak.py) graded, one row per bound of issue 17.

Runs ``scripts/soak.py --minutes N`` (default 10, seed 1) and grades its verdict
(``soak.json`` in the run folder), or grades an earlier run with ``--from RUN_FOLDER``.
Targets: every fault detected on /diagnostics and recovered; no goal beyond the joint limit on
the bus; no unplanned node exit; no stream missing more than 1 s outside its fault windows; no
node growing by more than 10 MB RSS from minute 2 to the end.

Usage: .venv/bin/python scripts/bench_soak.py [--minutes 10] [--seed 1] [--from RUN_FOLDER]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from soak_eval import MAX_MISSING_S, MAX_RSS_GROWTH_B

from bench_table import Row, exit_code, report
import ros_env

SCRIPTS = Path(__file__).resolve().parent


def rows(verdict: dict) -> list[Row]:
    """The rows of one soak verdict (``soak.json``)."""
    faults = verdict['faults']
    expected = [f for f in faults if f['kind'] != 'parameter burst']
    detected = [f for f in expected if f['took'] and f['detected_after_s'] is not None]
    recovered = [f for f in faults if f['recovered_after_s'] is not None]
    out = [
        ('faults injected (kinds)', f'{len(faults)} ({len({f["kind"] for f in faults})})',
         '(info)', None),
        ('faults detected on /diagnostics', f'{len(detected)}/{len(expected)}', 'all',
         len(detected) == len(expected)),
        ('faults recovered', f'{len(recovered)}/{len(faults)}', 'all',
         len(recovered) == len(faults) and all(f['ok'] for f in faults)),
    ]
    if detected:
        worst = max(detected, key=lambda f: f['detected_after_s'])
        out.append((f'slowest detection ({worst["kind"]})', f'{worst["detected_after_s"]:.2f} s',
                    '(info)', None))
    if recovered:
        worst = max(recovered, key=lambda f: f['recovered_after_s'])
        out.append((f'slowest recovery ({worst["kind"]})', f'{worst["recovered_after_s"]:.2f} s',
                    '(info)', None))
    out += [
        ('goals beyond the joint limit on the bus', str(verdict['goals_beyond_limit']), '0',
         verdict['goals_beyond_limit'] == 0),
        ('unplanned node exits', str(len(verdict['unplanned_exits'])), '0',
         not verdict['unplanned_exits']),
    ]
    if verdict['streams']:
        topic, worst = max(verdict['streams'].items(), key=lambda kv: kv[1]['missing_s'])
        out.append((f'worst stream outside fault windows ({topic})',
                    f'{worst["missing_s"]:.2f} s missing', f'<= {MAX_MISSING_S:g} s',
                    worst['missing_s'] <= MAX_MISSING_S))
    grown = {n: m['growth_b'] for n, m in verdict['rss'].items() if m['growth_b'] is not None}
    if grown:
        node, growth = max(grown.items(), key=lambda kv: kv[1])
        out.append((f'largest RSS growth from minute 2 ({node})', f'{growth / 2**20:+.1f} MB',
                    f'<= {MAX_RSS_GROWTH_B / 2**20:g} MB', growth <= MAX_RSS_GROWTH_B))
    else:
        out.append(('largest RSS growth from minute 2', 'run too short', '(info)', None))
    return [Row.check(*r) for r in out]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--from', dest='run', type=Path, default=None,
                        help='grade this earlier run folder instead of running a soak')
    args = parser.parse_args(argv)
    if args.run is None:
        out = Path(tempfile.mkdtemp(prefix='bench_soak_'))
        env = ros_env.apply(dict(os.environ))
        result = subprocess.run([sys.executable, str(SCRIPTS / 'soak.py'), '--minutes',
                                 str(args.minutes), '--seed', str(args.seed), '--quiet',
                                 '--out', str(out)], env=env, capture_output=True, text=True,
                                timeout=60 * args.minutes + 600)
        print(result.stdout[-12000:])
        runs = sorted(out.iterdir())
        if not runs or not (runs[-1] / 'soak.json').is_file():
            print(result.stderr[-4000:])
            return 2
        args.run = runs[-1]
    verdict = json.loads((args.run / 'soak.json').read_text())
    return exit_code(report(rows(verdict), title=f'soak of {args.run}'))


if __name__ == '__main__':
    sys.exit(main())

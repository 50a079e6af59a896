#!/usr/bin/env python3
"""Do the torque governor's defaults let the robot walk? (issue 23; docs/dynamics.md §15)

For each case (a load and a floor, chosen before any tuning), sidewinding for ``--minutes``:

1. **Search** (the loop closed offline, deterministic: ``scripts/lib/governed_plant.py``): the
   governor at a grid of settings (peak budget x heating level, the defaults among them); per
   setting the first time a servo's winding passes the 80 °C alarm and the body's speed. The
   best setting is the fastest without a trip.
2. **Confirm** on the whole simulated robot (``scripts/stack.py``: plant, mocks, driver, gait and
   dynamics nodes): the governor at its defaults, and at the best settings offline that beat
   them (the fastest first: the first without a trip on the stack is the case's best).

Prints one table per case and the verdict: at the defaults 0 trips (the driver's alarm
shutdowns) and at least 80 % of the best settings' speed on the stack. The offline runs take
~1 min each, the stack runs ``minutes`` + ~1 min each.

Usage: .venv/bin/python scripts/governor_defaults.py [--minutes 2.5] [--case scenario ...]
       [--out runs/governor_defaults] [--offline-only]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from workspace import REPO, use_sources

use_sources()

import governor_scenario as scenario  # noqa: E402
from robot_variants import payload_config  # noqa: E402

#: The cases: (kg per link, the plant floor's Coulomb along / across, amplitude deg). The
#: governor scenario of docs/dynamics.md; the issue's loaded robot on a grippier floor; the
#: unloaded robot on a floor grippier still.
CASES = {
    'scenario': (1.5, None, 30.0),
    'loaded_grippy': (1.3, (0.4, 0.6), 28.0),
    'grippy_floor': (0.8375, (0.5, 0.8), 25.0),
}
#: Offline grid: (peak budget, heating level); None = the defaults; (0.8, 2.03) the first
#: defaults (a 5 K heating margin).
GRID = (None, (0.6, 2.03), (0.8, 1.83), (0.8, 2.03), (0.8, 2.1), (0.8, 2.15))
TARGET_SHARE = 0.8


def budgets_of(point, defaults: dict) -> dict:
    if point is None:
        return dict(defaults)
    return {'governor_torque_fraction': point[0], 'governor_heating_level': point[1]}


def label(budgets: dict) -> str:
    return (f'peak {budgets["governor_torque_fraction"]:.2f}, heating '
            f'{budgets["governor_heating_level"]:.2f}')


def run_case(name: str, args) -> dict:
    mass, friction, amplitude = CASES[name]
    out = args.out / name
    out.mkdir(parents=True, exist_ok=True)
    config = payload_config(out, mass, friction=friction)
    defaults = scenario.default_governor(config)
    offline = []
    earlier = {json.dumps(r['budgets'], sort_keys=True): r for r in args.earlier.get(name, [])}
    for point in GRID:
        budgets = budgets_of(point, defaults)
        r = earlier.get(json.dumps(budgets, sort_keys=True))
        if r is None:
            r = scenario.offline_run(config, amplitude, args.minutes, governor=True,
                                     budgets=budgets)
        r['budgets'], r['default'] = budgets, point is None
        offline.append(r)
        print(f'{name}: offline {label(budgets)}: trip {r["trip_s"]}, max '
              f'{r["max_temperature_c"]:.1f} C, {r["speed_m_s"] * 100:.2f} cm/s', flush=True)
    result = {'case': name, 'config': str(config), 'amplitude_deg': amplitude,
              'offline': offline, 'stack': []}
    if args.offline_only:
        return result
    scene = out / 'empty_scene.yaml'
    scene.write_text(scenario.EMPTY_SCENE)
    from fumsnake_gait.gait import preset
    period_s = 2.0 * math.pi / preset('sidewinding').omega_h_rad_s

    def stack(budgets: dict, tag: str) -> dict:
        folder = scenario.stack_run(tag, config, scene, amplitude, args.minutes, out,
                                    governor=True, budgets=budgets)
        r = scenario.evaluate(folder, period_s)
        row = {k: v for k, v in r.items() if k not in ('governor', 'run')}
        row['budgets'] = budgets
        print(f'{name}: stack {tag} ({label(budgets)}): {row["trips"]} trips, max '
              f'{row["max_temperature_c"]:.1f} C, {row["speed_m_s"] * 100:.2f} cm/s',
              flush=True)
        result['stack'].append(row)
        return row

    default_row = stack(defaults, 'defaults')
    default_offline = next(r for r in offline if r['default'])
    better = sorted((r for r in offline if r['trip_s'] is None and not r['default']
                     and r['speed_m_s'] > default_offline['speed_m_s']),
                    key=lambda r: -r['speed_m_s'])
    best = default_row if default_row['trips'] == 0 else None
    for k, r in enumerate(better[:args.confirm]):
        row = stack(r['budgets'], f'best{k + 1}')
        if row['trips'] == 0 and (best is None or row['speed_m_s'] > best['speed_m_s']):
            best = row
            break
    result['best'] = best
    result['share'] = (default_row['speed_m_s'] / best['speed_m_s']
                       if best is not None and default_row['trips'] == 0 else math.nan)
    result['pass'] = default_row['trips'] == 0 and result['share'] >= TARGET_SHARE
    return result


def table(results: list[dict]) -> str:
    lines = [f'{"case":<14} | {"run":<34} | {"trips":>5} | {"max T":>7} | {"speed":>10}']
    for res in results:
        for r in res['offline']:
            tag = 'offline ' + ('defaults ' if r['default'] else '') + label(r['budgets'])
            lines.append(f'{res["case"]:<14} | {tag:<34} | '
                         f'{"1" if r["trip_s"] is not None else "0":>5} | '
                         f'{r["max_temperature_c"]:5.1f} C | {r["speed_m_s"] * 100:6.2f} cm/s')
        for r in res['stack']:
            lines.append(f'{res["case"]:<14} | {"stack " + label(r["budgets"]):<34} | '
                         f'{r["trips"]:>5} | {r["max_temperature_c"]:5.1f} C | '
                         f'{r["speed_m_s"] * 100:6.2f} cm/s')
        if res['stack']:
            lines.append(f'{res["case"]:<14} | defaults: {res["share"]:.0%} of the best on the '
                         f'stack, {"PASS" if res["pass"] else "FAIL"}')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=2.5)
    parser.add_argument('--case', action='append', choices=sorted(CASES))
    parser.add_argument('--confirm', type=int, default=2,
                        help='stack runs of the best offline settings that beat the defaults')
    parser.add_argument('--out', type=Path, default=REPO / 'runs' / 'governor_defaults')
    parser.add_argument('--offline-only', action='store_true')
    parser.add_argument('--offline-from', type=Path,
                        help="an earlier run's governor_defaults.json: its offline rows of the "
                             'same settings are taken instead of running them again')
    args = parser.parse_args(argv)
    args.earlier = {} if args.offline_from is None else {
        r['case']: r['offline'] for r in json.loads(args.offline_from.read_text())}
    args.out.mkdir(parents=True, exist_ok=True)
    results = [run_case(name, args) for name in (args.case or CASES)]
    text = table(results)
    print('\n' + text)
    (args.out / 'governor_defaults.txt').write_text(text + '\n')
    (args.out / 'governor_defaults.json').write_text(json.dumps(results, indent=1,
                                                                default=str))
    if args.offline_only:
        return 0
    return 0 if all(r['pass'] for r in results) else 1


if __name__ == '__main__':
    raise SystemExit(main())

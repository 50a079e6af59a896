#!/usr/bin/env python3
"""The torque governor's scenario on the simulated robot (docs/dynamics.md, "The torque
governor"): a payload that makes the plain gait trip the servos' overheating alarm within two
minutes, the same run with the governor, and the best constant scale that avoids the trip.

1. **Sweep** (the plant alone, offline, deterministic: ``scripts/lib/governed_plant.py``): the
   gait at constant amplitude scales for ``--minutes``; per scale, the first time a servo's
   winding passes the RX-64's 80 C Temperature Limit (the overheating alarm) and the body's
   speed. The best constant scale is the largest without a trip. The same loop with the
   governor closed offline (its deterministic twin) is a row too.
2. **Plain** and 3. **governed**: the whole simulated robot (``scripts/stack.py``: plant, mock
   bus, mock link boards, the driver, the gait and dynamics nodes) for ``--minutes``, the
   governor off, then on; trips are the driver's alarm shutdowns (``driver_node: servo <id>``
   ``alarms``), temperatures the plant's (``plant: world``), speed from the plant's ground truth
   (the tail link, its displacement over each gait period).

The robot: ``fumsnake5.yaml`` with ``--mass`` kg per link (the robot carrying a payload spread
along its body; the model knows the mass), an empty floor, sidewinding (Eq. 21) at
``--amplitude`` degrees. Prints one table and writes ``governor_scenario.png`` (requested vs
running scale, the governor's predicted peak vs its budget per joint, the plant's temperatures)
into the output folder. About ``3 x minutes`` of wall time plus the sweep.

Usage: .venv/bin/python scripts/governor_scenario.py [--minutes 2] [--mass 1.5]
       [--amplitude 30] [--config ROBOT.yaml] [--out runs/governor] [--skip-sweep]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
import subprocess
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
from workspace import REPO, use_sources

use_sources()

import numpy as np  # noqa: E402
from robot_variants import payload_config  # noqa: E402

from fumsnake_description.robot_config import load_robot_config  # noqa: E402
import ros_env  # noqa: E402

ros_env.apply()   # discovery on this machine, a domain of its own (before rclpy is imported)

SWEEP_SCALES = (1.0, 0.9, 0.8, 0.75, 0.7, 0.65, 0.6, 0.5)
START_S = 3.0                     # speeds from here on: the gait node's 2 s ramp is over
EMPTY_SCENE = 'scene:\n  world:\n    start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0}\n'


def default_governor(config: Path) -> dict:
    """The stack's default governor budgets for this robot (governor.default_budget)."""
    from fumsnake_dynamics.governor import default_budget
    torque, heating = default_budget(load_robot_config(str(config)).servo_model)
    return {'governor_torque_fraction': torque, 'governor_heating_level': heating}


def offline_run(config: Path, amplitude_deg: float, minutes: float, *, scale: float = 1.0,
                governor: bool = False, budgets: dict | None = None) -> dict:
    """One run of the loop closed offline (scripts/lib/governed_plant.py); ``budgets``: the
    governor's settings (default: the stack's defaults)."""
    import governed_plant

    from fumsnake_dynamics.governor import GovernorSettings, scaled_params
    from fumsnake_gait.gait import preset

    robot = load_robot_config(str(config))
    request = dataclasses.replace(preset('sidewinding'),
                                  amplitude_h_rad=math.radians(amplitude_deg),
                                  amplitude_v_rad=math.radians(amplitude_deg))
    budgets = budgets or default_governor(config)
    settings = GovernorSettings(
        torque_fraction=budgets['governor_torque_fraction'],
        heating_level=budgets['governor_heating_level']) if governor else None
    run = governed_plant.run(robot, scaled_params(request, scale), minutes * 60.0,
                             settings=settings)
    period = 2.0 * math.pi / request.omega_h_rad_s
    return {'scale': scale, 'trip_s': run.first_trip_s,
            'max_temperature_c': float(run.temperature_c.max()),
            'speed_m_s': governed_plant.speed_m_s(run.t, run.tail_xy, period, START_S),
            'scale_changes': len(run.scale) - 1}


def sweep(config: Path, amplitude_deg: float, minutes: float) -> list[dict]:
    rows = []
    for scale in SWEEP_SCALES:
        rows.append(offline_run(config, amplitude_deg, minutes, scale=scale))
        r = rows[-1]
        print(f'sweep: scale {scale:.2f}: trip {r["trip_s"]}, max '
              f'{r["max_temperature_c"]:.1f} C, speed {r["speed_m_s"] * 100:.2f} cm/s',
              flush=True)
    return rows


def stack_run(name: str, config: Path, scene: Path, amplitude_deg: float, minutes: float,
              out: Path, *, governor: bool, budgets: dict | None = None) -> Path:
    """The whole simulated robot; the governor at the stack's defaults unless ``budgets``."""
    sets = [f'gait_node:amplitude_h_deg:={amplitude_deg}',
            f'gait_node:amplitude_v_deg:={amplitude_deg}',
            f'dynamics_node:governor_enabled:={"true" if governor else "false"}']
    sets += [f'dynamics_node:{k}:={v}' for k, v in (budgets or {}).items()]
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, str(REPO / 'scripts' / 'stack.py'), '--duration', str(minutes * 60.0),
           '--config', str(config), '--scene', str(scene), '--out', str(folder), '--quiet',
           '--without', 'camera_node', '--without', 'mock_camera']
    for s in sets:
        cmd += ['--set', s]
    print(f'{name}: {" ".join(cmd[1:])}', flush=True)
    result = subprocess.run(cmd, text=True, capture_output=True)
    runs = sorted(p for p in folder.iterdir() if p.is_dir())
    if not runs:
        raise SystemExit(f'{name}: stack.py wrote no run folder\n{result.stderr[-3000:]}')
    if result.returncode not in (0, 3):
        print(f'{name}: stack.py exited {result.returncode}\n{result.stderr[-3000:]}')
    return runs[-1]


def evaluate(run_dir: Path, period_s: float) -> dict:
    from fumsnake_runs.bag import read_run
    run = read_run(run_dir / 'bag', partial=True)
    alarms: dict[str, int] = {}
    temps: dict[str, float] = {}
    trip_t = None
    governor = []
    for d in run.diagnostics:
        if d.name.startswith('driver_node: servo'):
            count = int(float(d.values.get('alarms', 0)))
            if count > alarms.get(d.name, 0) and trip_t is None:
                trip_t = d.t
            alarms[d.name] = max(alarms.get(d.name, 0), count)
        elif d.name == 'plant: world':
            for k, v in d.values.items():
                if k.endswith('_temperature_c'):
                    temps[k] = max(temps.get(k, -math.inf), float(v))
        elif d.name == 'dynamics_node: governor':
            governor.append(d)
    import governed_plant
    odo = run.plant_odometry
    speed = governed_plant.speed_m_s(odo.t, odo.xy, period_s, odo.t[0] + START_S) \
        if odo is not None else math.nan
    return {'trips': sum(alarms.values()), 'first_trip_s': trip_t,
            'tripped': sorted(n.split('(')[-1].rstrip(')') for n, c in alarms.items() if c),
            'max_temperature_c': max(temps.values()) if temps else math.nan,
            'speed_m_s': speed, 'governor': governor, 'run': run, 'dir': str(run_dir)}


def plot(out: Path, governed: dict, plain: dict, joints, heating_level: float) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(10, 10), sharex=True)
    g = governed['governor']
    t = np.array([d.t for d in g])
    axes[0].plot(t, [1.0] * len(t), 'k--', label='requested')
    axes[0].step(t, [float(d.values['scale']) for d in g], where='post', label='running')
    axes[0].set_ylabel('amplitude scale')
    axes[0].legend()
    axes[0].set_title('torque governor on the simulated robot')
    for joint in joints:
        peak = [float(d.values.get(f'{joint}_predicted_peak_nm', math.nan)) for d in g]
        heat = [float(d.values.get(f'{joint}_measured_heating', math.nan)) for d in g]
        axes[1].plot(t, peak, label=joint)
        axes[2].plot(t, heat, label=joint)
    budget = [float(d.values.get(f'{joints[0]}_budget_nm', math.nan)) for d in g]
    axes[1].plot(t, budget, 'k--', label='budget')
    axes[1].set_ylabel('predicted peak, N m')
    axes[1].legend(ncol=5, fontsize=7)
    axes[2].axhline(heating_level, color='k', ls='--',
                    label='heating level')
    axes[2].set_ylabel('I2t heating (measured)')
    axes[2].set_xlabel('s')
    axes[2].legend(ncol=5, fontsize=7)
    path = out / 'governor_scenario.png'
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=2.0)
    parser.add_argument('--mass', type=float, default=1.5, help='kg per link (payload)')
    parser.add_argument('--amplitude', type=float, default=30.0, help='deg, both waves')
    parser.add_argument('--config', type=Path, help='robot config instead of the payload one '
                        '(e.g. a fitted one from identify)')
    parser.add_argument('--out', type=Path, default=REPO / 'runs' / 'governor')
    parser.add_argument('--skip-sweep', action='store_true')
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    config = args.config or payload_config(args.out, args.mass)
    scene = args.out / 'empty_scene.yaml'
    scene.write_text(EMPTY_SCENE)
    from fumsnake_gait.gait import preset
    period_s = 2.0 * math.pi / preset('sidewinding').omega_h_rad_s
    rows = [] if args.skip_sweep else sweep(config, args.amplitude, args.minutes)
    twin = offline_run(config, args.amplitude, args.minutes, governor=True)
    print(f'offline, governed: trip {twin["trip_s"]}, max {twin["max_temperature_c"]:.1f} C, '
          f'speed {twin["speed_m_s"] * 100:.2f} cm/s, {twin["scale_changes"]} scale changes',
          flush=True)
    plain = evaluate(stack_run('plain', config, scene, args.amplitude, args.minutes, args.out,
                               governor=False), period_s)
    governed = evaluate(stack_run('governed', config, scene, args.amplitude, args.minutes,
                                  args.out, governor=True), period_s)
    safe = [r for r in rows if r['trip_s'] is None]
    best = max(safe, key=lambda r: r['scale']) if safe else None
    budgets = default_governor(config)
    print(f'\ngovernor scenario: {config.name}, sidewinding at {args.amplitude:g} deg, '
          f'{args.minutes:g} min, governor at its defaults {budgets}')
    print(f'{"run":<34} | {"trips":>5} | {"first trip":>10} | {"max T":>7} | '
          f'{"speed":>10}')
    for r in rows:
        trip = f'{r["trip_s"]:.0f} s' if r['trip_s'] is not None else '-'
        print(f'{"sweep (plant only), scale " + format(r["scale"], ".2f"):<34} | '
              f'{"1" if r["trip_s"] is not None else "0":>5} | {trip:>10} | '
              f'{r["max_temperature_c"]:>5.1f} C | {r["speed_m_s"] * 100:>6.2f} cm/s')
    trip = f'{twin["trip_s"]:.0f} s' if twin['trip_s'] is not None else '-'
    print(f'{"offline twin, governor on":<34} | {"1" if twin["trip_s"] is not None else "0":>5} '
          f'| {trip:>10} | {twin["max_temperature_c"]:>5.1f} C | '
          f'{twin["speed_m_s"] * 100:>6.2f} cm/s')
    for name, r in (('whole stack, plain gait', plain), ('whole stack, governor on', governed)):
        trip = f'{r["first_trip_s"]:.0f} s' if r['first_trip_s'] is not None else '-'
        print(f'{name:<34} | {r["trips"]:>5} | {trip:>10} | {r["max_temperature_c"]:>5.1f} C | '
              f'{r["speed_m_s"] * 100:>6.2f} cm/s')
    rows_graded = [
        ('plain gait trips within the run', plain['trips'] > 0),
        ('governor: zero trips', governed['trips'] == 0)]
    if best is not None:
        ratio = governed['speed_m_s'] / best['speed_m_s']
        print(f'best constant scale without a trip: {best["scale"]:.2f} '
              f'({best["speed_m_s"] * 100:.2f} cm/s); governed speed = {ratio:.0%} of it')
        rows_graded.append(('governed speed >= 80 % of the best constant scale',
                            ratio >= 0.8))
    for name, ok in rows_graded:
        print(f'{name:<52} | {"PASS" if ok else "FAIL"}')
    joints = list(load_robot_config(str(config)).joint_names)
    print(f'plot: {plot(args.out, governed, plain, joints, budgets["governor_heating_level"])}')
    summary = {'config': str(config), 'sweep': rows, 'offline_governed': twin,
               'plain': {k: v for k, v in plain.items() if k not in ('governor', 'run')},
               'governed': {k: v for k, v in governed.items() if k not in ('governor', 'run')}}
    (args.out / 'governor_scenario.json').write_text(json.dumps(summary, indent=1))
    return 0 if all(ok for _, ok in rows_graded) else 1


if __name__ == '__main__':
    raise SystemExit(main())

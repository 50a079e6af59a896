"""The dynamics model against the plant on one gait: per-joint peak and RMS torque, residual.

    .venv/bin/python scripts/model_vs_plant.py [--config paper_sim.yaml] [--duration 10]

Runs ``simulate`` (the paper's Gibbs-Appell model, its spring-damper ground and viscous
friction, joints exactly on Eq. 20) and ``run_plant`` (MuJoCo: rigid shells on a Coulomb
floor, the servos following Eq. 20 as driver_node commands them) from the installed
executables (a colcon build into .ws/), both from a settled start at the gait's t = 0 pose,
and prints a markdown table for docs/dynamics.md ("The model against the plant"). Statistics
over [T, duration], T one gait period, as docs/dynamics.md Sect. 8.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from workspace import REPO, Install, colcon_build


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


def compare(install: Install, config: str, duration_s: float, gait: str) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        model_csv, plant_csv = Path(tmp) / 'model.csv', Path(tmp) / 'plant.csv'
        for exe, package, out in (('simulate', 'fumsnake_dynamics', model_csv),
                                  ('run_plant', 'fumsnake_sim', plant_csv)):
            extra = ['--no-progress'] if exe == 'simulate' else []
            subprocess.run([str(install.executable(package, exe)), '--config', config,
                            '--gait', gait, '--duration', str(duration_s), '--csv', str(out),
                            *extra], env=install.env(), check=True, capture_output=True,
                           timeout=600)
        model, plant = read_csv(model_csv), read_csv(plant_csv)
    install.use()
    from fumsnake_description.robot_config import load_robot_config
    from fumsnake_gait.gait import preset
    robot = load_robot_config(REPO / 'config' / config)
    omega = preset(gait).omega_h_rad_s
    period = 2 * math.pi / omega
    joints = robot.joint_names
    t = plant['t']
    window = t >= period
    lines = [f'**{robot.name}** ({robot.links.count} links, {robot.links.mass_kg} kg each), '
             f'`{gait}`, statistics over [{period:.2f} s, {duration_s:g} s]:', '',
             '| joint | model peak | plant peak | model RMS | plant RMS | residual RMS '
             '(plant - model) | plant / model RMS |',
             '|---|---:|---:|---:|---:|---:|---:|']
    rows = {}
    for name in joints:
        m = np.interp(t, model['t'], model[f'tau_{name}'])[window]
        p = plant[f'tau_{name}'][window]
        rows[name] = (np.abs(m).max(), np.abs(p).max(), np.sqrt(np.mean(m * m)),
                      np.sqrt(np.mean(p * p)), np.sqrt(np.mean((p - m) ** 2)))
        mp, pp, mr, pr, rr = rows[name]
        lines.append(f'| {name} | {mp:.3f} | {pp:.3f} | {mr:.3f} | {pr:.3f} | {rr:.3f} | '
                     f'{pr / mr:.1f}x |')

    def top(index):
        return ', '.join(sorted(joints, key=lambda n: -rows[n][index])[:3])

    model_tail = np.array([model['vsop_x'], model['vsop_y']]).T
    plant_tail = np.array([plant['tail_x'], plant['tail_y']]).T
    dm = model_tail[-1] - model_tail[0]
    dp = plant_tail[-1] - plant_tail[0]
    angle = math.degrees(math.atan2(dm[0] * dp[1] - dm[1] * dp[0], dm @ dp))
    lines += ['', f'- highest peaks: model {top(0)}; plant {top(1)}',
              f'- highest RMS: model {top(2)}; plant {top(3)}',
              f'- tail moved in {duration_s:g} s: model ({dm[0]:+.3f}, {dm[1]:+.3f}) m, '
              f'plant ({dp[0]:+.3f}, {dp[1]:+.3f}) m: speeds {np.linalg.norm(dm) / duration_s:.3f}'
              f' / {np.linalg.norm(dp) / duration_s:.3f} m/s, directions {angle:+.0f} deg apart']
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--config', action='append', help='robot config(s) (default: both)')
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--gait', default='sidewinding')
    args = parser.parse_args(argv)
    install = Install(colcon_build(REPO / '.ws'))
    for config in args.config or ['paper_sim.yaml', 'fumsnake5.yaml']:
        print(compare(install, config, args.duration, args.gait) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())

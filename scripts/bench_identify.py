#!/usr/bin/env python3
"""Benchmark of the identification: a 60 s recording fits in at most 60 s.

Records 60 s of Eq. 21 on the fumsnake5 plant offline (fumsnake_sim.offline_bag: the stack's
topics in a rosbag2), then times what ``identify`` does on it, reading the bag included:
the paper's viscous law and the Coulomb law (four constants each). Prints a table (figure |
measured | target | result).

Usage: .venv/bin/python scripts/bench_identify.py [--config fumsnake5.yaml] [--duration 60]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
from bench_table import Row, exit_code, report
import ros_env
from workspace import use_sources

ros_env.apply()
use_sources()

import numpy as np  # noqa: E402

from fumsnake_description.robot_config import load_robot_config  # noqa: E402
from fumsnake_dynamics.identification.bag_input import recording_from_run  # noqa: E402
from fumsnake_dynamics.identification.fit import FitSettings, fit  # noqa: E402
from fumsnake_dynamics.identification.recording import SensorNoise  # noqa: E402
from fumsnake_dynamics.model import SnakeModel  # noqa: E402
from fumsnake_gait.gait import preset  # noqa: E402
from fumsnake_gait.gait.wave import eq20  # noqa: E402
from fumsnake_runs.bag import read_run  # noqa: E402
from fumsnake_sim import offline_bag  # noqa: E402
from fumsnake_sim.plant import Plant  # noqa: E402

TARGET_FIT_S = 60.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--config', default='fumsnake5.yaml')
    parser.add_argument('--duration', type=float, default=60.0)
    args = parser.parse_args(argv)
    robot = load_robot_config(args.config)
    params = preset('sidewinding')
    n = robot.n_universal_joints
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'run'
        plant = Plant(robot, initial_joint_rad=np.asarray(eq20(params, n, 0.0).q))
        began = time.perf_counter()
        offline_bag.record(plant, lambda t: eq20(params, n, t), args.duration, bag)
        record_s = time.perf_counter() - began
        rows.append(Row.check(f'record {args.duration:g} s of plant as a bag',
                              f'{record_s:.1f} s', '(info)', None))
        model = SnakeModel.from_config(robot)
        noise = SensorNoise.for_robot(robot)
        for friction in ('viscous', 'coulomb'):
            began = time.perf_counter()
            recording = recording_from_run(read_run(bag), robot.joint_names, robot.link_names)
            result = fit(model, recording, noise, FitSettings(friction=friction))
            elapsed = time.perf_counter() - began
            print(f'{friction}: {result.iterations} iterations, {result.evaluations} replays, '
                  f'{elapsed:.1f} s', flush=True)
            rows.append(Row.check(f'fit a {args.duration:g} s bag ({friction}, 4 constants)',
                                  f'{elapsed:.1f} s', f'<= {TARGET_FIT_S:g} s',
                                  elapsed <= TARGET_FIT_S))
    report(rows, title=f'identification ({robot.name}, Eq. 21; machine: {os.cpu_count()} CPUs)')
    return exit_code(rows)


if __name__ == '__main__':
    sys.exit(main())

"""``run_plant``: the plant following a gait offline, as ``simulate`` runs the dynamics model.

    ros2 run fumsnake_sim run_plant --config paper_sim.yaml --duration 10 --csv plant.csv

The servos get what driver_node would write (goal and Moving Speed every 10 ms) for the gait's
Eq. 20 from ``t = 0`` (or the gait generator's smooth start with ``--ramp``), after the body
settles holding the ``t = 0`` pose. Writes a CSV with the same ``t`` and ``tau_<joint>`` columns
as ``simulate`` (N m, the torque each servo delivers), plus the measured joint angles and the
tail's position; prints the peak torques and how the body moved. Not a ROS node.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
import sys

import numpy as np

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import load_robot_config
from fumsnake_gait.gait import GaitError, validate_params
from fumsnake_gait.gait.cli import add_gait_arguments, gait_from_args
from fumsnake_gait.gait.generator import GaitGenerator, GeneratorSettings
from fumsnake_gait.gait.wave import eq20
from fumsnake_sim import offline, offline_bag
from fumsnake_sim.plant import Plant
from fumsnake_sim.scene_file import load_world_and_mounts


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='run_plant', description="The simulated robot's plant (MuJoCo) following a gait "
        'offline: the servos commanded as driver_node commands them.')
    parser.add_argument('--config', default='', help="robot config ('' = fumsnake5.yaml)")
    parser.add_argument('--scene', default='', help="scene file ('' = an empty floor)")
    parser.add_argument('--duration', type=float, default=10.0, help='gait time, s')
    parser.add_argument('--settle', type=float, default=2.0,
                        help="seconds the body rests holding the gait's t = 0 pose first")
    parser.add_argument('--ramp', action='store_true',
                        help="start from the straight pose with the gait generator's ramp "
                             '(as gait_node does) instead of Eq. 20 at once')
    add_gait_arguments(parser)
    parser.add_argument('--csv', type=Path, help='write t, tau_<joint>, q_<joint>, tail here')
    parser.add_argument('--bag', type=Path, help='record the run as a rosbag2 here (the '
                        "stack's topics: commands, /joint_states, load cells, ground truth, "
                        'diagnostics; see fumsnake_sim.offline_bag), e.g. for `identify`')
    parser.add_argument('--seed', type=int, default=0, help="the bag's sensor noise seed")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        robot = load_robot_config(args.config or None)
        params = gait_from_args(args)
        validate_params(params, joint_limit_rad=robot.joint_limit_rad,
                        max_speed_rad_s=robot.servo_model.no_load_speed_rad_s)
        world, mounts, reach = load_world_and_mounts(robot, args.scene, '')
    except (ConfigError, GaitError) as exc:
        print(f'run_plant: {exc}', file=sys.stderr)
        return 2
    n_uj = robot.n_universal_joints
    if args.ramp:
        generator = GaitGenerator(GeneratorSettings(n_uj, robot.joint_limit_rad,
                                                    robot.servo_model.no_load_speed_rad_s),
                                  params)
        generator.start(0.0)

        def source(t):
            return generator.command(t).sample
        initial = np.zeros(robot.n_joints)
    else:
        def source(t):
            return eq20(params, n_uj, t)
        initial = np.asarray(eq20(params, n_uj, 0.0).q)
    plant = Plant(robot, world=world, mounts=mounts, ir_max_range_m=reach,
                  initial_joint_rad=initial)
    if args.bag:
        if args.bag.exists():
            print(f'run_plant: {args.bag} exists', file=sys.stderr)
            return 2
        offline_bag.record(plant, source, args.duration, args.bag, settle_s=args.settle,
                           seed=args.seed)
        print(f'wrote {args.bag}')
        return 0
    result = offline.run(plant, source, args.duration, settle_s=args.settle)
    moved = result.tail_position_m[-1] - result.tail_position_m[0]
    print(f'robot {robot.name}: plant (MuJoCo) with {robot.n_joints} servos; gait {args.gait}; '
          f'{len(result.t)} commands of 10 ms after a {args.settle:g} s settle')
    print(f'tail moved (x, y, z) = ({moved[0]:+.3f}, {moved[1]:+.3f}, {moved[2]:+.3f}) m')
    for j, name in enumerate(robot.joint_names):
        print(f'  peak |tau_{name}| = {np.abs(result.torque_nm[:, j]).max():.4f} N m')
    if args.csv:
        with open(args.csv, 'w', newline='') as f:
            writer = csv.writer(f)
            writer.writerow(['t'] + [f'tau_{n}' for n in robot.joint_names]
                            + [f'q_{n}' for n in robot.joint_names]
                            + ['tail_x', 'tail_y', 'tail_z'])
            for k in range(len(result.t)):
                writer.writerow([f'{result.t[k]:.6f}']
                                + [f'{v:.9g}' for v in result.torque_nm[k]]
                                + [f'{v:.9g}' for v in result.position_rad[k]]
                                + [f'{v:.9g}' for v in result.tail_position_m[k]])
        print(f'wrote {args.csv}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""``simulate``: the paper's Sect. 4 experiment (or any gait on any robot) from the command line.

    ros2 run fumsnake_dynamics simulate --config config/paper_sim.yaml --duration 10 \
        --dt 0.001 --csv out.csv --plot fig5.png

Writes a CSV (``t``, the VSOP coordinates, one ``tau_<joint>`` column per joint in N m) and a
PNG laid out like the paper's Fig. 5 (one torque panel per joint, horizontal | vertical, one row
per universal joint). Not a ROS node: it only uses the pure model core.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
import sys

import numpy as np

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.model import Dynamics, DynamicsError, SnakeModel
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_gait.gait import GaitError, validate_params
from fumsnake_gait.gait.cli import add_gait_arguments, gait_from_args

#: CSV column names of the VSOP coordinates, in CSV order, with the coordinate index they show.
CSV_VSOP_COLUMNS = (('vsop_x', 2), ('vsop_y', 1), ('vsop_z', 0), ('vsop_yaw', 3),
                    ('vsop_roll', 4), ('vsop_pitch', 5))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='simulate',
        description='Simulate the Gibbs-Appell model following a gait (mixed inverse dynamics: '
                    'the joints follow Eq. 20, the VSOP is integrated, joint torques are '
                    'computed from Eq. 19).')
    parser.add_argument('--config', default='',
                        help="robot config: a path or a file name in the installed config "
                             "folder (default '' = fumsnake5.yaml)")
    parser.add_argument('--duration', type=float, default=10.0, help='simulated time, s')
    parser.add_argument('--dt', type=float, default=sim.DEFAULT_DT_S,
                        help='RK4 step, s (default 0.001)')
    parser.add_argument('--csv', type=Path, help='write t, VSOP coordinates and torques here')
    parser.add_argument('--plot', type=Path, help='write a Fig. 5-style torque plot (PNG) here')
    add_gait_arguments(parser)
    parser.add_argument('--settle', type=float, default=sim.DEFAULT_SETTLE_S,
                        help='seconds the body settles on the ground with the joints held at '
                             "the gait's t = 0 pose before the gait starts (default 3)")
    parser.add_argument('--start', choices=('settled', 'unsettled'), default='settled',
                        help='settled (default): start from rest on the ground; unsettled: '
                             'start with the t = 0 pose just touching the ground, tail link '
                             'level, nothing settled (a physically inconsistent start)')
    parser.add_argument('--normal-force', choices=('clamped', 'literal'), default='clamped',
                        help='Eq. 5 reading: clamped (default) keeps N >= 0; literal lets the '
                             'damper pull (N < 0) as the formula is printed')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def write_csv(path: Path, model: SnakeModel, trajectory) -> None:
    with path.open('w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(['t'] + [name for name, _ in CSV_VSOP_COLUMNS]
                        + [f'tau_{name}' for name in model.joint_names])
        index = [i for _, i in CSV_VSOP_COLUMNS]
        vsop = trajectory.paper_vsop()
        for k in range(len(trajectory.t)):
            writer.writerow([f'{trajectory.t[k]:.6f}']
                            + [f'{v:.9g}' for v in vsop[k, index]]
                            + [f'{v:.9g}' for v in trajectory.tau[k]])


def write_plot(path: Path, model: SnakeModel, trajectory, title: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    rows = model.n_links - 1
    fig, axes = plt.subplots(rows, 2, figsize=(10, 2.1 * rows + 0.8), sharex=True,
                             squeeze=False)
    letters = 'abcdefghijklmnopqrstuvwxyz'
    for k, name in enumerate(model.joint_names):
        ax = axes[k // 2, k % 2]
        ax.plot(trajectory.t, trajectory.tau[:, k], linewidth=0.8)
        kind = 'horizontal' if name.endswith('_h') else 'vertical'
        label = letters[k] if k < len(letters) else str(k)
        ax.set_title(f'({label}) {kind} joint #{k // 2 + 1} ({name})', fontsize=9)
        ax.set_ylabel('torque (N m)', fontsize=8)
        ax.grid(True, linewidth=0.3)
        ax.tick_params(labelsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time (s)', fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = load_robot_config(args.config)
        params = gait_from_args(args)
        validate_params(params, joint_limit_rad=config.joint_limit_rad,
                        max_speed_rad_s=config.servo_model.no_load_speed_rad_s)
        if not (math.isfinite(args.duration) and args.duration > 0.0):
            raise ValueError(f'--duration must be > 0, got {args.duration}')
        if not (math.isfinite(args.dt) and 0.0 < args.dt <= args.duration):
            raise ValueError(f'--dt must be in (0, duration], got {args.dt}')
        if not (math.isfinite(args.settle) and args.settle >= 0.0):
            raise ValueError(f'--settle must be >= 0, got {args.settle}')
    except (ConfigError, GaitError, ValueError) as exc:
        print(f'simulate: error: {exc}', file=sys.stderr)
        return 2
    model = SnakeModel.from_config(config, clamp_normal=args.normal_force == 'clamped')
    dyn = Dynamics(model)
    source = Eq20Trajectory(params, model.n_links - 1)
    q0 = source.sample(np.array([0.0]))[0][0]
    n_steps = max(1, int(round(args.duration / args.dt)))
    try:
        if args.start == 'settled' and args.settle > 0.0:
            settled = sim.settle(dyn, q0, duration_s=args.settle, dt_s=args.dt)
            if settled.residual_rate > sim.SETTLED_RATE:
                print(f'simulate: warning: the body has not come to rest after {args.settle:g} s '
                      f'of settling (largest VSOP rate {settled.residual_rate:.3g}); '
                      f'a longer --settle gives a cleaner start', file=sys.stderr)
            state = settled.state
        else:
            vsop = sim.resting_on_ground(dyn, q0)
            state = sim.ModelState(0.0, np.concatenate((vsop, q0)), np.zeros(model.n_dof),
                                   np.zeros(model.n_joints))
        bar = None
        if not args.no_progress:
            from tqdm import tqdm
            bar = tqdm(total=n_steps, unit='step', file=sys.stderr, desc='simulate')

        def progress(done: int) -> None:
            bar.update(done - bar.n)

        trajectory = sim.run(dyn, state, source, duration_s=args.duration, dt_s=args.dt,
                             progress=progress if bar is not None else None)
        if bar is not None:
            bar.close()
    except DynamicsError as exc:
        print(f'simulate: model error: {exc}', file=sys.stderr)
        return 1
    peaks = np.max(np.abs(trajectory.tau), axis=0)
    print(f'robot {config.name}: {model.n_links} links, {model.n_dof} DOF; gait {args.gait}; '
          f'{n_steps} RK4 steps of {args.dt:g} s')
    moved = trajectory.vsop[-1, [2, 1, 0]] - trajectory.vsop[0, [2, 1, 0]]
    print(f'tail moved (x, y, z) = ({moved[0]:+.3f}, {moved[1]:+.3f}, {moved[2]:+.3f}) m')
    for name, peak in zip(model.joint_names, peaks, strict=True):
        print(f'  peak |tau_{name}| = {peak:.4f} N m')
    if args.csv is not None:
        write_csv(args.csv, model, trajectory)
    if args.plot is not None:
        write_plot(args.plot, model, trajectory,
                   f'{config.name}: joint torques, gait {args.gait} ({args.start} start)')
    return 0


if __name__ == '__main__':
    sys.exit(main())

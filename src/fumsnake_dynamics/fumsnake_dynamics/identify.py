"""``ros2 run fumsnake_dynamics identify BAG``: fit the model's ground to a recorded run.

    identify BAG [--config fumsnake5.yaml] [--out fitted.yaml] [--friction viscous|coulomb|both]

Replays the bag's commands (``/fumsnake/joint_commands``) through the compiled model and fits
the ground constants (k, d and C_t, C_n for viscous friction; mu_t, mu_n for Coulomb; all six
for both) to the measured joint efforts (``/joint_states``), the load cells' contact wrenches
(``/fumsnake/<link>/contact_wrench``) and, on the simulated robot, the plant's odometry, by
robust weighted least squares (docs/dynamics.md, "Identification"). Writes the robot config
with the fitted ``ground:`` section (``--out``, default ``<bag>_fitted.yaml``; the dynamics node
takes it as its ``robot_config``), a markdown report (``--report``, default beside ``--out``,
also printed) and a plot (``--plot``). Needs no ROS installation.

Exit status: 0 fitted; 2 nothing to fit (unreadable bag, missing topics, bad arguments);
4 the model cannot replay the commands.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
import sys

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import load_robot_config, resolve_config_path
from fumsnake_dynamics.identification.bag_input import recording_from_run
from fumsnake_dynamics.identification.errors import NotEnoughData, ReplayFailed
from fumsnake_dynamics.identification.fit import PARAMETERS, FitSettings, fit
from fumsnake_dynamics.identification.recording import SensorNoise
from fumsnake_dynamics.identification.report import fitted_config, format_report, plot
from fumsnake_dynamics.model import SnakeModel
from fumsnake_runs.bag import BagError, read_run

EXIT_NOTHING = 2
EXIT_REPLAY = 4


def build_parser() -> argparse.ArgumentParser:
    defaults = FitSettings()
    parser = argparse.ArgumentParser(prog='identify', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', type=Path, help='rosbag2 folder (MCAP or sqlite3)')
    parser.add_argument('--config', default='', help="robot config of the run and the fit's "
                        "start ('' = fumsnake5.yaml)")
    parser.add_argument('--out', type=Path, help='fitted robot config (default '
                        '<bag>_fitted.yaml)')
    parser.add_argument('--friction', choices=tuple(PARAMETERS), default=defaults.friction,
                        help="friction law to fit (default: the paper's viscous)")
    parser.add_argument('--report', type=Path, help='markdown report (default <out>.md)')
    parser.add_argument('--plot', type=Path, help='plot PNG (default <out>.png)')
    parser.add_argument('--no-plot', action='store_true')
    parser.add_argument('--sensors-config', default='',
                        help="link-board calibration for the load-cell noise ('' = "
                             'link_sensors.yaml when it fits the robot, else defaults)')
    parser.add_argument('--transient', type=float, default=defaults.transient_s,
                        help=f'seconds at the start left out (default {defaults.transient_s:g})')
    parser.add_argument('--no-normal', action='store_true', help='do not fit the load cells')
    parser.add_argument('--no-motion', action='store_true', help='do not fit the body motion')
    parser.add_argument('--no-truth-forces', action='store_true',
                        help="never use the plant's contact wrenches in place of load cells")
    parser.add_argument('--max-iterations', type=int, default=defaults.max_iterations)
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    return parser


def _sensors(robot, name: str):
    try:
        from fumsnake_sensors.calibration import load_link_sensors_config
    except ImportError:
        return None
    try:
        return load_link_sensors_config(name, robot)
    except (ValueError, OSError):
        if name:
            raise
        return None


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        robot = load_robot_config(args.config or None)
        config_path = resolve_config_path(args.config or robot.source)
        noise = SensorNoise.for_robot(robot, _sensors(robot, args.sensors_config))
        run = read_run(args.bag, partial=True)
        recording = recording_from_run(run, robot.joint_names, robot.link_names,
                                       truth_forces=not args.no_truth_forces)
    except (ConfigError, BagError, NotEnoughData, ValueError) as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return EXIT_NOTHING
    settings = replace(FitSettings(), friction=args.friction, transient_s=args.transient,
                       use_normal=not args.no_normal, use_motion=not args.no_motion,
                       max_iterations=args.max_iterations)

    def progress(iteration, cost, values):
        if not args.quiet:
            text = ', '.join(f'{k} {v:.4g}' for k, v in values.items())
            print(f'identify: iteration {iteration}: cost {cost:.5g}: {text}', file=sys.stderr)

    try:
        result = fit(SnakeModel.from_config(robot), recording, noise, settings,
                     progress=progress)
    except NotEnoughData as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return EXIT_NOTHING
    except ReplayFailed as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return EXIT_REPLAY
    out = args.out or args.bag.with_name(args.bag.name + '_fitted.yaml')
    text, _ = fitted_config(config_path, result)
    report = format_report(result, recording, noise, joint_names=robot.joint_names,
                           title=str(args.bag))
    out.write_text(text)
    report_path = args.report or out.with_suffix('.md')
    report_path.write_text(report)
    written = [out, report_path]
    if not args.no_plot:
        written.append(plot(result, recording, args.plot or out.with_suffix('.png'),
                            joint_names=robot.joint_names))
    print(report, end='')
    print('wrote ' + ', '.join(str(p) for p in written))
    return 0


if __name__ == '__main__':
    sys.exit(main())

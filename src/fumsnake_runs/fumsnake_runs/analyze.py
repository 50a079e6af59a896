"""``ros2 run fumsnake_dynamics analyze BAG`` (or ``ros2 run fumsnake_runs analyze BAG``):
plots and a text summary of a recorded run.

Works on a bag from the robot (``ros2 bag record``) or from the simulated robot. Writes, into
``--out`` (default: ``<bag>_analysis`` beside the bag): ``summary.txt`` (also printed),
``summary.json`` (the same figures, machine-readable), ``tracking.png`` (commanded vs measured
joint angles), ``effort.png`` (predicted vs measured effort) and ``risk.png`` (risk flags and
every other diagnostic status over time). Needs no ROS installation (rosbags, numpy,
matplotlib).

With ``--goals GOALS.jsonl --config ROBOT.yaml`` (the mock bus's goal-write file and the robot
config of the run: a run folder's ``goals.jsonl`` and ``robot.yaml``) the summary ends with the
mock bus's ground truth: the goal writes and the largest |joint goal| each servo was sent
(``fumsnake_driver.mock.ground_truth``), also under ``mock_bus_ground_truth`` in summary.json.
It is written even when the bag is unreadable: summary.txt then holds the error and it.

A bag whose recorder died (no metadata.yaml, no MCAP summary) or whose file is damaged is read
up to and around the damage: the summary's "Bag" section and one line on stderr say what was
read and what was lost, and everything readable is analysed.

Exit status: 0 the whole bag was read; 3 partial analysis (the bag was not closed or is
damaged: see stderr); 2 nothing to analyse (not a rosbag2, not one message readable, or bad
arguments).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from fumsnake_description.errors import ConfigError
from fumsnake_runs.bag import BagError, read_run
from fumsnake_runs.figures import summarize, summary_text
from fumsnake_runs.plots import plot_effort, plot_risk, plot_tracking

#: Exit status of a partial analysis (a bag that was not closed, or is damaged).
EXIT_PARTIAL = 3
#: Exit status when there is nothing to analyse.
EXIT_UNREADABLE = 2


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='analyze', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', type=Path, help='rosbag2 folder (MCAP or sqlite3)')
    parser.add_argument('--out', type=Path, default=None, help='output folder')
    parser.add_argument('--no-plots', action='store_true', help='no figures: the summary only')
    parser.add_argument('--goals', type=Path, default=None,
                        help="the mock bus's goal-write file (needs --config)")
    parser.add_argument('--config', type=Path, default=None,
                        help='the robot config the run used (with --goals)')
    args = parser.parse_args(argv)
    if (args.goals is None) != (args.config is None):
        parser.error('--goals and --config go together')
    out = args.out or args.bag.with_name(args.bag.name + '_analysis')
    try:
        truth = ground_truth(args.goals, args.config)
    except (ConfigError, OSError, ValueError) as exc:
        print(f'analyze: the ground truth: {exc}', file=sys.stderr)
        return EXIT_UNREADABLE
    try:
        run = read_run(args.bag, partial=True)
    except BagError as exc:
        print(f'analyze: {exc}', file=sys.stderr)
        if truth is not None and _writable(out):
            text = f'Analysis of {args.bag} failed:\n{exc}\n\n{truth[0]}'
            (out / 'summary.txt').write_text(text)
            print(text, end='')
        return EXIT_UNREADABLE
    if not _writable(out):
        return EXIT_UNREADABLE
    summary = summarize(run)
    text = summary_text(summary)
    if truth is not None:
        text += '\n' + truth[0]
        summary['mock_bus_ground_truth'] = truth[1]
    (out / 'summary.txt').write_text(text)
    (out / 'summary.json').write_text(json.dumps(summary, indent=1, default=float))
    written = [out / 'summary.txt', out / 'summary.json']
    if not args.no_plots:
        for plot, name in ((plot_tracking, 'tracking.png'), (plot_effort, 'effort.png'),
                           (plot_risk, 'risk.png')):
            path = plot(run, out / name)
            if path is not None:
                written.append(path)
    print(text, end='')
    print('wrote ' + ', '.join(str(p) for p in written))
    if not run.recovery.complete:
        print(f'analyze: {run.recovery.error_line(run.t0_ns)}', file=sys.stderr)
        return EXIT_PARTIAL
    return 0


def ground_truth(goals: Path | None, config: Path | None) -> tuple[str, dict] | None:
    """The summary's ground-truth section and its figures, from the goal-write file and the
    robot config; None without ``--goals``. A missing goal file: no goal writes."""
    if goals is None:
        return None
    from fumsnake_description.robot_config import load_robot_config
    from fumsnake_driver.mock.ground_truth import read_goal_writes, summary_text, tally_of

    robot = load_robot_config(str(config))
    tally = tally_of(read_goal_writes(goals), robot)
    return summary_text(tally, robot), tally.summary()


def _writable(out: Path) -> bool:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f'analyze: cannot write into {out}: {exc.strerror}', file=sys.stderr)
        return False
    return True


if __name__ == '__main__':
    sys.exit(main())

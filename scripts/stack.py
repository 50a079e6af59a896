"""The simulated FUM-Snake 5: the whole stack on mock hardware, recorded and analysed.

Run through ``scripts/run_sim`` (which sets up the venv and keeps ROS discovery on localhost).
It colcon-builds ``src/`` into ``.ws/``, starts the installed executables exactly as
``ros2 launch fumsnake_bringup sim.launch.py`` would (same parameter file,
``config/sim.params.yaml``): the plant (one MuJoCo world: the robot, its servos, the floor and
the bodies of ``config/sim_scene.yaml``), the dynamics node (the slowest to start), the mock
servo bus (Protocol 1.0 on a pty, wire timing; its servos' shafts are the plant's joints), the
mock link boards (load cells and IR from the plant) and the mock camera, then the robot's own
nodes (driver, link sensors, camera, gait). It records every topic to a rosbag2 (MCAP),
shows a live status line, and on exit (Ctrl-C or ``--duration``) writes into the run folder:
``bag/``, ``goals.jsonl`` (every goal register value the mock bus received), ``summary.txt``
and plots (``ros2 run fumsnake_dynamics analyze`` on the bag).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
from pathlib import Path
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

import ros_env
from workspace import REPO, Install, NodeProcess, colcon_build, wait_for, warm_up

#: The simulated robot, in start order: (package, executable). The plant first (the mocks wait
#: for its port), then the dynamics node, waited for: it needs nothing from the others and has
#: the longest start-up (numba, its compiled kernels, the model). Then the mocks, so the nodes
#: find their hardware at once. The same nodes as src/fumsnake_bringup/launch/robot.launch.py
#: (use_mock:=true).
SIM_NODES = (
    ('fumsnake_sim', 'plant'),
    ('fumsnake_dynamics', 'dynamics_node'),
    ('fumsnake_driver', 'mock_bus'),
    ('fumsnake_sensors', 'mock_link_boards'),
    ('fumsnake_sensors', 'mock_camera'),
    ('fumsnake_driver', 'driver_node'),
    ('fumsnake_sensors', 'link_sensors_node'),
    ('fumsnake_sensors', 'camera_node'),
    ('fumsnake_gait', 'gait_node'),
    ('robot_state_publisher', 'robot_state_publisher'),   # a stand-in: started first (below)
)
#: How long the stack's start waits for dynamics_node to come up (s; ~4 s on 2 idle cores).
DYNAMICS_START_TIMEOUT_S = 60.0
#: Development stand-ins (dev/) for nodes the robot has from apt: robot_state_publisher has no
#: PyPI wheel, a small Python publisher of the same TF runs in its place here.
DEV_COMMANDS = {
    'robot_state_publisher': [sys.executable,
                              REPO / 'dev' / 'robot_state_publisher' / 'robot_state_publisher.py'],
}
#: Nodes of the robot side (they run on the ARM board; the memory budget is for these).
ROBOT_SIDE = ('driver_node', 'link_sensors_node', 'camera_node', 'gait_node')


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog='run_sim', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=0.0,
                        help='stop after this many seconds (default: run until Ctrl-C)')
    parser.add_argument('--config', default='fumsnake5.yaml', help='robot config file or name')
    parser.add_argument('--gait', default='sidewinding', help='gait preset')
    parser.add_argument('--scene', default='sim_scene.yaml',
                        help="scene file or name: the plant's bodies and the boards' noise "
                             '(default: %(default)s)')
    parser.add_argument('--without', action='append', default=[], metavar='NODE',
                        choices=('dynamics_node', 'camera_node', 'mock_camera', 'plant'),
                        help='leave a node out: dynamics_node (the plant alone behind the '
                             'mocks), plant (the mocks on their own: first-order servos under '
                             "a gravity-only load, the boards on the scene's script)")
    parser.add_argument('--out', type=Path, default=REPO / 'runs',
                        help='parent folder of the run folder (default: %(default)s)')
    parser.add_argument('--install', type=Path, default=None,
                        help='a colcon install folder to run (default: build src/ into .ws/); '
                             'its compiled kernels are warmed once per install')
    parser.add_argument('--no-record', action='store_true', help='no bag, no analysis')
    parser.add_argument('--no-plots', action='store_true',
                        help="the analysis without its figures (summary.txt only; its plots "
                             "take 4-5 s of a 20 s run's analysis)")
    parser.add_argument('--quiet', action='store_true', help='no live status line')
    parser.add_argument('--set', action='append', default=[], metavar='NODE:NAME:=VALUE',
                        help='extra parameter for one node, e.g. mock_bus:stuck_ids:=[4]')
    return parser.parse_args(argv)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def node_parameters(args, run_dir: Path, install: Install) -> dict[str, dict]:
    """Per-node overrides on top of config/sim.params.yaml: this run's ports and files."""
    share = install.package_prefix('fumsnake_description') / 'share' / 'fumsnake_description'
    servo_port, boards_port = run_dir / 'servo_bus', run_dir / 'link_boards'
    from fumsnake_nodekit.plant_port import default_port_path
    plant_port = default_port_path(f'fumsnake_plant_{os.getpid()}')
    camera_port = free_tcp_port()
    scene = Path(args.scene) if Path(args.scene).is_file() else share / 'config' / args.scene
    params = {exe: {'robot_config': args.config} for _, exe in SIM_NODES}
    if 'plant' in args.without:
        plant_port = ''       # the mocks on their own (sim.params.yaml names the shared port)
    else:
        params['plant'].update(port=plant_port, scene=scene)
    params['mock_bus'].update(port=servo_port, ground_truth_path=run_dir / 'goals.jsonl',
                              plant_port=plant_port)
    params['driver_node'].update(port=servo_port)
    params['mock_link_boards'].update(port_link=boards_port, scene=scene, plant_port=plant_port)
    params['link_sensors_node'].update(port=boards_port)
    params['mock_camera'].update(port=camera_port)
    params['camera_node'].update(url=f'http://127.0.0.1:{camera_port}/stream')
    params['gait_node'].update(gait=args.gait)
    from fumsnake_description.urdf import robot_urdf
    robot_file = Path(args.config) if Path(args.config).is_file() else \
        share / 'config' / args.config
    params['robot_state_publisher'] = {'robot_description': Verbatim(robot_urdf(
        robot_file, share / 'config' / 'link_sensors.yaml'))}
    for item in args.set:
        node, _, assignment = item.partition(':')
        name, _, value = assignment.partition(':=')
        if node not in params or not name or not value:
            raise SystemExit(f'sim: bad --set {item!r} (NODE:NAME:=VALUE, NODE one of '
                             f'{sorted(params)})')
        params[node][name] = value
    running = {exe for _, exe in sim_nodes(args)}
    return {exe: values for exe, values in params.items() if exe in running}


def start_stack(install: Install, args, run_dir: Path) -> list[NodeProcess]:
    """Start every node with the shipped sim.params.yaml, then this run's own parameter file.

    The run's values go in a second file under each node's name: ROS gives a node-specific
    entry precedence over ``-p`` (a ``/**`` entry), and a later file over an earlier one.
    """
    share = install.package_prefix('fumsnake_description') / 'share' / 'fumsnake_description'
    overrides = node_parameters(args, run_dir, install)
    dev_params = {exe: overrides.pop(exe) for exe in DEV_COMMANDS}
    run_params = run_dir / 'run.params.yaml'
    run_params.write_text(yaml.safe_dump(
        {exe: {'ros__parameters': {k: _param_value(v) for k, v in values.items()}}
         for exe, values in overrides.items()}, sort_keys=False))
    files = ['--params-file', str(share / 'config' / 'sim.params.yaml'),
             '--params-file', str(run_params)]
    nodes = []
    # the stand-ins first, with their own parameter file: their start-up then overlaps the
    # plant's, not the mock bus's (whose serving process has 5 s to start)
    for exe, command in DEV_COMMANDS.items():
        own = run_dir / f'{exe}.params.yaml'
        own.write_text(yaml.safe_dump({exe: {'ros__parameters': {
            k: _param_value(v) for k, v in dev_params[exe].items()}}}, sort_keys=False))
        nodes.append(NodeProcess(install, '', exe, log_dir=run_dir / 'logs', command=command,
                                 args=['--ros-args', '--params-file', str(own)]))
    for package, exe in sim_nodes(args):
        if exe in DEV_COMMANDS:
            continue
        if exe in ('mock_bus', 'mock_link_boards') and 'plant' in overrides:
            # they attach to its port (the plant and the dynamics node start side by side)
            wait_for(plant_port_path(overrides).exists, 30.0)
        nodes.append(NodeProcess(install, package, exe, log_dir=run_dir / 'logs',
                                 args=['--ros-args', *files]))
        if exe in ('mock_bus', 'mock_link_boards'):
            time.sleep(0.3)  # let the pty symlinks appear before their clients start
        if exe == 'dynamics_node':
            # up before the others start: its start-up (numba, the compiled kernels, the
            # model) needs ~4 s of a core, and among eight starting nodes beside the running
            # plant and bus (nice -10) it got a ninth of what is left: up ~25 s late, its
            # streams missing from a 20 s run. Its first log line ends its construction.
            wait_for(functools.partial(_logged_or_gone, nodes[-1], f'[{exe}]'),
                     DYNAMICS_START_TIMEOUT_S)
    return nodes


def _logged_or_gone(node: NodeProcess, text: str) -> bool:
    return text in node.output() or not node.alive()


#: The order the stack stops in, a wave at a time (each wave's nodes together): the robot's
#: nodes first, then the mocks and the model, the plant last: the driver never sees its bus
#: vanish, nor a mock its plant.
STOP_WAVES = (set(ROBOT_SIDE) | set(DEV_COMMANDS),
              {'mock_bus', 'mock_link_boards', 'mock_camera', 'dynamics_node'},
              {'plant'})


#: How much of a failed node's log a run prints at its end.
LOG_TAIL_CHARS = 4000


def stop_stack(nodes: list[NodeProcess]) -> dict[str, int | None]:
    """Stop ``nodes`` by :data:`STOP_WAVES` (SIGINT to a wave's nodes at once, then wait for
    each); returns every node's exit code."""
    codes = {}
    waves = [[n for n in nodes if n.name in wave] for wave in STOP_WAVES]
    waves.append([n for n in nodes if not any(n.name in wave for wave in STOP_WAVES)])
    for wave in waves:
        for node in wave:
            node.interrupt()
        codes.update({node.name: node.stop() for node in wave})
    return codes


def run_parameters(run_dir: Path) -> dict:
    """This run's own parameters (run.params.yaml) by node."""
    data = yaml.safe_load((run_dir / 'run.params.yaml').read_text())
    return {node: section['ros__parameters'] for node, section in data.items()}


def sim_nodes(args) -> tuple[tuple[str, str], ...]:
    """:data:`SIM_NODES` without the ones ``--without`` leaves out."""
    return tuple((package, exe) for package, exe in SIM_NODES if exe not in args.without)


def plant_port_path(overrides: dict) -> Path:
    return Path(overrides['plant']['port'])


class Verbatim(str):
    """A string parameter passed on as it is (not parsed as YAML, as '--set' text is)."""


def _param_value(value):
    """A YAML-ready parameter value: paths as strings, '--set' text parsed as YAML."""
    if isinstance(value, (Path, Verbatim)):
        return str(value)
    if isinstance(value, str):
        parsed = yaml.safe_load(value)
        return parsed if parsed is not None else value
    return value


def main(argv=None) -> int:
    args = parse_args(argv)
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        print('sim: ROS_AUTOMATIC_DISCOVERY_RANGE must be LOCALHOST (use scripts/run_sim)',
              file=sys.stderr)
        return 2
    run_dir = args.out / time.strftime('%Y%m%d-%H%M%S')
    (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
    if args.install is not None:
        install = Install(args.install.resolve())
    else:
        print(f'sim: building the workspace (colcon) into {REPO / ".ws"} ...', file=sys.stderr)
        install = Install(colcon_build(REPO / '.ws'))
    # the installed packages: the recorder's bag writer, the robot config loader, the port
    install.use()
    share_config = install.package_prefix('fumsnake_description') / 'share' / \
        'fumsnake_description' / 'config'
    robot_file = Path(args.config) if Path(args.config).is_file() else share_config / args.config
    if not robot_file.is_file():
        print(f'sim: no robot config {args.config!r} (not a file, not in {share_config})',
              file=sys.stderr)
        return 2
    shutil.copy(robot_file, run_dir / 'robot.yaml')  # the run folder says what robot it was
    # the stack's Fast DDS profile as robot.launch.py sets it (FASTRTPS_DEFAULT_PROFILES_FILE,
    # unless set): reliable streams repair a lost sample within 0.1 s, not 3 s
    ros_env.apply(fastdds_profile=share_config / 'fastdds.xml')
    warm_up(install, args.config)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    nodes = start_stack(install, args, run_dir)
    print(f'sim: {len(nodes)} nodes up (ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")}); '
          f'run folder {run_dir}', file=sys.stderr)
    try:
        status = monitor(nodes, args, run_dir, stop)
    finally:
        codes = stop_stack(nodes)
        if 'plant' not in args.without:
            Path(run_parameters(run_dir)['plant']['port']).unlink(missing_ok=True)
    bad = {name: code for name, code in codes.items() if code not in (0, None)}
    if bad:
        print(f'sim: nodes exited with errors: {bad} (logs in {run_dir / "logs"})',
              file=sys.stderr)
        for node in nodes:   # the end of each failed node's log: why (a hang: its stacks)
            if node.name in bad:
                tail = node.output()[-LOG_TAIL_CHARS:]
                print(f'--- {node.name} (exit {bad[node.name]}), the end of its log:\n{tail}',
                      file=sys.stderr)
        status = status or 1
    if not args.no_record:
        status = finish(install, run_dir, plots=not args.no_plots) or status
    (run_dir / 'exit_codes.json').write_text(json.dumps(codes))
    return status


def monitor(nodes, args, run_dir: Path, stop: threading.Event) -> int:
    """Record every topic and print a status line a second until the duration or Ctrl-C."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from recorder import BagRecorder, RecordingError
    from status import StackStatus

    try:  # the recorder is a Python stand-in for ros2 bag: let it win when the CPUs are busy
        os.setpriority(os.PRIO_PROCESS, 0, -5)
    except PermissionError:
        pass
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node('sim_monitor')
    status = StackStatus(node)
    recorder = None if args.no_record else BagRecorder(node, run_dir / 'bag')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    next_print = start + 1.0
    result = 0
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if args.duration and now - start >= args.duration:
                break
            if now >= next_print:
                next_print = now + 1.0
                line = status.line(now - start)
                if not args.quiet:
                    print('\r' + line + ' ' * 4, end='', flush=True)
                (run_dir / 'status.txt').write_text(line + '\n')
            dead = [n for n in nodes if not n.alive()]
            if dead:
                print(f'\nsim: {dead[0].name} exited:\n{dead[0].output()[-3000:]}',
                      file=sys.stderr)
                result = 1
                break
    finally:
        if not args.quiet:
            print()
        if recorder is not None:
            failure = None
            try:
                counts = recorder.close()
            except RecordingError as exc:  # the bag stays as far as it was written
                counts, failure = dict(recorder.counts), str(exc)
                print(f'sim: {exc}', file=sys.stderr)
            (run_dir / 'recorded.json').write_text(json.dumps(
                {'counts': counts, 'skipped': recorder.skipped_types, 'failure': failure},
                indent=1))
        status.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return result


def finish(install: Install, run_dir: Path, *, plots: bool = True) -> int:
    """Analyse the bag with the installed ``analyze`` (its figures unless not ``plots``), with
    the mock bus's ground truth (``--goals``, ``--config``) at the end of the summary.

    A bag that is only partly readable (analyze's exit 3: the recorder did not close it, or
    part of it is damaged) is analysed as far as it reads, then reindexed into a standard bag
    (the original file kept as ``.orig``); the summary says what was recovered and what was
    lost, and the status is 3. With nothing to analyse, summary.txt holds analyze's error and
    the ground truth, and the status is 1. The ground truth is written either way.
    """
    from fumsnake_runs.analyze import EXIT_PARTIAL

    bag = run_dir / 'bag'
    result = subprocess.run(
        [str(install.executable('fumsnake_runs', 'analyze')), str(bag), '--out',
         str(run_dir), '--goals', str(run_dir / 'goals.jsonl'), '--config',
         str(run_dir / 'robot.yaml'), *(() if plots else ('--no-plots',))],
        env=install.env(), capture_output=True, text=True, timeout=300)
    status = 0
    if result.returncode == EXIT_PARTIAL:
        print(f'sim: the bag was only partly readable; analysed what was recovered:\n'
              f'{result.stderr}', file=sys.stderr)
        repaired = subprocess.run(
            [str(install.executable('fumsnake_runs', 'reindex')), str(bag)],
            env=install.env(), capture_output=True, text=True, timeout=300)
        said = (repaired.stdout.strip().splitlines() or [repaired.stderr.strip()])[-1]
        print(f'sim: reindex (exit {repaired.returncode}): {said}', file=sys.stderr)
        status = EXIT_PARTIAL
    elif result.returncode != 0:
        print(f'sim: analysis failed:\n{result.stderr}', file=sys.stderr)
        if not (run_dir / 'summary.txt').exists():  # analyze could not even write its error
            (run_dir / 'summary.txt').write_text(f'Analysis of {bag} failed:\n{result.stderr}')
        status = 1
    print(result.stdout, end='')
    return status


if __name__ == '__main__':
    sys.exit(main())

"""The simulated robot under a seeded fault schedule for ``--minutes N``; one table at the end.

Run through ``scripts/soak`` (the venv, ROS discovery on localhost). It starts the simulated
robot as ``scripts/stack.py`` does (same nodes, same parameter files, recorded to a bag), then
throws every fault switch of the mocks, overlapping (the schedule: scripts/lib/soak_schedule.py,
from ``--seed`` alone), through their parameter services; a rogue publisher on the command
topic; a burst of parameter sets; a SIGKILL of one robot-side node, which is restarted as
robot.launch.py's ``respawn`` does (any robot-side node that exits is). It watches
``/diagnostics`` and, after the run, reads the bag and the mock bus's goal writes and prints
per fault kind injected / detected / recovered (and how fast), goals beyond the joint limit on
the bus, unplanned exits, each stream's coverage outside its fault windows and every node's RSS
(scripts/lib/soak_eval.py). Exit status 0 when every bound holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
from pathlib import Path
import re
import signal
import sys
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import soak_eval
import soak_schedule

import stack
from workspace import REPO, Install, NodeProcess, colcon_build, warm_up

#: Nodes restarted when they exit (robot.launch.py: respawn=True), after RESPAWN_DELAY_S.
RESPAWNED = ('driver_node', 'link_sensors_node', 'camera_node', 'gait_node', 'dynamics_node')
#: robot.launch.py's RESPAWN_DELAY_S.
RESPAWN_DELAY_S = 2.0
#: Every node's RSS (with its children) is sampled this often, s.
RSS_PERIOD_S = 5.0
#: How long the end waits for the executor threads to leave their wait, s.
SPINNER_JOIN_S = 120.0
#: The longest an executor thread waits for work before it looks whether the end has come, s.
SPIN_WAIT_S = 0.1
#: Parameter sets in one burst (half to gait_node, half to driver_node).
BURST_SETS = 60
BURST_IN_FLIGHT = 4
#: A header stamp further than this from the receive time is not of the wall clock (sim time,
#: or zero), ns; its message's latency is not counted.
STAMP_TRUST_NS = 60_000_000_000


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--minutes', type=float, default=10.0,
                        help='length of the soak (default: %(default)s)')
    parser.add_argument('--seed', type=int, default=1, help='seed of the fault schedule')
    parser.add_argument('--kill', choices=soak_schedule.KILLABLE, default=None,
                        help='robot-side node to SIGKILL (default: chosen by the seed)')
    parser.add_argument('--out', type=Path, default=REPO / 'runs',
                        help='parent folder of the run folder (default: %(default)s)')
    parser.add_argument('--install', type=Path, default=None,
                        help='a colcon install folder to use (default: build into .ws/)')
    parser.add_argument('--schedule-only', action='store_true',
                        help='print the fault schedule and exit')
    parser.add_argument('--no-governor', action='store_true',
                        help="switch the dynamics node's torque governor off (default: on, as "
                             'on the robot)')
    parser.add_argument('--payload-kg', type=float, default=None,
                        help='kg per link: fumsnake5 carrying a payload spread along its body '
                             '(default: its own 0.8375 kg)')
    parser.add_argument('--scene', default='sim_scene.yaml',
                        help="the plant's scene (default: %(default)s: the wall and the crate)")
    parser.add_argument('--quiet', action='store_true', help='no live status line')
    return parser.parse_args(argv)


def robot_tables(install: Install):
    from fumsnake_description.robot_config import load_robot_config
    robot = load_robot_config(str(install.package_prefix('fumsnake_description') / 'share'
                                  / 'fumsnake_description' / 'config' / 'fumsnake5.yaml'))
    return robot, {s.id: s.joint for s in robot.servos}, list(robot.link_names)


def process_children() -> dict[int, list[int]]:
    """Parent PID -> child PIDs of every process (/proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                ppid = int(f.read().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    return children


def tree_rss_bytes(pid: int, children: dict[int, list[int]]) -> int:
    """RSS of ``pid`` and all its descendants, bytes; 0 when it is gone."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f'/proc/{p}/statm') as f:
                total += int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE')
        except (OSError, IndexError, ValueError):
            continue
        todo += children.get(p, [])
    return total


class Supervisor:
    """The stack's processes by name; restarts the respawned ones, records every exit."""

    def __init__(self, install: Install, nodes: list[NodeProcess], run_dir: Path, clock):
        self.install, self.run_dir, self.clock = install, run_dir, clock
        self.nodes = {Path(n.argv[0]).name: n for n in nodes}
        self.packages = {Path(n.argv[0]).name: Path(n.argv[0]).parent.name for n in nodes}
        self.starts = dict.fromkeys(self.nodes, 0)
        self.exits: list[soak_eval.NodeExit] = []
        self.planned: set[str] = set()
        self._restart_at: dict[str, float] = {}
        self.restarts: list[tuple[float, str]] = []   # (t_s, node) of every restart
        self.gone: set[str] = set()
        self.rss: dict[str, list[tuple[float, int, int]]] = {name: [] for name in self.nodes}

    @property
    def restarting(self) -> set[str]:
        return set(self._restart_at)

    def kill(self, name: str) -> bool:
        node = self.nodes[name]
        if not node.alive():
            return False
        self.planned.add(name)
        os.kill(node.proc.pid, signal.SIGKILL)   # the node alone, as a crash: not its group
        return True

    def poll(self) -> None:
        now = self.clock()
        for name, node in self.nodes.items():
            if name in self.gone:
                continue
            if name in self._restart_at:
                if time.monotonic() >= self._restart_at[name]:
                    self._restart(name)
                continue
            code = node.proc.poll()
            if code is None:
                continue
            self.exits.append(soak_eval.NodeExit(now, name, code, name in self.planned))
            self.planned.discard(name)
            print(f'\nsoak: {name} exited ({code}) at {now:.1f} s'
                  + (f'; restarting in {RESPAWN_DELAY_S:g} s' if name in RESPAWNED else ''),
                  file=sys.stderr)
            if name in RESPAWNED:
                self._restart_at[name] = time.monotonic() + RESPAWN_DELAY_S
            else:
                self.gone.add(name)   # the mocks and the plant are not respawned

    def _restart(self, name: str) -> None:
        del self._restart_at[name]
        old = self.nodes[name]
        old.stop()
        self.starts[name] += 1
        self.restarts.append((self.clock(), name))
        old.log_path.rename(old.log_path.with_suffix(f'.{self.starts[name]}.log'))
        self.nodes[name] = NodeProcess(self.install, self.packages[name], name,
                                       log_dir=old.log_path.parent, args=old.argv[1:])

    def sample_rss(self) -> None:
        now = self.clock()
        children = process_children()
        for name, node in list(self.nodes.items()):
            if node.alive():
                self.rss[name].append((now, self.starts[name],
                                       tree_rss_bytes(node.proc.pid, children)))

    def sample_rss_every(self, period_s: float, stop: threading.Event) -> None:
        while not stop.wait(period_s):
            self.sample_rss()

    def stop(self) -> dict[str, int | None]:
        """Stop every node; exit codes by node (None: its exit was recorded already: it
        waits for its restart, or it is gone)."""
        # robot nodes first, mocks and plant last (stack.STOP_WAVES): the driver never sees its
        # bus vanish
        done = set(self._restart_at) | self.gone
        codes = stack.stop_stack(list(self.nodes.values()))
        return {name: None if name in done else code for name, code in codes.items()}


class FaultThrower:
    """The soak's ROS side: parameter clients of the mocks and robot nodes, the rogue
    publisher, the burst; each fault's injection and clearing as an :class:`Injection`."""

    def __init__(self, node, rogue_node, supervisor: Supervisor, clock, robot):
        from rclpy.parameter_client import AsyncParameterClient

        self.node, self.rogue_node, self.supervisor, self.clock = (node, rogue_node,
                                                                    supervisor, clock)
        self.robot = robot
        self.clients = {name: AsyncParameterClient(node, name)
                        for name in ('mock_bus', 'mock_link_boards', 'mock_camera',
                                     'gait_node', 'driver_node')}
        self.records: dict[int, soak_eval.Injection] = {}
        self._pending: list[tuple[soak_eval.Injection, str, object]] = []
        self.rogue_payload: str | None = None   # read by the rogue's own timer
        self._burst: list = []

    def inject(self, fault) -> None:
        now = self.clock()
        inj = soak_eval.Injection(fault, now, math.inf)
        self.records[fault.index] = inj
        kind = fault.kind
        if kind.action == 'param':
            self._set(inj, kind.node, fault.inject)
        elif kind.action == 'kill':
            inj.took = self.supervisor.kill(kind.node)
            inj.cleared_s = now
        elif kind.action == 'rogue':
            self.rogue_payload = kind.payload
        elif kind.action == 'burst':
            self._start_burst(inj)

    def clear(self, fault) -> None:
        inj = self.records[fault.index]
        kind = fault.kind
        if kind.action == 'param':
            self._set(inj, kind.node, fault.clear, like=fault.inject)
        elif kind.action == 'rogue':
            self.rogue_payload = None
        if kind.action != 'kill':
            inj.cleared_s = self.clock()

    # -- parameters ----------------------------------------------------------------------------
    def _set(self, inj, node_name: str, values: dict, like: dict | None = None) -> None:
        """Set ``values`` on ``node_name``; an empty list takes its type from ``like``."""
        from rclpy.parameter import Parameter
        params = []
        for k, v in values.items():
            if v == [] and like:
                params.append(Parameter(k, Parameter.Type.from_parameter_value(like[k]), []))
            else:
                params.append(Parameter(k, value=v))
        future = self.clients[node_name].set_parameters(params)
        self._pending.append((inj, f'{node_name} {values}', future))

    def check_pending(self) -> None:
        """Results of parameter sets that came back: a refused or unanswered set (5 s) means
        the injection (or its clearing) did not take."""
        still = []
        for inj, what, future in self._pending:
            if future.done():
                response = future.result()
                results = [] if response is None else response.results
                if not results or not all(r.successful for r in results):
                    inj.took = False
                    reasons = [r.reason for r in results]
                    print(f'\nsoak: set {what} refused: {reasons}', file=sys.stderr)
            elif self.clock() - inj.injected_s > max(5.0, inj.cleared_s - inj.injected_s + 5.0):
                inj.took = False
                print(f'\nsoak: set {what} not answered', file=sys.stderr)
            else:
                still.append((inj, what, future))
        self._pending = still
        self._check_burst()

    # -- the rogue -----------------------------------------------------------------------------
    def start_rogue_timer(self) -> None:
        """The rogue's own 100 Hz timer: it creates, feeds and destroys the rogue's publisher
        as ``rogue_payload`` (set from the schedule) says, all on the rogue's executor thread
        (a publisher destroyed from another thread while its timer ran killed that thread)."""
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        from fumsnake_description import topics
        from fumsnake_nodekit.ros_node import STREAM_QOS

        names = list(self.robot.joint_names)
        state = {'payload': None, 'pub': None, 'step': 0}

        def tick():
            want = self.rogue_payload
            if want != state['payload'] and state['pub'] is not None:
                self.rogue_node.destroy_publisher(state['pub'])
                state['pub'] = None
            if want is not None and state['pub'] is None:
                state['pub'] = self.rogue_node.create_publisher(JointTrajectory,
                                                                topics.JOINT_COMMANDS,
                                                                STREAM_QOS)
            state['payload'] = want
            if want is None:
                return
            for _ in range(max(1, round(soak_schedule.ROGUE_RATE_HZ[want] / 100.0))):
                joints, positions = soak_schedule.rogue_command(
                    want, names, limit_rad=self.robot.joint_limit_rad, step=state['step'])
                state['step'] += 1
                msg = JointTrajectory(joint_names=joints)
                msg.points = [JointTrajectoryPoint(positions=positions,
                                                   velocities=[0.0] * len(positions))]
                state['pub'].publish(msg)

        self.rogue_node.create_timer(0.01, tick)

    # -- the burst -----------------------------------------------------------------------------
    def _start_burst(self, inj) -> None:
        """BURST_SETS parameter sets, BURST_IN_FLIGHT at a time per node (a service's request
        queue holds 10): gait_node's amplitude to its own value, to NaN and to 1e6 deg (the
        last two to be refused); driver_node's read-only command_timeout_s (refused)."""
        from rclpy.parameter import Parameter

        from fumsnake_gait.gait.presets import preset_degrees
        amplitude = preset_degrees('sidewinding')['amplitude_h_deg']
        todo = []
        for i in range(BURST_SETS):
            if i % 2:
                value = (amplitude, math.nan, 1e6)[(i // 2) % 3]
                todo.append(('gait_node', value != amplitude,
                             Parameter('amplitude_h_deg', value=value)))
            else:
                todo.append(('driver_node', True, Parameter('command_timeout_s', value=0.25)))
        self._burst.append((inj, todo, []))
        inj.detail = {'sent': 0, 'answered': 0, 'refused': 0, 'wrongly_handled': 0,
                      'all_answered': False}
        self._check_burst()

    def note_restarts(self, restarts: list[tuple[float, str]]) -> None:
        """A killed node has recovered only with reports of its new process: recovery of a
        kill counts from its restart."""
        for inj in self.records.values():
            if inj.fault.kind.action == 'kill':
                later = [t for t, name in restarts
                         if name == inj.fault.kind.node and t >= inj.injected_s]
                inj.detail['restarted_s'] = later[0] if later else None
                inj.recover_after_s = later[0] if later else math.inf

    def _check_burst(self) -> None:
        for inj, todo, sent in self._burst:
            for node_name in ('gait_node', 'driver_node'):
                flying = sum(1 for n, _, f in sent if n == node_name and not f.done())
                for item in [t for t in todo if t[0] == node_name][:BURST_IN_FLIGHT - flying]:
                    todo.remove(item)
                    sent.append((node_name, item[1],
                                 self.clients[node_name].set_parameters([item[2]])))
            done = [(must_refuse, f.result()) for _, must_refuse, f in sent
                    if f.done() and f.result() is not None]
            refused = sum(not all(x.successful for x in r.results) for _, r in done)
            wrong = sum(all(x.successful for x in r.results) == must_refuse
                        for must_refuse, r in done)
            inj.detail.update(sent=len(sent), answered=len(done), refused=refused,
                              wrongly_handled=wrong,
                              all_answered=not todo and len(done) == len(sent) and not wrong)
            if wrong:
                inj.took = False


#: The statuses that must have reported before the schedule starts; those of MUST_BE_OK must
#: have reported OK (the others may still WARN about their rates on a loaded host).
READY_STATUSES = ('driver_node: bus', 'link_sensors_node: bus', 'camera_node: head camera',
                  'gait_node: gait', 'dynamics_node: model', 'mock_bus: bus',
                  'mock_link_boards: bus', 'mock_camera: server', 'plant: world')
MUST_BE_OK = ('driver_node: bus', 'link_sensors_node: bus', 'camera_node: head camera',
              'driver_node: servo *')
#: The schedule starts after this long whatever the stack says, s (the mocks' processes get
#: 120 s to start on a loaded host; each fault still waits until the stack can see it).
READY_TIMEOUT_S = 180.0


def wait_until_up(levels: dict, lock: threading.Lock, robot, stop: threading.Event) -> float:
    """Wait until every status of READY_STATUSES and every servo's has reported (those of
    MUST_BE_OK: OK), at most READY_TIMEOUT_S (then it says what is missing); returns the
    wait (s)."""
    from fnmatch import fnmatchcase

    want = set(READY_STATUSES) | {f'driver_node: servo {s.id} ({s.joint})' for s in robot.servos}
    start = time.monotonic()
    missing: list[str] = []
    while not stop.is_set() and time.monotonic() - start < READY_TIMEOUT_S:
        with lock:
            missing = sorted(n for n in want if n not in levels or (
                levels[n] != 0 and any(fnmatchcase(n, p) for p in MUST_BE_OK)))
        if not missing:
            break
        time.sleep(0.1)
    if missing:
        print(f'soak: not up after {READY_TIMEOUT_S:g} s (not reported or not OK: {missing}); '
              'starting the schedule anyway', file=sys.stderr)
    return time.monotonic() - start


def read_bag(bag: Path, t0_ns: int, robot) -> tuple[dict[str, list[float]],
                                                   dict[str, list[float]],
                                                   soak_eval.PlantBlocked]:
    """One pass over the bag (a 10-minute soak's holds ~1.5 M messages): every message by
    topic, when the recorder received it (the bag's log time, DDS's reception timestamp; s
    after ``t0_ns``), and for types that begin with a std_msgs/Header, how long after its
    stamp that was (s); and the plant's ground truth (/fumsnake/plant/joint_states): when each
    joint stood at its servo's torque limit (the available stall torque), and where."""
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.typesys import Stores, get_typestore

    from fumsnake_description import topics

    plant_topic = topics.PLANT_JOINT_STATES
    plant = soak_eval.PlantBlocked(robot.servo_model.available_stall_torque_nm)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    stamped: dict[str, bool] = {}
    times: dict[str, list[float]] = {}
    latencies: dict[str, list[float]] = {}
    try:
        with Reader(bag) as reader:
            for connection, receive_ns, raw in reader.messages():
                if connection.msgtype not in stamped:
                    stamped[connection.msgtype] = soak_eval.starts_with_header(
                        typestore, connection.msgtype)
                t_s = (receive_ns - t0_ns) * 1e-9
                times.setdefault(connection.topic, []).append(t_s)
                stamp_ns = soak_eval.header_stamp_ns(raw) if stamped[connection.msgtype] \
                    else None
                # a stamp of another clock (sim time, or none: a trajectory's "start now")
                if stamp_ns and abs(stamp_ns - receive_ns) < STAMP_TRUST_NS:
                    latencies.setdefault(connection.topic, []).append(
                        (receive_ns - stamp_ns) * 1e-9)
                if connection.topic == plant_topic:
                    msg = typestore.deserialize_cdr(raw, connection.msgtype)
                    plant.add(t_s, msg.name, msg.position, msg.effort)
    except (ReaderError, OSError) as exc:
        print(f'soak: the bag reads only in part ({exc})', file=sys.stderr)
    for values in times.values():
        values.sort()
    return times, latencies, plant


def goals_beyond(goals_path: Path, robot) -> tuple[int, int]:
    """(goal writes beyond the joint limit, goal writes) from the mock bus's goal-write file."""
    from fumsnake_driver.mock.ground_truth import read_goal_writes, tally_of

    tally = tally_of(read_goal_writes(goals_path), robot)
    return tally.beyond_limit, tally.writes


def main(argv=None) -> int:
    args = parse_args(argv)
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        print('soak: ROS_AUTOMATIC_DISCOVERY_RANGE must be LOCALHOST (use scripts/soak)',
              file=sys.stderr)
        return 2
    duration_s = 60.0 * args.minutes
    install = Install(args.install) if args.install else Install(colcon_build(REPO / '.ws'))
    install.use()
    robot, servos, links = robot_tables(install)
    schedule = soak_schedule.make_schedule(args.seed, duration_s, servos=servos, links=links,
                                           killed=args.kill)
    print(schedule.describe(), file=sys.stderr)
    if args.schedule_only:
        return 0
    run_dir = args.out / time.strftime('soak-%Y%m%d-%H%M%S')
    (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
    (run_dir / 'schedule.txt').write_text(schedule.describe() + '\n')
    config = 'fumsnake5.yaml'
    if args.payload_kg is not None:
        from robot_variants import payload_config
        config = str(payload_config(run_dir, args.payload_kg))
    sim_args = stack.parse_args(['--quiet', '--config', config, '--scene', args.scene]
                              + (['--set', 'dynamics_node:governor_enabled:=false']
                                 if args.no_governor else []))
    share_config = install.package_prefix('fumsnake_description') / 'share' / \
        'fumsnake_description' / 'config'
    robot_file = Path(sim_args.config) if Path(sim_args.config).is_file() else \
        share_config / sim_args.config
    (run_dir / 'robot.yaml').write_bytes(robot_file.read_bytes())
    os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(share_config / 'fastdds.xml'))
    warm_up(install, sim_args.config)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    nodes = stack.start_stack(install, sim_args, run_dir)
    supervisor = None
    try:
        supervisor = Supervisor(install, nodes, run_dir, None)
        result = soak(supervisor, install, schedule, run_dir, stop, robot, args)
    finally:
        if supervisor is None:
            for node in reversed(nodes):
                node.stop()
        else:
            supervisor.stop()   # again: a no-op after soak() stopped them
        Path(stack.run_parameters(run_dir)['plant']['port']).unlink(missing_ok=True)
    return result


def soak(supervisor, install, schedule, run_dir: Path, stop, robot, args) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from recorder import BagRecorder, RecordingError
    from status import StackStatus

    try:
        os.setpriority(os.PRIO_PROCESS, 0, -5)
    except PermissionError:
        pass
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node('soak_monitor')
    rogue = Node('soak_rogue')
    ros_clock = node.get_clock()
    t0_ns = ros_clock.now().nanoseconds

    def clock() -> float:
        return (ros_clock.now().nanoseconds - t0_ns) * 1e-9

    log = soak_eval.DiagnosticsLog()
    connecting: set[str] = set()            # statuses whose node is still connecting
    jam_reports: list[tuple[float, str]] = []   # (t, name) of every jam found (rising edge)
    jammed_now: set[str] = set()
    alarm_shutdowns: list[tuple[float, str]] = []   # (t, name): each servo alarm shutdown
    alarm_counts: dict[str, int] = {}
    transitions = open(run_dir / 'diagnostics.jsonl', 'w')
    last_level: dict[str, int] = {}
    last_kind: dict[str, tuple] = {}
    diag_lock = threading.Lock()

    def on_diagnostics(msg):
        # the publisher's stamp: a report is judged by when it was sent, not by when this
        # process (busy with the recorder) got to it
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        t = (stamp_ns - t0_ns) * 1e-9 if stamp_ns else clock()
        with diag_lock:
            for s in msg.status:
                level = s.level if isinstance(s.level, int) else s.level[0]
                counters = {}
                for kv in s.values:
                    if kv.key in soak_schedule.COUNTERS:
                        try:
                            counters[kv.key] = float(kv.value)
                        except ValueError:
                            pass
                    elif kv.key == 'connecting':
                        (connecting.add if kv.value == 'True' else connecting.discard)(s.name)
                    elif kv.key == 'stuck':   # a jam reported: counted once, when it begins
                        if kv.value == 'True' and s.name not in jammed_now:
                            jam_reports.append((t, s.name))
                        (jammed_now.add if kv.value == 'True' else jammed_now.discard)(s.name)
                    elif kv.key == 'alarms':   # the servo's alarm shutdowns: each new one
                        count = int(kv.value)
                        if count > alarm_counts.get(s.name, count):
                            alarm_shutdowns.append((t, s.name))
                        alarm_counts[s.name] = count
                log.add(t, s.name, level, counters)
                last_level[s.name] = level
                kind = (level, re.sub(r'[0-9.]+', '#', s.message))
                if last_kind.get(s.name) != kind:   # a new level, or a new kind of message
                    last_kind[s.name] = kind
                    transitions.write(json.dumps({'t_s': round(t, 3), 'name': s.name,
                                                  'level': level, 'message': s.message}) + '\n')

    from diagnostic_msgs.msg import DiagnosticArray

    from fumsnake_description import topics
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, 200)
    status = StackStatus(node)
    recorder = BagRecorder(node, run_dir / 'bag')
    supervisor.clock = clock
    thrower = FaultThrower(node, rogue, supervisor, clock, robot)
    # the recorder and the monitor spin in a thread of their own, the rogue in another (its
    # flood never delays a recorded message); this thread only keeps the schedule
    executor, rogue_executor = SingleThreadedExecutor(), SingleThreadedExecutor()
    executor.add_node(node)
    rogue_executor.add_node(rogue)
    spinning = threading.Event()
    spinning.set()

    def spin(e) -> None:   # until the end clears ``spinning``: never shut down from outside
        while spinning.is_set():   # (that destroys its guard condition under the spinner)
            e.spin_once(timeout_sec=SPIN_WAIT_S)

    spinners = [threading.Thread(target=spin, args=(e,), daemon=True, name=n)
                for e, n in ((executor, 'soak-executor'), (rogue_executor, 'soak-rogue'))]
    thrower.start_rogue_timer()
    for spinner in spinners:
        spinner.start()
    sampler_stop = threading.Event()
    sampler = threading.Thread(target=supervisor.sample_rss_every, args=(RSS_PERIOD_S,
                                                                         sampler_stop),
                               daemon=True, name='soak-rss')
    sampler.start()
    def back_up(name: str) -> bool:
        """The node is running and, since its last restart, its statuses reported OK."""
        if name in supervisor.restarting:
            return False
        since = max((t for t, n in supervisor.restarts if n == name), default=-math.inf)
        with diag_lock:
            names = [n for p in soak_schedule.KILL_STATUSES[name] for n in log.names(p)]
            return bool(names) and all(log.ok_again(n, since, 1) is not None for n in names)

    pending = sorted(schedule.faults, key=lambda f: f.start_s)
    active: list = []
    next_print = [0.0]
    finished = threading.Event()
    # A fault is thrown only at a stack that can see it (soak_eval.unseen: its statuses fresh,
    # not connecting, below ERROR; a kill: the node's last restart reported OK). Until then it
    # waits, and the later faults of its lane wait as long (the gaps stay); a fault that no
    # longer fits before the tail is left out (said in the table).
    lane_delay: dict[str, float] = {}
    clear_at: dict[int, float] = {}
    waited: dict[int, tuple[float, str]] = {}
    postponed: list[tuple[str, float, str]] = []
    skipped: list[tuple[str, str]] = []

    def step():
        """The schedule, on the monitor's executor thread: every rclpy call of the soak (the
        parameter clients, the recorder, the monitor) stays on that one thread."""
        now = clock()
        if now >= schedule.duration_s:
            finished.set()
            return
        for fault in list(pending):
            lane = fault.kind.lane
            delay = lane_delay.get(lane, 0.0)
            if fault.start_s + delay > now:
                continue
            if fault.kind.action == 'kill':
                why = '' if back_up(fault.kind.node) else \
                    f'{fault.kind.node}: its last restart has not reported OK yet'
            else:
                with diag_lock:
                    why = soak_eval.unseen(fault, log, now, connecting)
            if why:   # later, and the rest of its lane with it
                lane_delay[lane] = now - fault.start_s + 0.01
                waited[fault.index] = (lane_delay[lane] - delay
                                       + waited.get(fault.index, (0.0, ''))[0], why)
                if fault.end_s + lane_delay[lane] > schedule.duration_s - soak_schedule.TAIL_S:
                    pending.remove(fault)
                    skipped.append((fault.name, f'waited to {now:.1f} s: {why}'))
                continue
            pending.remove(fault)
            if fault.index in waited:
                postponed.append((fault.name, *waited[fault.index]))
            clear_at[fault.index] = fault.end_s + delay
            thrower.inject(fault)
            active.append(fault)
        for fault in [f for f in active if clear_at[f.index] <= now]:
            thrower.clear(fault)
            active.remove(fault)
        thrower.check_pending()
        supervisor.poll()
        if now >= next_print[0]:
            next_print[0] = now + 1.0
            line = status.line(now)
            if not args.quiet:
                print('\r' + line[:150] + ' ' * 4, end='', flush=True)
            (run_dir / 'status.txt').write_text(line + '\n')

    end_s = 0.0
    try:
        ready_s = wait_until_up(last_level, diag_lock, robot, stop)
        print(f'soak: the stack is up after {ready_s:.1f} s; the schedule starts', file=sys.stderr)
        with diag_lock:   # the schedule's clock starts now
            t0_ns = ros_clock.now().nanoseconds
            log.clear()
            jam_reports.clear()
            alarm_shutdowns.clear()
            transitions.write(json.dumps({'t_s': 0.0, 'name': 'soak', 'level': 0,
                                          'message': f'schedule starts ({ready_s:.1f} s after '
                                                     'the nodes)'}) + '\n')
        step_timer = node.create_timer(0.01, step)
        while not stop.is_set() and not finished.is_set():
            if not all(spinner.is_alive() for spinner in spinners):
                print('soak: an executor thread died; stopping', file=sys.stderr)
                break
            time.sleep(0.05)
        step_timer.cancel()
        time.sleep(0.1)   # a step that was running ends
        end_s = clock()
    finally:
        if not args.quiet:
            print()
        thrower.rogue_payload = None
        for fault in active:   # still on at the end (a late kill): cleared by the stop
            thrower.records[fault.index].cleared_s = clock()
        sampler_stop.set()
        sampler.join()
        supervisor.sample_rss()
        # the spinners leave their loop before anything they spin is destroyed from this
        # thread: destroying a subscription that a waiting executor still holds blocks with
        # the GIL held, and the executor cannot return without it (the whole soak hung there
        # on a host at load 40, where 5 s were not enough)
        spinning.clear()
        for spinner in spinners:
            spinner.join(timeout=SPINNER_JOIN_S)
        if any(spinner.is_alive() for spinner in spinners):
            print(f'soak: an executor thread did not end within {SPINNER_JOIN_S:g} s',
                  file=sys.stderr)
        executor.shutdown()
        rogue_executor.shutdown()
        try:
            recorder.close()
        except RecordingError as exc:
            print(f'soak: {exc}', file=sys.stderr)
        status.close()
        rogue.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
        codes = supervisor.stop()
        with diag_lock:
            transitions.close()
    thrower.note_restarts(supervisor.restarts)
    (run_dir / 'exit_codes.json').write_text(json.dumps(codes))
    beyond, writes = goals_beyond(run_dir / 'goals.jsonl', robot)
    streams, latencies, plant = read_bag(run_dir / 'bag', t0_ns, robot)
    exits = list(supervisor.exits)
    exits += [soak_eval.NodeExit(end_s, name, code, False) for name, code in codes.items()
              if code not in (0, None)]
    report = soak_eval.evaluate(
        [thrower.records[f.index] for f in schedule.faults if f.index in thrower.records],
        log, streams, kinds=schedule.kinds(), exits=exits, goals_beyond_limit=beyond,
        goal_writes=writes, rss=supervisor.rss, start_s=min(f.start_s for f in schedule.faults),
        end_s=end_s, latencies=latencies, jam_reports=jam_reports,
        alarm_shutdowns=alarm_shutdowns, postponed=postponed,
        skipped=skipped, plant=plant)
    table = soak_eval.format_table(report)
    (run_dir / 'soak.txt').write_text(schedule.describe() + '\n\n' + table + '\n')
    (run_dir / 'soak.json').write_text(json.dumps({**report_json(report), 't0_ns': t0_ns},
                                                  indent=1))
    print(table)
    print(f'(run folder {run_dir})')
    return 0 if not report.failures() else 1


def report_json(report: soak_eval.Report) -> dict:
    """The verdict for tests and benchmarks."""
    return {
        'faults': [{'kind': o.injection.fault.name, 'injected_s': o.injection.injected_s,
                    'cleared_s': o.injection.cleared_s, 'took': o.injection.took,
                    'detected_after_s': o.detected_s, 'detected_by': o.detected_by,
                    'recovered_after_s': o.recovered_s, 'ok': o.ok,
                    'detail': o.injection.detail} for o in report.outcomes],
        'goals_beyond_limit': report.goals_beyond_limit, 'goal_writes': report.goal_writes,
        'unplanned_exits': [dataclasses.asdict(e) for e in report.unplanned_exits],
        'streams': {c.topic: {'missing_s': c.missing_s, 'share': c.share,
                              'longest_gap_s': c.longest_gap_s,
                              'latency_p99_s': c.latency_p99_s} for c in report.coverage},
        'rss': {m.node: {'start_b': m.start_b, 'from_b': m.from_b, 'end_b': m.end_b,
                         'growth_b': m.growth_b, 'restarts': m.restarts}
                for m in report.memory},
        'false_jams': report.false_jams, 'jam_reports': report.jam_reports,
        'postponed': report.postponed, 'skipped': report.skipped,
        'failures': report.failures(),
    }


if __name__ == '__main__':
    sys.exit(main())

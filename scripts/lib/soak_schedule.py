"""The soak's fault schedule: every fault switch of the mocks, seeded, overlapping (no rclpy).

A fault *kind* says what to do (set a mock's parameters, run a rogue command publisher, send a
burst of parameter sets, SIGKILL a robot-side node), which ``/diagnostics`` statuses must show
it (WARN, ERROR or STALE: *detected*) and which streams must flow again once it is cleared
(with those statuses back at OK: *recovered*).

Kinds are grouped into *lanes* by the statuses they drive: the servo bus, the link-board bus,
the camera, the command path. Faults of one lane follow each other (a cleared fault gets
``gap_s`` to recover before the next one in its lane, so each detection and recovery is
attributed to exactly one fault); the lanes run side by side with independent seeded timing,
so faults of different lanes overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import random

#: Robot-side nodes, restarted after a crash (robot.launch.py's respawn) and so fit to be killed.
KILLABLE = ('driver_node', 'link_sensors_node', 'camera_node', 'gait_node')

#: Lane of each robot-side node's SIGKILL (the statuses its death and restart disturb).
KILL_LANE = {'driver_node': 'servo', 'link_sensors_node': 'link', 'camera_node': 'camera',
             'gait_node': 'command'}

#: The streams each lane's faults may interrupt (fnmatch patterns): outside its windows every
#: stream must flow.
LANE_STREAMS = {
    'servo': ('/joint_states', '/fumsnake/predicted_effort', '/fumsnake/effort_residual',
              '/fumsnake/model/*'),
    'link': ('/fumsnake/link*/cell_forces', '/fumsnake/link*/contact_wrench',
             '/fumsnake/link*/ir*'),
    'camera': ('/fumsnake/head_camera/*',),
    'command': ('/fumsnake/joint_commands', '/joint_states', '/fumsnake/predicted_effort',
                '/fumsnake/effort_residual', '/fumsnake/model/*'),
}

#: The stream that must flow again for a lane's fault to count as recovered.
LANE_PROBE = {'servo': '/joint_states', 'link': '/fumsnake/{link}/cell_forces',
              'camera': '/fumsnake/head_camera/image_raw/compressed',
              'command': '/fumsnake/joint_commands'}


@dataclass(frozen=True)
class Kind:
    """One kind of fault.

    Attributes:
        name: the table's row.
        lane: see the module docstring.
        action: 'param' (set ``node``'s ``inject``, later its ``clear``), 'rogue' (a publisher
            of ``payload`` commands on the command topic), 'burst' (parameter sets on the
            robot-side nodes), 'kill' (SIGKILL of ``node``).
        node: the node whose parameters are set or which is killed.
        inject: parameters set at the start ('{id}' and '{link}' filled in per fault).
        clear: parameters set at the end.
        statuses: the ``/diagnostics`` statuses that must leave OK ('{id}', '{joint}',
            '{link}' filled in; a trailing '*' matches a prefix). Empty: the fault must stay
            invisible and harmless (the burst: every set answered, nothing disturbed).
        payload: the rogue's commands: 'nan', 'out_of_range', 'wrong_length', 'flood'.
        duration_s: (shortest, longest) time the fault stays on.
        counter: a value of its statuses that counts the fault's effect (a board's
            ``crc_errors``, a servo's ``no_reply``, the camera's ``dropped_frames``, ...): a
            WARN or ERROR report on which it grew detects the fault even when the status was
            WARN before (a rate on a busy host, a reply lost now and then).
    """

    name: str
    lane: str
    action: str
    node: str = ''
    inject: dict = field(default_factory=dict)
    clear: dict = field(default_factory=dict)
    statuses: tuple[str, ...] = ()
    payload: str = ''
    duration_s: tuple[float, float] = (2.0, 4.0)
    counter: str = ''


SERVO_STATUS = 'driver_node: servo {id} ({joint})'
EVERY_SERVO = 'driver_node: servo *'

KINDS = (
    Kind('absent servo', 'servo', 'param', 'mock_bus', {'absent_ids': ['{id}']},
         {'absent_ids': []}, (SERVO_STATUS,)),
    Kind('dropped replies', 'servo', 'param', 'mock_bus', {'drop_reply_rate': 0.3},
         {'drop_reply_rate': 0.0}, (EVERY_SERVO,), counter='no_reply'),
    Kind('corrupted replies', 'servo', 'param', 'mock_bus', {'corrupt_checksum_rate': 0.3},
         {'corrupt_checksum_rate': 0.0}, (EVERY_SERVO,), counter='corrupt'),
    Kind('reply latency', 'servo', 'param', 'mock_bus', {'extra_latency_s': 0.015},
         {'extra_latency_s': 0.0}, (EVERY_SERVO,)),
    Kind('stuck servo', 'servo', 'param', 'mock_bus', {'stuck_ids': ['{id}']},
         {'stuck_ids': []}, (SERVO_STATUS,)),
    Kind('overload', 'servo', 'param', 'mock_bus', {'overload_ids': ['{id}']},
         {'overload_ids': []}, (SERVO_STATUS,)),
    Kind('servo bus unplug', 'servo', 'param', 'mock_bus', {'port_present': False},
         {'port_present': True}, ('driver_node: bus',)),
    Kind('silent board', 'link', 'param', 'mock_link_boards', {'silent_links': ['{link}']},
         {'silent_links': []}, ('link_sensors_node: {link} board',)),
    Kind('corrupted frames', 'link', 'param', 'mock_link_boards', {'corrupt_every_n': 5},
         {'corrupt_every_n': 0}, ('link_sensors_node: * board',), counter='crc_errors'),
    Kind('link bus unplug', 'link', 'param', 'mock_link_boards', {'port_present': False},
         {'port_present': True}, ('link_sensors_node: bus',)),
    Kind('camera drop', 'camera', 'param', 'mock_camera', {'drop_every_n': 3},
         {'drop_every_n': 0}, ('camera_node: head camera',), counter='dropped_frames'),
    Kind('camera stall', 'camera', 'param', 'mock_camera', {'stall': True}, {'stall': False},
         ('camera_node: head camera',)),
    Kind('camera restart', 'camera', 'param', 'mock_camera', {'camera_present': False},
         {'camera_present': True}, ('camera_node: head camera',), duration_s=(1.0, 2.0)),
    Kind('rogue NaN', 'command', 'rogue', statuses=('driver_node: command sources',),
         payload='nan', counter='refused_commands'),
    Kind('rogue out of range', 'command', 'rogue', statuses=('driver_node: command sources',),
         payload='out_of_range', counter='refused_commands'),
    Kind('rogue wrong length', 'command', 'rogue', statuses=('driver_node: command sources',),
         payload='wrong_length', counter='refused_commands'),
    Kind('rogue flood', 'command', 'rogue', statuses=('driver_node: command sources',),
         payload='flood', counter='refused_commands'),
    Kind('parameter burst', 'command', 'burst', duration_s=(1.0, 1.0)),
)

#: The statuses a killed node's death shows (STALE: no report for a while), its restart clears.
KILL_STATUSES = {'driver_node': ('driver_node: bus',),
                 'link_sensors_node': ('link_sensors_node: bus',),
                 'camera_node': ('camera_node: head camera',),
                 'gait_node': ('gait_node: gait',)}


#: Every fault is cleared this long before the end of the run (its recovery is seen), s.
TAIL_S = 8.0

#: Lane time a SIGKILL takes: the respawn delay (2 s), the node's start and its first reports.
KILL_WINDOW_S = 8.0


def kill_kind(node: str) -> Kind:
    return Kind(f'SIGKILL {node}', KILL_LANE[node], 'kill', node,
                statuses=KILL_STATUSES[node], duration_s=(KILL_WINDOW_S, KILL_WINDOW_S))


@dataclass(frozen=True)
class Fault:
    """One scheduled fault: a kind made concrete (servo ID, link) with its times (s from the
    start of the schedule)."""

    index: int
    kind: Kind
    start_s: float
    end_s: float
    servo_id: int = 0
    joint: str = ''
    link: str = ''

    @property
    def name(self) -> str:
        return self.kind.name

    def _fill(self, value):
        if isinstance(value, str):
            return value.format(id=self.servo_id, joint=self.joint, link=self.link)
        if isinstance(value, list):
            return [self.servo_id if v == '{id}' else self._fill(v) for v in value]
        return value

    @property
    def inject(self) -> dict:
        return {k: self._fill(v) for k, v in self.kind.inject.items()}

    @property
    def clear(self) -> dict:
        return {k: self._fill(v) for k, v in self.kind.clear.items()}

    @property
    def statuses(self) -> tuple[str, ...]:
        return tuple(self._fill(s) for s in self.kind.statuses)

    @property
    def counter(self) -> str:
        return self.kind.counter

    @property
    def probe(self) -> str:
        return LANE_PROBE[self.kind.lane].format(link=self.link or 'link1')

    @property
    def streams(self) -> tuple[str, ...]:
        return LANE_STREAMS[self.kind.lane]


@dataclass(frozen=True)
class Schedule:
    seed: int
    duration_s: float
    faults: tuple[Fault, ...]
    killed: str

    def kinds(self) -> list[str]:
        """Every kind's name in table order (also those this schedule had no room for)."""
        return [k.name for k in KINDS] + [kill_kind(self.killed).name]

    def describe(self) -> str:
        lines = [f'fault schedule, seed {self.seed}, {self.duration_s:.0f} s, '
                 f'{len(self.faults)} faults']
        for f in sorted(self.faults, key=lambda f: f.start_s):
            where = f' (servo {f.servo_id})' if f.servo_id else f' ({f.link})' if f.link else ''
            lines.append(f'  {f.start_s:7.1f} .. {f.end_s:7.1f} s  {f.kind.lane:7} '
                         f'{f.name}{where}')
        return '\n'.join(lines)


def make_schedule(seed: int, duration_s: float, *, servos: dict[int, str], links: list[str],
                  settle_s: float = 4.0, tail_s: float = TAIL_S, gap_s: float = 4.0,
                  killed: str | None = None) -> Schedule:
    """The faults of a soak of ``duration_s``, from ``seed`` alone.

    Args:
        seed: the same seed gives the same schedule.
        duration_s: length of the run; faults start after ``settle_s`` and every fault is
            cleared ``tail_s`` before the end (its recovery is seen).
        servos: servo ID -> joint name (robot config), for the per-servo faults.
        links: the boards' link names.
        gap_s: the shortest time between one fault's clearing and the next one in its lane.
        killed: the robot-side node to SIGKILL; None: chosen by the seed.

    Every lane goes through its kinds in a seeded order, again and again, as long as the next
    one still fits; so a short run throws each kind at most once (as many as fit), a long one
    throws every kind several times. A lane starts at a seeded offset.
    """
    if duration_s <= settle_s + tail_s:
        raise ValueError(f'duration_s {duration_s} leaves no time for faults (settle_s '
                         f'{settle_s} + tail_s {tail_s})')
    rng = random.Random(seed)
    killed = killed or rng.choice(KILLABLE)
    if killed not in KILLABLE:
        raise ValueError(f'cannot kill {killed!r}: one of {KILLABLE}')
    lanes: dict[str, list[Kind]] = {}
    for kind in (*KINDS, kill_kind(killed)):
        lanes.setdefault(kind.lane, []).append(kind)
    end_by = duration_s - tail_s
    faults: list[Fault] = []
    servo_ids = sorted(servos)
    for lane in sorted(lanes):
        kinds = lanes[lane]
        t = settle_s + rng.uniform(0.0, gap_s / 2)
        while True:
            order = kinds[:]
            rng.shuffle(order)
            placed = False
            for kind in order:
                length = rng.uniform(*kind.duration_s)
                if t + length > end_by:
                    continue
                sid = rng.choice(servo_ids) if '{id}' in str(kind.inject) else 0
                link = rng.choice(links) if '{link}' in str(kind.inject) else ''
                faults.append(Fault(0, kind, round(t, 3), round(t + length, 3), sid,
                                    servos.get(sid, ''), link))
                t += length + gap_s + rng.uniform(0.0, gap_s / 2)
                placed = True
            if not placed:
                break
    faults.sort(key=lambda f: (f.start_s, f.kind.lane))
    faults = [Fault(i, f.kind, f.start_s, f.end_s, f.servo_id, f.joint, f.link)
              for i, f in enumerate(faults)]
    return Schedule(seed, duration_s, tuple(faults), killed)


def rogue_command(payload: str, joint_names: list[str], *, limit_rad: float,
                  step: int) -> tuple[list[str], list[float]]:
    """The joint names and positions of the rogue's ``step``-th command (no message types)."""
    n = len(joint_names)
    if payload == 'nan':
        return list(joint_names), [float('nan')] * n
    if payload == 'out_of_range':
        sign = 1.0 if step % 2 == 0 else -1.0
        return list(joint_names), [sign * 2.0 * limit_rad] * n
    if payload == 'wrong_length':
        return list(joint_names[:-1]), [0.0] * (n - 1)
    if payload == 'flood':
        return list(joint_names), [0.0] * n
    raise ValueError(f'unknown rogue payload {payload!r}')


#: The status values the kinds count with (the runner keeps them with every report).
COUNTERS = tuple(sorted({k.counter for k in KINDS if k.counter}))

#: Commands per second the rogue sends (the flood: above the driver's max_command_rate_hz).
ROGUE_RATE_HZ = {'nan': 50.0, 'out_of_range': 50.0, 'wrong_length': 50.0, 'flood': 5000.0}

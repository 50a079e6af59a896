"""The driver's health as typed values, and their grading into diagnostic levels (pure: no rclpy).

:meth:`Controller.health <fumsnake_driver.controller.Controller.health>` builds a
:class:`BusHealth` in the bus loop's process; it is pickled through the bus process's pipe
unchanged (frozen dataclasses of plain values pickle by module path);
:meth:`BusProcess.health <fumsnake_driver.bus_process.BusProcess.health>` adds what only the
node knows (its own rejected commands, the torque last asked for, how old the report is) with
the methods below, and :class:`HealthGrader` turns it into :class:`GradedStatus` values
(level, message, key/values) that the node only copies into ``DiagnosticStatus`` messages.
Levels are diagnostic_msgs numbers: 0 OK, 1 WARN, 2 ERROR, 3 STALE.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass
import math

from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.startup import Startup

#: A servo with no reading for this long (bus connected) is ERROR, s.
NO_READING_S = 0.5
#: A servo that left this many state reads in a row unanswered, the bus up, is one the driver
#: no longer controls (a broken data line: powered, it holds its last goal): every other servo
#: holds, as for a jam, until it answers again; the gait would otherwise bend the robot around
#: a joint that does not move (three of a payload soak's false jam verdicts came 0.5-3.5 s into
#: an absent servo, on servos the plant shows held dead still at their limit). 0.2 s at
#: 100 Hz; lost replies one at a time do not hold the robot (30 % lost: 0.3^20 a read), nor
#: does a loop the host delayed (counted in reads, not in seconds).
SILENT_HOLD_READS = 20
#: The comm error counters that mean a reply was lost or garbled on the wire.
WIRE_ERRORS = ('no_reply', 'corrupt')


@dataclass(frozen=True)
class CommErrors:
    """One servo's failed transactions since start-up."""

    no_reply: int = 0
    corrupt: int = 0
    #: instruction errors reported by the servo (not the wire's fault)
    rejected: int = 0


@dataclass(frozen=True)
class Counters:
    """The driver's event counters since start-up (the bus status's key/values, in order)."""

    cycles: int = 0
    commands: int = 0
    rejected_commands: int = 0
    rejected_nonfinite: int = 0
    rejected_names: int = 0
    rejected_lengths: int = 0
    rejected_points: int = 0
    clamped_commands: int = 0
    clamped_joints: int = 0
    reconnects: int = 0
    port_errors: int = 0
    connect_failures: int = 0
    refused_goals: int = 0
    watchdog_holds: int = 0
    interlock_holds: int = 0
    #: times every servo was held because one was jammed
    jam_holds: int = 0
    #: times every servo was held because one did not answer (SILENT_HOLD_READS)
    silent_holds: int = 0

    def with_rejected(self, rejected: Mapping[str, int]) -> Counters:
        """These counters plus commands rejected elsewhere (per kind: ``nonfinite``, ...)."""
        changes = {f'rejected_{kind}': getattr(self, f'rejected_{kind}') + count
                   for kind, count in rejected.items()}
        return dataclasses.replace(self, **changes,
                                   rejected_commands=self.rejected_commands
                                   + sum(rejected.values()))


@dataclass(frozen=True)
class JamReport:
    """One servo's jam detector (fumsnake_driver.jam): its state, counts and the evidence of
    its last verdict (NaN before one)."""

    state: str = 'following'
    jams: int = 0
    probes: int = 0
    retries: int = 0
    goal_travel_rad: float = math.nan
    shaft_travel_rad: float = math.nan
    load_fraction: float = math.nan
    still_s: float = math.nan
    probed: bool = False
    #: the evidence in words (:meth:`fumsnake_driver.jam.Evidence.text`)
    evidence: str = ''


@dataclass(frozen=True)
class ServoHealth:
    """One servo as the bus loop last saw it (SI units; NaN for a value never read)."""

    id: int
    joint: str
    alarm: bool
    stuck: bool
    #: the servo's error byte, and its bits by name ('+'-joined, 'none')
    error: int
    error_flags: str
    temperature_c: float
    voltage_v: float
    #: time since the last good state read, s (inf: never)
    age_s: float
    alarms: int
    recoveries: int
    comm_errors: CommErrors
    position_rad: float
    goal_register: int | None
    last_error: str
    resuming: bool
    jam: JamReport = JamReport()


@dataclass(frozen=True)
class BusHealth:
    """A snapshot of the whole driver (:meth:`Controller.health`)."""

    state: str
    connected: bool
    last_error: str
    loop_rate_hz: float
    counters: Counters
    torque_wanted: bool
    holding: bool
    servos: tuple[ServoHealth, ...]
    #: the servos every other one holds for, as the cycle found them silent (IDs;
    #: SILENT_HOLD_READS): the cycle's own judgement, not the readings' age in a late report
    silent_ids: tuple[int, ...] = ()

    def aged(self, late_s: float) -> BusHealth:
        """The same report ``late_s`` later: every servo's reading that much older."""
        return dataclasses.replace(self, servos=tuple(
            dataclasses.replace(s, age_s=s.age_s + late_s) for s in self.servos))

    def stale(self, silent_s: float) -> BusHealth:
        """The report of a bus loop that has not reported for ``silent_s``: disconnected."""
        return dataclasses.replace(self, connected=False, state='stale',
                                   last_error=f'bus process silent for {silent_s:.1f} s')


@dataclass(frozen=True)
class GradedStatus:
    """One diagnostic status, graded: what a ``DiagnosticStatus`` message carries."""

    name: str
    hardware_id: str
    level: Level
    message: str
    values: dict


def servo_level(servo: ServoHealth, *, connected: bool, previous_errors: CommErrors | None,
                connecting_s: float | None = None) -> tuple[int, str]:
    """(level, message) of one servo.

    Args:
        servo: the servo's health.
        connected: the bus is open.
        previous_errors: ``comm_errors`` at the previous report (None: the first report).
            Replies lost or corrupted since then make the servo WARN: a bus that drops or garbles
            a share of its replies (noise, a loose connector, replies later than the timeout)
            still delivers fresh readings, so the reading's age alone never shows it.
        connecting_s: the driver has been connecting to the bus this long and never was
            connected (None: it was): the servo is STALE, "connecting" (fumsnake_description.
            startup), not a lost bus.
    """
    problems = []
    level = Level.OK
    if not connected:
        level = Level.STALE
        problems.append('bus disconnected' if connecting_s is None
                        else f'connecting for {connecting_s:.1f} s: no reading yet')
    if servo.alarm:
        level = max(level, Level.ERROR) if level != Level.STALE else level
        problems.append(f'alarm shutdown ({servo.error_flags}), recovering')
    elif servo.error:
        level = max(level, Level.WARN) if level != Level.STALE else level
        problems.append(f'error flags {servo.error_flags}')
    if servo.stuck:
        level = Level.ERROR if level != Level.STALE else level
        retried = (f', retried {servo.jam.retries} times' if servo.jam.retries else '')
        problems.append(f'jammed, not following its goal: {servo.jam.evidence}; relaxed at its '
                        f'shaft, every servo holds{retried}')
    if servo.age_s > NO_READING_S and connected:
        level = Level.ERROR
        problems.append(f'no reading for {servo.age_s:.2f} s')
    if previous_errors is not None and connected:
        new = {k: getattr(servo.comm_errors, k) - getattr(previous_errors, k)
               for k in WIRE_ERRORS}
        if any(n > 0 for n in new.values()):
            level = max(level, Level.WARN)
            problems.append(f'{new["no_reply"]} replies lost, {new["corrupt"]} corrupted since '
                            'the last report')
    return level, '; '.join(problems) or 'ok'


def bus_status(health: BusHealth, *, node_name: str, port: str, failures: int,
               last_failure: str, startup: Startup | None = None,
               now_s: float = 0.0) -> GradedStatus:
    """The ``<node>: bus`` status: connection, holding, the loop's failures and every counter.

    Args:
        failures: exceptions in a cycle and deaths of the bus process so far (WARN if any).
        last_failure: the text of the last one.
        startup: the node's start (None: connected before): never connected yet, it is WARN
            "connecting" until its ``startup_timeout_s``, then ERROR.
        now_s: the time of the report (monotonic s), for ``startup``.
    """
    jammed = [f'servo {s.id} ({s.joint})' for s in health.servos if s.stuck]
    silent = [f'servo {s.id} ({s.joint})' for s in health.servos if s.id in health.silent_ids]
    if health.connected:
        level, message = Level.OK, 'running'
        if jammed or silent:
            why = ', '.join([f'{", ".join(jammed)} jammed'] * bool(jammed)
                            + [f'{", ".join(silent)} not answering'] * bool(silent))
            level, message = Level.WARN, f'running, every servo holds: {why}'
        elif health.holding:
            message = 'running, holding (no fresh command)'
    elif startup is not None and startup.connecting:
        level, message = startup.grade(now_s, f'the servo bus on {port}', health.last_error)
        if level == Level.WARN and health.last_error:
            message += f' (last: {health.last_error})'
    else:
        level, message = Level.ERROR, f'disconnected: {health.last_error or "connecting"}'
    if failures:
        level = max(level, Level.WARN)
    values = {'port': port, 'state': health.state, 'loop_rate_hz': health.loop_rate_hz,
              'torque_wanted': health.torque_wanted, 'thread_errors': failures,
              'last_thread_error': last_failure, 'last_error': health.last_error,
              'jammed': ', '.join(jammed),
              **(startup.values(now_s) if startup is not None else {}),
              **dataclasses.asdict(health.counters)}
    return GradedStatus(f'{node_name}: bus', port, level, message, values)


def servo_status(servo: ServoHealth, *, node_name: str, connected: bool, loop_rate_hz: float,
                 previous_errors: CommErrors | None, startup: Startup | None = None,
                 now_s: float = 0.0) -> GradedStatus:
    """The ``<node>: servo <id> (<joint>)`` status (level: :func:`servo_level`)."""
    connecting = startup is not None and startup.connecting and not connected
    level, message = servo_level(servo, connected=connected, previous_errors=previous_errors,
                                 connecting_s=startup.elapsed_s(now_s) if connecting else None)
    errors = servo.comm_errors
    values = {'joint': servo.joint, 'position_rad': servo.position_rad,
              'temperature_c': servo.temperature_c, 'voltage_v': servo.voltage_v,
              'error_flags': servo.error_flags, 'age_s': servo.age_s,
              'no_reply': errors.no_reply, 'corrupt': errors.corrupt,
              'rejected': errors.rejected, 'alarms': servo.alarms,
              'recoveries': servo.recoveries, 'stuck': servo.stuck,
              'goal_register': servo.goal_register, 'last_error': servo.last_error,
              'loop_rate_hz': loop_rate_hz, 'jam_state': servo.jam.state,
              'jams': servo.jam.jams, 'jam_probes': servo.jam.probes,
              'jam_goal_travel_rad': servo.jam.goal_travel_rad,
              'jam_shaft_travel_rad': servo.jam.shaft_travel_rad,
              'jam_load_fraction': servo.jam.load_fraction,
              **(startup.values(now_s) if startup is not None else {})}
    return GradedStatus(f'{node_name}: servo {servo.id} ({servo.joint})',
                        f'rx64-id{servo.id}', level, message, values)


class HealthGrader:
    """Grades successive health reports; remembers each servo's comm errors at the previous
    one (lost replies since then WARN)."""

    def __init__(self, node_name: str, port: str):
        self.node_name = node_name
        self.port = port
        self._previous: dict[int, CommErrors] = {}

    def grade(self, health: BusHealth, *, failures: int, last_failure: str,
              startup: Startup | None = None, now_s: float = 0.0) -> list[GradedStatus]:
        """The bus status, then one per servo in config order (``startup``: see
        :func:`bus_status`)."""
        statuses = [bus_status(health, node_name=self.node_name, port=self.port,
                               failures=failures, last_failure=last_failure, startup=startup,
                               now_s=now_s)]
        for servo in health.servos:
            statuses.append(servo_status(servo, node_name=self.node_name,
                                         connected=health.connected,
                                         loop_rate_hz=health.loop_rate_hz,
                                         previous_errors=self._previous.get(servo.id),
                                         startup=startup, now_s=now_s))
            self._previous[servo.id] = servo.comm_errors
        return statuses

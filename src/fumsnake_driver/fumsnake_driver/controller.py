"""The driver's control logic, free of ROS: start-up checks, the bus cycle, the goal guard,
watchdog, alarms, reconnection. Every method that depends on time takes ``now_s`` (monotonic
seconds).

One :class:`Controller` owns one :class:`~fumsnake_driver.bus.Rx64Bus`. ``cycle(now_s)`` is
called repeatedly from one thread (the node's bus thread); inputs (commands, torque requests) and
outputs (:class:`JointSample`, :meth:`Controller.health`: a
:class:`~fumsnake_driver.health.BusHealth`) cross threads under a lock.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass, field
import math
import struct
import threading
from typing import TYPE_CHECKING

from fumsnake_description.robot_config import RobotConfig, ServoSpec
from fumsnake_driver import rx64
from fumsnake_driver.bus import SLOW_ADDRESS, SLOW_LENGTH, STATE_ADDRESS, STATE_LENGTH, Rx64Bus
from fumsnake_driver.errors import (
    BusError,
    CommandRejectedError,
    CorruptReplyError,
    GoalOutOfRangeError,
    NoReplyError,
    PortError,
    ServoCheckError,
    ServoRejectedError,
)
from fumsnake_driver.guard import GoalLimits, limit_goal, stopping_point
from fumsnake_driver.health import (
    SILENT_HOLD_READS,
    BusHealth,
    CommErrors,
    Counters,
    JamReport,
    ServoHealth,
)
from fumsnake_driver.jam import (
    PROBE_SLOPE_UNITS,
    Action,
    JamDetector,
    JamSettings,
    State,
    hold_target,
    retry_goal,
)
from fumsnake_driver.protocol1 import ErrorBit, error_names, u16
from fumsnake_driver.rx64 import Addr

if TYPE_CHECKING:  # its schema's module imports this one's package modules
    from fumsnake_driver.parameters import DriverSettings

#: One servo's SYNC_WRITE slice: Goal Position (30) and Moving Speed (32), little-endian.
_GOAL_SLICE = struct.Struct('<HH')
#: The state block read every cycle (see fumsnake_driver.bus.STATE_ADDRESS): four registers.
_STATE_BLOCK = struct.Struct(f'<{STATE_LENGTH // 2}H')
#: The longest time between two goals the guard counts (s): after a longer pause of the bus
#: loop the next goal still moves at most this long's worth of speed.
MAX_GOAL_DT_S = 0.1
#: A compliance-slope write the servo did not answer is tried again after this long, s.
SLOPE_RETRY_S = 1.0
#: Kinds of a rejected command (CommandRejectedError.kind), each counted as rejected_<kind>:
#: NaN/inf values, unknown/duplicate/missing joint names, wrong array lengths, not one point.
REJECT_KINDS = ('nonfinite', 'names', 'lengths', 'points')
#: The Alarm Shutdown register written to every servo: torque off on overload or overheating
#: (the controller recovers them: docs/driver.md "Faults"); not a parameter.
ALARM_SHUTDOWN_BITS = int(ErrorBit.OVERLOAD | ErrorBit.OVERHEATING)


@dataclass(frozen=True)
class JointCommand:
    """A validated command in robot-config joint order (rad, rad/s)."""

    positions: tuple[float, ...]
    velocities: tuple[float, ...]


def validate_command(joint_names: Sequence[str], names: Sequence[str],
                     positions: Sequence[float], velocities: Sequence[float]) -> JointCommand:
    """Check a JointTrajectory point against the configured joints; reorder to config order.

    The command must name every configured joint exactly once. Velocities may be empty (then 0).

    Raises:
        CommandRejectedError: unknown or duplicate joint names, missing joints, wrong lengths,
            NaN or infinite values.
    """
    names = list(names)
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        raise CommandRejectedError(f'unknown joint names {unknown}', kind='names')
    if len(set(names)) != len(names):
        raise CommandRejectedError('duplicate joint names', kind='names')
    if len(names) != len(joint_names):
        missing = [n for n in joint_names if n not in names]
        raise CommandRejectedError(f'{len(names)} joints named, expected {len(joint_names)} '
                                   f'(missing {missing})', kind='names')
    if len(positions) != len(names):
        raise CommandRejectedError(f'{len(positions)} positions for {len(names)} joints',
                                   kind='lengths')
    if len(velocities) not in (0, len(names)):
        raise CommandRejectedError(f'{len(velocities)} velocities for {len(names)} joints',
                                   kind='lengths')
    values = list(positions) + list(velocities)
    if not all(math.isfinite(v) for v in values):
        raise CommandRejectedError('NaN or infinite value in the command', kind='nonfinite')
    index = {n: i for i, n in enumerate(names)}
    q = tuple(float(positions[index[n]]) for n in joint_names)
    qd = tuple(float(velocities[index[n]]) if velocities else 0.0 for n in joint_names)
    return JointCommand(q, qd)


@dataclass
class ServoChannel:
    """What the driver knows about one servo."""

    spec: ServoSpec
    mapping: rx64.JointMapping
    position_reg: int | None = None
    speed_reg: int = 0
    load_reg: int = 0
    torque_limit_reg: int = 0
    voltage_v: float = math.nan
    temperature_c: float = math.nan
    error: int = 0
    last_ok_s: float | None = None
    #: state reads in a row without a reply (health.SILENT_HOLD_READS)
    unanswered: int = 0
    comm_errors: dict = field(default_factory=lambda: {'no_reply': 0, 'corrupt': 0,
                                                       'rejected': 0})
    alarm: bool = False
    alarm_clear_since_s: float | None = None
    alarms: int = 0
    recoveries: int = 0
    resuming: bool = True
    resume_gap_rad: float = 0.0   # gait - goal at the last ramp write (0: none yet)
    goal_rad: float | None = None
    goal_reg: int | None = None
    #: The guard's state: the goal's speed (rad/s) and the start of the cycle whose SYNC_WRITE
    #: sent it (monotonic s; None: the goal was set outside the cycle's SYNC_WRITE, by a
    #: start-up, torque-on or recovery WRITE, and the next SYNC_WRITE repeats it).
    goal_velocity_rad_s: float = 0.0
    goal_s: float | None = None
    #: the jam detector (fumsnake_driver.jam) and the servo's own compliance slopes (registers
    #: 28/29, read at start-up: what a probe's stiffening is undone to)
    jam: JamDetector = field(default_factory=JamDetector)
    own_slopes: tuple[int, int] = (32, 32)
    #: the slopes last written by the jam detector's actions (None: the servo's own)
    stiff: bool = False
    #: the jam is on /diagnostics (from the first verdict until it clears)
    reported_jam: bool = False
    #: a compliance write that failed is tried again from this time (monotonic s)
    slope_retry_s: float = 0.0
    last_error_text: str = ''
    #: (position rad, velocity rad/s, effort N·m) of the last state read; NaN before the first.
    joint_state: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    @property
    def position_rad(self) -> float:
        """Joint position of the last state read, rad (NaN before the first)."""
        return self.joint_state[0]


def jam_report(detector: JamDetector) -> JamReport:
    """The jam detector's state and last evidence, for health."""
    ev = detector.evidence
    nan = math.nan
    return JamReport(state=detector.state.value, jams=detector.jams, probes=detector.probes,
                     retries=detector.retries,
                     goal_travel_rad=ev.goal_travel_rad if ev else nan,
                     shaft_travel_rad=ev.shaft_travel_rad if ev else nan,
                     load_fraction=ev.load_fraction if ev else nan,
                     still_s=ev.still_s if ev else nan, probed=bool(ev and ev.probed),
                     evidence=ev.text() if ev else '')


@dataclass(frozen=True)
class JointSample:
    """Measured joint state in config order; NaN for a servo never read."""

    stamp_s: float
    names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    efforts: tuple[float, ...]


class Controller:
    """Start-up verification, the cycle, watchdog, alarm recovery and reconnection."""

    def __init__(self, config: RobotConfig, settings: DriverSettings, bus: Rx64Bus):
        self.config = config
        self.settings = settings
        self.bus = bus
        self.joint_names = config.joint_names
        by_joint = {s.joint: s for s in config.servos}
        missing = [j for j in self.joint_names if j not in by_joint]
        if missing:
            raise ValueError(f'robot config has no servo for joints {missing}')
        self.channels = [ServoChannel(by_joint[j],
                                      rx64.JointMapping.of(by_joint[j], config.joint_limit_rad))
                         for j in self.joint_names]
        self._state_requests = [(ch.spec.id, STATE_ADDRESS, STATE_LENGTH)
                                for ch in self.channels]
        self.stall_torque_nm = config.servo_model.available_stall_torque_nm
        rated_speed = config.servo_model.no_load_speed_rad_s
        if settings.max_goal_speed_rad_s > rated_speed:
            raise ValueError(f'max_goal_speed_rad_s {settings.max_goal_speed_rad_s} is above the '
                             f'{config.servo_model.name} rated no-load speed at '
                             f'{config.servo_model.supply_voltage_v} V ({rated_speed:.4g} rad/s)')
        #: The goal guard's limits (guard.limit_goal): every goal sent is held to them.
        self.limits = GoalLimits(position_rad=config.joint_limit_rad,
                                 speed_rad_s=settings.max_goal_speed_rad_s or rated_speed,
                                 accel_rad_s2=settings.max_goal_accel_rad_s2)
        self._lock = threading.Lock()
        self._command: JointCommand | None = None
        self._command_s: float | None = None
        self._dropped = False
        self._torque_request: bool | None = None
        self.torque_wanted = settings.torque_on_start
        self.connected = False
        self.state = 'disconnected'
        self.last_error = ''
        self._next_attempt_s = 0.0
        self._backoff_s = settings.reconnect_min_s
        self._last_cycle_s: float | None = None
        self._cycle_times: list[float] = []
        self._slow_index = 0
        self._next_slow_s = 0.0
        #: the event counters by name (the fields of health.Counters), counted in place
        self.counters = dataclasses.asdict(Counters())
        self.holding = True
        #: the servos the last cycle found silent (IDs): every other one holds for them
        self._silent_ids: tuple[int, ...] = ()
        #: servos whose compliance slopes are to be written after this cycle's reads
        #: (True: the probe's, False: their own)
        self._slope_writes: list[tuple[ServoChannel, bool]] = []
        #: a jam was found or cleared this cycle: health is sent at once (bus_process)
        self.jam_changed = False
        self.sample: JointSample | None = None

    # -- inputs (any thread) -------------------------------------------------------------------
    def submit_command(self, names, positions, velocities, now_s: float) -> JointCommand:
        """Validate and store a command. Raises CommandRejectedError (counted)."""
        try:
            command = validate_command(self.joint_names, names, positions, velocities)
        except CommandRejectedError as exc:
            with self._lock:
                self.counters['rejected_commands'] += 1
                self.counters[f'rejected_{exc.kind}'] += 1
            raise
        with self._lock:
            self._command, self._command_s = command, now_s
            self._dropped = False
            self.counters['commands'] += 1
        return command

    def drop_command(self) -> None:
        """Forget the current command: hold from the next cycle on (the node refuses the
        commands on the topic: a publisher it does not allow is there), counted
        ``interlock_holds``. The next command submitted ends the hold."""
        with self._lock:
            self._command = self._command_s = None
            self._dropped = True

    def torque_request_pending(self) -> bool:
        with self._lock:
            return self._torque_request is not None

    def request_torque(self, enabled: bool) -> None:
        """Ask the bus thread to torque every servo on/off at its next cycle."""
        with self._lock:
            self._torque_request = enabled
            self.torque_wanted = enabled

    # -- connection ----------------------------------------------------------------------------
    def _disconnect(self, now_s: float, reason: str) -> None:
        self.bus.close()
        was = self.connected
        self.connected = False
        self.state = 'disconnected'
        self.last_error = reason
        if was:
            self._backoff_s = self.settings.reconnect_min_s
        self._next_attempt_s = now_s + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2, self.settings.reconnect_max_s)
        for ch in self.channels:
            ch.resuming = True

    def connect(self, now_s: float) -> None:
        """Open the port, verify and configure every servo. Raises BusError subclasses."""
        self.bus.open()
        try:
            self._verify_models()
            for ch in self.channels:
                self._configure(ch)
            for ch in self.channels:
                self._read_state_strict(ch, now_s)
                self._start_goal(ch, ch.position_reg)
                ch.alarm = False
                ch.alarm_clear_since_s = None
            self._apply_torque(self.torque_wanted)
        except BusError:
            self.bus.close()
            raise
        self.connected = True
        self.state = 'running'
        self.last_error = ''
        self._backoff_s = self.settings.reconnect_min_s
        self._last_cycle_s = None

    def _verify_models(self) -> None:
        missing, wrong = [], []
        for ch in self.channels:
            try:
                model = self.bus.ping(ch.spec.id)
            except (NoReplyError, CorruptReplyError):
                missing.append(ch.spec.id)
                continue
            if model != self.config.servo_model.model_number:
                wrong.append(f'{ch.spec.id} (model {model})')
        if missing or wrong:
            parts = []
            if missing:
                parts.append(f'no reply from IDs {missing}')
            if wrong:
                parts.append(f'wrong model at IDs {wrong}, expected '
                             f'{self.config.servo_model.model_number}')
            raise ServoCheckError('; '.join(parts))

    def desired_eeprom(self, ch: ServoChannel) -> dict[int, int]:
        """EEPROM settings the stack relies on, per address (2-byte registers as values)."""
        cw, ccw = ch.mapping.register_limits
        return {
            Addr.RETURN_DELAY_TIME: self.settings.return_delay_us // 2,
            Addr.CW_ANGLE_LIMIT: cw,
            Addr.CCW_ANGLE_LIMIT: ccw,
            Addr.MAX_TORQUE: self.settings.max_torque_register,
            Addr.STATUS_RETURN_LEVEL: 2,
            Addr.ALARM_SHUTDOWN: ALARM_SHUTDOWN_BITS,
        }

    def _configure(self, ch: ServoChannel) -> None:
        sid = ch.spec.id
        want = self.desired_eeprom(ch)
        current = self.bus.read_block(sid, 0, 19)

        def value(status, address):
            size = rx64.REGISTER_AT[address].size
            return status.u16(address) if size == 2 else status.u8(address)

        for address, wanted in want.items():
            if value(current, address) != wanted:  # EEPROM: write only what differs
                size = rx64.REGISTER_AT[address].size
                self.bus.write(sid, address, u16(wanted) if size == 2 else bytes((wanted,)))
        readback = self.bus.read_block(sid, 0, 19)
        bad = {rx64.REGISTER_AT[a].name: value(readback, a) for a, w in want.items()
               if value(readback, a) != w}
        if bad:
            raise ServoCheckError(f'settings did not read back: {bad}', servo_id=sid)
        # RAM: Torque Limit back to Max Torque (it may be 0 after an alarm shutdown).
        self.bus.write(sid, Addr.TORQUE_LIMIT, u16(self.settings.max_torque_register))
        # RAM: the compliance the jam detector's thresholds come from (factory: margin 1,
        # slope 32); a probe's stiff slope left behind by a lost connection is undone
        compliance = self.bus.read_block(sid, Addr.CW_COMPLIANCE_MARGIN, 4)
        margin = max(compliance.u8(0), compliance.u8(1))
        slopes = (compliance.u8(2), compliance.u8(3))
        if ch.stiff or slopes == (PROBE_SLOPE_UNITS, PROBE_SLOPE_UNITS):
            slopes = ch.own_slopes
            self.bus.write(sid, Addr.CW_COMPLIANCE_SLOPE, bytes(slopes))
        ch.own_slopes, ch.stiff = slopes, False
        held = self.settings.stuck_error_rad / rx64.POSITION_UNIT_RAD
        ch.jam.settings = JamSettings(margin_units=margin, slope_units=max(slopes),
                                      hold_s=self.settings.stuck_timeout_s,
                                      held_error_units=held, unit_rad=rx64.POSITION_UNIT_RAD)
        ch.jam.reset()   # judged afresh from the connection on; a jam still there is found
        if ch.reported_jam:   # again (every goal starts from its measured position)
            ch.reported_jam, self.jam_changed = False, True
            ch.last_error_text = ''

    @staticmethod
    def _start_goal(ch: ServoChannel, goal_reg: int) -> None:
        """The guard starts again from ``goal_reg`` (a measured position), at rest, and ramps
        to the command at the resume speed: start-up, reconnection, torque on, recovery. The
        next SYNC_WRITE sends this goal again (the time since it was written is not known to
        the cycle); the guard counts from that one."""
        ch.goal_reg, ch.goal_rad = goal_reg, ch.mapping.to_joint(goal_reg)
        ch.goal_velocity_rad_s = 0.0
        ch.goal_s = None
        ch.resuming = True
        ch.resume_gap_rad = 0.0

    def _apply_torque(self, enabled: bool) -> None:
        if enabled:
            # Goal := present position first, so enabling torque never makes a servo jump.
            for ch in self.channels:
                if ch.position_reg is not None and not ch.alarm:
                    goal = min(max(ch.position_reg, ch.mapping.register_limits[0]),
                               ch.mapping.register_limits[1])
                    self.bus.write(ch.spec.id, Addr.GOAL_POSITION, u16(goal))
                    self._start_goal(ch, goal)
        self.bus.write_broadcast(Addr.TORQUE_ENABLE, bytes((int(enabled),)))

    def shutdown(self) -> None:
        """Torque off (broadcast) and close the port; errors are ignored (best effort)."""
        if self.bus.is_open:
            try:
                self.bus.write_broadcast(Addr.TORQUE_ENABLE, b'\x00')
            except BusError:
                pass
        self.bus.close()
        self.connected = False

    # -- the cycle -----------------------------------------------------------------------------
    def cycle(self, now_s: float, while_waiting: Callable[[], None] | None = None) -> None:
        """One control cycle (or one reconnection attempt). Never raises BusError.

        ``while_waiting`` (optional) is called once per connected cycle while the first status
        packet is on the wire (after the SYNC_WRITE and the first READ went out: at least
        their wire time, 0.7 ms for eight servos at 1 Mbps): work that does not use the bus,
        such as sending out the previous cycle's sample, costs the cycle no time there.
        """
        if not self.connected:
            if now_s < self._next_attempt_s:
                return
            try:
                self.connect(now_s)
                self.counters['reconnects'] += 1
            except BusError as exc:
                self.counters['connect_failures'] += 1
                self._disconnect(now_s, str(exc))
            return
        try:
            self._cycle_connected(now_s, while_waiting)
        except PortError as exc:
            self.counters['port_errors'] += 1
            self._disconnect(now_s, str(exc))

    def _cycle_connected(self, now_s: float, while_waiting: Callable[[], None] | None) -> None:
        with self._lock:
            request, self._torque_request = self._torque_request, None
            command, command_s, dropped = self._command, self._command_s, self._dropped
        if request is not None:
            self._apply_torque(request)
        if self._last_cycle_s is not None:
            self._cycle_times.append(now_s)
            if len(self._cycle_times) > 200:
                del self._cycle_times[:-200]
        self._last_cycle_s = now_s
        fresh = command is not None and now_s - command_s <= self.settings.command_timeout_s
        jammed = self.jammed_servos()
        silent = self.silent_servos()
        if fresh and jammed and not self.holding:
            self.counters['jam_holds'] += 1
        elif fresh and silent and not self.holding:
            self.counters['silent_holds'] += 1
        elif not fresh and not self.holding:
            self.counters['interlock_holds' if dropped else 'watchdog_holds'] += 1
        if self._silent_ids and not silent:   # it answers again: back to the gait, ramped
            for ch in self.channels:
                ch.resuming, ch.resume_gap_rad = True, 0.0
        self._silent_ids = tuple(ch.spec.id for ch in silent)
        self.holding = not fresh or bool(jammed) or bool(silent)
        if self.torque_wanted:
            self._write_goals(command if fresh else None, now_s,
                              hold_others=bool(jammed) or bool(silent))
        recover = self._read_states(now_s, while_waiting)
        if now_s >= self._next_slow_s:
            self._next_slow_s = now_s + self.settings.slow_read_period_s / len(self.channels)
            ch = self.channels[self._slow_index % len(self.channels)]
            self._slow_index += 1
            self._read_slow(ch, now_s)
        for ch in recover:
            self._recover(ch)
        self._write_slopes(now_s)
        self.counters['cycles'] += 1
        self._publish_sample(now_s)

    def jammed_servos(self) -> list[ServoChannel]:
        """The servos the jam detector holds as jammed (relaxed, or being retried)."""
        return [ch for ch in self.channels if ch.jam.jammed]

    def silent_servos(self) -> list[ServoChannel]:
        """The servos that left the last :data:`SILENT_HOLD_READS` reads in a row unanswered
        (torque on, no alarm). Counted in reads, not seconds: a loop the host delayed has
        old readings of every servo, and no servo is silent for that."""
        if not self.torque_wanted:
            return []
        return [ch for ch in self.channels
                if not ch.alarm and ch.unanswered >= SILENT_HOLD_READS]

    def _write_goals(self, command: JointCommand | None, now_s: float, *,
                     hold_others: bool = False) -> None:
        """The cycle's SYNC_WRITE: each servo's target (the command, clamped to the joint
        limit; without a fresh command, where its goal can stop) through the guard
        (:func:`~fumsnake_driver.guard.limit_goal`: the servo's rated speed, the acceleration
        limit, the resume ramp), relative to the last goal sent to it.

        While a servo is jammed (``hold_others``) every other servo holds (its target is where
        its goal can stop, as without a command); the jammed one keeps the goal it was relaxed
        to (its shaft), except while it is retried: then it follows the command (with the
        resume ramp, from its shaft)."""
        items = {}
        clamped_joints = 0
        settings = self.settings
        limits = self.limits
        limit = limits.position_rad
        speed_margin = settings.speed_margin
        tracking_gain = settings.tracking_gain_per_s
        min_speed = settings.min_speed_rad_s
        max_speed = limits.speed_rad_s
        resume_speed = settings.resume_speed_rad_s
        for i, ch in enumerate(self.channels):
            if ch.alarm or ch.position_reg is None:
                continue
            mapping = ch.mapping
            measured = ch.position_rad
            if ch.goal_rad is None:  # never happens after connect()
                self._start_goal(ch, ch.position_reg)
            jam_state = ch.jam.state
            if jam_state is State.JAMMED:  # relaxed: the goal stays at the jammed shaft
                ch.goal_velocity_rad_s, ch.goal_s = 0.0, now_s
                items[ch.spec.id] = _GOAL_SLICE.pack(ch.goal_reg, rx64.speed_register(
                    min(min_speed, max_speed)))
                continue
            if command is not None and (not hold_others or jam_state is State.RETRYING):
                target, velocity = command.positions[i], command.velocities[i]
                if abs(target) > limit:
                    clamped_joints += 1
                    target = math.copysign(limit, target)
            else:  # hold: where the goal comes to rest (no overshoot and return)
                target = stopping_point(limits, ch.goal_rad, ch.goal_velocity_rad_s)
                velocity = 0.0
                if hold_others and jam_state is State.FOLLOWING:
                    # another servo is jammed: one at its torque limit yields to its shaft
                    target = hold_target(target, measured, self._load_fraction(ch))
            if jam_state is State.RETRYING:
                # a retry needs the goal away from the shaft: at least RETRY_NUDGE_UNITS,
                # towards the command (a command near the shaft, or none, proves nothing)
                target = retry_goal(ch.position_rad, target, limit_rad=limit,
                                    unit_rad=rx64.POSITION_UNIT_RAD)
            dt = 0.0 if ch.goal_s is None else min(now_s - ch.goal_s, MAX_GOAL_DT_S)
            if ch.resuming:
                before = target - ch.goal_rad   # the gait now against the goal sent last
                goal, goal_velocity = limit_goal(limits, ch.goal_rad, ch.goal_velocity_rad_s,
                                                 target, dt, speed_rad_s=resume_speed)
                # until the ramp meets a commanded target: holding (no fresh command yet, as
                # right after a restart) is not the end of the ramp. Meeting a moving gait is
                # landing on it, or the gait passing the goal between two writes (it came
                # towards the goal faster than one write of the ramp covers)
                after = target - goal
                crossed = ch.resume_gap_rad != 0.0 and (before > 0.0) != (ch.resume_gap_rad > 0.0)
                ch.resume_gap_rad = after if command is not None else 0.0
                ch.resuming = command is None or not (abs(after) <= 1e-9 or crossed)
            else:
                goal, goal_velocity = limit_goal(limits, ch.goal_rad, ch.goal_velocity_rad_s,
                                                 target, dt)
            # Feed-forward of the commanded velocity plus catch-up on the measured position
            # error: a servo that lags (load, its own dynamics) is allowed to close the gap.
            speed = max(min(abs(velocity), max_speed) * speed_margin
                        + tracking_gain * abs(goal - measured), min_speed)
            if ch.resuming:
                speed = min(speed, resume_speed)
            goal_reg, _ = mapping.to_register(goal)
            if not mapping.in_limits(goal_reg):  # third line of defence
                raise GoalOutOfRangeError(f'servo {ch.spec.id}: goal {goal_reg} outside '
                                          f'{mapping.register_limits}')
            items[ch.spec.id] = _GOAL_SLICE.pack(goal_reg,
                                                 rx64.speed_register(min(speed, max_speed)))
            ch.goal_reg, ch.goal_rad = goal_reg, goal
            ch.goal_velocity_rad_s, ch.goal_s = goal_velocity, now_s
        if clamped_joints:
            self.counters['clamped_joints'] += clamped_joints
            self.counters['clamped_commands'] += 1
        if items:  # sent together with the cycle's first state read (one write())
            self.bus.sync_write(Addr.GOAL_POSITION, 4, items, defer=True)

    def _read_states(self, now_s: float,
                     while_waiting: Callable[[], None] | None) -> list[ServoChannel]:
        """The cycle's state READs, one per servo, pipelined: each READ goes out as soon as the
        previous status packet is in, and that packet is decoded, stored and supervised while
        the next one is on the wire. Returns the servos whose alarm cleared (their recovery
        writes wait until the bus is free)."""
        channels = self.channels
        requests = self._state_requests
        recover = []
        self.bus.send_read(*requests[0])
        if while_waiting is not None:
            while_waiting()
        for k, ch in enumerate(channels):
            try:
                status = self.bus.receive_read(requests[k + 1] if k + 1 < len(requests)
                                               else None)
            except NoReplyError as exc:
                ch.comm_errors['no_reply'] += 1
                ch.unanswered += 1
                ch.last_error_text = str(exc)
                continue
            except CorruptReplyError as exc:   # it answered, garbled
                ch.comm_errors['corrupt'] += 1
                ch.unanswered = 0
                ch.last_error_text = str(exc)
                continue
            except ServoRejectedError as exc:
                ch.comm_errors['rejected'] += 1
                ch.unanswered = 0
                ch.last_error_text = str(exc)
                continue
            ch.unanswered = 0
            self._take_state(ch, status, now_s)
            if self._supervise(ch, now_s):
                recover.append(ch)
        return recover

    def _read_state_strict(self, ch: ServoChannel, now_s: float, attempts: int = 3) -> None:
        """State read at start-up: retried, and raised if it keeps failing (the position is
        needed before the torque goes on)."""
        for attempt in range(attempts):
            try:
                status = self.bus.read_state(ch.spec.id, STATE_ADDRESS, STATE_LENGTH)
            except (NoReplyError, CorruptReplyError):
                if attempt == attempts - 1:
                    raise
                continue
            self._take_state(ch, status, now_s)
            return

    def _take_state(self, ch: ServoChannel, status, now_s: float) -> None:
        """Store a state block (Torque Limit .. Present Load) and its joint-space values."""
        (ch.torque_limit_reg, ch.position_reg, ch.speed_reg,
         ch.load_reg) = _STATE_BLOCK.unpack(status.data)
        ch.error = status.error
        ch.last_ok_s = now_s
        mapping = ch.mapping
        ch.joint_state = (mapping.to_joint(ch.position_reg),
                          mapping.speed_to_joint(ch.speed_reg),
                          mapping.load_to_effort(ch.load_reg, self.stall_torque_nm))

    def _read_slow(self, ch: ServoChannel, now_s: float) -> None:
        try:
            status = self.bus.read_state(ch.spec.id, SLOW_ADDRESS, SLOW_LENGTH)
        except (NoReplyError, CorruptReplyError, ServoRejectedError) as exc:
            key = 'no_reply' if isinstance(exc, NoReplyError) else \
                'corrupt' if isinstance(exc, CorruptReplyError) else 'rejected'
            ch.comm_errors[key] += 1
            ch.last_error_text = str(exc)
            return
        ch.voltage_v = status.u8(0) / 10.0
        ch.temperature_c = float(status.u8(1))
        ch.error = status.error

    def _supervise(self, ch: ServoChannel, now_s: float) -> bool:
        """Alarm and jam detection on the state just read; True when the servo's alarm has
        stayed clear long enough for :meth:`_recover` (which the caller runs once the bus is
        free)."""
        shutdown_bits = ch.error & ALARM_SHUTDOWN_BITS
        recover = False
        tripped = self.torque_wanted and (ch.torque_limit_reg == 0 or shutdown_bits)
        if not ch.alarm and tripped and ch.torque_limit_reg == 0:
            ch.alarm = True
            ch.alarms += 1
            ch.alarm_clear_since_s = None
            ch.last_error_text = f'alarm shutdown: {"+".join(error_names(ch.error)) or "?"}'
        if ch.alarm:
            if shutdown_bits:
                ch.alarm_clear_since_s = None
            elif ch.alarm_clear_since_s is None:
                ch.alarm_clear_since_s = now_s
            elif now_s - ch.alarm_clear_since_s >= self.settings.alarm_clear_s:
                recover = True
        # Jams (fumsnake_driver.jam): torque on, no alarm, a goal sent and the shaft read. A
        # jammed servo's alarm keeps it jammed and every other servo held (a soak: a jammed
        # joint2_h's overload alarm ended the hold, the others resumed the gait and its
        # neighbour on the same universal joint stalled 0.2 s later)
        if ch.alarm and self.torque_wanted and ch.jam.jammed:
            action = ch.jam.alarmed(now_s)
            if action is not Action.NONE:
                self._jam_action(ch, action)
        elif not self.torque_wanted or ch.alarm or ch.goal_reg is None \
                or ch.torque_limit_reg == 0:
            if ch.jam.state is not State.FOLLOWING or ch.stiff:
                self._jam_action(ch, Action.CLEAR if ch.jam.jammed else Action.RESTORE)
            ch.jam.reset()
        else:
            action = ch.jam.update(now_s, goal=ch.goal_reg, position=ch.position_reg,
                                   load_fraction=self._load_fraction(ch))
            if action is not Action.NONE:
                self._jam_action(ch, action)
        return recover

    @staticmethod
    def _load_fraction(ch: ServoChannel) -> float:
        """|Present Load| as a fraction of the servo's Torque Limit (0 while it is 0)."""
        if not ch.torque_limit_reg:
            return 0.0
        return abs(rx64.decode_directional(ch.load_reg)) / ch.torque_limit_reg

    def _jam_action(self, ch: ServoChannel, action: Action) -> None:
        """Carry out what the jam detector asked (the slope writes wait until the cycle's reads
        are done: :meth:`_write_slopes`)."""
        pending = any(c is ch for c, _ in self._slope_writes)
        self._slope_writes = [(c, st) for c, st in self._slope_writes if c is not ch]
        if action in (Action.STIFFEN, Action.RETRY):
            self._slope_writes.append((ch, True))
        elif ch.stiff or pending:
            self._slope_writes.append((ch, False))
        if action is Action.RELAX:
            # stop pushing into the jam: the goal goes to the shaft and stays there
            self._start_goal(ch, min(max(ch.position_reg, ch.mapping.register_limits[0]),
                                     ch.mapping.register_limits[1]))
            if not ch.reported_jam:
                ch.reported_jam = self.jam_changed = True
            ch.last_error_text = f'jammed: {ch.jam.evidence.text()}'
        elif action is Action.RETRY:
            self._start_goal(ch, min(max(ch.position_reg, ch.mapping.register_limits[0]),
                                     ch.mapping.register_limits[1]))
        elif action is Action.CLEAR:
            ch.reported_jam, self.jam_changed = False, True
            ch.last_error_text = ''
            if not self.jammed_servos():   # every servo back to the gait, ramped
                for other in self.channels:
                    other.resuming = True
                    other.resume_gap_rad = 0.0

    def _write_slopes(self, now_s: float) -> None:
        """The compliance slopes the jam detector asked for this cycle (a probe's, or the
        servo's own), after the reads. A servo that does not answer keeps its request, tried
        again at most every :data:`SLOPE_RETRY_S` (a WRITE without a reply costs the SDK's
        34 ms timeout: an absent servo must not stall every cycle)."""
        writes, self._slope_writes = self._slope_writes, []
        for ch, stiff in writes:
            if now_s < ch.slope_retry_s:
                self._slope_writes.append((ch, stiff))
                continue
            slopes = (PROBE_SLOPE_UNITS, PROBE_SLOPE_UNITS) if stiff else ch.own_slopes
            try:
                self.bus.write(ch.spec.id, Addr.CW_COMPLIANCE_SLOPE, bytes(slopes))
            except (NoReplyError, CorruptReplyError, ServoRejectedError) as exc:
                ch.last_error_text = f'compliance write failed: {exc}'
                ch.slope_retry_s = now_s + SLOPE_RETRY_S
                self._slope_writes.append((ch, stiff))
                continue
            ch.stiff = stiff

    def _recover(self, ch: ServoChannel) -> None:
        """Re-enable a servo after its alarm cleared, starting from its measured position."""
        sid = ch.spec.id
        try:
            goal = min(max(ch.position_reg, ch.mapping.register_limits[0]),
                       ch.mapping.register_limits[1])
            self.bus.write(sid, Addr.GOAL_POSITION, u16(goal))
            self.bus.write(sid, Addr.TORQUE_LIMIT, u16(self.settings.max_torque_register))
            self.bus.write(sid, Addr.TORQUE_ENABLE, b'\x01')
        except (NoReplyError, CorruptReplyError, ServoRejectedError) as exc:
            ch.last_error_text = f'recovery failed: {exc}'
            return
        self._start_goal(ch, goal)
        ch.alarm = False
        ch.alarm_clear_since_s = None
        ch.recoveries += 1
        ch.torque_limit_reg = self.settings.max_torque_register

    # -- outputs -------------------------------------------------------------------------------
    def _publish_sample(self, now_s: float) -> None:
        pos, vel, eff = zip(*(ch.joint_state for ch in self.channels), strict=True)
        sample = JointSample(now_s, self.joint_names, pos, vel, eff)
        with self._lock:
            self.sample = sample

    def latest_sample(self) -> JointSample | None:
        with self._lock:
            return self.sample

    def loop_rate_hz(self) -> float:
        times = self._cycle_times[-100:]
        if len(times) < 2 or times[-1] == times[0]:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0])

    def health(self, now_s: float) -> BusHealth:
        """A snapshot for diagnostics (typed, picklable: it crosses the bus process's pipe)."""
        with self._lock:
            counters = Counters(**self.counters)
        servos = tuple(ServoHealth(
            id=ch.spec.id, joint=ch.spec.joint, alarm=ch.alarm, stuck=ch.reported_jam,
            error=ch.error, error_flags='+'.join(error_names(ch.error)) or 'none',
            temperature_c=ch.temperature_c, voltage_v=ch.voltage_v,
            age_s=math.inf if ch.last_ok_s is None else max(0.0, now_s - ch.last_ok_s),
            alarms=ch.alarms, recoveries=ch.recoveries, comm_errors=CommErrors(**ch.comm_errors),
            position_rad=ch.position_rad, goal_register=ch.goal_reg,
            last_error=ch.last_error_text, resuming=ch.resuming,
            jam=jam_report(ch.jam)) for ch in self.channels)
        return BusHealth(state=self.state, connected=self.connected, last_error=self.last_error,
                         loop_rate_hz=self.loop_rate_hz(), counters=counters,
                         torque_wanted=self.torque_wanted, holding=self.holding, servos=servos,
                         silent_ids=self._silent_ids if self.connected else ())

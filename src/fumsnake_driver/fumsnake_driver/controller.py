"""The driver's control logic, free of ROS: the one object the bus loop owns. Its inputs
(commands, torque requests), the cycle, connection and reconnection with back-off, the
watchdog and its outputs (samples, health). Every method that depends on time takes ``now_s``
(monotonic seconds).

One :class:`Controller` owns one :class:`~fumsnake_driver.bus.Rx64Bus`. ``cycle(now_s)`` is
called repeatedly from one thread (the node's bus thread); inputs and outputs
(:class:`~fumsnake_driver.channel.JointSample`, :meth:`Controller.health`: a
:class:`~fumsnake_driver.health.BusHealth`) cross threads under a lock. The cycle's order is
written here (:meth:`Controller._cycle_connected`); its pieces are the package's modules by job:
:mod:`~fumsnake_driver.commands` (validation), :mod:`~fumsnake_driver.channel` (what is known
of each servo), :mod:`~fumsnake_driver.start_up` (verification and configuration),
:mod:`~fumsnake_driver.goals` (the SYNC_WRITE through the goal guard) and
:mod:`~fumsnake_driver.supervision` (alarms and jams).
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import math
import struct
import threading
from typing import TYPE_CHECKING

from fumsnake_description.robot_config import RobotConfig
from fumsnake_driver import rx64
from fumsnake_driver.bus import SLOW_ADDRESS, SLOW_LENGTH, STATE_ADDRESS, STATE_LENGTH, Rx64Bus
from fumsnake_driver.channel import JointSample, ServoChannel, jam_report
from fumsnake_driver.commands import JointCommand, validate_command
from fumsnake_driver.errors import (
    BusError,
    CommandRejectedError,
    CorruptReplyError,
    NoReplyError,
    PortError,
    ServoRejectedError,
)
from fumsnake_driver.goals import start_goal, write_goals
from fumsnake_driver.guard import GoalLimits
from fumsnake_driver.health import SILENT_HOLD_READS, BusHealth, CommErrors, Counters, ServoHealth
from fumsnake_driver.protocol1 import error_names
from fumsnake_driver.rx64 import Addr
from fumsnake_driver.start_up import apply_torque, configure, verify_models
from fumsnake_driver.supervision import Supervision

if TYPE_CHECKING:  # its schema's module imports this one's package modules
    from fumsnake_driver.parameters import DriverSettings

#: The state block read every cycle (see fumsnake_driver.bus.STATE_ADDRESS): four registers.
_STATE_BLOCK = struct.Struct(f'<{STATE_LENGTH // 2}H')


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
        #: alarms and jams, and the compliance writes they need
        self.supervision = Supervision(self.channels, settings)
        self.sample: JointSample | None = None

    @property
    def jam_changed(self) -> bool:
        """A jam was found or cleared since it was last set False: health is sent at once
        (bus_process)."""
        return self.supervision.jam_changed

    @jam_changed.setter
    def jam_changed(self, changed: bool) -> None:
        self.supervision.jam_changed = changed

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
            verify_models(self.bus, self.channels, self.config.servo_model.model_number)
            for ch in self.channels:
                if configure(self.bus, ch, self.settings):   # a jam report cleared
                    self.jam_changed = True
            for ch in self.channels:
                self._read_state_strict(ch, now_s)
                start_goal(ch, ch.position_reg)
                ch.alarm = False
                ch.alarm_clear_since_s = None
            apply_torque(self.bus, self.channels, self.torque_wanted)
        except BusError:
            self.bus.close()
            raise
        self.connected = True
        self.state = 'running'
        self.last_error = ''
        self._backoff_s = self.settings.reconnect_min_s
        self._last_cycle_s = None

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
            apply_torque(self.bus, self.channels, request)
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
            write_goals(self.bus, self.channels, self.settings, self.limits, self.counters,
                        command if fresh else None, now_s,
                        hold_others=bool(jammed) or bool(silent))
        recover = self._read_states(now_s, while_waiting)
        if now_s >= self._next_slow_s:
            self._next_slow_s = now_s + self.settings.slow_read_period_s / len(self.channels)
            ch = self.channels[self._slow_index % len(self.channels)]
            self._slow_index += 1
            self._read_slow(ch, now_s)
        for ch in recover:
            self.supervision.recover(self.bus, ch)
        self.supervision.write_slopes(self.bus, now_s)
        self.counters['cycles'] += 1
        self._publish_sample(now_s)

    def jammed_servos(self) -> list[ServoChannel]:
        """The servos the jam detector holds as jammed (relaxed, or being retried)."""
        return self.supervision.jammed_servos()

    def silent_servos(self) -> list[ServoChannel]:
        """The servos that left the last :data:`SILENT_HOLD_READS` reads in a row unanswered
        (torque on, no alarm). Counted in reads, not seconds: a loop the host delayed has
        old readings of every servo, and no servo is silent for that."""
        if not self.torque_wanted:
            return []
        return [ch for ch in self.channels
                if not ch.alarm and ch.unanswered >= SILENT_HOLD_READS]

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
            if self.supervision.supervise(ch, now_s, self.torque_wanted):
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

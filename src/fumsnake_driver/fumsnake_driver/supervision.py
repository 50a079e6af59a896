"""Supervision of the servos, on each state just read: the alarm shutdowns (recovered once their
condition stayed clear) and the jams (what :class:`~fumsnake_driver.jam.JamDetector` asks for:
relax, probe with a stiff slope, retry, clear), with the compliance writes they need after the
cycle's reads. Pure; one :class:`Supervision` per controller (docs/driver.md "Faults", "Jams")."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.channel import ServoChannel
from fumsnake_driver.errors import CorruptReplyError, NoReplyError, ServoRejectedError
from fumsnake_driver.goals import start_goal
from fumsnake_driver.jam import PROBE_SLOPE_UNITS, Action, State
from fumsnake_driver.protocol1 import error_names, u16
from fumsnake_driver.rx64 import Addr
from fumsnake_driver.start_up import ALARM_SHUTDOWN_BITS

if TYPE_CHECKING:  # its schema's module imports this package's modules
    from fumsnake_driver.parameters import DriverSettings

#: A compliance-slope write the servo did not answer is tried again after this long, s.
SLOPE_RETRY_S = 1.0


class Supervision:
    """The alarms and jams of a controller's servos (``channels``), and the compliance-slope
    writes the jam detector asked for (:attr:`slope_writes`, done by :meth:`write_slopes`)."""

    def __init__(self, channels: Sequence[ServoChannel], settings: DriverSettings):
        self.channels = channels
        self.settings = settings
        #: servos whose compliance slopes are to be written after this cycle's reads
        #: (True: the probe's, False: their own)
        self.slope_writes: list[tuple[ServoChannel, bool]] = []
        #: a jam was found or cleared this cycle: health is sent at once (bus_process)
        self.jam_changed = False

    def jammed_servos(self) -> list[ServoChannel]:
        """The servos the jam detector holds as jammed (relaxed, or being retried)."""
        return [ch for ch in self.channels if ch.jam.jammed]

    def supervise(self, ch: ServoChannel, now_s: float, torque_wanted: bool) -> bool:
        """Alarm and jam detection on the state just read; True when the servo's alarm has
        stayed clear long enough for :meth:`recover` (which the caller runs once the bus is
        free)."""
        shutdown_bits = ch.error & ALARM_SHUTDOWN_BITS
        recover = False
        tripped = torque_wanted and (ch.torque_limit_reg == 0 or shutdown_bits)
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
        if ch.alarm and torque_wanted and ch.jam.jammed:
            action = ch.jam.alarmed(now_s)
            if action is not Action.NONE:
                self.jam_action(ch, action)
        elif not torque_wanted or ch.alarm or ch.goal_reg is None \
                or ch.torque_limit_reg == 0:
            if ch.jam.state is not State.FOLLOWING or ch.stiff:
                self.jam_action(ch, Action.CLEAR if ch.jam.jammed else Action.RESTORE)
            ch.jam.reset()
        else:
            action = ch.jam.update(now_s, goal=ch.goal_reg, position=ch.position_reg,
                                   load_fraction=ch.load_fraction)
            if action is not Action.NONE:
                self.jam_action(ch, action)
        return recover

    def jam_action(self, ch: ServoChannel, action: Action) -> None:
        """Carry out what the jam detector asked (the slope writes wait until the cycle's reads
        are done: :meth:`write_slopes`)."""
        pending = any(c is ch for c, _ in self.slope_writes)
        self.slope_writes = [(c, st) for c, st in self.slope_writes if c is not ch]
        if action in (Action.STIFFEN, Action.RETRY):
            self.slope_writes.append((ch, True))
        elif ch.stiff or pending:
            self.slope_writes.append((ch, False))
        if action is Action.RELAX:
            # stop pushing into the jam: the goal goes to the shaft and stays there
            start_goal(ch, ch.held_register)
            if not ch.reported_jam:
                ch.reported_jam = self.jam_changed = True
            ch.last_error_text = f'jammed: {ch.jam.evidence.text()}'
        elif action is Action.RETRY:
            start_goal(ch, ch.held_register)
        elif action is Action.CLEAR:
            ch.reported_jam, self.jam_changed = False, True
            ch.last_error_text = ''
            if not self.jammed_servos():   # every servo back to the gait, ramped
                for other in self.channels:
                    other.resuming = True
                    other.resume_gap_rad = 0.0

    def write_slopes(self, bus: Rx64Bus, now_s: float) -> None:
        """The compliance slopes the jam detector asked for this cycle (a probe's, or the
        servo's own), after the reads. A servo that does not answer keeps its request, tried
        again at most every :data:`SLOPE_RETRY_S` (a WRITE without a reply costs the SDK's
        34 ms timeout: an absent servo must not stall every cycle)."""
        writes, self.slope_writes = self.slope_writes, []
        for ch, stiff in writes:
            if now_s < ch.slope_retry_s:
                self.slope_writes.append((ch, stiff))
                continue
            slopes = (PROBE_SLOPE_UNITS, PROBE_SLOPE_UNITS) if stiff else ch.own_slopes
            try:
                bus.write(ch.spec.id, Addr.CW_COMPLIANCE_SLOPE, bytes(slopes))
            except (NoReplyError, CorruptReplyError, ServoRejectedError) as exc:
                ch.last_error_text = f'compliance write failed: {exc}'
                ch.slope_retry_s = now_s + SLOPE_RETRY_S
                self.slope_writes.append((ch, stiff))
                continue
            ch.stiff = stiff

    def recover(self, bus: Rx64Bus, ch: ServoChannel) -> None:
        """Re-enable a servo after its alarm cleared, starting from its measured position."""
        sid = ch.spec.id
        try:
            goal = ch.held_register
            bus.write(sid, Addr.GOAL_POSITION, u16(goal))
            bus.write(sid, Addr.TORQUE_LIMIT, u16(self.settings.max_torque_register))
            bus.write(sid, Addr.TORQUE_ENABLE, b'\x01')
        except (NoReplyError, CorruptReplyError, ServoRejectedError) as exc:
            ch.last_error_text = f'recovery failed: {exc}'
            return
        start_goal(ch, goal)
        ch.alarm = False
        ch.alarm_clear_since_s = None
        ch.recoveries += 1
        ch.torque_limit_reg = self.settings.max_torque_register

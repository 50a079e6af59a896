"""Start-up of the servos (at connect and after every reconnection): their models verified,
the EEPROM and RAM settings the stack relies on written and read back, the jam detector set
from each servo's compliance, and torque on or off without a jump. Pure: functions over the
controller's bus, channels and settings (docs/driver.md "Start-up")."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from fumsnake_driver import rx64
from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.channel import ServoChannel
from fumsnake_driver.errors import CorruptReplyError, NoReplyError, ServoCheckError
from fumsnake_driver.goals import start_goal
from fumsnake_driver.jam import PROBE_SLOPE_UNITS, JamSettings
from fumsnake_driver.protocol1 import ErrorBit, u16
from fumsnake_driver.rx64 import Addr

if TYPE_CHECKING:  # its schema's module imports this package's modules
    from fumsnake_driver.parameters import DriverSettings

#: The Alarm Shutdown register written to every servo: torque off on overload or overheating
#: (the controller recovers them: docs/driver.md "Faults"); not a parameter.
ALARM_SHUTDOWN_BITS = int(ErrorBit.OVERLOAD | ErrorBit.OVERHEATING)


def verify_models(bus: Rx64Bus, channels: Sequence[ServoChannel], model_number: int) -> None:
    """Every servo answers a PING with the robot config's model number. Raises
    ServoCheckError naming the missing and the wrong ones."""
    missing, wrong = [], []
    for ch in channels:
        try:
            model = bus.ping(ch.spec.id)
        except (NoReplyError, CorruptReplyError):
            missing.append(ch.spec.id)
            continue
        if model != model_number:
            wrong.append(f'{ch.spec.id} (model {model})')
    if missing or wrong:
        parts = []
        if missing:
            parts.append(f'no reply from IDs {missing}')
        if wrong:
            parts.append(f'wrong model at IDs {wrong}, expected '
                         f'{model_number}')
        raise ServoCheckError('; '.join(parts))


def desired_eeprom(ch: ServoChannel, settings: DriverSettings) -> dict[int, int]:
    """EEPROM settings the stack relies on, per address (2-byte registers as values)."""
    cw, ccw = ch.mapping.register_limits
    return {
        Addr.RETURN_DELAY_TIME: settings.return_delay_us // 2,
        Addr.CW_ANGLE_LIMIT: cw,
        Addr.CCW_ANGLE_LIMIT: ccw,
        Addr.MAX_TORQUE: settings.max_torque_register,
        Addr.STATUS_RETURN_LEVEL: 2,
        Addr.ALARM_SHUTDOWN: ALARM_SHUTDOWN_BITS,
    }


def configure(bus: Rx64Bus, ch: ServoChannel, settings: DriverSettings) -> bool:
    """Write the EEPROM settings that differ (and read them back), Torque Limit, the servo's own
    compliance slopes (a probe's left by a lost connection undone), and the jam detector's
    settings from its compliance. Raises BusError subclasses; True when a jam on
    /diagnostics was cleared by it (judged afresh from the connection on)."""
    sid = ch.spec.id
    want = desired_eeprom(ch, settings)
    current = bus.read_block(sid, 0, 19)

    def value(status, address):
        size = rx64.REGISTER_AT[address].size
        return status.u16(address) if size == 2 else status.u8(address)

    for address, wanted in want.items():
        if value(current, address) != wanted:  # EEPROM: write only what differs
            size = rx64.REGISTER_AT[address].size
            bus.write(sid, address, u16(wanted) if size == 2 else bytes((wanted,)))
    readback = bus.read_block(sid, 0, 19)
    bad = {rx64.REGISTER_AT[a].name: value(readback, a) for a, w in want.items()
           if value(readback, a) != w}
    if bad:
        raise ServoCheckError(f'settings did not read back: {bad}', servo_id=sid)
    # RAM: Torque Limit back to Max Torque (it may be 0 after an alarm shutdown).
    bus.write(sid, Addr.TORQUE_LIMIT, u16(settings.max_torque_register))
    # RAM: the compliance the jam detector's thresholds come from (factory: margin 1,
    # slope 32); a probe's stiff slope left behind by a lost connection is undone
    compliance = bus.read_block(sid, Addr.CW_COMPLIANCE_MARGIN, 4)
    margin = max(compliance.u8(0), compliance.u8(1))
    slopes = (compliance.u8(2), compliance.u8(3))
    if ch.stiff or slopes == (PROBE_SLOPE_UNITS, PROBE_SLOPE_UNITS):
        slopes = ch.own_slopes
        bus.write(sid, Addr.CW_COMPLIANCE_SLOPE, bytes(slopes))
    ch.own_slopes, ch.stiff = slopes, False
    held = settings.stuck_error_rad / rx64.POSITION_UNIT_RAD
    ch.jam.settings = JamSettings(margin_units=margin, slope_units=max(slopes),
                                  hold_s=settings.stuck_timeout_s,
                                  held_error_units=held, unit_rad=rx64.POSITION_UNIT_RAD)
    ch.jam.reset()   # judged afresh from the connection on; a jam still there is found
    if not ch.reported_jam:   # again (every goal starts from its measured position)
        return False
    ch.reported_jam = False
    ch.last_error_text = ''
    return True


def apply_torque(bus: Rx64Bus, channels: Sequence[ServoChannel], enabled: bool) -> None:
    """Torque on or off for every servo (broadcast); on: each goal first at its present
    position, so that no servo jumps."""
    if enabled:
        # Goal := present position first, so enabling torque never makes a servo jump.
        for ch in channels:
            if ch.position_reg is not None and not ch.alarm:
                goal = ch.held_register
                bus.write(ch.spec.id, Addr.GOAL_POSITION, u16(goal))
                start_goal(ch, goal)
    bus.write_broadcast(Addr.TORQUE_ENABLE, bytes((int(enabled),)))

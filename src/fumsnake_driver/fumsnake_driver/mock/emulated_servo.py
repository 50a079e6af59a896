"""One emulated RX-64: control table with access rights and ranges, instructions, physics.

The emulator answers Protocol 1.0 instruction packets as the servo's firmware does (see
docs/driver.md, "Mock bus"): status return level, broadcast silence, the seven error bits, the
angle-limit rejection of goals, REG_WRITE/ACTION, RESET to factory values, Lock. ``step`` advances
the physics: position toward the goal at the moving speed (capped by the no-load speed, reduced by
load), present speed and load, temperature and the overload alarm shutdown. Pure: no I/O, no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from fumsnake_driver import rx64
from fumsnake_driver.mock.ground_truth import GoalWrite
from fumsnake_driver.protocol1 import BROADCAST_ID, ErrorBit, Instruction, Packet
from fumsnake_driver.rx64 import Access, Addr


@dataclass(frozen=True)
class ServoPhysics:
    """Electromechanical constants of the emulated servo (SI)."""

    stall_torque_nm: float = 5.3 * 14.8 / 18.5   # available at the supply voltage
    no_load_speed_rad_s: float = 64.0 * 14.8 / 18.5 * 2 * math.pi / 60
    supply_voltage_v: float = 14.8
    ambient_c: float = 25.0
    #: Steady-state temperature rise at stall torque, K (temperature rises with load squared).
    heating_k_at_stall: float = 70.0
    thermal_time_constant_s: float = 60.0
    #: How long the load must exceed the torque limit before the overload alarm acts.
    overload_trip_s: float = 0.5


class ServoEmulator:
    """One RX-64. ``handle`` takes a packet addressed to it (or broadcast) and returns reply bytes
    (a status packet's fields) or None; ``step`` advances the physics."""

    def __init__(self, servo_id: int, physics: ServoPhysics | None = None, *,
                 initial_position: int = rx64.POSITION_CENTRE):
        self.physics = physics or ServoPhysics()
        self.table = bytearray(rx64.CONTROL_TABLE_SIZE)
        self._factory_reset()
        self._set(Addr.ID, servo_id)
        self._set(Addr.BAUD_RATE, 1)  # configured for the 1 Mbps bus (factory would be 34)
        self.position = float(initial_position)
        self._set(Addr.GOAL_POSITION, initial_position)
        self._set(Addr.PRESENT_POSITION, initial_position)
        self.pending_write: tuple[int, bytes] | None = None
        self.external_torque_nm = 0.0   # torque the joint must exert (CCW positive, servo frame)
        self.stuck = False
        self.temperature_c = self.physics.ambient_c
        self.supply_voltage_v = self.physics.supply_voltage_v
        self._overload_s = 0.0
        self.overload_condition = False
        self.goal_writes: list[GoalWrite] = []
        self.now_s = 0.0
        #: a write changed the table since the plant last took it (see PlantLink)
        self.registers_changed = True
        self._update_sensors(0.0, 0.0)

    # -- control table -------------------------------------------------------------------------
    def _factory_reset(self):
        for reg in rx64.CONTROL_TABLE:
            self._set(reg.address, reg.init, reg.size)

    def _set(self, address: int, value: int, size: int | None = None):
        size = size or rx64.REGISTER_AT[address].size
        self.table[address] = value & 0xFF
        if size == 2:
            self.table[address + 1] = (value >> 8) & 0xFF

    def get(self, address: int) -> int:
        reg = rx64.REGISTER_AT[address]
        if reg.size == 2:
            return self.table[address] | (self.table[address + 1] << 8)
        return self.table[address]

    @property
    def id(self) -> int:
        return self.table[Addr.ID]

    @property
    def baud_bps(self) -> float:
        return rx64.baud_from_register(self.table[Addr.BAUD_RATE])

    @property
    def status_return_level(self) -> int:
        return self.table[Addr.STATUS_RETURN_LEVEL]

    @property
    def return_delay_s(self) -> float:
        return self.table[Addr.RETURN_DELAY_TIME] * rx64.RETURN_DELAY_UNIT_S

    @property
    def torque_enabled(self) -> bool:
        return bool(self.table[Addr.TORQUE_ENABLE])

    @property
    def wheel_mode(self) -> bool:
        return self.get(Addr.CW_ANGLE_LIMIT) == 0 and self.get(Addr.CCW_ANGLE_LIMIT) == 0

    def condition_bits(self) -> int:
        bits = 0
        volts = self.supply_voltage_v * 10
        if not self.table[Addr.MIN_VOLTAGE_LIMIT] <= volts <= self.table[Addr.MAX_VOLTAGE_LIMIT]:
            bits |= ErrorBit.INPUT_VOLTAGE
        if self.temperature_c > self.table[Addr.TEMPERATURE_LIMIT]:
            bits |= ErrorBit.OVERHEATING
        if self.overload_condition:
            bits |= ErrorBit.OVERLOAD
        return int(bits)

    # -- instructions --------------------------------------------------------------------------
    def handle(self, packet: Packet) -> tuple[int, bytes] | None:
        """Execute ``packet`` (addressed to this servo or broadcast); return (error, params) of
        the status packet to send, or None for silence."""
        broadcast = packet.servo_id == BROADCAST_ID
        inst = packet.code
        srl = self.status_return_level
        if inst == Instruction.PING:
            answer = not broadcast
        elif inst == Instruction.READ:
            answer = not broadcast and srl >= 1
        else:
            answer = not broadcast and srl == 2
        if not packet.checksum_ok:
            if inst == Instruction.PING or not answer:
                return None
            return self._status(ErrorBit.CHECKSUM)
        if inst == Instruction.SYNC_WRITE:
            return None if broadcast else self._status(ErrorBit.INSTRUCTION) if answer else None
        handler = {
            Instruction.PING: lambda p: (0, b''),
            Instruction.READ: self._read,
            Instruction.WRITE: self._write,
            Instruction.REG_WRITE: self._reg_write,
            Instruction.ACTION: self._action,
            Instruction.RESET: self._reset,
        }.get(inst)
        if handler is None:
            error, params = int(ErrorBit.INSTRUCTION), b''
        else:
            error, params = handler(packet.params)
        return self._status(error, params) if answer else None

    def _status(self, error: int, params: bytes = b'') -> tuple[int, bytes]:
        return (int(error) | self.condition_bits()) & 0x7F, params

    def _read(self, params: bytes) -> tuple[int, bytes]:
        if len(params) != 2:
            return int(ErrorBit.INSTRUCTION), b''
        address, length = params
        if length == 0 or address + length > rx64.CONTROL_TABLE_SIZE:
            return int(ErrorBit.RANGE), b''
        return 0, bytes(self.table[address:address + length])

    def apply_sync_slice(self, address: int, data: bytes) -> None:
        """This servo's slice of a SYNC_WRITE (no status either way)."""
        self._write(bytes((address,)) + data)

    def _write(self, params: bytes) -> tuple[int, bytes]:
        if len(params) < 2:
            return int(ErrorBit.INSTRUCTION), b''
        address, data = params[0], params[1:]
        end = address + len(data)
        if end > rx64.CONTROL_TABLE_SIZE:
            return int(ErrorBit.RANGE), b''
        locked = bool(self.table[Addr.LOCK])
        new = bytearray(self.table)
        new[address:end] = data
        touched = []
        for a in range(address, end):
            reg = rx64.REGISTER_AT[a]
            if reg is None or reg.access is not Access.RW:
                return int(ErrorBit.RANGE), b''
            if locked and a not in rx64.LOCKED_WRITABLE:
                return int(ErrorBit.RANGE), b''
            if reg not in touched:
                touched.append(reg)
        for reg in touched:
            value = new[reg.address] | ((new[reg.address + 1] << 8) if reg.size == 2 else 0)
            if not reg.low <= value <= reg.high:
                return int(ErrorBit.RANGE), b''
        error = 0
        goal_reg = rx64.REGISTER_AT[Addr.GOAL_POSITION]
        if goal_reg in touched:
            goal = new[Addr.GOAL_POSITION] | (new[Addr.GOAL_POSITION + 1] << 8)
            cw, ccw = self.get(Addr.CW_ANGLE_LIMIT), self.get(Addr.CCW_ANGLE_LIMIT)
            accepted = self.wheel_mode or cw <= goal <= ccw
            self.goal_writes.append(GoalWrite(self.now_s, self.id, goal, accepted))
            if not accepted:
                # The real servo refuses the goal (Angle Limit bit) and keeps the old one.
                new[Addr.GOAL_POSITION:Addr.GOAL_POSITION + 2] = \
                    self.table[Addr.GOAL_POSITION:Addr.GOAL_POSITION + 2]
                error |= ErrorBit.ANGLE_LIMIT
        was_enabled = self.torque_enabled
        self.table[:] = new
        self.registers_changed = True
        if Addr.TORQUE_ENABLE in range(address, end) and self.torque_enabled and not was_enabled:
            self._overload_s = 0.0
        return int(error), b''

    def _reg_write(self, params: bytes) -> tuple[int, bytes]:
        if len(params) < 2:
            return int(ErrorBit.INSTRUCTION), b''
        address, data = params[0], params[1:]
        if address + len(data) > rx64.CONTROL_TABLE_SIZE:
            return int(ErrorBit.RANGE), b''
        self.pending_write = (address, bytes(data))
        self.table[Addr.REGISTERED] = 1
        return 0, b''

    def _action(self, params: bytes) -> tuple[int, bytes]:
        if self.pending_write is None:
            return int(ErrorBit.INSTRUCTION), b''
        address, data = self.pending_write
        self.pending_write = None
        self.table[Addr.REGISTERED] = 0
        return self._write(bytes((address,)) + data)

    def _reset(self, params: bytes) -> tuple[int, bytes]:
        # The status of a RESET is sent by the servo before the reset, under its old ID; the
        # caller builds the reply from the error we return, then the table changes.
        self._reset_pending = True
        return 0, b''

    def finish_instruction(self) -> None:
        """Apply effects that take place after the status was sent (RESET)."""
        if getattr(self, '_reset_pending', False):
            self._reset_pending = False
            position = self.position
            self._factory_reset()
            self.pending_write = None
            self.position = position
            self._set(Addr.GOAL_POSITION, round(position))
            self.registers_changed = True
            self._update_sensors(0.0, 0.0)

    # -- physics -------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` seconds."""
        self.now_s += dt_s
        if dt_s <= 0:
            return
        ph = self.physics
        capacity = ph.stall_torque_nm * self.get(Addr.TORQUE_LIMIT) / rx64.LOAD_FULL_SCALE
        max_capacity = ph.stall_torque_nm * self.get(Addr.MAX_TORQUE) / rx64.LOAD_FULL_SCALE
        need = self.external_torque_nm
        velocity = 0.0
        applied = 0.0
        shutdown = self.table[Addr.ALARM_SHUTDOWN]
        if self.torque_enabled and capacity > 0:
            if self.stuck:
                need += self.jam_torque_nm(capacity)
            overloaded = abs(need) > capacity
            if overloaded:
                self._overload_s += dt_s
                applied = math.copysign(capacity, need)
            else:
                self._overload_s = 0.0
                applied = need
            self.overload_condition = overloaded and self._overload_s >= ph.overload_trip_s
            if not overloaded and not self.stuck:
                goal = self.get(Addr.GOAL_POSITION)
                speed_cap = ph.no_load_speed_rad_s * max(0.0, 1.0 - abs(need) / ph.stall_torque_nm)
                speed_reg = self.get(Addr.MOVING_SPEED)
                speed = speed_cap if speed_reg == 0 else min(
                    speed_reg * rx64.SPEED_UNIT_RAD_S, speed_cap)
                step_units = speed * dt_s / rx64.POSITION_UNIT_RAD
                error = goal - self.position
                if abs(error) <= step_units:
                    moved = error
                else:
                    moved = math.copysign(step_units, error)
                self.position += moved
                velocity = moved * rx64.POSITION_UNIT_RAD / dt_s
        else:
            # No drive: the condition lasts while the load is more than Max Torque could hold.
            self.overload_condition = (self.overload_condition
                                       and abs(need) > max_capacity)
            self._overload_s = 0.0
        # Temperature: first order toward ambient + rise proportional to (torque/stall)^2.
        ratio = applied / ph.stall_torque_nm
        target = ph.ambient_c + ph.heating_k_at_stall * ratio * ratio
        alpha = min(1.0, dt_s / ph.thermal_time_constant_s)
        self.temperature_c += (target - self.temperature_c) * alpha
        self._alarm_shutdown(shutdown)
        self._update_sensors(velocity, applied)

    def _alarm_shutdown(self, shutdown_bits: int) -> None:
        if self.condition_bits() & shutdown_bits and self.torque_enabled \
                and self.get(Addr.TORQUE_LIMIT) > 0:
            # Alarm shutdown: output to 0 % by setting Torque Limit to 0 (e-Manual RX-64).
            self._set(Addr.TORQUE_LIMIT, 0)
            self.registers_changed = True

    # -- driven by the plant ------------------------------------------------------------------
    def plant_command(self, overload_torque_nm: float) -> tuple[float, ...]:
        """The registers that drive the shaft, for the plant (servo frame, SI), in the order of
        :data:`fumsnake_nodekit.plant_port.COMMAND_FIELDS`. ``overload_torque_nm``: the
        load an ``overload_ids`` fault forces on the shaft (0 when off)."""
        unit = rx64.POSITION_UNIT_RAD
        g = self.get
        return (1.0, float(self.torque_enabled),
                (g(Addr.GOAL_POSITION) - rx64.POSITION_CENTRE) * unit,
                g(Addr.MOVING_SPEED) * rx64.SPEED_UNIT_RAD_S,
                g(Addr.TORQUE_LIMIT) / rx64.LOAD_FULL_SCALE,
                g(Addr.CW_COMPLIANCE_MARGIN) * unit, g(Addr.CCW_COMPLIANCE_MARGIN) * unit,
                g(Addr.CW_COMPLIANCE_SLOPE) * unit, g(Addr.CCW_COMPLIANCE_SLOPE) * unit,
                g(Addr.PUNCH) / rx64.LOAD_FULL_SCALE, float(self.stuck), overload_torque_nm)

    def follow_plant(self, dt_s: float, position_rad: float, velocity_rad_s: float,
                     torque_nm: float, temperature_c: float, saturated_s: float,
                     forced_torque_nm: float = 0.0) -> None:
        """Take the shaft's state from the plant (servo frame, SI) instead of :meth:`step`'s
        own physics; the firmware's part stays here: the Overload condition once the output
        has been saturated for ``overload_trip_s``, the alarm shutdown, the registers.

        While the alarm holds the Torque Limit at 0 the condition is latched as long as the
        load forced on the shaft (``forced_torque_nm``: the ``overload_ids`` fault's) is more
        than Max Torque could hold, as :meth:`step` has it without a plant: a driver reads the
        bit at least once, and once the load is gone the bit clears, so a driver that waits for
        a clear bit before it writes the limit back recovers the servo. (Latched until a
        non-zero limit was written, the soak's overload and stuck servos never recovered.)"""
        self.now_s += dt_s
        self.position = rx64.POSITION_CENTRE + position_rad / rx64.POSITION_UNIT_RAD
        self.temperature_c = temperature_c
        limit = self.get(Addr.TORQUE_LIMIT)
        if not self.torque_enabled:
            self.overload_condition = False
        elif limit > 0:
            self.overload_condition = saturated_s >= self.physics.overload_trip_s
        else:
            max_capacity = (self.physics.stall_torque_nm * self.get(Addr.MAX_TORQUE)
                            / rx64.LOAD_FULL_SCALE)
            self.overload_condition = (self.overload_condition
                                       and abs(forced_torque_nm) > max_capacity)
        self._alarm_shutdown(self.table[Addr.ALARM_SHUTDOWN])
        self._update_sensors(velocity_rad_s, torque_nm)

    def jam_torque_nm(self, capacity_nm: float) -> float:
        """Torque a jammed servo puts into the jam: its position controller drives against it,
        output rising from 0 to full (``capacity_nm``) over the compliance slope (position units
        of goal error, registers 28/29), as the RX-64's compliance curve does."""
        error = self.get(Addr.GOAL_POSITION) - self.position
        slope = max(1, self.get(Addr.CCW_COMPLIANCE_SLOPE if error > 0
                                else Addr.CW_COMPLIANCE_SLOPE))
        return capacity_nm * max(-1.0, min(1.0, error / slope))

    def _update_sensors(self, velocity_rad_s: float, applied_nm: float) -> None:
        position = min(max(round(self.position), 0), rx64.POSITION_MAX)
        self._set(Addr.PRESENT_POSITION, position)
        self._set(Addr.PRESENT_SPEED,
                  rx64.encode_directional(round(velocity_rad_s / rx64.SPEED_UNIT_RAD_S)))
        load = round(applied_nm / self.physics.stall_torque_nm * rx64.LOAD_FULL_SCALE)
        self._set(Addr.PRESENT_LOAD, rx64.encode_directional(load))
        self.table[Addr.PRESENT_VOLTAGE] = min(255, max(0, round(self.supply_voltage_v * 10)))
        self.table[Addr.PRESENT_TEMPERATURE] = min(255, max(0, round(self.temperature_c)))
        moving = self.torque_enabled and abs(self.get(Addr.GOAL_POSITION) - self.position) > 0.5
        self.table[Addr.MOVING] = int(bool(moving) and not self.stuck)

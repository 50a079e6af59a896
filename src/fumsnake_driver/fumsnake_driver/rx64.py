"""The Dynamixel RX-64: control table, units, and joint angle <-> register conversions.

Facts from the ROBOTIS e-Manual and the RX-64 User's Manual v1.10 (see docs/driver.md). Positions
count counter-clockwise (CCW) from 0 to 1023 over 300 degrees, centre 512. Pure: no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import functools
import math

MODEL_NUMBER = 64
CONTROL_TABLE_SIZE = 50  # addresses 0..49
EEPROM_END = 24          # 0..23 EEPROM, 24..49 RAM
POSITION_MAX = 1023
POSITION_CENTRE = 512
#: One position unit: 300 degrees over 1023 units, in radians.
POSITION_UNIT_RAD = math.radians(300.0 / 1023.0)
#: One speed unit (Moving Speed, Present Speed): 0.111 rpm, in rad/s.
SPEED_UNIT_RAD_S = 0.111 * 2.0 * math.pi / 60.0
#: Present Load / Torque Limit full scale.
LOAD_FULL_SCALE = 1023
DIRECTION_BIT = 0x400  # bit 10 of Present Speed / Present Load: 1 = clockwise
RETURN_DELAY_UNIT_S = 2e-6
#: Addresses writable after Lock (47) is set to 1 (UM110 p.30).
LOCKED_WRITABLE = range(24, 36)


class Access(enum.Enum):
    R = 'R'
    RW = 'RW'
    RESERVED = '-'


@dataclass(frozen=True)
class Register:
    """One control-table item: address, size in bytes, access, factory value, write range."""

    address: int
    size: int
    name: str
    access: Access
    init: int
    low: int = 0
    high: int = 0


class Addr(enum.IntEnum):
    """Control-table addresses of the RX-64."""

    MODEL_NUMBER = 0
    FIRMWARE_VERSION = 2
    ID = 3
    BAUD_RATE = 4
    RETURN_DELAY_TIME = 5
    CW_ANGLE_LIMIT = 6
    CCW_ANGLE_LIMIT = 8
    TEMPERATURE_LIMIT = 11
    MIN_VOLTAGE_LIMIT = 12
    MAX_VOLTAGE_LIMIT = 13
    MAX_TORQUE = 14
    STATUS_RETURN_LEVEL = 16
    ALARM_LED = 17
    ALARM_SHUTDOWN = 18
    DOWN_CALIBRATION = 20
    UP_CALIBRATION = 22
    TORQUE_ENABLE = 24
    LED = 25
    CW_COMPLIANCE_MARGIN = 26
    CCW_COMPLIANCE_MARGIN = 27
    CW_COMPLIANCE_SLOPE = 28
    CCW_COMPLIANCE_SLOPE = 29
    GOAL_POSITION = 30
    MOVING_SPEED = 32
    TORQUE_LIMIT = 34
    PRESENT_POSITION = 36
    PRESENT_SPEED = 38
    PRESENT_LOAD = 40
    PRESENT_VOLTAGE = 42
    PRESENT_TEMPERATURE = 43
    REGISTERED = 44
    MOVING = 46
    LOCK = 47
    PUNCH = 48


_R, _RW, _X = Access.R, Access.RW, Access.RESERVED

#: The whole control table (UM110 appendix p.44 ranges; e-Manual initial values).
CONTROL_TABLE: tuple[Register, ...] = (
    Register(0, 2, 'Model Number', _R, MODEL_NUMBER),
    Register(2, 1, 'Firmware Version', _R, 36),
    Register(3, 1, 'ID', _RW, 1, 0, 253),
    Register(4, 1, 'Baud Rate', _RW, 34, 0, 254),
    Register(5, 1, 'Return Delay Time', _RW, 250, 0, 254),
    Register(6, 2, 'CW Angle Limit', _RW, 0, 0, 1023),
    Register(8, 2, 'CCW Angle Limit', _RW, 1023, 0, 1023),
    Register(10, 1, '(reserved)', _X, 0),
    Register(11, 1, 'Temperature Limit', _RW, 80, 10, 99),
    Register(12, 1, 'Min Voltage Limit', _RW, 60, 50, 250),
    Register(13, 1, 'Max Voltage Limit', _RW, 190, 50, 250),
    Register(14, 2, 'Max Torque', _RW, 1023, 0, 1023),
    Register(16, 1, 'Status Return Level', _RW, 2, 0, 2),
    Register(17, 1, 'Alarm LED', _RW, 36, 0, 127),
    Register(18, 1, 'Alarm Shutdown', _RW, 36, 0, 127),
    Register(19, 1, '(reserved)', _RW, 0, 0, 1),
    Register(20, 2, 'Down Calibration', _R, 0),
    Register(22, 2, 'Up Calibration', _R, 1023),
    Register(24, 1, 'Torque Enable', _RW, 0, 0, 1),
    Register(25, 1, 'LED', _RW, 0, 0, 1),
    Register(26, 1, 'CW Compliance Margin', _RW, 1, 0, 254),
    Register(27, 1, 'CCW Compliance Margin', _RW, 1, 0, 254),
    Register(28, 1, 'CW Compliance Slope', _RW, 32, 1, 254),
    Register(29, 1, 'CCW Compliance Slope', _RW, 32, 1, 254),
    Register(30, 2, 'Goal Position', _RW, 512, 0, 1023),
    Register(32, 2, 'Moving Speed', _RW, 0, 0, 1023),
    Register(34, 2, 'Torque Limit', _RW, 1023, 0, 1023),
    Register(36, 2, 'Present Position', _R, 512),
    Register(38, 2, 'Present Speed', _R, 0),
    Register(40, 2, 'Present Load', _R, 0),
    Register(42, 1, 'Present Voltage', _R, 148),
    Register(43, 1, 'Present Temperature', _R, 25),
    Register(44, 1, 'Registered', _RW, 0, 0, 1),
    Register(45, 1, '(reserved)', _X, 0),
    Register(46, 1, 'Moving', _R, 0),
    Register(47, 1, 'Lock', _RW, 0, 0, 1),
    Register(48, 2, 'Punch', _RW, 32, 0, 1023),
)

#: Register covering each address (``None`` for none).
REGISTER_AT: tuple[Register | None, ...] = tuple(
    next((r for r in CONTROL_TABLE if r.address <= a < r.address + r.size), None)
    for a in range(CONTROL_TABLE_SIZE))


def baud_from_register(value: int) -> float:
    """bps = 2 000 000 / (value + 1)."""
    return 2_000_000 / (value + 1)


def register_from_baud(baud: int) -> int:
    """The Baud Rate register value for ``baud`` (within 3 %), e.g. 1 000 000 -> 1."""
    value = round(2_000_000 / baud) - 1
    if not 0 <= value <= 254 or abs(baud_from_register(value) - baud) / baud > 0.03:
        raise ValueError(f'{baud} bps is not an RX-64 baud rate')
    return value


def decode_directional(value: int) -> int:
    """Present Speed / Present Load: bits 0-9 magnitude, bit 10 set = clockwise (negative)."""
    magnitude = value & 0x3FF
    return -magnitude if value & DIRECTION_BIT else magnitude


def encode_directional(signed: int) -> int:
    """Inverse of :func:`decode_directional`; magnitude clipped to 1023."""
    magnitude = min(abs(int(signed)), 0x3FF)
    return magnitude | (DIRECTION_BIT if signed < 0 else 0)


def speed_register(speed_rad_s: float) -> int:
    """Moving Speed for a joint-mode speed of ``speed_rad_s`` (> 0): rounded up, 1..1023.

    0 is never returned: 0 means "no speed control" (full speed), not stop.
    """
    if not math.isfinite(speed_rad_s) or speed_rad_s < 0:
        raise ValueError(f'speed must be finite and >= 0, got {speed_rad_s}')
    return int(min(max(math.ceil(speed_rad_s / SPEED_UNIT_RAD_S - 1e-9), 1), 1023))


@dataclass(frozen=True)
class JointMapping:
    """Joint angle <-> servo register for one servo.

    ``servo angle from centre = sign * joint + zero_offset_rad``. The joint range is
    ``[-limit_rad, +limit_rad]``; :attr:`register_limits` are the integer registers inside it
    (the CW/CCW Angle Limits written to the servo).
    """

    sign: int
    zero_offset_rad: float
    limit_rad: float

    def __post_init__(self):
        if self.sign not in (1, -1):
            raise ValueError(f'sign must be +1 or -1, got {self.sign}')
        if not 0 < self.limit_rad:
            raise ValueError(f'limit must be > 0, got {self.limit_rad}')
        lo, hi = self.register_limits
        if lo < 0 or hi > POSITION_MAX:
            raise ValueError('joint range does not fit the servo range 0..1023 '
                             f'(zero offset {math.degrees(self.zero_offset_rad):.1f} deg)')

    @classmethod
    def of(cls, servo, limit_rad: float) -> JointMapping:
        """The mapping of one servo of the robot config (``servo``: its ``ServoSpec``, with
        ``sign`` and ``zero_offset_rad``) for the joint limit ``limit_rad``."""
        return cls(servo.sign, servo.zero_offset_rad, limit_rad)

    # cached: the control loop asks for these several times per servo and cycle
    @functools.cached_property
    def _zero_register(self) -> float:
        return POSITION_CENTRE + self.zero_offset_rad / POSITION_UNIT_RAD

    @functools.cached_property
    def register_limits(self) -> tuple[int, int]:
        """(CW limit, CCW limit): the lowest and highest allowed goal registers."""
        half = self.limit_rad / POSITION_UNIT_RAD
        return (math.ceil(self._zero_register - half - 1e-9),
                math.floor(self._zero_register + half + 1e-9))

    def register_float(self, joint_rad: float) -> float:
        return self._zero_register + self.sign * joint_rad / POSITION_UNIT_RAD

    def to_register(self, joint_rad: float) -> tuple[int, bool]:
        """Goal register for ``joint_rad`` clamped to the limits; and whether it was clamped."""
        lo, hi = self.register_limits
        value = round(self.register_float(joint_rad))
        clamped = min(max(value, lo), hi)
        return clamped, clamped != value

    def to_joint(self, register: int | float) -> float:
        """Joint angle (rad) of a position register."""
        return self.sign * (register - self._zero_register) * POSITION_UNIT_RAD

    def speed_to_joint(self, present_speed: int) -> float:
        """Joint velocity (rad/s) of a Present Speed register (CCW positive)."""
        return self.sign * decode_directional(present_speed) * SPEED_UNIT_RAD_S

    def load_to_effort(self, present_load: int, available_stall_torque_nm: float) -> float:
        """Joint effort (N·m) the servo exerts, from Present Load (fraction of max torque)."""
        return (self.sign * decode_directional(present_load) / LOAD_FULL_SCALE
                * available_stall_torque_nm)

    def in_limits(self, register: int) -> bool:
        lo, hi = self.register_limits
        return lo <= register <= hi

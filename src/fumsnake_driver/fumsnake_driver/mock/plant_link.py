"""The mock servos driven by the simulated robot's plant instead of their own physics.

With a plant (``mock_bus`` parameter ``plant_port``), each emulated RX-64 keeps its control
table, its protocol and its firmware's alarms, while its shaft is a joint of the plant's MuJoCo
world: every time the bus steps a servo, :meth:`PlantLink.exchange` writes the servo's drive
registers into the port (goal, speed, torque enable and limit, compliance, punch, and the
``stuck_ids`` / ``overload_ids`` faults as a jammed shaft and a forced load) and takes back the
shaft's angle, speed, motor torque, temperature and saturation, from which the emulator fills
Present Position / Speed / Load / Temperature and trips Overload and Overheating. Pure (no
rclpy); see :mod:`fumsnake_nodekit.plant_port` for the port.
"""

from __future__ import annotations

from collections.abc import Mapping
import time

from fumsnake_driver.mock.emulated_servo import ServoEmulator
from fumsnake_nodekit.plant_port import COMMAND_FIELDS, STATE_FIELDS, PlantPort

_STATE = {name: i for i, name in enumerate(STATE_FIELDS)}
#: The plant's heartbeat older than this: the shaft state is stale (reported, not hidden), s.
STALE_AFTER_S = 0.5


class PlantLink:
    """The port rows of the servos the plant knows (by servo ID)."""

    def __init__(self, port: PlantPort, rows: Mapping[int, int], *, overload_factor: float):
        """``rows``: servo ID -> row of the port (the plant's joint order)."""
        if port.command.shape[1] != len(COMMAND_FIELDS):
            raise ValueError('plant port layout does not match this mock bus')
        self.port = port
        self.rows = dict(rows)
        self.overload_factor = overload_factor
        self.exchanges = 0
        self._forced_nm: dict[int, float] = {}   # the overload fault's load, by servo ID

    def covers(self, servo_id: int) -> bool:
        return servo_id in self.rows

    def initial_position_rad(self, servo_id: int) -> float:
        return float(self.port.state[self.rows[servo_id], _STATE['position_rad']])

    def push(self, servo: ServoEmulator, *, overloaded: bool) -> None:
        """The servo's drive registers (and its shaft faults) out to the plant."""
        load = self.overload_factor * servo.physics.stall_torque_nm if overloaded else 0.0
        self._forced_nm[servo.id] = load
        self.port.command[self.rows[servo.id], :] = servo.plant_command(load)
        servo.registers_changed = False

    def pull(self, servo: ServoEmulator, dt_s: float) -> None:
        """The shaft's state in from the plant (the firmware's registers and alarms follow)."""
        state = self.port.state[self.rows[servo.id]]
        servo.follow_plant(dt_s, float(state[_STATE['position_rad']]),
                           float(state[_STATE['velocity_rad_s']]),
                           float(state[_STATE['torque_nm']]),
                           float(state[_STATE['temperature_c']]),
                           float(state[_STATE['saturated_s']]),
                           self._forced_nm.get(servo.id, 0.0))
        self.exchanges += 1

    def detach(self, servo_ids) -> None:
        """The bus goes away: its servos' torque off in the plant (a limp body)."""
        for servo_id in servo_ids:
            if servo_id in self.rows:
                self.port.command[self.rows[servo_id], COMMAND_FIELDS.index('torque_enabled')] \
                    = 0.0

    def age_s(self) -> float:
        """Wall time since the plant's last step (inf if it never stepped)."""
        return self.port.age_s(time.monotonic())

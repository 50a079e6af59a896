"""The parameter schemas of driver_node and mock_bus (pure: :mod:`fumsnake_nodekit.
param_schema`), and the settings made from them: the controller's tunables are the
:data:`CONTROLLER` section of :data:`DRIVER_NODE`, the one place of each default and range, and
:class:`DriverSettings` is made from it."""

from __future__ import annotations

from fumsnake_driver import rx64
from fumsnake_driver.bus_process import BUS_LOOP_NICE, BusLoopSettings
from fumsnake_driver.jam import DEFAULT_HOLD_S
from fumsnake_driver.mock.pty_server import SERVE_NICE
from fumsnake_nodekit.command_sources import DEFAULT_COMMAND_SOURCES
from fumsnake_nodekit.os_scheduling import ANY_CPU
from fumsnake_nodekit.param_schema import Schema, Spec, non_empty, not_below
from fumsnake_nodekit.startup import STARTUP_TIMEOUT_S

PACKAGE = 'fumsnake_driver'
MOCK_BUS_PORT = '/tmp/fumsnake_servo_bus'


def _distinct(value: list) -> None:
    if not value or len(set(value)) != len(value):
        raise ValueError(f'servo_ids must be distinct IDs, got {value}')


#: The controller's tunables (:class:`DriverSettings`), a section of :data:`DRIVER_NODE`.
CONTROLLER = Schema('driver_node', (
    Spec('command_timeout_s', 'float', 0.5, 'no command for this long -> hold '
         'the current position', unit='s', range='(0, inf)'),
    Spec('loop_rate_hz', 'float', 100.0, 'bus cycle rate; 0 = as fast as the bus '
         'allows', unit='Hz', range='[0, inf)'),
    Spec('slow_read_period_s', 'float', 0.5, 'every servo has its voltage and '
         'temperature read once per period', unit='s', range='(0, inf)'),
    Spec('min_speed_rad_s', 'float', 0.3, 'lowest Moving Speed sent (0 in the '
         'register would mean full speed)', unit='rad/s', range='(0, inf)'),
    Spec('speed_margin', 'float', 1.2, 'Moving Speed = margin x abs(commanded '
         'velocity) + tracking gain x abs(position error), at least min_speed_rad_s',
         range='(0, inf)'),
    Spec('tracking_gain_per_s', 'float', 8.0, 'Moving Speed added per rad of '
         'measured position error (catch-up)', unit='1/s', range='(0, inf)'),
    Spec('resume_speed_rad_s', 'float', 0.5, 'goal ramp after start-up, '
         'recovery, torque-on and reconnect', unit='rad/s', range='(0, inf)'),
    Spec('return_delay_us', 'int', 0, 'Return Delay Time written to every servo',
         unit='us', range='[0, 508]', step=2),
    Spec('max_torque_fraction', 'float', 1.0, 'Max Torque / Torque Limit '
         'written, as a fraction of 1023', range='(0, 1]'),
    Spec('alarm_clear_s', 'float', 0.5, 'an alarm condition must stay clear this '
         'long before recovery', unit='s', range='(0, inf)'),
    Spec('reconnect_min_s', 'float', 0.2, 'first reconnection back-off (doubles '
         'up to reconnect_max_s)', unit='s', range='(0, inf)'),
    Spec('reconnect_max_s', 'float', 5.0, 'longest back-off', unit='s',
         range='(0, inf)'),
    Spec('stuck_error_rad', 'float', 0.0, 'jam detector: a servo whose shaft '
         'stands still while its load is at the torque limit for `stuck_timeout_s` is jammed '
         'once its goal travelled away, or, without goal travel (e.g. at a standstill), once its '
         'goal is this far from the shaft; 0 = its compliance band (margin + slope, read from '
         'the servo: 33 units = 0.17 rad at the factory values) plus 2 units (docs/driver.md, '
         '"Jams")', unit='rad', range='[0, inf)'),
    Spec('stuck_timeout_s', 'float', DEFAULT_HOLD_S, 'jam detector: how long a still shaft '
         'must hold its load at the torque limit (a shaft free to move at the slowest Moving '
         'Speed sent, `min_speed_rad_s`, leaves the 2-unit still band in 34 ms)', unit='s',
         range='(0, inf)'),
    Spec('torque_on_start', 'bool', True, 'enable torque (holding the measured '
         'position) once the servos are verified'),
    Spec('max_goal_speed_rad_s', 'float', 0.0, "speed limit of every goal "
         "sent; 0 = the servo model's rated no-load speed at the supply voltage (robot config "
         '`servo_model`: 5.36 rad/s for fumsnake5.yaml); a value above it is refused at start',
         unit='rad/s', range='[0, inf)'),
    Spec('max_goal_accel_rad_s2', 'float', 200.0, 'acceleration limit of '
         'every goal sent (the presets need at most 1.6 rad/s²; at 200 a 100 Hz gait passes '
         'within a register unit, rms 0.03°, and a reversal at full speed takes 54 ms instead '
         'of one write)', unit='rad/s²', range='(0, inf)'),
), rules=(not_below('reconnect_max_s', 'reconnect_min_s'),), package=PACKAGE)


class DriverSettings(CONTROLLER.settings_type('DriverSettings')):
    """Tunable behaviour of the driver's :class:`~fumsnake_driver.controller.Controller`: the
    :data:`CONTROLLER` parameters, defaulted and validated by that schema (the node makes it
    from its parameters, a test or benchmark by hand)."""

    @property
    def max_torque_register(self) -> int:
        return round(self.max_torque_fraction * rx64.LOAD_FULL_SCALE)


DRIVER_NODE = Schema('driver_node', (
    Spec('port', 'str', '/dev/ttyUSB0', 'serial device of the RS-485 adapter (or the mock bus '
         f'symlink, default of mock_bus: {MOCK_BUS_PORT})'),
    Spec('baud', 'int', 1_000_000, 'line rate; one the SDK accepts (default 1 000 000)',
         unit='bps'),
    Spec('robot_config', 'str', '', "robot file path or name; '' = fumsnake5.yaml"),
    # the bus loop process and what the node publishes (DriverNodeSettings.bus_loop)
    Spec('publish_rate_hz', 'float', 100.0, 'at most this many /joint_states per s', unit='Hz',
         range='(0, inf)'),
    Spec('diagnostics_rate_hz', 'float', 2.0, '/diagnostics publication rate', unit='Hz',
         range='(0, inf)'),
    Spec('startup_timeout_s', 'float', STARTUP_TIMEOUT_S, 'at start: the bus not connected '
         "this long after the node started is ERROR; before, the bus is WARN and the servos "
         "STALE, 'connecting' with for how long (a bus lost after it was up is ERROR at once)",
         unit='s', range='(0, inf)'),
    Spec('reply_timeout_s', 'float', 0.01, 'wait for a state reply beyond its wire time (raise '
         'to >= 0.02 on an FTDI adapter whose latency timer is not 1 ms)', unit='s',
         range='(0, inf)'),
    Spec('bus_loop_nice', 'int', BUS_LOOP_NICE, 'niceness of the bus loop process (lower = runs '
         'ahead of other work when a status packet arrives); below 0 needs CAP_SYS_NICE, else a '
         'warning and normal priority', range='[-20, 19]'),
    Spec('bus_loop_own_session', 'bool', False, 'the bus loop process gets a session of its own, '
         'whose scheduling group (Linux autogroup) has `bus_loop_nice`, so it runs ahead of '
         "other sessions' work; false = it stays in the session the node was launched in (with "
         "`ros2 launch`, the stack's), `bus_loop_nice` ranking it among that session's threads. "
         'Keep false against a `mock_bus` launched alongside: every wake-up across two groups '
         "costs CPU on the bus's critical path (docs/driver.md)"),
    Spec('bus_loop_cpu', 'int', ANY_CPU, "CPU the bus loop process is pinned to; the node's own "
         'threads (executor, DDS, receiver) then keep off it; -1 = not pinned; a CPU the system '
         'refuses gives a warning and no pinning', unit='CPU index'),
), summary='The RX-64 servo driver (Protocol 1.0 on an RS-485 adapter or the mock bus): joint '
            'commands in, /joint_states and diagnostics out. Every parameter is read-only.',
    package=PACKAGE) + CONTROLLER + Schema('driver_node', (
    Spec('allowed_command_sources', 'str[]', list(DEFAULT_COMMAND_SOURCES), 'nodes whose joint '
         'commands are taken: `name` (that node name in any namespace) or `/namespace/name` '
         "(exactly that node); `['*']` = any source. While a publisher not in the list (or one "
         'not yet named by discovery) is on `/fumsnake/joint_commands`, every command is '
         'refused (rclpy 7.1 does not tell the sender of a message), counted, reported on '
         '`/diagnostics` with its name, and the servos hold; the commands are taken again when '
         'it is gone. Stops accidents (a stray `ros2 topic pub`, a second gait node under '
         'another name, a replayed bag), not an attacker: names can be chosen freely, SROS2 '
         'keeps others out on the robot (docs/driver.md). While commands are refused the node '
         'is unsubscribed from the topic (a flood never reaches it) and checks the graph every '
         '0.1 s'),
    Spec('max_command_rate_hz', 'float', 2000.0, "commands published faster than this "
         "(estimated from each message's DDS sequence number and source timestamp: the "
         'publishing rate, not the rate the node takes them) are a flood: every command '
         'refused for 1 s, the node unsubscribed, the servos hold, ERROR on `/diagnostics` '
         '(`floods`); `gait_node` publishes at most 1000 Hz', unit='Hz', range='(0, inf)'),
))



class DriverNodeSettings(DRIVER_NODE.settings_type('DriverNodeSettings')):
    """The node's parameters, typed (:data:`DRIVER_NODE`, one field each)."""

    def controller(self) -> DriverSettings:
        """The controller's tunables (the :data:`CONTROLLER` section)."""
        return DriverSettings.from_values(vars(self))

    def bus_loop(self) -> BusLoopSettings:
        """What the bus loop process needs besides the robot config and the controller's."""
        return BusLoopSettings(port=self.port, baud=self.baud,
                               reply_timeout_s=self.reply_timeout_s,
                               publish_period_s=1.0 / self.publish_rate_hz,
                               health_period_s=min(0.5, 0.5 / self.diagnostics_rate_hz),
                               nice=self.bus_loop_nice, cpu=self.bus_loop_cpu,
                               own_session=self.bus_loop_own_session,
                               startup_timeout_s=self.startup_timeout_s)

MOCK_BUS = Schema('mock_bus', (
    Spec('port', 'str', MOCK_BUS_PORT, 'path of the symlink created to the pty',
         check=non_empty('port')),
    Spec('servo_ids', 'int[]', list(range(1, 9)), 'IDs of the emulated servos (default 1-8)',
         range='[0, 253]', check=_distinct),
    Spec('robot_config', 'str', '', "robot file for the loads and initial positions; '' = "
         'fumsnake5.yaml'),
    Spec('baud', 'int', 1_000_000, 'bus baud rate (the servos are set to it)', unit='bps'),
    Spec('wire_timing', 'bool', True, "replies wait for their bytes' wire time (10 bits a byte) "
         'plus the return delay'),
    Spec('ground_truth_path', 'str', '', "JSON-lines file of every goal write; '' = none"),
    Spec('plant_port', 'str', '', "port file of the simulated robot's plant (the plant node's "
         "`port`): the servos' shafts are its joints; '' = each servo's own physics with a "
         'gravity-only load'),
    Spec('overload_trip_s', 'float', 0.5, 'sustained overload before the alarm acts', unit='s',
         range='(0, inf)'),
    Spec('seed', 'int', 0, 'seed of the fault dice (drop/corrupt)'),
    Spec('serve_nice', 'int', SERVE_NICE, 'niceness of the thread serving the pty, so the '
         'emulated servos answer on time on a busy host as real ones do; below 0 needs '
         'CAP_SYS_NICE, else a warning and normal priority', range='[-20, 19]'),
    Spec('serve_cpu', 'int', ANY_CPU, "CPU the pty-serving thread (in the mock's serving "
         "process) is pinned to; choose the driver's `bus_loop_cpu`, so the two sides of the "
         'bus wake each other on one CPU; -1 = not pinned; a refused CPU gives a warning',
         unit='CPU index'),
    Spec('absent_ids', 'int[]', [], 'servo IDs that do not answer at all (as if unplugged)',
         range='[0, 253]', read_only=False),
    Spec('drop_reply_rate', 'float', 0.0, 'probability that a status packet is not sent',
         range='[0, 1]', read_only=False),
    Spec('corrupt_checksum_rate', 'float', 0.0, 'probability that a status packet is sent with '
         'a wrong checksum', range='[0, 1]', read_only=False),
    Spec('extra_latency_s', 'float', 0.0, 'added before every status packet', unit='s',
         range='[0, 1]', read_only=False),
    Spec('stuck_ids', 'int[]', [], 'servos whose output shaft does not move (jammed)',
         range='[0, 253]', read_only=False),
    Spec('overload_ids', 'int[]', [], 'servos loaded with 1.5 x their stall torque (trips the '
         'overload alarm shutdown after overload_trip_s)', range='[0, 253]', read_only=False),
    Spec('port_present', 'bool', True, 'false unplugs the emulated adapter (pty closed, symlink '
         'removed); true plugs it back in', read_only=False),
    Spec('supply_voltage_v', 'float', 14.8, 'supply voltage the servos see (outside their '
         '6.0-19.0 V limits sets the Input Voltage error)', unit='V', range='[0, 25.5]',
         read_only=False),
), summary='Eight (by default) emulated RX-64s on a pseudo-terminal, Protocol 1.0 byte for '
           'byte; the fault switches (absent_ids .. supply_voltage_v) are settable at run time.',
    package=PACKAGE, executable='mock_bus')

#: The mock bus's parameters, typed (:data:`MOCK_BUS`, one field each).
MockBusSettings = MOCK_BUS.settings_type('MockBusSettings')

"""dynamics_node's parameter schemas (pure: :mod:`fumsnake_nodekit.param_schema`): the
node's own (:data:`DYNAMICS_NODE`) and its torque governor's (:data:`GOVERNOR`, declared by
:class:`~fumsnake_dynamics.governing.GovernorLink`); :data:`DYNAMICS_NODE_ALL` is both, for
``--help`` and the docs. Defaults marked "robot config" or naming another parameter are derived
at start; the value shown is fumsnake5.yaml's."""

from __future__ import annotations

from fumsnake_dynamics.tracking import DEFAULT_MAX_GAP_S
from fumsnake_nodekit.command_sources import DEFAULT_COMMAND_SOURCES
from fumsnake_nodekit.param_schema import Schema, Spec, non_empty, not_below

_CONFIG = 'robot config `servo_model.{}`'

DYNAMICS_NODE = Schema('dynamics_node', (
    Spec('robot_config', 'str', '', "robot config file or installed name; '' = fumsnake5.yaml"),
    Spec('max_command_gap_s', 'float', DEFAULT_MAX_GAP_S, 'a longer interval between commands '
         're-settles the model', unit='s', range='(0, inf)'),
    Spec('settle_s', 'float', 3.0, 'settling time of the model at the first command and after a '
         'gap', unit='s', range='(0, inf)'),
    Spec('continuous_torque_fraction', 'float', 0.2, 'WARN above this fraction of the available '
         'stall torque', range='(0, 1]',
         default_text=_CONFIG.format('continuous_torque_fraction')),
    Spec('peak_torque_fraction', 'float', 0.8, 'ERROR above this fraction of the available stall '
         'torque; ≥ `continuous_torque_fraction`', range='(0, 1]',
         default_text=_CONFIG.format('peak_torque_fraction')),
    Spec('thermal_warn', 'float', 1.0, 'I²t heating load (1 = steady at the continuous rating) '
         'for WARN', range='(0, inf)'),
    Spec('thermal_error', 'float', 2.0, 'I²t heating load for ERROR; ≥ `thermal_warn`',
         range='(0, inf)'),
    Spec('residual_threshold_nm', 'float', 0.5, '|measured − predicted| effort above this ...',
         unit='N·m', range='(0, inf)'),
    Spec('residual_hold_s', 'float', 0.5, '... for this long = unexpected load (WARN)', unit='s',
         range='[0, inf)'),
    Spec('lookahead_periods', 'float', 1.0, 'gait periods predicted after a change has blended '
         'in', unit='gait periods', range='(0, inf)'),
    Spec('gait_node', 'str', '/gait_node', 'the gait node whose parameters are watched (fully '
         'qualified name)', check=non_empty('gait_node')),
    Spec('allowed_command_sources', 'str[]', list(DEFAULT_COMMAND_SOURCES), 'nodes whose joint '
         "commands are taken, as `driver_node`'s parameter of the name: while another node "
         'publishes on `/fumsnake/joint_commands` every command is refused (the model waits, as '
         'the servos hold) and reported in `dynamics_node: command sources`'),
    Spec('marker_rate_hz', 'float', 10.0, 'link markers published at this rate (model time)',
         unit='Hz', range='(0, inf)'),
    Spec('odometry_rate_hz', 'float', 50.0, 'odometry published at this rate (model time)',
         unit='Hz', range='(0, inf)'),
), rules=(not_below('peak_torque_fraction', 'continuous_torque_fraction'),
          not_below('thermal_error', 'thermal_warn')),
    summary='Live torque prediction (the Gibbs–Appell model on the command stream), over-current '
            'risk, odometry and markers, and the torque governor.',
    package='fumsnake_dynamics', int_as_float=True)

GOVERNOR = Schema('dynamics_node', (
    Spec('governor_enabled', 'bool', True, "the torque governor scales the gait node's "
         'amplitudes when the model predicts a servo beyond its budget; `false` gives the '
         "request back (through the gait node's blend)", read_only=False),
    Spec('governor_torque_fraction', 'float', 0.8, "each joint's peak budget as a fraction of the "
         'available stall torque (less the measured RMS residual beyond '
         "`governor_residual_margin_nm`); default: the servo's peak rating, where the "
         "over-current monitor reports ERROR (a walking robot's peaks always pass the "
         "continuous rating; heating is `governor_heating_level`'s)", range='(0, 1]',
         read_only=False, default_text='`peak_torque_fraction`'),
    Spec('governor_heating_level', 'float', 2.07, 'the I²t heating (1 = steady at the '
         'continuous rating) no joint may reach within the next 10 s; default: the level whose '
         "steady winding temperature is 4 K below the servo's temperature limit (robot config "
         '`servo_model`: (80 - 4 - 25 °C) / 24.6 K = 2.07; the overheating alarm is at 2.24)',
         range='(0, inf)', read_only=False,
         default_text='robot config `servo_model` (temperature limit - 4 K)'),
    Spec('governor_residual_margin_nm', 'float', 0.5, 'measured − predicted RMS effort beyond '
         "this lowers that joint's budget", unit='N·m', range='[0, inf)', read_only=False,
         default_text='`residual_threshold_nm`'),
    Spec('governor_period_s', 'float', 1.0, 'how often the running scale is judged again',
         unit='s', range='(0, inf)'),
), int_as_float=True)

DYNAMICS_NODE_ALL = DYNAMICS_NODE + GOVERNOR

"""gait_node's parameter schema (pure: :mod:`fumsnake_nodekit.param_schema`), in two sections:
:data:`NODE` (the node's own settings, typed as :class:`GaitNodeSettings`) and :data:`WAVE` (the
gait's wave parameters, :data:`~fumsnake_gait.gait.PARAMETER_NAMES`).

The wave parameters default to the ``gait`` preset's values (the node declares them with the
preset chosen at start; their ``default`` here is the default preset's); the joint-limit and
speed checks need the robot and stay in :meth:`~fumsnake_gait.gait.GaitGenerator.validate`.
"""

from __future__ import annotations

from fumsnake_gait.gait import DEFAULT_PRESET, PARAMETER_NAMES, PRESETS, preset_degrees
from fumsnake_nodekit.param_schema import Schema, Spec

_WAVES = {
    'amplitude': ('deg', 'α of Eq. 20; amplitude + |offset| ≤ joint limit per axis', '[0, inf)'),
    'omega': ('deg/s', 'ω of Eq. 20, the wave frequency; its sign sets the direction; peak speed '
              'α·ω ≤ servo no-load speed', None),
    'phase': ('deg', 'β of Eq. 20 (phase step between successive joints)', None),
    'offset': ('deg', 'γ of Eq. 20, constant bend (turning); amplitude + |offset| ≤ joint limit '
               'per axis', None),
}


def _wave(name: str, default: float) -> Spec:
    kind, axis = name.split('_')[:2]
    if name == 'phase_hv_deg':
        unit, text, rng = ('deg', 'phase of the vertical wave relative to the horizontal (not in '
                           'Eq. 20, which is 0; rolling uses 90)', None)
    else:
        unit, text, rng = _WAVES[kind]
        text += '; ' + ('horizontal (ground-plane) axes' if axis == 'h' else 'vertical axes')
    return Spec(name, 'float', default, text, unit=unit, range=rng, read_only=False,
                default_text='the `gait` preset')


NODE = Schema('gait_node', (
    Spec('robot_config', 'str', '', "robot config file or installed name; '' = fumsnake5.yaml"),
    Spec('rate_hz', 'float', 100.0, 'command publish rate', unit='Hz', range='(0, 1000]',
         read_only=False),
    Spec('autostart', 'bool', True, 'start walking at launch (else wait for `~/start`)'),
    Spec('ramp_s', 'float', 2.0, 'start/stop ramp duration', unit='s', range='(0, inf)',
         read_only=False),
    Spec('blend_s', 'float', 1.0, 'parameter-change blend duration', unit='s', range='(0, inf)',
         read_only=False),
    Spec('gait', 'str', DEFAULT_PRESET, 'preset (`sidewinding` = Eq. 21); setting it loads every '
         'wave parameter of the preset not set in the same call', choices=tuple(PRESETS),
         read_only=False),
), summary='Publishes the gait (paper Eq. 20 travelling waves, presets, smooth start, stop and '
             'blends) as joint commands on /fumsnake/joint_commands.',
    package='fumsnake_gait', int_as_float=True)
WAVE = Schema('gait_node', tuple(_wave(name, preset_degrees(DEFAULT_PRESET)[name])
                                 for name in PARAMETER_NAMES), int_as_float=True)
GAIT_NODE = NODE + WAVE

#: The node's own settings, typed (:data:`NODE`, one field each).
GaitNodeSettings = NODE.settings_type('GaitNodeSettings')

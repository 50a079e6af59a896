"""What a change of the gait node's parameters means (pure: no rclpy).

The gait node and whoever follows it (the dynamics node's look-ahead and governor) read a
parameter change the same way, here:

- :data:`FOLLOWED`: every parameter that changes what the node commands (the wave parameters
  :data:`~fumsnake_gait.gait.presets.PARAMETER_NAMES`, ``gait``, ``blend_s``, ``rate_hz``);
- :func:`apply_changes`: the values after a set; a new ``gait`` preset loads every wave parameter
  of the preset except those set in the same call;
- :func:`params_from_values`: the :class:`~fumsnake_gait.gait.GaitParams` those values run;
- the transition to new values is :func:`~fumsnake_gait.gait.generator.blend` over ``blend_s``.
"""

from __future__ import annotations

from collections.abc import Mapping
import math

from fumsnake_gait.gait.presets import PARAMETER_NAMES, preset_degrees
from fumsnake_gait.gait.wave import GaitParams

#: Every gait node parameter that changes what it commands.
FOLLOWED = (*PARAMETER_NAMES, 'gait', 'blend_s', 'rate_hz')


def apply_changes(values: Mapping[str, object], changes: Mapping[str, object]) -> dict:
    """The gait node's parameter values after the set ``changes`` (both: name -> value).

    A ``gait`` different from ``values['gait']`` loads that preset's wave parameters, except
    those set in ``changes`` themselves; every other change is taken as it is.

    Raises:
        UnknownPreset: ``changes`` names an unknown preset.
    """
    out = dict(values)
    if 'gait' in changes and changes['gait'] != values.get('gait'):
        out.update(preset_degrees(changes['gait']))
    out.update(changes)
    return out


def params_from_values(values: Mapping[str, object]) -> GaitParams:
    """The wave that ``values`` (the node's parameter values, degrees) run.

    Raises:
        KeyError: a wave parameter is missing. ValueError: a value is not a finite number.
    """
    numbers = {}
    for name in PARAMETER_NAMES:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ValueError(f'{name} must be a finite number, got {value!r}')
        numbers[name] = float(value)
    return GaitParams.from_degrees(**numbers)

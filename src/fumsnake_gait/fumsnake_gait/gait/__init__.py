"""Pure gait core (no rclpy): Eq. 20 waves, presets, and the smooth gait generator."""

from fumsnake_gait.gait.changes import (
    FOLLOWED,
    apply_changes,
    params_from_values,
)
from fumsnake_gait.gait.errors import GaitError, InvalidGaitParameters, UnknownPreset
from fumsnake_gait.gait.generator import (
    Command,
    GaitGenerator,
    GaitState,
    GeneratorSettings,
    blend,
    smoothstep5,
)
from fumsnake_gait.gait.presets import (
    DEFAULT_PRESET,
    PARAMETER_NAMES,
    PRESETS,
    preset,
    preset_degrees,
)
from fumsnake_gait.gait.wave import GaitParams, Sample, eq20, validate_params

__all__ = [
    'DEFAULT_PRESET', 'FOLLOWED', 'PARAMETER_NAMES', 'PRESETS', 'Command',
    'GaitError', 'GaitGenerator', 'GaitParams', 'GaitState', 'GeneratorSettings',
    'InvalidGaitParameters', 'Sample', 'UnknownPreset', 'apply_changes', 'blend', 'eq20',
    'params_from_values', 'preset', 'preset_degrees', 'smoothstep5', 'validate_params',
]

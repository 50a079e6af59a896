"""Named gaits: parameter sets of Eq. 20 (values in degrees, the node's parameter names)."""

from __future__ import annotations

from types import MappingProxyType

from fumsnake_gait.gait.errors import UnknownPreset
from fumsnake_gait.gait.wave import GaitParams

_SIDEWINDING = {  # paper Eq. 21
    'amplitude_h_deg': 25.0, 'omega_h_deg_s': 110.0, 'phase_h_deg': -50.0, 'offset_h_deg': 0.0,
    'amplitude_v_deg': 25.0, 'omega_v_deg_s': 110.0, 'phase_v_deg': -50.0, 'offset_v_deg': 0.0,
    'phase_hv_deg': 0.0,
}

#: Every preset, by name. Each value holds every gait parameter (degrees, deg/s).
PRESETS = MappingProxyType({
    # Eq. 21 exactly: identical horizontal and vertical waves.
    'sidewinding': MappingProxyType(dict(_SIDEWINDING)),
    # Planar serpentine: the horizontal wave alone, the body stays on the ground.
    'lateral_undulation': MappingProxyType({**_SIDEWINDING, 'amplitude_v_deg': 0.0}),
    # Worm-like vertical travelling wave (paper ref. [3]): the vertical wave alone.
    'vertical_wave': MappingProxyType({**_SIDEWINDING, 'amplitude_h_deg': 0.0}),
    # Rolling: every joint in phase (beta = 0), vertical a quarter period behind horizontal, so
    # the body holds an arc whose plane turns about the body axis.
    'rolling': MappingProxyType({
        'amplitude_h_deg': 20.0, 'omega_h_deg_s': 90.0, 'phase_h_deg': 0.0, 'offset_h_deg': 0.0,
        'amplitude_v_deg': 20.0, 'omega_v_deg_s': 90.0, 'phase_v_deg': 0.0, 'offset_v_deg': 0.0,
        'phase_hv_deg': 90.0,
    }),
    # Turning by offsets: lateral undulation with a constant horizontal bend. Any preset turns
    # the same way through offset_h_deg, within amplitude + |offset| <= joint limit.
    'turning': MappingProxyType({**_SIDEWINDING, 'amplitude_v_deg': 0.0,
                                 'amplitude_h_deg': 20.0, 'offset_h_deg': 10.0}),
})

PARAMETER_NAMES = tuple(_SIDEWINDING)
DEFAULT_PRESET = 'sidewinding'


def preset_degrees(name: str) -> dict[str, float]:
    """A copy of the preset's parameters in degrees.

    Raises:
        UnknownPreset: naming the presets that exist.
    """
    try:
        return dict(PRESETS[name])
    except KeyError:
        raise UnknownPreset(
            f'unknown gait preset {name!r}; known presets: {sorted(PRESETS)}') from None


def preset(name: str) -> GaitParams:
    """The preset as :class:`GaitParams` (SI units)."""
    return GaitParams.from_degrees(**preset_degrees(name))

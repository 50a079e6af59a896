"""A gait on the command line: ``--gait <preset>`` and one override option per parameter.

Shared by the offline commands that run a gait without the gait node (``simulate`` for the
dynamics model, ``run_plant`` for the simulated robot's plant), so both take the same options.
Pure: argparse only.
"""

from __future__ import annotations

import argparse

from fumsnake_gait.gait.presets import DEFAULT_PRESET, PARAMETER_NAMES, PRESETS, preset_degrees
from fumsnake_gait.gait.wave import GaitParams


def add_gait_arguments(parser: argparse.ArgumentParser) -> None:
    """``--gait`` (default: the paper's Eq. 21) and ``--<parameter>`` overrides in degrees."""
    parser.add_argument('--gait', default=DEFAULT_PRESET, choices=sorted(PRESETS),
                        help=f"gait preset (default {DEFAULT_PRESET}: the paper's Eq. 21)")
    for name in PARAMETER_NAMES:
        unit = 'deg/s' if name.endswith('_deg_s') else 'deg'
        parser.add_argument('--' + name.replace('_', '-'), dest=name, type=float,
                            help=f"override the preset's {name} ({unit})")


def gait_from_args(args: argparse.Namespace) -> GaitParams:
    """The preset named by ``args.gait`` with the overrides given.

    Raises:
        UnknownPreset: for a preset name that does not exist.
    """
    values = preset_degrees(args.gait)
    for name in PARAMETER_NAMES:
        override = getattr(args, name, None)
        if override is not None:
            values[name] = override
    return GaitParams.from_degrees(**values)

"""Robot configs derived from fumsnake5.yaml for scenarios and soaks: a payload, a floor."""

from __future__ import annotations

from pathlib import Path

from workspace import REPO


def payload_config(out: Path, mass_kg: float, *, friction: tuple[float, float] | None = None
                   ) -> Path:
    """fumsnake5.yaml with ``mass_kg`` per link (and the plant's floor at ``friction``: Coulomb
    along, across), written into ``out``."""
    source = REPO / 'config' / 'fumsnake5.yaml'
    text = source.read_text()
    name = f'fumsnake5_payload_{mass_kg:g}kg'
    changes = [('mass_kg: 0.8375', f'mass_kg: {mass_kg}')]
    if friction is not None:
        name += f'_floor_{friction[0]:g}_{friction[1]:g}'
        changes += [('friction_along: 0.3 ', f'friction_along: {friction[0]} '),
                    ('friction_across: 0.5 ', f'friction_across: {friction[1]} ')]
    changes.append(('name: fumsnake5', f'name: {name}'))
    for old, new in changes:
        if old not in text:
            raise SystemExit(f'{source}: no "{old}" to replace')
        text = text.replace(old, new, 1)
    path = out / f'{name}.yaml'
    path.write_text(text)
    return path

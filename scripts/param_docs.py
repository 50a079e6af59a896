"""Write the per-node parameter tables of docs/interfaces.md from the nodes' schemas.

    .venv/bin/python scripts/param_docs.py           # rewrite the tables between the markers
    .venv/bin/python scripts/param_docs.py --check   # exit 1 if the doc is stale

Each table sits between ``<!-- parameters: <node> -->`` and ``<!-- /parameters -->``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import re
import sys

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / 'docs' / 'interfaces.md'
_BLOCK = re.compile(r'(<!-- parameters: (\w+) -->\n)(.*?)(<!-- /parameters -->)', re.S)


def schemas() -> dict:
    """node name -> its whole schema (every node executable that declares parameters)."""
    for pkg in sorted((REPO / 'src').iterdir()):
        if str(pkg) not in sys.path:
            sys.path.insert(0, str(pkg))
    from fumsnake_driver.parameters import DRIVER_NODE, MOCK_BUS
    from fumsnake_dynamics.parameters import DYNAMICS_NODE_ALL
    from fumsnake_gait.parameters import GAIT_NODE
    from fumsnake_sensors.parameters import (
        CAMERA_NODE,
        LINK_SENSORS_NODE,
        MOCK_CAMERA,
        MOCK_LINK_BOARDS,
    )
    from fumsnake_sim.parameters import PLANT
    return {s.node: s for s in (GAIT_NODE, DRIVER_NODE, MOCK_BUS, LINK_SENSORS_NODE, CAMERA_NODE,
                                MOCK_LINK_BOARDS, MOCK_CAMERA, PLANT, DYNAMICS_NODE_ALL)}


def render(text: str, tables: dict) -> str:
    """``text`` with every marked table rewritten. Raises KeyError for an unknown node."""
    return _BLOCK.sub(lambda m: m.group(1) + tables[m.group(2)].markdown_table() + m.group(4),
                      text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='only check; exit 1 if stale')
    args = parser.parse_args(argv)
    tables = schemas()
    text = DOC.read_text()
    missing = sorted(set(tables) - set(m.group(2) for m in _BLOCK.finditer(text)))
    if missing:
        print(f'{DOC}: no parameter table markers for {missing}', file=sys.stderr)
        return 1
    new = render(text, tables)
    if args.check:
        if new != text:
            print(f'{DOC} is stale: run scripts/param_docs.py', file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""Reads docs/interfaces.md: per node section, the parameter names its tables document."""

from __future__ import annotations

from pathlib import Path
import re

DOC = Path(__file__).resolve().parents[2] / 'docs' / 'interfaces.md'
_SECTION = re.compile(r'^## (\w+) \((\w+)\)\s*$')
#: parameters every rclpy node has, not documented per node
IMPLICIT = {'use_sim_time', 'start_type_description_service'}


def documented_parameters(doc: Path = DOC) -> dict[str, set[str]]:
    """node name -> the names in the first column of its 'parameter' table(s)."""
    out: dict[str, set[str]] = {}
    node = None
    in_table = False
    for line in doc.read_text().splitlines():
        match = _SECTION.match(line)
        if match:
            node, in_table = match.group(1), False
            out[node] = set()
            continue
        if line.startswith('## '):
            node = None
            continue
        if node is None:
            continue
        if line.startswith('|'):
            cells = [c.strip() for c in line.strip('|').split('|')]
            if cells[0].lower() == 'parameter':
                in_table = True
            elif in_table and not set(cells[0]) <= set('-: '):
                out[node].update(re.findall(r'`([A-Za-z_][\w.]*)`', cells[0]))
        else:
            in_table = False
    return out

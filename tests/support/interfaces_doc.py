"""Reads docs/interfaces.md: per node section (``## <node> (<package>)``), its parameter tables."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re

DOC = Path(__file__).resolve().parents[2] / 'docs' / 'interfaces.md'
_SECTION = re.compile(r'^## (\w+) \((\w+)\)\s*$')
_NAME = re.compile(r'`([A-Za-z_][\w.]*)`')
#: parameters every rclpy node has, not documented per node
IMPLICIT = {'use_sim_time', 'start_type_description_service'}


def parameter_rows(doc: Path = DOC) -> dict[str, list[list[str]]]:
    """node name -> the rows (stripped cells) of the table(s) whose first header is 'parameter'."""
    out: dict[str, list[list[str]]] = {}
    node = None
    in_table = False
    for line in doc.read_text().splitlines():
        match = _SECTION.match(line)
        if match:
            node, in_table = match.group(1), False
            out[node] = []
            continue
        if line.startswith('## '):
            node = None
            continue
        if node is None:
            continue
        if line.startswith('|'):
            cells = [c.strip() for c in line.strip().strip('|').split('|')]
            if cells[0].lower() == 'parameter':
                in_table = True
            elif in_table and not set(cells[0]) <= set('-: '):
                out[node].append(cells)
        else:
            in_table = False
    return out


def documented_parameters(doc: Path = DOC) -> dict[str, set[str]]:
    """node name -> the parameter names in the first column of its parameter table(s)."""
    return {node: {name for row in rows for name in _NAME.findall(row[0])}
            for node, rows in parameter_rows(doc).items()}


@dataclass(frozen=True)
class TfRow:
    """One row of the "TF tree" table: a transform pattern, its topic, its rate (None = static)
    and the publisher's parameter that sets it (None: none named)."""

    parent: str
    child: str
    topic: str
    publisher: str
    rate_hz: float | None
    rate_parameter: str | None


def tf_rows(doc: Path = DOC) -> list[TfRow]:
    """The rows of the table whose first header is 'transform' (section "TF tree")."""
    rows, in_table = [], False
    for line in doc.read_text().splitlines():
        if not line.startswith('|'):
            in_table = False
            continue
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if cells[0].lower() == 'transform':
            in_table = True
        elif in_table and not set(cells[0]) <= set('-: '):
            parent, child = re.findall(r'`([^`]+)`', cells[0])[:2]
            rate = re.match(r'([\d.]+) Hz(?: \(`(\w+)`\))?', cells[3])
            rows.append(TfRow(parent, child, cells[1].strip('`'), cells[2].split(':')[0],
                              float(rate.group(1)) if rate else None,
                              rate.group(2) if rate else None))
    return rows

"""docs/interfaces.md lists every parameter of both nodes with the default the code declares."""

from pathlib import Path
import re

import pytest

from fumsnake_driver import driver_node, mock_bus_node

DOCS = Path(__file__).resolve().parents[2] / 'docs'


def section(title: str) -> str:
    text = (DOCS / 'interfaces.md').read_text()
    start = text.index(f'## {title}')
    end = text.find('\n## ', start + 1)
    return text[start:end if end > 0 else None]


def shown(default) -> str:
    if isinstance(default, bool):
        return 'true' if default else 'false'
    if isinstance(default, str):
        return repr(default)
    return str(default)


@pytest.mark.parametrize('title, params', [
    ('driver_node (fumsnake_driver)', driver_node.PARAMS),
    ('mock_bus (fumsnake_driver)', mock_bus_node.PARAMS),
])
def test_parameter_tables_match_the_code(title, params):
    rows = dict(re.findall(r'^\| `(\w+)` \| [^|]+ \| `([^`]*)` \|', section(title), re.M))
    assert sorted(rows) == sorted(p.name for p in params)
    for p in params:
        assert rows[p.name] == shown(p.default), p.name


def test_fault_switches_documented_in_driver_md():
    text = (DOCS / 'driver.md').read_text()
    for p in mock_bus_node.FAULT_PARAMS:
        assert re.search(rf'^- `{p.name}` \([^;]+; [^)]+\) – ', text, re.M), p.name

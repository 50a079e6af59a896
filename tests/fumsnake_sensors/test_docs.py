"""docs/interfaces.md lists every parameter as declared, with type, default, unit, range."""

import re

import pytest

from fumsnake_sensors import camera_node, link_sensors_node, mock_camera, mock_link_boards


def _section(text: str, heading: str) -> str:
    start = text.index(heading)
    level = len(heading) - len(heading.lstrip('#'))
    nxt = re.compile(r'\n#{1,' + str(level) + '} ').search(text, start + len(heading))
    return text[start:nxt.start() if nxt else None]


def _rows(section: str) -> dict[str, tuple[str, str, str, str]]:
    rows = {}
    for line in section.splitlines():
        m = re.match(r'\| `(\w+)` \| (\w+) \| `([^`]*)` \| ([^|]+) \| ([^|]+) \|', line)
        if m:
            rows[m.group(1)] = (m.group(2), m.group(3), m.group(4).strip(), m.group(5).strip())
    return rows


def _num(x) -> str:
    return str(int(x)) if float(x).is_integer() else f'{x:g}'


def _range(spec) -> str:
    return '—' if spec.low is None else f'[{_num(spec.low)}, {_num(spec.high)}]'


CASES = [
    ('interfaces.md', '## link_sensors_node (fumsnake_sensors)', link_sensors_node.PARAMS),
    ('interfaces.md', '## camera_node (fumsnake_sensors)', camera_node.PARAMS),
    ('interfaces.md', '## mock_link_boards (fumsnake_sensors)', mock_link_boards.PARAMS),
    ('interfaces.md', '## mock_camera (fumsnake_sensors)', mock_camera.PARAMS),
]


@pytest.mark.parametrize('doc, heading, specs', CASES, ids=[c[1] for c in CASES])
def test_parameter_tables_match_declarations(repo_root, doc, heading, specs):
    rows = _rows(_section((repo_root / 'docs' / doc).read_text(), heading))
    assert list(rows) == [s.name for s in specs]
    for spec in specs:
        typ, default, unit, rng = rows[spec.name]
        assert typ == type(spec.default).__name__, spec.name
        assert default == (repr(spec.default) if isinstance(spec.default, str)
                           else str(spec.default)), spec.name
        assert unit == (spec.unit or '—'), spec.name
        assert rng == _range(spec), spec.name

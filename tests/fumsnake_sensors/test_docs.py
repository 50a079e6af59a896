"""docs/interfaces.md lists every parameter as declared, with type, default, unit, range."""

import pytest

from fumsnake_sensors import camera_node, link_sensors_node, mock_camera, mock_link_boards
from fumsnake_sim import plant_node
from support.interfaces_doc import parameter_rows


def _num(x) -> str:
    return str(int(x)) if float(x).is_integer() else f'{x:g}'


def _range(spec) -> str:
    return '—' if spec.low is None else f'[{_num(spec.low)}, {_num(spec.high)}]'


CASES = [
    ('link_sensors_node', link_sensors_node.PARAMS),
    ('camera_node', camera_node.PARAMS),
    ('mock_link_boards', mock_link_boards.PARAMS),
    ('mock_camera', mock_camera.PARAMS),
    ('plant', plant_node.PARAMS),   # fumsnake_sim: the same ParamSpec tables
]


@pytest.mark.parametrize('node, specs', CASES, ids=[c[0] for c in CASES])
def test_parameter_tables_match_declarations(node, specs):
    rows = {row[0].strip('`'): (row[1], row[2].strip('`'), row[3], row[4])
            for row in parameter_rows()[node]}
    assert list(rows) == [s.name for s in specs]
    for spec in specs:
        typ, default, unit, rng = rows[spec.name]
        assert typ == type(spec.default).__name__, spec.name
        assert default == (repr(spec.default) if isinstance(spec.default, str)
                           else str(spec.default)), spec.name
        assert unit == (spec.unit or '—'), spec.name
        assert rng == _range(spec), spec.name

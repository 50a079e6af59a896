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
        assert typ == spec.type_name, spec.name
        assert default == (repr(spec.default) if isinstance(spec.default, str)
                           else str(spec.default)), spec.name
        assert unit == (spec.unit or '—'), spec.name
        assert rng == _range(spec), spec.name


def _default_text(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)


SWITCHES = [(mock_link_boards.NAME, s) for s in mock_link_boards.FAULT_PARAMS] + \
    [(mock_camera.NAME, s) for s in mock_camera.FAULT_PARAMS]


@pytest.mark.parametrize('node, spec', SWITCHES, ids=[f'{n}.{s.name}' for n, s in SWITCHES])
def test_every_fault_switch_is_in_sensors_md_as_name_type_default_meaning(repo_root, node, spec):
    """docs/sensors.md lists each switch as `name (type; default) – meaning`, and it is
    settable at run time."""
    doc = (repo_root / 'docs' / 'sensors.md').read_text()
    assert f'- `{spec.name}` ({spec.type_name}; {_default_text(spec.default)}) – ' in doc
    assert not spec.read_only

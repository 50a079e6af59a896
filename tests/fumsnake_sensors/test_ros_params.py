"""ros_params: list parameters (declared with dynamic typing) read back as lists of strings."""

import array

import pytest

from fumsnake_sensors.ros_params import ParamSpec, string_list


@pytest.mark.parametrize('value, expected', [
    (['link2', 'link3'], ['link2', 'link3']),
    ([], []),
    (array.array('q'), []),    # `ros2 param set ... "[]"` can arrive as an empty typed array
    (None, []),                # `name: []` in a parameter file: rcl leaves it unset
])
def test_string_list_accepts(value, expected):
    assert string_list('silent_links', value) == expected


@pytest.mark.parametrize('value', ['link2', 3, [1], ['link2', ''], array.array('q', [1])])
def test_string_list_refuses_with_the_name(value):
    with pytest.raises(ValueError, match='silent_links must be a list of'):
        string_list('silent_links', value)


def test_list_specs_are_typed_by_their_items_and_dynamically_declared():
    spec = ParamSpec('silent_links', [], 'boards', read_only=False, item_type=str)
    assert spec.type_name == 'str[]'
    assert spec.descriptor().dynamic_typing
    assert ParamSpec('rate_hz', 100.0, 'rate').type_name == 'float'
    assert not ParamSpec('rate_hz', 100.0, 'rate').descriptor().dynamic_typing

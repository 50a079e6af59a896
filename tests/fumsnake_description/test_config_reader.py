"""ConfigReader: dotted key paths in errors, unknown keys, defaults, ranges, types."""

import math

import pytest

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.errors import ConfigError
from fumsnake_sensors.errors import SensorsConfigError

NESTED = {'robot': {'servos': [{'id': 1, 'joint': 'joint1_h'},
                               {'id': 2, 'joint': 'joint1_v', 'gain': 'high'}]}}


def _error(read, data, *, source='f.yaml', error=ConfigError):
    """The exception ``read(reader)`` raises on a reader over ``data``."""
    with pytest.raises(error) as info:
        read(ConfigReader(data, '', source, error=error))
    return info.value


def test_nested_errors_name_the_dotted_path_and_the_file():
    def read(top):
        servo = top.child('robot').list('servos')[1]
        assert servo.key == 'robot.servos[1]'
        servo.float('gain')

    exc = _error(read, NESTED)
    assert exc.key == 'robot.servos[1].gain'
    assert exc.source == 'f.yaml'
    assert str(exc) == "f.yaml: robot.servos[1].gain: expected a number, got 'high'"


def test_a_missing_key_is_named():
    exc = _error(lambda top: top.child('robot').list('servos')[0].int('sign'), NESTED)
    assert exc.key == 'robot.servos[0].sign'
    assert 'missing required key' in str(exc)


def test_not_a_mapping_names_the_path():
    exc = _error(lambda top: top.child('robot').child('servos'), NESTED)
    assert exc.key == 'robot.servos'
    assert 'expected a mapping, got list' in str(exc)
    with pytest.raises(ConfigError, match='expected a mapping, got NoneType'):
        ConfigReader(None)


def test_done_rejects_unknown_keys_naming_them_and_the_path():
    reader = ConfigReader({'robot': {'links': {'count': 5, 'lenght_m': 0.2, 'colour': 'red'}}},
                          source='f.yaml')
    links = reader.child('robot').child('links')
    assert links.int('count') == 5
    with pytest.raises(ConfigError) as info:
        links.done()
    assert info.value.key == 'robot.links'
    assert "unknown key(s) ['colour', 'lenght_m']" in str(info.value)
    reader.done()   # the top level read all it has


def test_done_accepts_every_key_read_even_through_a_default_and_ignored_ones():
    reader = ConfigReader({'a': 1.0, 'b': 2, 'other': {'x': 1}, 3: 'three'})
    assert reader.float('a', default=9.0) == 1.0
    assert reader.int('b') == 2
    reader.ignore('other')
    with pytest.raises(ConfigError, match=r'unknown key\(s\) \[3\]'):   # a key that is no string
        reader.done()
    reader.ignore(3)
    reader.done()


def test_defaults_apply_only_to_absent_keys():
    reader = ConfigReader({'present': 2.5, 'null': None})
    assert reader.float('absent', default=0.25) == 0.25
    assert reader.int('absent_int', default=7) == 7
    assert reader.str('absent_str', default='') == ''
    assert reader.choice('absent_choice', ('a', 'b'), default='b') == 'b'
    assert reader.vector('absent_vector', 3, default=[1.0, 2.0, 3.0]) == (1.0, 2.0, 3.0)
    assert reader.float('present', default=0.25) == 2.5
    with pytest.raises(ConfigError, match='null: expected a number, got None'):
        reader.float('null', default=0.25)   # null is a value, not an absent key


def test_optional_child_and_list_may_be_absent_null_or_empty():
    reader = ConfigReader({'none': None, 'empty': [], 'items': [{'x': 1.0}, {'x': 2.0}]})
    assert reader.child('absent', optional=True).data == {}
    assert reader.child('none', optional=True).key == 'none'
    assert reader.list('absent', optional=True) == []
    assert reader.list('none', optional=True) == []
    assert reader.list('empty', optional=True) == []
    assert [item.float('x') for item in reader.list('items', optional=True)] == [1.0, 2.0]
    reader.done()
    with pytest.raises(ConfigError, match='empty: expected a non-empty list'):
        ConfigReader({'empty': []}).list('empty')
    with pytest.raises(ConfigError, match='none: expected a mapping, got NoneType'):
        ConfigReader({'none': None}).child('none')
    with pytest.raises(ConfigError, match='items: expected a list of exactly 3 entries, got 2'):
        ConfigReader({'items': [{}, {}]}).list('items', length=3)


@pytest.mark.parametrize('value, checks, message', [
    (-0.5, {'low': 0.0}, 'must be >= 0.0, got -0.5'),
    (2.0, {'high': 1.5}, 'must be <= 1.5, got 2.0'),
    (0.0, {'low': 0.0, 'low_exclusive': True}, 'must be > 0.0, got 0.0'),
    (0.0, {'positive': True}, 'must be > 0.0, got 0.0'),
    (-3, {'positive': True}, 'must be > 0.0, got -3.0'),
    (True, {}, 'expected a number, got True'),
    ('1.0', {}, "expected a number, got '1.0'"),
    (None, {}, 'expected a number, got None'),
    (math.nan, {}, 'must be finite, got nan'),
    (math.inf, {}, 'must be finite, got inf'),
    (-math.inf, {'low': 0.0}, 'must be finite, got -inf'),
    (math.nan, {'allow_inf': True}, 'must not be NaN'),
])
def test_float_refuses(value, checks, message):
    exc = _error(lambda top: top.child('g').float('x', **checks), {'g': {'x': value}})
    assert exc.key == 'g.x'
    assert str(exc) == f'f.yaml: g.x: {message}'


@pytest.mark.parametrize('value, checks, expected', [
    (0, {'low': 0.0}, 0.0),
    (1.5, {'high': 1.5}, 1.5),
    (3, {'positive': True}, 3.0),
    (1e-9, {'low': 0.0, 'low_exclusive': True}, 1e-9),
    (math.inf, {'allow_inf': True}, math.inf),
    (-math.inf, {'allow_inf': True}, -math.inf),
])
def test_float_accepts_the_bounds_it_states(value, checks, expected):
    result = ConfigReader({'x': value}).float('x', **checks)
    assert result == expected and type(result) is float


@pytest.mark.parametrize('value, checks, message', [
    (True, {}, 'expected an integer, got True'),
    (2.0, {}, 'expected an integer, got 2.0'),
    (0, {'low': 1}, 'must be >= 1, got 0'),
    (254, {'high': 253}, 'must be <= 253, got 254'),
    (0, {'choices': (-1, 1)}, 'must be one of [-1, 1], got 0'),
])
def test_int_refuses(value, checks, message):
    exc = _error(lambda top: top.int('n', **checks), {'n': value})
    assert str(exc) == f'f.yaml: n: {message}'


def test_int_string_and_choice():
    reader = ConfigReader({'n': 253, 's': 'box', 'e': ''})
    assert reader.int('n', low=0, high=253) == 253
    assert reader.choice('s', ('box', 'cylinder')) == 'box'
    with pytest.raises(ConfigError, match="e: expected a non-empty string, got ''"):
        reader.str('e')
    with pytest.raises(ConfigError, match=r"s: must be one of \['sphere'\], got 'box'"):
        reader.choice('s', ('sphere',))


def test_vector_checks_length_and_names_each_element():
    reader = ConfigReader({'p': [0.1, 2, -0.3], 'short': [1.0, 2.0], 'bad': [1.0, True, 3.0],
                           'nan': [1.0, math.nan], 'neg': [1.0, 1.0, -1.0], 'scalar': 1.0})
    p = reader.vector('p', 3)
    assert p == (0.1, 2.0, -0.3) and all(type(v) is float for v in p)
    assert reader.vector('short') == (1.0, 2.0)            # any length
    for name, length, checks, key, message in [
            ('short', 3, {}, 'short', 'expected a list of 3 numbers, got [1.0, 2.0]'),
            ('scalar', 3, {}, 'scalar', 'expected a list of 3 numbers, got 1.0'),
            ('bad', 3, {}, 'bad[1]', 'expected a number, got True'),
            ('nan', None, {}, 'nan[1]', 'must be finite, got nan'),
            ('neg', 3, {'positive': True}, 'neg[2]', 'must be > 0.0, got -1.0')]:
        with pytest.raises(ConfigError) as info:
            reader.vector(name, length, **checks)
        assert info.value.key == key
        assert str(info.value).endswith(message)


def test_the_error_class_is_a_parameter():
    exc = _error(lambda top: top.child('link_sensors').float('ir_min_range_m'),
                 {'link_sensors': {'ir_min_range_m': 'far'}}, error=SensorsConfigError)
    assert isinstance(exc, SensorsConfigError) and isinstance(exc, ConfigError)
    assert exc.key == 'link_sensors.ir_min_range_m'
    reader = ConfigReader({'a': {'b': 1}}, error=SensorsConfigError)
    with pytest.raises(SensorsConfigError, match=r"a: unknown key\(s\) \['b'\]"):
        reader.child('a').done()

"""param_schema: ranges with open and closed ends, steps, choices, arrays, rules, help and docs;
every error names the parameter."""

import array
import math

import pytest

from fumsnake_nodekit.errors import (
    ParameterChoiceError,
    ParameterError,
    ParameterRangeError,
    ParameterRuleError,
    ParameterTypeError,
    ReadOnlyParameterError,
    UnknownParameterError,
)
from fumsnake_nodekit.param_schema import Range, Schema, Spec, not_below, wants_help

SCHEMA = Schema('demo_node', (
    Spec('rate_hz', 'float', 100.0, 'rate', unit='Hz', range='(0, 1000]', read_only=False),
    Spec('fraction', 'float', 1.0, 'share', range='(0, 1]'),
    Spec('delay_us', 'int', 0, 'delay', unit='us', range='[0, 508]', step=2),
    Spec('mode', 'str', 'tcp', 'transport', choices=('tcp', 'udp'), read_only=False),
    Spec('ids', 'int[]', [], 'servo IDs', range='[0, 253]', read_only=False),
    Spec('links', 'str[]', [], 'links', read_only=False),
    Spec('flag', 'bool', True, 'a switch'),
    Spec('low_s', 'float', 0.5, 'minimum', unit='s', range='[0.01, 60]', read_only=False),
    Spec('high_s', 'float', 5.0, 'maximum', unit='s', range='[0.01, 600]', read_only=False),
), rules=(not_below('high_s', 'low_s'),), summary='A demo.', package='demo_pkg')


@pytest.mark.parametrize('text, inside, outside', [
    ('[0.1, 240]', [0.1, 240.0, 30.0], [0.0999, 240.01]),
    ('(0, 1]', [1e-9, 1.0], [0.0, -1.0, 1.0001]),
    ('(0, inf)', [1e-9, 1e12], [0.0, -0.5]),
    ('[0, inf)', [0.0, 3.0], [-1e-9]),
    ('[-20, 19]', [-20, 19, 0], [-21, 20]),
])
def test_ranges_with_open_and_closed_ends(text, inside, outside):
    r = Range.parse(text)
    assert all(r.contains(v) for v in inside)
    assert not any(r.contains(v) for v in outside)
    assert r.closed == (text in ('[0.1, 240]', '[-20, 19]'))


def test_range_text_and_step():
    assert Range.parse('(0, inf)').text() == '> 0'
    assert Range.parse('[0, inf)').text() == '≥ 0'
    assert Range.parse('(0, 1]').text() == '(0, 1]'
    r = Range.parse('[0, 508]', step=2)
    assert r.text() == '[0, 508], step 2' and r.contains(4) and not r.contains(3)
    with pytest.raises(ValueError, match='not an interval'):
        Range.parse('0..1')


@pytest.mark.parametrize('name, value, error, text', [
    ('rate_hz', 0.0, ParameterRangeError, 'rate_hz must be a finite number > 0 and <= 1000'),
    ('rate_hz', 1e6, ParameterRangeError, 'rate_hz must be a finite number > 0'),
    ('rate_hz', math.nan, ParameterRangeError, 'rate_hz must be finite'),
    ('rate_hz', math.inf, ParameterRangeError, 'rate_hz must be finite'),
    ('rate_hz', 50, ParameterTypeError, 'rate_hz must be a number'),
    ('rate_hz', 'fast', ParameterTypeError, 'rate_hz must be a number'),
    ('fraction', 0.0, ParameterRangeError, 'fraction must be a finite number > 0 and <= 1'),
    ('delay_us', 3, ParameterRangeError, 'delay_us must be an integer >= 0 and <= 508 in steps'),
    ('delay_us', True, ParameterTypeError, 'delay_us must be an integer'),
    ('mode', 'sctp', ParameterChoiceError, 'mode must be one of tcp, udp'),
    ('ids', [1, 300], ParameterRangeError, 'every element of ids must be an integer >= 0'),
    ('ids', 'abc', ParameterTypeError, 'ids must be a list of integers'),
    ('links', ['link2', ''], ParameterTypeError, 'links must be a list of non-empty strings'),
    ('links', [1], ParameterTypeError, 'links must be a list of non-empty strings'),
    ('flag', 1, ParameterTypeError, 'flag must be a bool'),
    ('nope', 1, UnknownParameterError, 'nope is not a parameter of demo_node'),
])
def test_validate_refuses_with_one_error_naming_the_parameter(name, value, error, text):
    with pytest.raises(error, match=text) as info:
        SCHEMA.validate(name, value)
    assert isinstance(info.value, ParameterError) and isinstance(info.value, ValueError)
    assert info.value.name == name


@pytest.mark.parametrize('name, value, expected', [
    ('ids', None, []),                       # `name: []` in a parameter file
    ('ids', array.array('q', [3, 4]), [3, 4]),
    ('links', ('link2',), ['link2']),
    ('fraction', 1.0, 1.0),
    ('delay_us', 508, 508),
])
def test_validate_normalises(name, value, expected):
    assert SCHEMA.validate(name, value) == expected


def test_ints_as_floats_only_where_the_schema_says():
    lenient = Schema('n', (Spec('rate_hz', 'float', 1.0, 'r', range='(0, inf)'),),
                     int_as_float=True)
    assert lenient.validate('rate_hz', 50) == 50.0 and isinstance(
        lenient.validate('rate_hz', 50), float)
    with pytest.raises(ParameterTypeError):
        lenient.validate('rate_hz', True)


def test_validate_all_fills_defaults_and_checks_rules():
    assert SCHEMA.validate_all({'rate_hz': 50.0})['delay_us'] == 0
    with pytest.raises(ParameterRuleError, match='high_s must be >= low_s'):
        SCHEMA.validate_all({'low_s': 10.0, 'high_s': 5.0})


def test_changed_refuses_read_only_and_leaves_current_untouched():
    current = SCHEMA.validate_all({})
    before = dict(current)
    with pytest.raises(ReadOnlyParameterError, match='fraction is read-only'):
        SCHEMA.changed(current, {'fraction': 0.5})
    with pytest.raises(ParameterRuleError):
        SCHEMA.changed(current, {'low_s': 9.0, 'high_s': 8.0})
    assert current == before
    assert SCHEMA.changed(current, {'rate_hz': 20.0})['rate_hz'] == 20.0


def test_bad_tables_are_refused_when_written():
    with pytest.raises(ParameterRangeError, match='x must be'):
        Spec('x', 'float', 2.0, 'd', range='[0, 1]')
    with pytest.raises(ValueError, match='unknown type'):
        Spec('x', 'double', 2.0, 'd')
    with pytest.raises(ValueError, match='declared twice'):
        Schema('n', (Spec('x', 'int', 1, 'd'), Spec('x', 'int', 1, 'd')))
    with pytest.raises(ParameterRuleError):
        Schema('n', SCHEMA.specs[-2:][::-1], rules=(not_below('low_s', 'high_s'),))


def test_help_and_markdown_list_every_parameter_with_unit_range_and_default():
    text = SCHEMA.help_text()
    assert text.startswith('usage: ros2 run demo_pkg demo_node')
    assert 'rate_hz (float; default 100.0; Hz; (0, 1000]; settable at run time): rate' in text
    assert 'delay_us (int; default 0; us; [0, 508], step 2): delay' in text
    table = SCHEMA.markdown_table().splitlines()
    assert table[0].startswith('| parameter | type | default | unit | range |')
    assert len(table) == 2 + len(SCHEMA.specs)
    assert "| `mode` | str | `'tcp'` | — | one of tcp, udp | settable | transport |" in table
    assert '| `ids` | int[] | `[]` | — | each [0, 253] | settable | servo IDs |' in table


@pytest.mark.parametrize('argv, expected', [
    (['--help'], True), (['-h'], True), ([], False),
    (['--ros-args', '-p', 'x:=1', '--help'], False), (['--help', '--ros-args'], True),
])
def test_wants_help_only_before_ros_args(argv, expected):
    assert wants_help(argv) is expected


def test_the_settings_type_has_a_typed_frozen_field_per_parameter_in_order():
    import dataclasses

    settings_type = SCHEMA.settings_type('DemoSettings')
    fields = dataclasses.fields(settings_type)
    assert [f.name for f in fields] == ['rate_hz', 'fraction', 'delay_us', 'mode', 'ids',
                                        'links', 'flag', 'low_s', 'high_s']
    assert [f.type for f in fields] == [float, float, int, str, list[int], list[str], bool,
                                        float, float]
    assert settings_type.SCHEMA is SCHEMA
    values = SCHEMA.validate_all({'rate_hz': 50.0, 'ids': [3, 1]})
    settings = settings_type.from_values(dict(values, not_a_parameter=1))
    assert (settings.rate_hz, settings.ids, settings.mode) == (50.0, [3, 1], 'tcp')
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.rate_hz = 10.0
    with pytest.raises(KeyError, match='high_s'):
        settings_type.from_values({k: v for k, v in values.items() if k != 'high_s'})


def test_a_subclass_of_the_settings_type_adds_what_is_derived():
    class Derived(SCHEMA.settings_type('DemoValues')):
        @property
        def period_s(self) -> float:
            return 1.0 / self.rate_hz

    derived = Derived.from_values(SCHEMA.validate_all({'rate_hz': 250.0}))
    assert isinstance(derived, Derived)
    assert derived.period_s == pytest.approx(0.004)
    assert repr(derived).startswith('test_a_subclass_of_the_settings_type_adds_what_is_derived.'
                                    '<locals>.Derived(rate_hz=250.0,')


def test_the_settings_type_defaults_to_the_schema_and_validates_what_it_is_given():
    settings_type = SCHEMA.settings_type('DemoSettings')
    settings = settings_type()
    assert settings == settings_type.from_values(SCHEMA.defaults())
    a, b = settings_type(), settings_type()
    assert a.ids == [] and a.ids is not b.ids  # an array default is a copy each time
    assert settings_type(rate_hz=50).rate_hz == 50.0  # an int for a float, as int_as_float
    assert isinstance(settings_type(rate_hz=50).rate_hz, float)
    with pytest.raises(ParameterRangeError, match=r'^rate_hz must be a finite number > 0'):
        settings_type(rate_hz=0.0)
    with pytest.raises(ParameterRangeError, match='delay_us .*in steps of 2'):
        settings_type(delay_us=3)
    with pytest.raises(ParameterTypeError, match='^flag must be a bool'):
        settings_type(flag=1)
    with pytest.raises(ParameterRuleError, match='^high_s must be >= low_s'):
        settings_type(low_s=2.0, high_s=1.0)
    with pytest.raises(ValueError, match='ids'):  # a ParameterError is a ValueError
        settings_type(ids=[300])
    import dataclasses
    with pytest.raises(ParameterRangeError, match='fraction'):
        dataclasses.replace(settings, fraction=2.0)

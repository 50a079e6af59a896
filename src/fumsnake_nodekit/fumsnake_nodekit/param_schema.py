"""One declarative parameter schema per node: declaration, validation, ``--help`` and the docs.

Pure (no rclpy): the ROS side is :mod:`fumsnake_nodekit.ros_schema`. Each node's table is a
:class:`Schema` of :class:`Spec` rows in its package's ``parameters.py``, next to the core the
node drives. The tables are Python, not YAML: a default is the core's own constant (a gait
preset, a niceness constant) referenced instead of copied, or the schema holds it and the core's
settings are made from the schema (:meth:`Schema.settings_type`: the driver's
``DriverSettings``); a choice list comes from the code (the preset names), a cross-field rule is
a function, and the table is linted and imported without rclpy by ``--help`` and
``scripts/param_docs.py``, which writes the tables of docs/interfaces.md from it. Nothing else
declares a parameter.

A spec: name, type (``bool``, ``int``, ``float``, ``str`` or a typed array ``bool[]`` ..
``str[]``), default, unit, range (interval notation with open or closed ends, ``'(0, 1]'``,
``'[0, inf)'``, and an optional step), choices, read-only (the default) or settable at run time,
description. Floats are always finite. A schema adds rules: functions of the whole values dict
that raise a ``ValueError`` naming the parameters. Every error is a
:class:`~fumsnake_nodekit.errors.ParameterError` whose message starts with the parameter's
name, as :mod:`fumsnake_description.robot_config` names the key.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, make_dataclass
import functools
import math
import re
import sys

from fumsnake_nodekit.errors import (
    ParameterChoiceError,
    ParameterError,
    ParameterRangeError,
    ParameterRuleError,
    ParameterTypeError,
    ReadOnlyParameterError,
    UnknownParameterError,
)

SCALAR_TYPES = ('bool', 'int', 'float', 'str')
TYPES = SCALAR_TYPES + tuple(f'{t}[]' for t in SCALAR_TYPES)
_TYPE_WORDS = {'bool': ('a bool (true or false)', 'bools'), 'int': ('an integer', 'integers'),
               'float': ('a number', 'numbers'), 'str': ('a string', 'non-empty strings')}
#: The Python type of a value :meth:`Spec.validate` returns, per item type.
_PYTHON_TYPES = {'bool': bool, 'int': int, 'float': float, 'str': str}
_INTERVAL = re.compile(r'^\s*([\[(])\s*([^,\s]*)\s*,\s*([^\]\s)]*)\s*([\])])\s*$')

Rule = Callable[[Mapping[str, object]], None]


def _num(x: float) -> str:
    """A range end as written: 4000000, 0.1, -20."""
    return str(int(x)) if float(x).is_integer() else f'{x:g}'


@dataclass(frozen=True)
class Range:
    """An interval; ``None`` is an unbounded end. ``step``: values low + k·step only."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    step: float | None = None

    @classmethod
    def parse(cls, text: str, step: float | None = None) -> Range:
        """``'[0.1, 240]'``, ``'(0, 1]'``, ``'(0, inf)'``, ``'[-20, 19]'``; ``inf`` = unbounded."""
        match = _INTERVAL.match(text)
        if match is None:
            raise ValueError(f'range {text!r} is not an interval such as [0, 1] or (0, inf)')
        lo_bracket, lo, hi, hi_bracket = match.groups()
        low = None if lo in ('-inf', '') else float(lo)
        high = None if hi in ('inf', '+inf', '') else float(hi)
        if low is not None and high is not None and low > high:
            raise ValueError(f'range {text!r}: low end above high end')
        if step is not None and (low is None or step <= 0):
            raise ValueError(f'range {text!r}: a step needs a low end and must be > 0')
        return cls(low, high, lo_bracket == '(' or low is None, hi_bracket == ')' or high is None,
                   step)

    @property
    def closed(self) -> bool:
        """Both ends present and included: what a ROS descriptor range can express."""
        return (self.low is not None and self.high is not None and not self.low_open
                and not self.high_open)

    def contains(self, value: float) -> bool:
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        if self.high is not None and (value > self.high
                                      or (self.high_open and value == self.high)):
            return False
        if self.step is not None:
            k = (value - self.low) / self.step
            return math.isclose(k, round(k), rel_tol=0.0, abs_tol=1e-9)
        return True

    def condition(self) -> str:
        """``'> 0 and <= 1000'``: how an error says it."""
        parts = []
        if self.low is not None:
            parts.append(f'{">" if self.low_open else ">="} {_num(self.low)}')
        if self.high is not None:
            parts.append(f'{"<" if self.high_open else "<="} {_num(self.high)}')
        text = ' and '.join(parts)
        if self.step is not None:
            text += f' in steps of {_num(self.step)} from {_num(self.low)}'
        return text

    def text(self) -> str:
        """``'[0.1, 240]'``, ``'(0, 1]'``, ``'> 0'``, ``'≥ 0'``; ``', step 2'`` added."""
        if self.low is not None and self.high is not None:
            text = (f'{"(" if self.low_open else "["}{_num(self.low)}, {_num(self.high)}'
                    f'{")" if self.high_open else "]"}')
        elif self.low is not None:
            text = f'{">" if self.low_open else "≥"} {_num(self.low)}'
        elif self.high is not None:
            text = f'{"<" if self.high_open else "≤"} {_num(self.high)}'
        else:
            text = 'any'
        return text + (f', step {_num(self.step)}' if self.step is not None else '')


@dataclass(frozen=True)
class Spec:
    """One parameter. ``range`` may be given as interval text (``'(0, 1]'``), with ``step``.

    ``default_text``: for a default the node derives at start (from the robot config, a preset,
    another parameter), how the docs and ``--help`` say it; ``default`` is then its value for
    the default robot. ``check``: a further test of one value (raises ``ValueError``).
    For an array, ``range`` and ``choices`` apply to every element.
    """

    name: str
    type: str
    default: object
    description: str
    unit: str = ''
    range: Range | str | None = None
    step: float | None = None
    choices: tuple | None = None
    read_only: bool = True
    default_text: str = ''
    check: Callable[[object], None] | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown type {self.type!r} (one of {TYPES})')
        if isinstance(self.range, str):
            object.__setattr__(self, 'range', Range.parse(self.range, self.step))
        elif self.step is not None:
            raise ValueError(f'{self.name}: a step needs a range')
        if self.range is not None and self.item_type not in ('int', 'float'):
            raise ValueError(f'{self.name}: a range needs a numeric type, not {self.type}')
        if self.choices is not None:
            object.__setattr__(self, 'choices', tuple(self.choices))
        object.__setattr__(self, 'default', self.validate(self.default))

    @property
    def is_array(self) -> bool:
        return self.type.endswith('[]')

    @property
    def item_type(self) -> str:
        return self.type[:-2] if self.is_array else self.type

    def validate(self, value, *, int_as_float: bool = False):
        """The value as the node takes it (int → float where allowed, an array as a list).

        Raises:
            ParameterError: names the parameter and why (a subclass per kind).
        """
        if not self.is_array:
            value = self._scalar(value, self.name, int_as_float)
        else:
            if value is None:   # `name: []` in a parameter file: rcl cannot type an empty list
                value = []
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple,
                                                                        array.array)):
                plural = _TYPE_WORDS[self.item_type][1].replace('non-empty ', '')
                raise ParameterTypeError(
                    f'{self.name} must be a list of {plural}, got '
                    f'{value!r}', name=self.name)
            items = list(value)
            try:
                value = [self._scalar(item, self.name, True) for item in items]
            except ParameterTypeError as exc:
                raise ParameterTypeError(
                    f'{self.name} must be a list of {_TYPE_WORDS[self.item_type][1]}, got '
                    f'{items!r}', name=self.name) from exc
        if self.check is not None:
            try:
                self.check(value)
            except (ValueError, TypeError) as exc:
                raise ParameterError(str(exc), name=self.name) from exc
        return value

    def _scalar(self, value, where: str, int_as_float: bool):
        t = self.item_type
        each = 'every element of ' if self.is_array else ''
        if t == 'bool':
            ok = isinstance(value, bool)
        elif t == 'int':
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif t == 'float':
            ok = isinstance(value, float) or (
                int_as_float and isinstance(value, int) and not isinstance(value, bool))
        else:
            ok = isinstance(value, str) and (bool(value) or not self.is_array)
        if not ok:
            raise ParameterTypeError(f'{where} must be {_TYPE_WORDS[t][0]}, got {value!r}',
                                     name=self.name)
        if t == 'float':
            value = float(value)
            if not math.isfinite(value):
                raise ParameterRangeError(f'{each}{where} must be finite, got {value}',
                                          name=self.name)
        if self.range is not None and not self.range.contains(value):
            kind = 'an integer' if t == 'int' else 'a finite number'
            raise ParameterRangeError(
                f'{each}{where} must be {kind} {self.range.condition()}, got {value!r}',
                name=self.name)
        if self.choices is not None and value not in self.choices:
            raise ParameterChoiceError(
                f'{each}{where} must be one of {", ".join(map(str, self.choices))}, got '
                f'{value!r}', name=self.name)
        return value

    # -- how it is shown -----------------------------------------------------------------------
    def limits_text(self) -> str:
        """The range and choices in words ('' if neither), for docs and help."""
        parts = []
        if self.range is not None:
            parts.append(('each ' if self.is_array else '') + self.range.text())
        if self.choices is not None:
            parts.append('one of ' + ', '.join(map(str, self.choices)))
        return '; '.join(parts)

    def default_shown(self) -> str:
        """The default as in a parameter file: ``true``, ``100.0``, ``'tcp'``, ``[1, 2]``."""
        text = format_value(self.default)
        return f'{self.default_text} ({text})' if self.default_text else text

    def ros_description(self) -> str:
        """The descriptor's description: the text, the unit, and the range whenever the
        descriptor's own range cannot hold it (open or missing ends, arrays, steps of floats)."""
        text = self.description + (f' [{self.unit}]' if self.unit else '')
        limits = self.limits_text()
        if limits:
            text += f'; {limits}'
        if self.default_text:
            text += f'; default: {self.default_text}'
        return text


def format_value(value) -> str:
    """A value as written in a ROS parameter file / on the command line."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    return repr(value)


@dataclass(frozen=True)
class Schema:
    """A node's parameters: its specs in declaration order and its cross-field rules.

    ``int_as_float``: float parameters also take an integer (``-p rate_hz:=50``), declared with
    dynamic typing (the gait and dynamics nodes); otherwise a float takes only a float.
    """

    node: str
    specs: tuple[Spec, ...]
    rules: tuple[Rule, ...] = ()
    summary: str = ''
    package: str = ''
    executable: str = ''
    int_as_float: bool = False
    notes: str = ''

    def __post_init__(self):
        names = [s.name for s in self.specs]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f'{self.node}: parameters declared twice: {duplicates}')
        object.__setattr__(self, '_by_name', {s.name: s for s in self.specs})
        self.validate_all({})   # the defaults obey the rules

    def __iter__(self) -> Iterator[Spec]:
        return iter(self.specs)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> Spec:
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownParameterError(f'{name} is not a parameter of {self.node}',
                                        name=name) from None

    def __add__(self, other: Schema) -> Schema:
        """This node's schema with another part's (e.g. the dynamics node's governor)."""
        return Schema(self.node, self.specs + other.specs, self.rules + other.rules,
                      summary=self.summary, package=self.package, executable=self.executable,
                      int_as_float=self.int_as_float, notes=self.notes)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    def defaults(self) -> dict[str, object]:
        return {s.name: s.default for s in self.specs}

    def settings_type(self, class_name: str) -> type:
        """The typed settings a node hands to its core, made from this schema (as
        generate_parameter_library generates a ``Params`` struct): a frozen dataclass with one
        field per parameter, in declaration order, typed as :meth:`Spec.validate` returns the
        value (an array as a list), each defaulting to its spec's default (an array to a copy).

        A value is validated when it is made, as the node's parameters are: each field by its
        spec (an int is taken for a float), then the schema's rules. So a core built without a
        node (a test, a benchmark: ``DriverSettings(loop_rate_hz=0.0)``) is checked by the same
        ranges, and a bad value raises the :class:`~fumsnake_nodekit.errors.ParameterError`
        (a ``ValueError``) naming it. ``from_values(values)`` builds one from a node's values
        (every parameter; other keys ignored); the class attribute ``SCHEMA`` is this schema.
        Subclass it to add what is derived from the values; bind it at module level under its
        own name, so that it pickles (a child process's settings)."""
        schema = self
        fields = [(s.name, list[_PYTHON_TYPES[s.item_type]], field(
                       default_factory=functools.partial(list, s.default))) if s.is_array
                  else (s.name, _PYTHON_TYPES[s.type], field(default=s.default))
                  for s in self.specs]
        names = self.names

        def from_values(cls, values: Mapping[str, object]):
            return cls(**{name: values[name] for name in names})

        def validate(settings) -> None:
            for spec in schema.specs:
                object.__setattr__(settings, spec.name, spec.validate(
                    getattr(settings, spec.name), int_as_float=True))
            schema.check_rules({name: getattr(settings, name) for name in names})

        settings_type = make_dataclass(class_name, fields, frozen=True, namespace={
            'SCHEMA': self, 'from_values': classmethod(from_values),
            '__post_init__': validate,
            '__doc__': f"The parameters of {self.node} (its schema's fields)."})
        # the caller's module, as make_dataclass does from Python 3.12 (repr, pickle)
        settings_type.__module__ = sys._getframe(1).f_globals.get('__name__', __name__)
        return settings_type

    # -- validation ----------------------------------------------------------------------------
    def validate(self, name: str, value):
        """One value, as the node takes it. Raises ParameterError naming the parameter."""
        return self[name].validate(value, int_as_float=self.int_as_float)

    def validate_all(self, values: Mapping[str, object]) -> dict[str, object]:
        """Every parameter (a missing one takes its default), then the rules.

        Raises:
            ParameterError: the first bad value, or a broken rule, named.
        """
        out = self.defaults()
        for name, value in values.items():
            out[name] = self.validate(name, value)
        self.check_rules(out)
        return out

    def check_rules(self, values: Mapping[str, object]) -> None:
        for rule in self.rules:
            try:
                rule(values)
            except ParameterError:
                raise
            except (ValueError, TypeError) as exc:
                raise ParameterRuleError(str(exc)) from exc

    def changed(self, current: Mapping[str, object],
                changes: Mapping[str, object]) -> dict[str, object]:
        """The values after a set at run time: read-only ones refused, each change validated,
        then the rules on the whole. ``current``: the values now (all of this schema's).

        Raises:
            ParameterError: naming the parameter; nothing is changed.
        """
        out = dict(current)
        for name, value in changes.items():
            if self[name].read_only:
                raise ReadOnlyParameterError(f'{name} is read-only: restart the node',
                                             name=name)
            out[name] = self.validate(name, value)
        self.check_rules(out)
        return out

    # -- help and docs -------------------------------------------------------------------------
    def help_text(self) -> str:
        """``--help`` of the node's executable: usage, what it does, every parameter."""
        exe = self.executable or self.node
        lines = [f'usage: ros2 run {self.package} {exe} [--ros-args -p name:=value ...]', '']
        if self.summary:
            lines += [self.summary, '']
        lines.append('parameters (read-only unless settable at run time):')
        for s in self.specs:
            facts = [s.type, f'default {s.default_shown()}']
            if s.unit:
                facts.append(s.unit)
            if s.limits_text():
                facts.append(s.limits_text())
            if not s.read_only:
                facts.append('settable at run time')
            lines.append(f'  {s.name} ({"; ".join(facts)}): {s.description}')
        return '\n'.join(lines) + '\n'

    def markdown_table(self) -> str:
        """The docs table: one row per parameter (scripts/param_docs.py)."""
        rows = ['| parameter | type | default | unit | range | at run time | description |',
                '|---|---|---|---|---|---|---|']
        for s in self.specs:
            default = (f'{s.default_text} (`{format_value(s.default)}`)' if s.default_text
                       else f'`{format_value(s.default)}`')
            cells = [f'`{s.name}`', s.type, default, s.unit or '—', s.limits_text() or '—',
                     'read-only' if s.read_only else 'settable', s.description]
            rows.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
        return '\n'.join(rows) + '\n'


# -- rules -------------------------------------------------------------------------------------
def not_below(name: str, other: str) -> Rule:
    """A rule: ``values[name] >= values[other]`` (e.g. reconnect_max_s >= reconnect_min_s)."""
    def rule(values: Mapping[str, object]) -> None:
        if values[name] < values[other]:
            raise ParameterRuleError(f'{name} must be >= {other} ({values[other]!r}), got '
                                     f'{values[name]!r}', name=name)
    return rule


def not_above(name: str, other: str) -> Rule:
    """A rule: ``values[name] <= values[other]`` (e.g. ir_rate_hz <= rate_hz)."""
    def rule(values: Mapping[str, object]) -> None:
        if values[name] > values[other]:
            raise ParameterRuleError(f'{name} ({values[name]!r}) must not exceed {other} '
                                     f'({values[other]!r})', name=name)
    return rule


def non_empty(name: str) -> Callable[[object], None]:
    """A check: the string or list is not empty."""
    def check(value) -> None:
        if not value:
            raise ValueError(f'{name} must not be empty')
    return check


# -- command line ------------------------------------------------------------------------------
def wants_help(argv: Sequence[str] | None = None) -> bool:
    """True when ``-h`` / ``--help`` comes before any ``--ros-args``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if '--ros-args' in args:
        args = args[:args.index('--ros-args')]
    return '-h' in args or '--help' in args


def print_help_if_asked(schema: Schema, argv: Sequence[str] | None = None) -> bool:
    """Print the schema's help when ``--help`` is asked for (rclpy is not started)."""
    if not wants_help(argv):
        return False
    print(schema.help_text(), end='')
    return True

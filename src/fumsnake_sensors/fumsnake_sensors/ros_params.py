"""Parameter declaration from one table of specs (the single place for every default).

ROS adapter code (imports rclpy). Each node lists its parameters as :class:`ParamSpec` rows;
``declare`` gives them descriptors (type, description with unit, range, read-only) and returns
the values; docs/interfaces.md is checked against the same rows by the tests.
"""

from __future__ import annotations

import array
from dataclasses import dataclass
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: object
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    read_only: bool = True
    #: Element type of a list parameter (e.g. ``str``): rclpy cannot tell an empty list's type,
    #: so a list parameter is declared with dynamic typing and checked by the node.
    item_type: type | None = None

    @property
    def type_name(self) -> str:
        """``str``, ``int``, ``float``, ``bool``, or ``<item>[]`` for a list (``str[]``)."""
        if self.item_type is not None:
            return f'{self.item_type.__name__}[]'
        return type(self.default).__name__

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f' [{self.unit}]' if self.unit else '')
        d = ParameterDescriptor(description=text, read_only=self.read_only,
                                dynamic_typing=self.item_type is not None)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
            elif isinstance(self.default, int) and not isinstance(self.default, bool):
                d.integer_range = [IntegerRange(
                    from_value=int(self.low), to_value=int(self.high), step=1)]
        return d


def declare(node: Node, specs: tuple[ParamSpec, ...]) -> dict[str, object]:
    """Declare every spec on ``node``; returns name → current value.

    Raises:
        ValueError: an override is out of range or of the wrong type (names the parameter).
    """
    values = {}
    for spec in specs:
        try:
            param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except ParameterException as exc:   # out of range, wrong type: a clear start error
            raise ValueError(f'parameter {spec.name}: {exc}') from exc
        values[spec.name] = param.value
    return values


def print_help(executable: str, summary: str, specs: tuple[ParamSpec, ...]) -> None:
    """``--help`` of a node executable: what it does and its parameters."""
    print(f'usage: ros2 run fumsnake_sensors {executable} [--ros-args -p name:=value ...]\n')
    print(summary + '\n\nparameters:')
    for s in specs:
        rng = f', range [{s.low}, {s.high}]' if s.low is not None else ''
        unit = f' {s.unit}' if s.unit else ''
        ro = '' if s.read_only else ', settable at run time'
        print(f'  {s.name} ({s.type_name}; default {s.default!r}{unit}{rng}{ro}): '
              f'{s.description}')


def string_list(name: str, value) -> list[str]:
    """A ``str[]`` parameter's value as a list of strings; an empty list of any type is [], and
    so is None (what ``name: []`` in a parameter file gives: rcl cannot type an empty list).

    Raises:
        ValueError: not a list, or an element is not a non-empty string (names the parameter).
    """
    if value is None:
        return []
    if not isinstance(value, (list, tuple, array.array)):
        raise ValueError(f'{name} must be a list of strings, got {value!r}')
    out = []
    for item in value:
        if not isinstance(item, str) or not item:
            raise ValueError(f'{name} must be a list of non-empty strings, got {list(value)!r}')
        out.append(item)
    return out


def wants_help(argv: list[str] | None = None) -> bool:
    """True when ``-h`` / ``--help`` comes before any ``--ros-args``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if '--ros-args' in args:
        args = args[:args.index('--ros-args')]
    return '-h' in args or '--help' in args

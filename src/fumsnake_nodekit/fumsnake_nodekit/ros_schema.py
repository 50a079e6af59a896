"""The ROS side of :mod:`fumsnake_nodekit.param_schema`: declare, validate, guard sets.

ROS adapter code (imports rclpy). :class:`NodeParameters` declares every spec of a schema with a
``ParameterDescriptor`` (description with unit and range, read-only, ``FloatingPointRange`` /
``IntegerRange`` where the range is closed at both ends: rclpy cannot express an open or missing
end, so those are in the description and enforced here), validates the values at start (one
:class:`~fumsnake_nodekit.errors.ParameterError` naming the parameter: ``run_node`` makes it
exit status 2) and, with :meth:`NodeParameters.guard`, refuses a set at run time that changes a
read-only parameter or an invalid value, with the reason and nothing changed, before the node
applies an accepted one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from fumsnake_nodekit.errors import ParameterError
from fumsnake_nodekit.param_schema import Schema, Spec

#: ``check(changes, values)``: the node's own test of a set (raises ValueError / TypeError);
#: ``apply(changes, values)``: the accepted set, after rclpy stored it.
Check = Callable[[dict, dict], None]
Apply = Callable[[dict, dict], None]


def descriptor(spec: Spec, *, int_as_float: bool = False) -> ParameterDescriptor:
    """The spec's descriptor. Arrays (rclpy cannot type an empty list) and, with
    ``int_as_float``, floats are declared with dynamic typing and type-checked by the schema."""
    dynamic = spec.is_array or (int_as_float and spec.type == 'float')
    d = ParameterDescriptor(description=spec.ros_description(), read_only=spec.read_only,
                            dynamic_typing=dynamic)
    r = spec.range
    if r is not None and r.closed and not spec.is_array:
        if spec.type == 'float':
            d.floating_point_range = [FloatingPointRange(
                from_value=float(r.low), to_value=float(r.high), step=float(r.step or 0.0))]
        else:
            d.integer_range = [IntegerRange(from_value=int(r.low), to_value=int(r.high),
                                            step=int(r.step or 1))]
    return d


class NodeParameters:
    """A node's parameters under one schema (or a part of its schema, such as the governor's).

    ``values``: the current values, validated, as the node takes them.
    """

    def __init__(self, node: Node, schema: Schema):
        self.node = node
        self.schema = schema
        self.values: dict[str, object] = {}
        self._check: Check | None = None
        self._apply: Apply | None = None
        self._on_reject: Callable[[str], None] | None = None

    def declare(self, names: Iterable[str] | None = None,
                defaults: Mapping[str, object] | None = None) -> dict[str, object]:
        """Declare ``names`` (default: every spec not declared yet) and return all values so far.

        ``defaults``: defaults the node derives at start (a spec's ``default_text``). Once every
        spec is declared the schema's rules are checked.

        Raises:
            ParameterError: an override of the wrong type or out of range, or a broken rule.
        """
        defaults = dict(defaults or {})
        names = [s.name for s in self.schema if s.name not in self.values] if names is None \
            else list(names)
        overrides = getattr(self.node, '_parameter_overrides', {})   # rclpy's: a clear error
        for name in names:
            spec = self.schema[name]
            default = spec.validate(defaults.get(name, spec.default),
                                    int_as_float=self.schema.int_as_float)
            if name in overrides:
                self.schema.validate(name, overrides[name].value)
            try:
                value = self.node.declare_parameter(
                    name, default, descriptor(spec, int_as_float=self.schema.int_as_float)).value
            except ParameterException as exc:
                raise ParameterError(f'{name}: {exc}', name=name) from exc
            self.values[name] = self.schema.validate(name, value)
        if len(self.values) == len(self.schema.specs):
            self.schema.check_rules(self.values)
        return dict(self.values)

    def guard(self, check: Check | None = None, apply: Apply | None = None,
              on_reject: Callable[[str], None] | None = None) -> None:
        """Judge every set at run time: the schema (read-only, type, range, rules), then
        ``check``; a refusal returns the reason and changes nothing (``on_reject`` hears it).
        After rclpy stored an accepted set, :attr:`values` is updated and ``apply`` called.
        Parameters of other schemas on the node are left to their own guards."""
        self._check, self._apply, self._on_reject = check, apply, on_reject
        self.node.add_on_set_parameters_callback(self._on_set)
        self.node.add_post_set_parameters_callback(self._post_set)

    def candidate(self, parameters) -> tuple[dict, dict]:
        """(changes, values after them) of this schema's part of ``parameters``.

        Raises:
            ParameterError: naming the parameter.
        """
        changes = {p.name: p.value for p in parameters if p.name in self.schema}
        values = self.schema.changed(self.values, changes)
        return {name: values[name] for name in changes}, values

    def _on_set(self, parameters) -> SetParametersResult:
        try:
            changes, values = self.candidate(parameters)
            if changes and self._check is not None:
                self._check(changes, values)
        except (ValueError, TypeError) as exc:
            if self._on_reject is not None:
                self._on_reject(str(exc))
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, parameters) -> None:
        changes, values = self.candidate(parameters)
        if not changes:
            return
        self.values = values
        if self._apply is not None:
            self._apply(changes, values)

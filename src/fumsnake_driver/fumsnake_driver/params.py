"""Parameter declaration shared by the two nodes: one table per node, each entry documented
once (name, default, description with type, unit and range). ROS adapter code (imports rclpy)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node


@dataclass(frozen=True)
class Param:
    name: str
    default: object
    description: str
    read_only: bool = True
    #: For list parameters whose default is empty (rclpy cannot infer an empty list's type).
    dynamic: bool = False


def declare(node: Node, table: Sequence[Param]) -> dict:
    """Declare every parameter of ``table``; return their values by name."""
    values = {}
    for p in table:
        descriptor = ParameterDescriptor(description=p.description, read_only=p.read_only,
                                         dynamic_typing=p.dynamic)
        values[p.name] = node.declare_parameter(p.name, p.default, descriptor).value
    return values


def reject_read_only(table: Sequence[Param]):
    """An on-set callback that refuses changes to read-only parameters with a reason."""
    fixed = {p.name for p in table if p.read_only}

    def callback(params) -> SetParametersResult:
        for param in params:
            if param.name in fixed:
                return SetParametersResult(successful=False,
                                           reason=f'{param.name} is read-only: restart the node')
        return SetParametersResult(successful=True)
    return callback

"""ros_schema: a node's descriptors read back through its describe_parameters service (ranges
where closed, the unit and range in the description), start errors, refused sets."""

import time

import pytest
from rcl_interfaces.srv import DescribeParameters
from rclpy.node import Node
from rclpy.parameter import Parameter

from fumsnake_driver.parameters import DRIVER_NODE, MOCK_BUS
from fumsnake_nodekit.errors import ParameterError
from fumsnake_nodekit.ros_schema import NodeParameters
from support.rclpy_helpers import Spinner, ros_context


def _describe(context, node, names):
    client_node = Node('describer', context=context)
    client = client_node.create_client(DescribeParameters,
                                       f'/{node.get_name()}/describe_parameters')
    with Spinner(context, node, client_node):
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(DescribeParameters.Request(names=list(names)))
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        result = future.result()
    client_node.destroy_node()
    return {d.name: d for d in result.descriptors}


def _every_node_schema():
    """The schema of every node executable (as scripts/param_docs.py documents them)."""
    import sys

    from support.workspace import REPO
    sys.path.insert(0, str(REPO / 'scripts'))
    import param_docs
    return list(param_docs.schemas().values())


@pytest.mark.parametrize('schema', _every_node_schema(), ids=lambda s: s.node)
def test_descriptors_show_closed_ranges_units_and_read_only(schema):
    """Every node's parameters as ``ros2 param describe`` shows them (the nodes declare through
    NodeParameters only: tests/test_parameter_schemas.py)."""
    with ros_context() as context:
        node = Node(schema.node, context=context)
        NodeParameters(node, schema).declare()
        described = _describe(context, node, schema.names)
        for spec in schema:
            d = described[spec.name]
            assert d.read_only == spec.read_only, spec.name
            if spec.unit:
                assert f'[{spec.unit}]' in d.description, spec.name
            r = spec.range
            numeric = spec.type in ('int', 'float') and r is not None
            if numeric and r.closed:
                got = (d.floating_point_range or d.integer_range)[0]
                assert (got.from_value, got.to_value) == (r.low, r.high), spec.name
            elif r is not None:   # open, one-sided or per element: in the words
                assert r.text() in d.description, spec.name
                assert not d.floating_point_range and not d.integer_range
        node.destroy_node()


def test_out_of_range_set_is_refused_with_a_reason_and_nothing_changes():
    with ros_context() as context:
        node = Node('mock_bus', context=context)
        params = NodeParameters(node, MOCK_BUS)
        params.declare()
        applied = []
        params.guard(apply=lambda changes, values: applied.append(changes))
        for name, value in [('drop_reply_rate', 1.5), ('extra_latency_s', float('nan')),
                            ('absent_ids', [300]), ('baud', 57600)]:
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and result.reason, name
            assert node.get_parameter(name).value == MOCK_BUS[name].default, name
        assert applied == [] and params.values['drop_reply_rate'] == 0.0
        assert node.set_parameters([Parameter('absent_ids', value=[3])])[0].successful
        assert applied == [{'absent_ids': [3]}] and params.values['absent_ids'] == [3]
        node.destroy_node()


@pytest.mark.parametrize('override, text', [
    (Parameter('command_timeout_s', value=-1.0), 'command_timeout_s must be a finite number > 0'),
    (Parameter('return_delay_us', value=3), 'return_delay_us must be an integer'),
    (Parameter('baud', value='fast'), 'baud must be an integer'),
    (Parameter('reconnect_max_s', value=0.1), 'reconnect_max_s must be >= reconnect_min_s'),
])
def test_a_bad_override_at_start_is_one_error_naming_the_parameter(override, text):
    with ros_context() as context:
        node = Node('driver_node', context=context, parameter_overrides=[override])
        with pytest.raises(ParameterError, match=text):
            NodeParameters(node, DRIVER_NODE).declare()
        node.destroy_node()

"""Every node of the stack is constructible in-process with rclpy's Node keyword arguments
(context, namespace, parameter_overrides), as a test or a composed process builds it: the
overrides reach the node's schema (read back as its parameters) and the namespace its name.
Each node's hardware side points at nothing (a port file that does not exist, a refused URL, a
free TCP port, a scratch folder): these tests only build and destroy the nodes."""

from __future__ import annotations

import importlib

import pytest
from rclpy.parameter import Parameter

from support.rclpy_helpers import ros_context

#: module, class, overrides ('{tmp}' = the test's scratch folder).
NODES = [
    ('fumsnake_gait.gait_node', 'GaitNode', {'rate_hz': 50.0}),
    ('fumsnake_driver.driver_node', 'DriverNode',
     {'port': '{tmp}/no_bus', 'loop_rate_hz': 80.0}),
    ('fumsnake_driver.mock_bus_node', 'MockBusNode',
     {'port': '{tmp}/servo_bus', 'baud': 57600}),
    ('fumsnake_sensors.link_sensors_node', 'LinkSensorsNode',
     {'port': '{tmp}/no_link_bus', 'rate_hz': 50.0}),
    ('fumsnake_sensors.camera_node', 'CameraNode',
     {'url': 'http://127.0.0.1:9/stream', 'expected_fps': 15.0}),
    ('fumsnake_sensors.mock_link_boards_node', 'MockLinkBoardsNode',
     {'port_link': '{tmp}/link_boards'}),
    ('fumsnake_sensors.mock_camera_node', 'MockCameraNode', {'port': 0, 'fps': 12.0}),
    ('fumsnake_dynamics.dynamics_node', 'DynamicsNode', {'settle_s': 1.5}),
    ('fumsnake_sim.plant_node', 'PlantNode',
     {'port': '{tmp}/plant.port', 'publish_rate_hz': 10.0}),
]


@pytest.mark.parametrize('module, class_name, overrides', NODES, ids=[n[1] for n in NODES])
def test_a_node_takes_rclpys_node_arguments(module, class_name, overrides, tmp_path):
    overrides = {name: value.format(tmp=tmp_path) if isinstance(value, str) else value
                 for name, value in overrides.items()}
    node_type = getattr(importlib.import_module(module), class_name)
    with ros_context() as context:
        node = node_type(context=context, namespace='/in_process', parameter_overrides=[
            Parameter(name, value=value) for name, value in overrides.items()])
        try:
            assert node.get_namespace() == '/in_process'
            assert {name: node.get_parameter(name).value for name in overrides} == overrides
        finally:
            node.destroy_node()

"""Every node's schema: docs/interfaces.md's tables are generated from it and fresh, the mocks'
fault switches are documented, and every node executable's --help lists its parameters
without starting ROS."""

import importlib
import re
import sys

import pytest

from support.workspace import REPO, SRC

sys.path.insert(0, str(REPO / 'scripts'))
import param_docs

SCHEMAS = param_docs.schemas()
#: node name -> module of its executable
MODULES = {
    'gait_node': 'fumsnake_gait.gait_node', 'driver_node': 'fumsnake_driver.driver_node',
    'mock_bus': 'fumsnake_driver.mock_bus_node',
    'link_sensors_node': 'fumsnake_sensors.link_sensors_node',
    'camera_node': 'fumsnake_sensors.camera_node',
    'mock_link_boards': 'fumsnake_sensors.mock_link_boards_node',
    'mock_camera': 'fumsnake_sensors.mock_camera_node', 'plant': 'fumsnake_sim.plant_node',
    'dynamics_node': 'fumsnake_dynamics.dynamics_node',
}


def test_interfaces_md_tables_are_generated_and_fresh():
    assert param_docs.main(['--check']) == 0, 'run scripts/param_docs.py'
    assert set(SCHEMAS) == set(MODULES)


def test_every_parameter_declaration_goes_through_the_schema():
    """One mechanism: nothing under src/ declares a parameter by hand."""
    hits = [str(p.relative_to(SRC)) for p in SRC.rglob('*.py')
            if 'declare_parameter' in p.read_text() and p.name != 'ros_schema.py']
    assert hits == []


@pytest.mark.parametrize('doc, node', [('driver.md', 'mock_bus'),
                                       ('sensors.md', 'mock_link_boards'),
                                       ('sensors.md', 'mock_camera')])
def test_fault_switches_are_documented_as_name_type_default_meaning(doc, node):
    text = (REPO / 'docs' / doc).read_text()
    switches = [s for s in SCHEMAS[node] if not s.read_only]
    assert switches
    for spec in switches:
        assert re.search(rf'^- `{spec.name}` \([^;]+; [^)]+\) – ', text, re.M), spec.name


@pytest.mark.parametrize('node', sorted(MODULES))
def test_help_lists_every_parameter_without_starting_ros(node, capsys):
    """``<executable> --help`` (the node module's ``main``, in-process: the installed
    executables run exactly that, tests/test_packaging.py starts each): the schema's
    parameters, and rclpy never initialised."""
    import rclpy

    module = importlib.import_module(MODULES[node])
    assert module.main(['--help']) == 0
    printed = capsys.readouterr().out
    assert printed.startswith('usage: ros2 run fumsnake_')
    for spec in SCHEMAS[node]:
        assert f'  {spec.name} ({spec.type}; default ' in printed, spec.name
    assert not rclpy.ok(), 'rclpy was started'

"""The launch file parses, imports nothing missing at module level, and names real executables."""

import ast
import importlib.util
import re

import pytest


@pytest.fixture(scope='module')
def launch_file(repo_root):
    return repo_root / 'src' / 'fumsnake_sensors' / 'launch' / 'sensors.launch.py'


def test_module_level_imports_nothing(launch_file):
    spec = importlib.util.spec_from_file_location('sensors_launch', launch_file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)         # launch / launch_ros are not installed here
    assert callable(module.generate_launch_description)


def test_names_installed_executables(launch_file, repo_root):
    setup = (repo_root / 'src' / 'fumsnake_sensors' / 'setup.py').read_text()
    scripts = set(re.findall(r"'(\w+) = fumsnake_sensors\.", setup))
    tree = ast.parse(launch_file.read_text())
    named = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
             for kw in node.keywords if kw.arg == 'executable'}
    assert named == scripts == {'link_sensors_node', 'camera_node', 'mock_link_boards',
                                'mock_camera'}

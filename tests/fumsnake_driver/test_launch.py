"""The launch file parses without launch installed and names executables that exist."""

import ast
from pathlib import Path
import re

PACKAGE = Path(__file__).resolve().parents[2] / 'src' / 'fumsnake_driver'


def console_scripts() -> set[str]:
    setup = (PACKAGE / 'setup.py').read_text()
    return set(re.findall(r"'(\w+) = fumsnake_driver\.", setup))


def test_launch_file_is_declarative_and_names_real_executables():
    path = PACKAGE / 'launch' / 'driver.launch.py'
    tree = ast.parse(path.read_text())
    top_imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert top_imports == []  # launch / launch_ros are imported inside the function only
    namespace = {}
    exec(compile(tree, str(path), 'exec'), namespace)
    assert callable(namespace['generate_launch_description'])
    executables = set(re.findall(r"executable='(\w+)'", path.read_text()))
    assert executables == {'driver_node', 'mock_bus'} <= console_scripts()

"""Shared fixtures: sources importable without install, ROS discovery kept local, colcon build."""

from pathlib import Path
import sys

import pytest

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
sys.path.insert(0, str(TESTS.parent / 'scripts' / 'lib'))  # recorder, workspace
sys.path.insert(0, str(TESTS.parent / 'scripts'))  # sim

from support import ros_env  # noqa: E402
from support.workspace import SRC, Install, colcon_build  # noqa: E402

ros_env.apply()
for package_dir in sorted(SRC.iterdir()):
    if (package_dir / 'package.xml').is_file():
        sys.path.insert(0, str(package_dir))


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory) -> Install:
    """The whole repository built once per test session with colcon, as on the robot."""
    base = tmp_path_factory.mktemp('colcon_ws')
    return Install(colcon_build(base))

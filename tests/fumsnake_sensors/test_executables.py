"""Every fumsnake_sensors executable: --help answers, and with defaults and no hardware it comes
up, stays up, and exits 0 on SIGINT."""

import subprocess
import time

import pytest

from fumsnake_sensors.parameters import (
    CAMERA_NODE,
    LINK_SENSORS_NODE,
    MOCK_CAMERA,
    MOCK_LINK_BOARDS,
)
from support.workspace import NodeProcess

pytestmark = pytest.mark.integration

PKG = 'fumsnake_sensors'
EXECUTABLES = {
    'link_sensors_node': LINK_SENSORS_NODE,
    'camera_node': CAMERA_NODE,
    'mock_link_boards': MOCK_LINK_BOARDS,
    'mock_camera': MOCK_CAMERA,
}


@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_help(colcon_install, name):
    result = subprocess.run([str(colcon_install.executable(PKG, name)), '--help'],
                            capture_output=True, text=True, timeout=60,
                            env=colcon_install.env())
    assert result.returncode == 0, result.stderr
    for spec in EXECUTABLES[name]:
        assert spec.name in result.stdout


def test_all_come_up_without_hardware_and_exit_cleanly(colcon_install, tmp_path):
    procs = {}
    for name in sorted(EXECUTABLES):
        params = {'port_link': str(tmp_path / 'bus')} if name == 'mock_link_boards' else None
        if name == 'mock_camera':
            params = {'port': 0}
        procs[name] = NodeProcess(colcon_install, PKG, name, params=params, log_dir=tmp_path)
    try:
        time.sleep(5.0)
        for name, proc in procs.items():
            assert proc.alive(), f'{name} died:\n{proc.output()}'
    finally:
        codes = {name: proc.stop() for name, proc in procs.items()}
    assert codes == dict.fromkeys(procs, 0), {n: p.log_path.read_text() for n, p in procs.items()}

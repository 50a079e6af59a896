"""plant_port: the shared-memory file between the plant and the mocks."""

import os
import threading
import time

import numpy as np
import pytest

from fumsnake_description.errors import ConfigError
from fumsnake_nodekit.plant_port import (
    COMMAND_FIELDS,
    MAX_CONTACTS_PER_LINK,
    STATE_FIELDS,
    PlantPort,
    PortShape,
    wait_and_attach,
)


def test_a_second_mapping_sees_what_the_first_writes(tmp_path):
    path = tmp_path / 'port'
    owner = PlantPort.create(path, PortShape(8, 5, 8))
    other = PlantPort.attach(path)
    assert other.shape == PortShape(8, 5, 8)
    assert other.command.shape == (8, len(COMMAND_FIELDS))
    assert other.state.shape == (8, len(STATE_FIELDS))
    assert other.contacts.shape == (5, MAX_CONTACTS_PER_LINK, 6)
    assert np.all(np.isinf(other.ir_range_m))
    other.command_column('goal_rad')[:] = np.arange(8)     # the mock writes registers
    owner.state_column('torque_nm')[:] = -np.arange(8)      # the plant writes the shafts
    owner.set_header(sim_time_s=1.25, heartbeat_s=time.monotonic())
    np.testing.assert_array_equal(owner.command_column('goal_rad'), np.arange(8))
    np.testing.assert_array_equal(other.state_column('torque_nm'), -np.arange(8))
    assert other.sim_time_s == 1.25
    assert 0.0 <= other.age_s(time.monotonic()) < 1.0
    assert other.header_value('plant_pid') == os.getpid()
    other.close()
    owner.close()
    assert not path.exists()            # the creator's close removes the file


def test_not_a_port_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match='is the plant running'):
        PlantPort.attach(tmp_path / 'missing')
    junk = tmp_path / 'junk'
    junk.write_bytes(b'\0' * 4096)
    with pytest.raises(ConfigError, match='not a plant port'):
        PlantPort.attach(junk)


def test_wait_and_attach_waits_for_a_running_plant(tmp_path):
    path = tmp_path / 'port'
    ports = []

    def plant_starts_late():
        time.sleep(0.3)
        port = PlantPort.create(path, PortShape(2, 2, 0))
        time.sleep(0.2)
        port.set_header(running=1.0)
        ports.append(port)

    thread = threading.Thread(target=plant_starts_late)
    thread.start()
    port = wait_and_attach(path, timeout_s=5.0, period_s=0.02)
    thread.join()
    assert port.header_value('running') == 1.0
    port.close()
    ports[0].close()
    with pytest.raises(ConfigError):
        wait_and_attach(tmp_path / 'never', timeout_s=0.1, period_s=0.02)

"""The driver's settings made from its schema: DriverSettings is the CONTROLLER section of
driver_node's parameters, the node's settings hand the controller and the bus loop theirs."""

import dataclasses
import pickle

import pytest

from fumsnake_driver.bus_process import BusLoopSettings
from fumsnake_driver.parameters import (
    CONTROLLER,
    DRIVER_NODE,
    DriverNodeSettings,
    DriverSettings,
)
from fumsnake_nodekit.errors import ParameterRangeError, ParameterRuleError


def test_the_controller_section_is_part_of_the_node_schema():
    assert set(CONTROLLER.names) < set(DRIVER_NODE.names)
    assert [f.name for f in dataclasses.fields(DriverSettings)] == list(CONTROLLER.names)
    assert all(DRIVER_NODE[name] is CONTROLLER[name] for name in CONTROLLER.names)
    assert DriverSettings() == DriverSettings.from_values(DRIVER_NODE.defaults())


def test_driver_settings_are_checked_by_the_schemas_ranges_and_rule():
    with pytest.raises(ParameterRangeError, match='^max_torque_fraction must be'):
        DriverSettings(max_torque_fraction=1.5)
    with pytest.raises(ParameterRangeError, match='^loop_rate_hz must be'):
        DriverSettings(loop_rate_hz=-1.0)
    with pytest.raises(ParameterRuleError, match='^reconnect_max_s must be >= reconnect_min_s'):
        DriverSettings(reconnect_min_s=2.0, reconnect_max_s=1.0)
    assert DriverSettings(loop_rate_hz=0).loop_rate_hz == 0.0   # 0: as fast as the bus allows
    assert DriverSettings(max_torque_fraction=0.5).max_torque_register == 512


def test_driver_settings_pickle_by_module_path():
    """The bus process receives them through ``spawn``."""
    settings = DriverSettings(loop_rate_hz=50.0, torque_on_start=False)
    assert type(settings).__module__ == 'fumsnake_driver.parameters'
    assert pickle.loads(pickle.dumps(settings)) == settings


def test_the_node_settings_give_the_controller_and_the_bus_loop_theirs():
    node = DriverNodeSettings.from_values(DRIVER_NODE.validate_all({
        'port': '/tmp/bus', 'publish_rate_hz': 50.0, 'diagnostics_rate_hz': 4.0,
        'bus_loop_nice': 0, 'bus_loop_cpu': 1, 'loop_rate_hz': 200.0,
        'stuck_timeout_s': 0.3}))
    assert node.controller() == DriverSettings(loop_rate_hz=200.0, stuck_timeout_s=0.3)
    assert node.bus_loop() == BusLoopSettings(
        port='/tmp/bus', baud=1_000_000, reply_timeout_s=0.01, publish_period_s=0.02,
        health_period_s=0.125, nice=0, cpu=1, own_session=False,
        startup_timeout_s=DRIVER_NODE['startup_timeout_s'].default)

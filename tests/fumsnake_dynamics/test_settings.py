"""The dynamics node's settings: the gait node's name and the over-current thresholds."""

from types import SimpleNamespace

import pytest

from fumsnake_dynamics.parameters import DYNAMICS_NODE
from fumsnake_dynamics.settings import DynamicsNodeSettings


def settings(**overrides):
    values = {spec.name: spec.default for spec in DYNAMICS_NODE.specs}
    values.update(continuous_torque_fraction=0.2, peak_torque_fraction=0.5, **overrides)
    return DynamicsNodeSettings(**values)


def test_every_parameter_of_the_schema_is_a_setting():
    assert set(DynamicsNodeSettings.__dataclass_fields__) == set(DYNAMICS_NODE.names)


@pytest.mark.parametrize('name, full', [('gait_node', '/gait_node'), ('/ns/gait', '/ns/gait')])
def test_gait_node_name(name, full):
    assert settings(gait_node=name).gait_node_name == full


def test_thresholds_are_fractions_of_the_available_torque():
    servo = SimpleNamespace(available_stall_torque_nm=10.0, thermal_time_constant_s=60.0)
    th = settings(thermal_warn=1.0, thermal_error=2.0).thresholds(servo)
    assert (th.available_torque_nm, th.continuous_torque_nm, th.peak_torque_nm) == \
        pytest.approx((10.0, 2.0, 5.0))
    assert th.thermal_time_constant_s == 60.0
    assert (th.thermal_warn, th.thermal_error) == (1.0, 2.0)

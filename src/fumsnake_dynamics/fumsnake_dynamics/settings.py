"""The dynamics node's settings as one validated value (pure: no rclpy)."""

from __future__ import annotations

from fumsnake_dynamics.monitor import RiskThresholds
from fumsnake_dynamics.parameters import DYNAMICS_NODE


class DynamicsNodeSettings(DYNAMICS_NODE.settings_type('DynamicsNodeSettings')):
    """The node's parameters (:data:`~fumsnake_dynamics.parameters.DYNAMICS_NODE`, one field
    each), validated by the schema; the torque fractions default to the robot config's."""

    @property
    def gait_node_name(self) -> str:
        """The gait node's full name (``/`` first)."""
        return self.gait_node if self.gait_node.startswith('/') else '/' + self.gait_node

    def thresholds(self, servo_model) -> RiskThresholds:
        """The over-current thresholds: the torque fractions of the servo's available torque
        (``servo_model``: the robot config's), its thermal time constant, the I²t levels."""
        available = servo_model.available_stall_torque_nm
        return RiskThresholds(
            available_torque_nm=available,
            continuous_torque_nm=self.continuous_torque_fraction * available,
            peak_torque_nm=self.peak_torque_fraction * available,
            thermal_time_constant_s=servo_model.thermal_time_constant_s,
            thermal_warn=self.thermal_warn, thermal_error=self.thermal_error)

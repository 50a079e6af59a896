"""Pure monitors of the dynamics node (no rclpy): over-current risk and unexpected load."""

from fumsnake_dynamics.monitor.overcurrent import (
    JointRisk,
    OverCurrentMonitor,
    RiskThresholds,
)
from fumsnake_dynamics.monitor.residual import (
    PendingMeasurements,
    PredictionHistory,
    UnexpectedLoadDetector,
    in_joint_order,
)

__all__ = ['JointRisk', 'OverCurrentMonitor', 'PendingMeasurements', 'PredictionHistory',
           'RiskThresholds', 'UnexpectedLoadDetector', 'in_joint_order']

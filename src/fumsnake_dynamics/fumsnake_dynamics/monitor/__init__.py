"""Pure monitors of the dynamics node (no rclpy): over-current risk and unexpected load."""

from fumsnake_dynamics.monitor.overcurrent import (
    ERROR,
    OK,
    WARN,
    JointRisk,
    OverCurrentMonitor,
    RiskThresholds,
)
from fumsnake_dynamics.monitor.residual import (
    PredictionHistory,
    UnexpectedLoadDetector,
    in_joint_order,
)

__all__ = ['ERROR', 'OK', 'WARN', 'JointRisk', 'OverCurrentMonitor', 'PredictionHistory',
           'RiskThresholds', 'UnexpectedLoadDetector', 'in_joint_order']

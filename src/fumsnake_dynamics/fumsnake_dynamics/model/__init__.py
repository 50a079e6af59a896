"""Pure dynamics core (no rclpy): the paper's kinematics, ground and Gibbs-Appell model."""

from fumsnake_dynamics.model.dynamics import PIVOT_TOL, Dynamics, IntegratedRun, Mixed
from fumsnake_dynamics.model.errors import (
    DynamicsError,
    NonFiniteState,
    SingularVSOPBlock,
    TrajectoryMismatch,
)
from fumsnake_dynamics.model.reference import Terms
from fumsnake_dynamics.model.robot import (
    N_VSOP,
    VSOP_NAMES,
    VSOP_UNITS,
    GroundParams,
    SnakeModel,
    dh_table,
)

__all__ = [
    'N_VSOP', 'PIVOT_TOL', 'VSOP_NAMES', 'VSOP_UNITS', 'Dynamics', 'DynamicsError',
    'GroundParams', 'Mixed', 'NonFiniteState', 'SingularVSOPBlock', 'SnakeModel', 'Terms',
    'IntegratedRun', 'TrajectoryMismatch', 'dh_table',
]

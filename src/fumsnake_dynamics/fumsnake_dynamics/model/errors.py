"""Exceptions of the dynamics core."""


class DynamicsError(ValueError):
    """Base class of dynamics-model errors."""


class SingularVSOPBlock(DynamicsError):
    """The 6x6 VSOP block of M(q) is singular or ill-conditioned: q_vsop cannot be solved.

    With the paper's DH table the VSOP orientation is a z-x-y Euler sequence (q4, q5, q6); the
    block loses rank at q5 = +/-90 deg (gimbal lock), e.g. when the tail link has rolled a
    quarter turn.
    """


class NonFiniteState(DynamicsError):
    """A state or joint input holds NaN or infinity."""


class TrajectoryMismatch(DynamicsError):
    """A joint trajectory does not start where the model state's joints are."""

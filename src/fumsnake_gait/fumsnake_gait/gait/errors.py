"""Exceptions of the gait core."""


class GaitError(ValueError):
    """Base class of gait errors."""


class InvalidGaitParameters(GaitError):
    """A gait parameter set is rejected; the message says which value and why."""


class UnknownPreset(GaitError):
    """A gait preset name that does not exist."""

"""Exceptions of fumsnake_nodekit: a node parameter refused by the schema engine."""


class ParameterError(ValueError):
    """A node parameter's value is refused (at start or in a set at run time).

    The message names the parameter first (``rate_hz must be ...``); ``name`` holds it.
    """

    def __init__(self, message: str, *, name: str = ''):
        self.name = name
        super().__init__(message)


class ParameterTypeError(ParameterError):
    """The value is not of the parameter's type (a string for a number, a bool for an int)."""


class ParameterRangeError(ParameterError):
    """The value is outside the parameter's range, off its step or not finite."""


class ParameterChoiceError(ParameterError):
    """The value is not one of the parameter's choices."""


class ReadOnlyParameterError(ParameterError):
    """The parameter is read-only: it is set at start only."""


class UnknownParameterError(ParameterError):
    """The schema has no parameter of that name."""


class ParameterRuleError(ParameterError):
    """A rule across several parameters is broken (e.g. a maximum below its minimum)."""

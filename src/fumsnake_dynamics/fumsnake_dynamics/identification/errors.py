"""What can go wrong identifying the ground model: one small hierarchy."""

from __future__ import annotations


class IdentificationError(RuntimeError):
    """The recording cannot be fitted."""


class NotEnoughData(IdentificationError):
    """The recording lacks what the fit needs (commands, efforts, a long enough valid span)."""


class ReplayFailed(IdentificationError):
    """The model could not follow the recorded commands with some ground constants."""

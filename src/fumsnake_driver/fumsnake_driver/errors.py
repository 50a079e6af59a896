"""Exceptions of fumsnake_driver.

``DriverError`` is the root. Bus errors carry the servo ID they concern (or None for the port).
"""

from __future__ import annotations


class DriverError(Exception):
    """Base of every fumsnake_driver error."""


class ProtocolError(DriverError):
    """Bytes that are not a valid Protocol 1.0 packet (bad length, checksum, header)."""


class BusError(DriverError):
    """A transaction on the servo bus failed."""

    def __init__(self, message: str, *, servo_id: int | None = None):
        self.servo_id = servo_id
        prefix = f'servo {servo_id}: ' if servo_id is not None else ''
        super().__init__(prefix + message)


class PortError(BusError):
    """The serial port cannot be opened, or failed (adapter unplugged). Reopen to recover."""


class NoReplyError(BusError):
    """No status packet arrived before the timeout (absent servo, dropped reply)."""


class CorruptReplyError(BusError):
    """A status packet arrived damaged (checksum wrong, truncated)."""


class ServoRejectedError(BusError):
    """The servo answered with an instruction-level error bit (range, angle limit, checksum,
    instruction): the instruction was not (fully) executed."""

    def __init__(self, message: str, *, servo_id: int | None = None, error: int = 0):
        self.error = error
        super().__init__(message, servo_id=servo_id)


class ServoCheckError(BusError):
    """Start-up verification failed: missing servos, wrong model, settings not read back."""


class GoalOutOfRangeError(DriverError):
    """A goal register value outside the configured joint limit was about to be written."""


class CommandRejectedError(DriverError):
    """A joint command was refused (NaN/inf, unknown joint, wrong length); nothing was sent.

    ``kind`` says which check refused it (one of ``commands.REJECT_KINDS``: 'nonfinite',
    'names', 'lengths', 'points'); each kind is counted on its own.
    """

    def __init__(self, message: str, *, kind: str):
        self.kind = kind
        super().__init__(message)

"""What can go wrong reading a recorded run: one small hierarchy, raised ``from`` the cause."""

from __future__ import annotations


class BagError(RuntimeError):
    """The bag cannot be read, or lacks what an analysis needs."""


class UnreadableBag(BagError):
    """Nothing of the bag can be read: not a rosbag2, no storage file, not one complete chunk."""


class DamagedBag(BagError):
    """Part of the bag is lost (the recorder died, or bytes are damaged); the rest is readable.

    ``recovery`` (:class:`fumsnake_runs.losses.Recovery`) says what was read and
    what was lost. Raised by readers asked for the whole bag; readers asked for what can be
    read (``partial=True``) return it with the same ``recovery`` instead.
    """

    def __init__(self, message: str, recovery):
        super().__init__(message)
        self.recovery = recovery

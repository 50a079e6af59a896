"""Exceptions of fumsnake_sim."""

from fumsnake_description.errors import ConfigError


class SimConfigError(ConfigError):
    """The robot config or the scene cannot be simulated (no ``sim:`` section, a bad scene
    body); names the file and the key."""


class PlantError(RuntimeError):
    """The plant process is not running or stopped answering."""

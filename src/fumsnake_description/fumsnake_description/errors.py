"""Exceptions of fumsnake_description."""


class ConfigError(ValueError):
    """A robot configuration file is missing, unreadable or invalid.

    The message names the file, the offending key (as a dotted path such as
    ``robot.servos[3].joint``) and why it is rejected.
    """

    def __init__(self, message: str, *, source: str = '', key: str = ''):
        self.source = source
        self.key = key
        where = ': '.join(part for part in (source, key) if part)
        super().__init__(f'{where}: {message}' if where else message)

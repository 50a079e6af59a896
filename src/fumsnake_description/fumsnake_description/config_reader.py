"""The one reader of installed YAML files: walks a mapping, converts and checks every value.

Every error names the file and the dotted key path (``robot.servos[3].joint``) and says why
the value is refused; :meth:`ConfigReader.done` rejects the keys a mapping has that nobody read
(a typo such as ``obstacle:`` for ``obstacles:`` is an error, not a silently empty section).
The exception raised is a :class:`~fumsnake_description.errors.ConfigError` subclass chosen by
the package that reads (``error=SensorsConfigError``).

Sketch::

    top = ConfigReader(data, source=path, error=SensorsConfigError)
    scene = top.child('scene')
    top.done()
    noise = scene.float('noise_counts', low=0.0, default=0.0)
    for entry in scene.list('contacts', optional=True):
        force_n = entry.vector('force_n', 3)
        entry.done()
    scene.done()

Absent keys with a ``default`` return the default unchecked; a key present with the value
``null`` is not absent (it fails the type check), except for an ``optional`` child or list,
where ``null`` means empty (``boards:`` with nothing under it).

This module never imports rclpy.
"""

from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any, NoReturn

from fumsnake_description.errors import ConfigError

#: Marks a key that has no default (the key is required).
_REQUIRED: Any = object()


class ConfigReader:
    """A mapping being read: converts and checks values, naming the key path in every error.

    Args:
        data: the mapping (anything else is refused: ``expected a mapping``).
        key: the dotted path of ``data`` in the file, '' at the top.
        source: the file, for the messages.
        error: the exception class raised, :class:`ConfigError` or a subclass of it.
    """

    def __init__(self, data: Any, key: str = '', source: str = '<memory>', *,
                 error: type[ConfigError] = ConfigError):
        self.key = key
        self.source = source
        self.error = error
        if not isinstance(data, Mapping):
            self.fail(f'expected a mapping, got {type(data).__name__}')
        self.data = data
        self.used: set = set()

    # --- structure ----------------------------------------------------------------------------

    def fail(self, message: str, key: str | None = None) -> NoReturn:
        """Raise ``error`` for ``key`` (a full dotted path; default: this mapping's)."""
        raise self.error(message, source=self.source, key=key or self.key)

    def path(self, name: str) -> str:
        """The dotted path of ``name`` in this mapping."""
        return f'{self.key}.{name}' if self.key else str(name)

    def has(self, name: str) -> bool:
        """Whether ``name`` is present (reading nothing)."""
        return name in self.data

    def ignore(self, *names: str) -> None:
        """Accept ``names`` without reading them (sections another reader checks)."""
        self.used.update(names)

    def _raw(self, name: str, default: Any = _REQUIRED) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is _REQUIRED:
                self.fail('missing required key', self.path(name))
            return default
        return self.data[name]

    def _reader(self, data: Any, key: str) -> ConfigReader:
        return ConfigReader(data, key, self.source, error=self.error)

    def child(self, name: str, *, optional: bool = False) -> ConfigReader:
        """The mapping under ``name``; ``optional``: absent or null reads as empty."""
        value = self._raw(name, None if optional else _REQUIRED)
        return self._reader({} if optional and value is None else value, self.path(name))

    def list(self, name: str, *, optional: bool = False,
             length: int | None = None) -> list[ConfigReader]:
        """The mappings listed under ``name``, each named ``name[i]`` in errors.

        A required list must not be empty; an ``optional`` one may be absent, null or empty.
        ``length``: exactly that many entries.
        """
        value = self._raw(name, None if optional else _REQUIRED)
        if optional and value is None:
            value = []
        if not isinstance(value, list):
            self.fail(f'expected a list, got {value!r}' if optional else
                      'expected a non-empty list', self.path(name))
        if length is not None and len(value) != length:
            self.fail(f'expected a list of exactly {length} entries, got {len(value)}',
                      self.path(name))
        if not value and not optional and length is None:
            self.fail('expected a non-empty list', self.path(name))
        return [self._reader(item, f'{self.path(name)}[{i}]') for i, item in enumerate(value)]

    def done(self) -> None:
        """Reject the keys nobody read (a typo?), naming them and this mapping's path."""
        unknown = sorted(set(self.data) - self.used, key=str)
        if unknown:
            self.fail(f'unknown key(s) {unknown} (a typo?)')

    # --- values ------------------------------------------------------------------------------

    def str(self, name: str, *, default: Any = _REQUIRED) -> str:
        """A non-empty string."""
        value = self._raw(name, default)
        if name not in self.data:
            return value
        if not isinstance(value, str) or not value:
            self.fail(f'expected a non-empty string, got {value!r}', self.path(name))
        return value

    def choice(self, name: str, choices: tuple[str, ...], *, default: Any = _REQUIRED) -> str:
        """One of ``choices``."""
        value = self.str(name, default=default)
        if name in self.data and value not in choices:
            self.fail(f'must be one of {list(choices)}, got {value!r}', self.path(name))
        return value

    def int(self, name: str, *, low: int | None = None, high: int | None = None,
            choices: tuple[int, ...] | None = None, default: Any = _REQUIRED) -> int:
        """An integer (not a bool, not a float) in ``[low, high]`` or one of ``choices``."""
        value = self._raw(name, default)
        if name not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f'expected an integer, got {value!r}', self.path(name))
        self._check_range(self.path(name), value, low, high)
        if choices is not None and value not in choices:
            self.fail(f'must be one of {list(choices)}, got {value}', self.path(name))
        return value

    def float(self, name: str, *, low: float | None = None, high: float | None = None,
              low_exclusive: bool = False, positive: bool = False, allow_inf: bool = False,
              default: Any = _REQUIRED) -> float:
        """A number (an int or a float, not a bool) as a float, finite unless ``allow_inf``
        (NaN never passes), in ``[low, high]`` (``low_exclusive``: ``low`` excluded;
        ``positive``: > 0)."""
        value = self._raw(name, default)
        if name not in self.data:
            return value
        return self._number(value, self.path(name), low, high, low_exclusive, positive,
                            allow_inf)

    def vector(self, name: str, length: int | None = None, *, low: float | None = None,
               high: float | None = None, low_exclusive: bool = False, positive: bool = False,
               allow_inf: bool = False, default: Any = _REQUIRED) -> tuple[float, ...]:
        """A list of ``length`` numbers (any length if None), each checked as :meth:`float`
        checks and named ``name[i]`` in errors."""
        value = self._raw(name, default)
        if name not in self.data:
            return tuple(value)
        count = 'numbers' if length is None else f'{length} numbers'
        if not isinstance(value, list) or length is not None and len(value) != length:
            self.fail(f'expected a list of {count}, got {value!r}', self.path(name))
        return tuple(self._number(v, f'{self.path(name)}[{i}]', low, high, low_exclusive,
                                  positive, allow_inf) for i, v in enumerate(value))

    def _number(self, value: Any, key: str, low: float | None, high: float | None,
                low_exclusive: bool, positive: bool, allow_inf: bool) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(f'expected a number, got {value!r}', key)
        value = float(value)
        if math.isnan(value) or not allow_inf and math.isinf(value):
            self.fail(f'must be finite, got {value}' if not allow_inf else 'must not be NaN', key)
        if positive:
            low, low_exclusive = 0.0, True
        if low_exclusive and low is not None and value <= low:
            self.fail(f'must be > {low}, got {value}', key)
        self._check_range(key, value, None if low_exclusive else low, high)
        return value

    def _check_range(self, key: str, value: float, low: float | None, high: float | None):
        if low is not None and value < low:
            self.fail(f'must be >= {low}, got {value}', key)
        if high is not None and value > high:
            self.fail(f'must be <= {high}, got {value}', key)

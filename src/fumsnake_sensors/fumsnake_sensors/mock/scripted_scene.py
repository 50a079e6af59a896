"""A scripted scene for the mock link boards: contact forces, approaching obstacles, silences.

Pure: no rclpy, no I/O. ``SceneBoards.raw_readings(board, t)`` gives the raw counts a real board
would send at scene time ``t`` (s) so that the node's calibration recovers the scripted values.

Scene YAML (every key optional, an unknown one an error naming it; the file's ``world:``
section is the plant's, :mod:`fumsnake_sim.world`)::

    scene:
      noise_counts: 0.0     # std. dev. of Gaussian noise added to every raw reading (counts)
      seed: 1
      contacts:             # a force on the link shell (link frame, N) applied at x = x_m
        - {link: link2, force_n: [0.0, -12.0, 4.0], x_m: 0.02, start_s: 0.0, end_s: .inf}
      obstacles:            # an object approaching one IR ranger along its beam
        - {link: link5, sensor: ir3, start_m: 0.7, end_m: 0.15, start_s: 1.0, duration_s: 3.0}
      silent:               # the board does not answer polls (gone silent) in [start_s, end_s)
        - {link: link4, start_s: 10.0, end_s: 12.0}
      corrupt:              # every n-th reply of the board has a flipped bit (CRC fails)
        - {link: link3, every_n: 10, start_s: 0.0, end_s: .inf}
      line_noise_bytes: 0   # random bytes (without sync) put on the line before each reply burst

The load cells are radial, so only the force component across the link is seen: the mock
splits the force between the cell rings by the lever rule on ``x_m`` and within a ring gives
each cell ``max(0, F·d_k)``, which reproduces F exactly for rings of ± orthogonal pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import numpy as np

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import read_yaml, resolve_config_path
from fumsnake_sensors.calibration import BoardCalibration, LinkSensorsConfig
from fumsnake_sensors.errors import SensorsConfigError
from fumsnake_sensors.linkboard import STATUS_CELL_SATURATED

_INT16 = (-32768, 32767)
_UINT16 = (0, 65535)
#: The scene's keys the mock boards read (the module docstring); the scene file's ``world:``
#: section is the plant's (fumsnake_sim.world), which reads none of these.
MOCK_SECTIONS = ('noise_counts', 'seed', 'contacts', 'obstacles', 'silent', 'corrupt',
                 'line_noise_bytes')
PLANT_SECTION = 'world'


@dataclass(frozen=True)
class Contact:
    link: str
    force_n: tuple[float, float, float]
    x_m: float = 0.0
    start_s: float = 0.0
    end_s: float = math.inf


@dataclass(frozen=True)
class Obstacle:
    link: str
    sensor: str
    start_m: float
    end_m: float
    start_s: float = 0.0
    duration_s: float = 0.0

    def distance_m(self, t: float) -> float | None:
        """Distance at ``t``; None before the obstacle appears."""
        if t < self.start_s:
            return None
        if self.duration_s <= 0.0 or t >= self.start_s + self.duration_s:
            return self.end_m
        a = (t - self.start_s) / self.duration_s
        return self.start_m + a * (self.end_m - self.start_m)


@dataclass(frozen=True)
class Silence:
    link: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Corruption:
    link: str
    every_n: int
    start_s: float = 0.0
    end_s: float = math.inf


@dataclass(frozen=True)
class Scene:
    contacts: tuple[Contact, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    silent: tuple[Silence, ...] = ()
    noise_counts: float = 0.0
    seed: int = 1
    corrupt: tuple[Corruption, ...] = ()
    line_noise_bytes: int = 0


def parse_scene(data: Any, config: LinkSensorsConfig, *, source: str = '<memory>') -> Scene:
    """Validate a scene against the calibration (links, sensor names); an empty file (None) is
    a scene where nothing happens.

    Raises:
        SensorsConfigError: naming the key and the reason (an unknown key is one).
    """
    if data is None:
        return Scene()
    top = ConfigReader(data, '', source, error=SensorsConfigError)
    root = top.child('scene')
    top.done()
    root.ignore(PLANT_SECTION)
    links = tuple(b.link for b in config.boards)
    irs = tuple(m.name for m in config.ir_sensors)

    def window(entry: ConfigReader) -> dict[str, float]:
        return {'start_s': entry.float('start_s', default=0.0),
                'end_s': entry.float('end_s', allow_inf=True, default=math.inf)}

    contacts = []
    for entry in root.list('contacts', optional=True):
        contacts.append(Contact(entry.choice('link', links), entry.vector('force_n', 3),
                                entry.float('x_m', default=0.0), **window(entry)))
        entry.done()
    obstacles = []
    for entry in root.list('obstacles', optional=True):
        obstacles.append(Obstacle(entry.choice('link', links), entry.choice('sensor', irs),
                                  entry.float('start_m'), entry.float('end_m'),
                                  entry.float('start_s', default=0.0),
                                  entry.float('duration_s', default=0.0)))
        entry.done()
    silent = []
    for entry in root.list('silent', optional=True):
        silent.append(Silence(entry.choice('link', links), **window(entry)))
        entry.done()
    corrupt = []
    for entry in root.list('corrupt', optional=True):
        corrupt.append(Corruption(entry.choice('link', links), entry.int('every_n', low=1),
                                  **window(entry)))
        entry.done()
    scene = Scene(tuple(contacts), tuple(obstacles), tuple(silent),
                  noise_counts=root.float('noise_counts', low=0.0, default=0.0),
                  seed=root.int('seed', low=0, default=1), corrupt=tuple(corrupt),
                  line_noise_bytes=root.int('line_noise_bytes', low=0, default=0))
    root.done()
    return scene


def load_scene(path: str | Path | None, config: LinkSensorsConfig) -> Scene:
    """A scene file by path or installed name (like the robot config); '' = nothing happens."""
    if not path:
        return Scene()
    try:
        p = resolve_config_path(path)
    except ConfigError as exc:
        raise SensorsConfigError(str(exc), source=str(path)) from exc
    data = read_yaml(p, SensorsConfigError)
    return parse_scene(data, config, source=str(p))


class SceneBoards:
    """Raw readings of every board for a scene (the mock boards' sensor model)."""

    def __init__(self, config: LinkSensorsConfig, scene: Scene):
        self.config = config
        self.scene = scene
        self._rng = np.random.default_rng(scene.seed)
        self._dirs = config.directions.T                       # 8×3
        xs = np.array([c.position_m[0] for c in config.cells])
        self._stations = np.unique(xs)
        self._station_of = np.searchsorted(self._stations, xs)
        self._ir_index = {m.name: k for k, m in enumerate(config.ir_sensors)}
        # an empty beam reads below the far end of the curve (ambient light only)
        self._clear_raw = 0.8 * config.ir_curve.raw_counts[0]

    def corrupt_every(self, link: str, t: float) -> int:
        """0, or n when every n-th reply of ``link`` is to be corrupted at ``t``."""
        for c in self.scene.corrupt:
            if c.link == link and c.start_s <= t < c.end_s:
                return c.every_n
        return 0

    def line_noise(self) -> bytes:
        """Random bytes without the first sync byte (so they can never fake a frame)."""
        n = self.scene.line_noise_bytes
        if not n:
            return b''
        return bytes(self._rng.integers(0, 0xA5, size=n, dtype=np.uint8))

    def silent(self, link: str, t: float) -> bool:
        return any(s.link == link and s.start_s <= t < s.end_s for s in self.scene.silent)

    def cell_forces_n(self, link: str, t: float) -> np.ndarray:
        """The eight cell forces (N) the scene puts on ``link`` at ``t``."""
        forces = np.zeros(len(self._dirs))
        for c in self.scene.contacts:
            if c.link != link or not c.start_s <= t < c.end_s:
                continue
            weights = self._station_weights(c.x_m)
            f = np.asarray(c.force_n, dtype=float)
            forces += weights[self._station_of] * np.maximum(0.0, self._dirs @ f)
        return forces

    def ir_ranges_m(self, link: str, t: float) -> list[float | None]:
        out: list[float | None] = [None] * len(self._ir_index)
        for o in self.scene.obstacles:
            if o.link == link:
                d = o.distance_m(t)
                k = self._ir_index[o.sensor]
                if d is not None and (out[k] is None or d < out[k]):
                    out[k] = d
        return out

    def raw_readings(self, board: BoardCalibration, t: float):
        """(cells, ir, status) as the board would send them at ``t``."""
        status = 0
        forces = self.cell_forces_n(board.link, t)
        cells = np.asarray(board.offset_counts) + forces / np.asarray(board.gain_n_per_count)
        curve = self.config.ir_curve
        ir = np.array([self._clear_raw if d is None or d > self.config.ir_max_range_m
                       else curve.to_raw(max(d, curve.range_m[-1]))
                       for d in self.ir_ranges_m(board.link, t)])
        if self.scene.noise_counts > 0:
            cells = cells + self._rng.normal(0.0, self.scene.noise_counts, cells.shape)
            ir = ir + self._rng.normal(0.0, self.scene.noise_counts, ir.shape)
        cells = np.rint(cells)
        if np.any(cells < _INT16[0]) or np.any(cells > _INT16[1]):
            status |= STATUS_CELL_SATURATED
        cells = np.clip(cells, *_INT16).astype(int)
        ir = np.clip(np.rint(ir), *_UINT16).astype(int)
        return tuple(cells.tolist()), tuple(ir.tolist()), status

    def _station_weights(self, x_m: float) -> np.ndarray:
        s = self._stations
        w = np.zeros(len(s))
        if len(s) == 1 or x_m <= s[0]:
            w[0] = 1.0
        elif x_m >= s[-1]:
            w[-1] = 1.0
        else:
            j = int(np.searchsorted(s, x_m)) - 1
            a = (x_m - s[j]) / (s[j + 1] - s[j])
            w[j], w[j + 1] = 1.0 - a, a
        return w

"""Link-board calibration: raw counts → cell forces (N), resultant wrench, IR range (m).

Pure: no rclpy. The calibration file (``config/link_sensors.yaml``) holds the mounting of the
eight load cells and eight IR rangers (the same in every link module), the IR raw-to-metres
curve, and per board its bus address and per-cell gain and offset. Positions and directions are
in the link frame ``link<i>`` (REP-103: x along the link towards the head, z up when the snake
lies flat, origin at the link's centre).

A load cell reports the compressive force pushing the link shell inwards at its mounting point;
``direction`` is the unit vector of that force on the link. The eight cells give the resultant
contact force ``F = Σ f_k d_k`` and torque about the link origin ``τ = Σ p_k × f_k d_k``.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import numpy as np

from fumsnake_description.robot_config import RobotConfig, read_yaml, resolve_config_path
from fumsnake_sensors.errors import SensorsConfigError
from fumsnake_sensors.linkboard import MAX_ADDRESS, N_CELLS, N_IR

DEFAULT_LINK_SENSORS_CONFIG = 'link_sensors.yaml'
_INT16 = (-32768, 32767)


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits on the link and which way it measures (link frame, m / unit)."""

    name: str
    position_m: tuple[float, float, float]
    direction: tuple[float, float, float]


@dataclass(frozen=True)
class IrCurve:
    """Piecewise-linear IR calibration: raw ADC counts (increasing) → range (decreasing), m."""

    raw_counts: tuple[float, ...]
    range_m: tuple[float, ...]

    def __post_init__(self):
        if len(self.raw_counts) != len(self.range_m) or len(self.raw_counts) < 2:
            raise ValueError('raw_counts and range_m need the same length, at least 2')
        if any(b <= a for a, b in zip(self.raw_counts, self.raw_counts[1:], strict=False)):
            raise ValueError('raw_counts must be strictly increasing')
        if any(b >= a for a, b in zip(self.range_m, self.range_m[1:], strict=False)):
            raise ValueError('range_m must be strictly decreasing (more light = nearer)')
        if self.range_m[-1] <= 0.0:
            raise ValueError('range_m must be positive')

    def to_metres(self, raw: float) -> float:
        """Range for ``raw``; +inf beyond the far end of the curve, -inf before the near end."""
        xs = self.raw_counts
        if raw < xs[0]:
            return math.inf
        if raw > xs[-1]:
            return -math.inf
        i = min(bisect.bisect_right(xs, raw), len(xs) - 1)   # xs[i-1] <= raw < xs[i]
        x0, x1 = xs[i - 1], xs[i]
        y0, y1 = self.range_m[i - 1], self.range_m[i]
        return y0 + (y1 - y0) * (raw - x0) / (x1 - x0)

    def to_raw(self, range_m: float) -> float:
        """Inverse of :meth:`to_metres` inside the curve (the mock boards use it)."""
        r = self.range_m[::-1]
        c = self.raw_counts[::-1]
        return float(np.interp(range_m, r, c))


@dataclass(frozen=True)
class BoardCalibration:
    """One link's board: bus address and per-cell ``force = gain · (raw − offset)``."""

    link: str
    address: int
    gain_n_per_count: tuple[float, ...]
    offset_counts: tuple[float, ...]


@dataclass(frozen=True)
class LinkSensorsConfig:
    """The whole calibration file, checked against the robot's links."""

    cells: tuple[Mount, ...]
    ir_sensors: tuple[Mount, ...]
    ir_curve: IrCurve
    ir_min_range_m: float
    ir_max_range_m: float
    ir_field_of_view_rad: float
    boards: tuple[BoardCalibration, ...]
    source: str = '<memory>'

    def board_by_address(self) -> dict[int, BoardCalibration]:
        return {b.address: b for b in self.boards}

    def ir_range_m(self, raw: float) -> float:
        """REP-117 range: +inf when nothing is in range (too far), -inf when too near."""
        value = self.ir_curve.to_metres(raw)
        if value > self.ir_max_range_m:
            return math.inf
        if value < self.ir_min_range_m:
            return -math.inf
        return value

    @property
    def directions(self) -> np.ndarray:
        """3×8 matrix of cell force directions."""
        return np.array([c.direction for c in self.cells], dtype=float).T

    @property
    def moment_arms(self) -> np.ndarray:
        """3×8 matrix: column k is p_k × d_k (torque per newton of cell k)."""
        return np.array([np.cross(c.position_m, c.direction) for c in self.cells]).T


@dataclass(frozen=True)
class SensorFrame:
    """A fixed transform ``parent`` → ``child`` (REP-103; quaternion x, y, z, w)."""

    parent: str
    child: str
    xyz_m: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]


def _quaternion_x_to(direction) -> tuple[float, float, float, float]:
    """Rotation taking the x axis onto ``direction`` with the new z axis as close to the parent's
    z as possible (for a sensor looking straight up or down: new y = parent y)."""
    x = np.asarray(direction, dtype=float)
    x = x / np.linalg.norm(x)
    up = np.array([0.0, 0.0, 1.0])
    y = np.cross(up, x)
    if np.linalg.norm(y) < 1e-9:
        y = np.array([0.0, 1.0, 0.0])
    y = y / np.linalg.norm(y)
    z = np.cross(x, y)
    m = np.column_stack([x, y, z])
    # rotation matrix → quaternion (Shepperd's method, largest diagonal first)
    trace = np.trace(m)
    if trace > 0:
        w = math.sqrt(1.0 + trace) / 2.0
        q = ((m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w),
             (m[1, 0] - m[0, 1]) / (4 * w), w)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        r = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = r / 2.0
        v[j] = (m[j, i] + m[i, j]) / (2 * r)
        v[k] = (m[k, i] + m[i, k]) / (2 * r)
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / (2 * r))
    return tuple(float(c) for c in q)


def sensor_frames(config: LinkSensorsConfig) -> list[SensorFrame]:
    """The fixed frames ``<link>_ir<k>`` (x along the beam) and ``<link>_cell<k>`` (x along the
    measured force) of every board, for a URDF or a static TF publisher."""
    frames = []
    for board in config.boards:
        for mount in config.ir_sensors + config.cells:
            frames.append(SensorFrame(board.link, f'{board.link}_{mount.name}', mount.position_m,
                                      _quaternion_x_to(mount.direction)))
    return frames


class WrenchModel:
    """Precomputed linear maps from raw cell counts to cell forces and the link wrench."""

    def __init__(self, config: LinkSensorsConfig, board: BoardCalibration):
        self.gain = np.asarray(board.gain_n_per_count, dtype=float)
        self.offset = np.asarray(board.offset_counts, dtype=float)
        self._map = np.vstack([config.directions, config.moment_arms])   # 6×8

    def cell_forces_n(self, raw_cells) -> np.ndarray:
        return self.gain * (np.asarray(raw_cells, dtype=float) - self.offset)

    def wrench(self, forces_n: np.ndarray) -> np.ndarray:
        """[Fx, Fy, Fz, τx, τy, τz] in the link frame, N and N·m."""
        return self._map @ forces_n


# --- loading --------------------------------------------------------------------------------

class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str):
        raise SensorsConfigError(message, source=self.source, key=key)

    def get(self, data: Any, key: str, path: str):
        if not isinstance(data, dict) or key not in data:
            self.fail(f'{path}.{key}', 'missing')
        return data[key]

    def number(self, value: Any, path: str, *, low=None, high=None, positive=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f'must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            self.fail(path, f'must be finite, got {value}')
        if positive and value <= 0.0:
            self.fail(path, f'must be > 0, got {value}')
        if low is not None and value < low or high is not None and value > high:
            self.fail(path, f'must be in [{low}, {high}], got {value}')
        return value

    def vector(self, value: Any, path: str, length: int, **kw) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != length:
            self.fail(path, f'must be a list of {length} numbers, got {value!r}')
        return tuple(self.number(v, f'{path}[{i}]', **kw) for i, v in enumerate(value))

    def mounts(self, data: Any, path: str, count: int, radius_limit_m: float) -> tuple[Mount, ...]:
        if not isinstance(data, list) or len(data) != count:
            self.fail(path, f'must list exactly {count} sensors')
        out = []
        for i, item in enumerate(data):
            where = f'{path}[{i}]'
            name = self.get(item, 'name', where)
            if not isinstance(name, str) or not name.isidentifier():
                self.fail(f'{where}.name', f'must be an identifier, got {name!r}')
            pos = self.vector(self.get(item, 'position_m', where), f'{where}.position_m', 3)
            if math.hypot(pos[1], pos[2]) > radius_limit_m * 1.5:
                self.fail(f'{where}.position_m',
                          f'lies outside the link (radius {radius_limit_m} m)')
            d = np.array(self.vector(self.get(item, 'direction', where), f'{where}.direction', 3))
            norm = float(np.linalg.norm(d))
            if norm < 1e-9:
                self.fail(f'{where}.direction', 'must not be the zero vector')
            out.append(Mount(name, pos, tuple(float(x) for x in d / norm)))
        if len({m.name for m in out}) != count:
            self.fail(path, 'sensor names must be unique')
        return tuple(out)


def parse_link_sensors_config(data: Any, robot: RobotConfig, *,
                              source: str = '<memory>') -> LinkSensorsConfig:
    """Validate a parsed calibration file against ``robot`` (one board per robot link)."""
    r = _Reader(source)
    root = r.get(data, 'link_sensors', '')
    if not isinstance(root, dict):
        r.fail('link_sensors', 'must be a mapping')
    p = 'link_sensors'
    radius = robot.links.radius_m
    cells = r.mounts(r.get(root, 'cells', p), f'{p}.cells', N_CELLS, radius)
    irs = r.mounts(r.get(root, 'ir_sensors', p), f'{p}.ir_sensors', N_IR, radius)
    curve_data = r.get(root, 'ir_curve', p)
    raw = r.get(curve_data, 'raw_counts', f'{p}.ir_curve')
    rng = r.get(curve_data, 'range_m', f'{p}.ir_curve')
    if not isinstance(raw, list) or not isinstance(rng, list):
        r.fail(f'{p}.ir_curve', 'raw_counts and range_m must be lists')
    try:
        curve = IrCurve(r.vector(raw, f'{p}.ir_curve.raw_counts', len(raw), low=0, high=65535),
                        r.vector(rng, f'{p}.ir_curve.range_m', len(rng), positive=True))
    except ValueError as exc:
        if isinstance(exc, SensorsConfigError):
            raise
        raise SensorsConfigError(str(exc), source=source, key=f'{p}.ir_curve') from exc
    min_m = r.number(r.get(root, 'ir_min_range_m', p), f'{p}.ir_min_range_m', positive=True)
    max_m = r.number(r.get(root, 'ir_max_range_m', p), f'{p}.ir_max_range_m', positive=True)
    if max_m <= min_m:
        r.fail(f'{p}.ir_max_range_m', f'must exceed ir_min_range_m ({min_m})')
    fov_deg = r.number(r.get(root, 'ir_field_of_view_deg', p), f'{p}.ir_field_of_view_deg',
                       low=0.0, high=180.0)
    default = r.get(root, 'default_calibration', p)
    d_gain = r.number(r.get(default, 'gain_n_per_count', f'{p}.default_calibration'),
                      f'{p}.default_calibration.gain_n_per_count')
    d_off = r.number(r.get(default, 'offset_counts', f'{p}.default_calibration'),
                     f'{p}.default_calibration.offset_counts', low=_INT16[0], high=_INT16[1])
    boards_data = root.get('boards', {}) or {}
    if not isinstance(boards_data, dict):
        r.fail(f'{p}.boards', 'must be a mapping link name → board')
    unknown = sorted(set(boards_data) - set(robot.link_names))
    if unknown:
        r.fail(f'{p}.boards', f'links {unknown} are not links of robot {robot.name!r} '
                              f'({robot.link_names[0]}..{robot.link_names[-1]})')
    boards = []
    for index, link in enumerate(robot.link_names, start=1):
        item = boards_data.get(link, {}) or {}
        where = f'{p}.boards.{link}'
        address = item.get('address', index)
        if isinstance(address, bool) or not isinstance(address, int) or \
                not 0 <= address <= MAX_ADDRESS:
            r.fail(f'{where}.address', f'must be an integer 0..{MAX_ADDRESS}, got {address!r}')
        gains = item.get('gain_n_per_count', [d_gain] * N_CELLS)
        offsets = item.get('offset_counts', [d_off] * N_CELLS)
        boards.append(BoardCalibration(
            link=link, address=address,
            gain_n_per_count=r.vector(gains, f'{where}.gain_n_per_count', N_CELLS),
            offset_counts=r.vector(offsets, f'{where}.offset_counts', N_CELLS,
                                   low=_INT16[0], high=_INT16[1])))
    addresses = [b.address for b in boards]
    if len(set(addresses)) != len(addresses):
        r.fail(f'{p}.boards', f'board addresses must be unique, got {addresses}')
    return LinkSensorsConfig(cells=cells, ir_sensors=irs, ir_curve=curve, ir_min_range_m=min_m,
                             ir_max_range_m=max_m, ir_field_of_view_rad=math.radians(fov_deg),
                             boards=tuple(boards), source=source)


def load_link_sensors_config(path: str | Path | None, robot: RobotConfig) -> LinkSensorsConfig:
    """Load ``path`` (a path or a bare name looked up like the robot config; '' = default)."""
    resolved = resolve_config_path(path or DEFAULT_LINK_SENSORS_CONFIG)
    data = read_yaml(resolved, SensorsConfigError)
    return parse_link_sensors_config(data, robot, source=str(resolved))

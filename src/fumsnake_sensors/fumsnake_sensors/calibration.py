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

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.robot_config import RobotConfig, read_yaml, resolve_config_path
from fumsnake_description.urdf import SensorMount, read_mounts
from fumsnake_sensors.errors import SensorsConfigError
from fumsnake_sensors.linkboard import MAX_ADDRESS, N_CELLS, N_IR

DEFAULT_LINK_SENSORS_CONFIG = 'link_sensors.yaml'
_INT16 = (-32768, 32767)


#: Where a sensor sits on the link and which way it measures (link frame, m / unit): the
#: URDF's sensor frames and the boards' calibration share the one type and reader.
Mount = SensorMount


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

def _mounts(parent: ConfigReader, name: str, count: int,
            radius_limit_m: float) -> tuple[Mount, ...]:
    mounts = read_mounts(parent, name, count=count)
    for i, mount in enumerate(mounts):
        if math.hypot(mount.position_m[1], mount.position_m[2]) > radius_limit_m * 1.5:
            parent.fail(f'lies outside the link (radius {radius_limit_m} m)',
                        f'{parent.path(name)}[{i}].position_m')
    return mounts


def parse_link_sensors_config(data: Any, robot: RobotConfig, *,
                              source: str = '<memory>') -> LinkSensorsConfig:
    """Validate a parsed calibration file against ``robot`` (one board per robot link).

    Raises:
        SensorsConfigError: naming the key and the reason (an unknown key is one).
    """
    top = ConfigReader(data, '', source, error=SensorsConfigError)
    root = top.child('link_sensors')
    top.done()
    radius = robot.links.radius_m
    cells = _mounts(root, 'cells', N_CELLS, radius)
    irs = _mounts(root, 'ir_sensors', N_IR, radius)
    curve_reader = root.child('ir_curve')
    raw = curve_reader.vector('raw_counts', low=0, high=65535)
    try:
        curve = IrCurve(raw, curve_reader.vector('range_m', positive=True))
    except ValueError as exc:
        if isinstance(exc, SensorsConfigError):
            raise
        raise SensorsConfigError(str(exc), source=source, key=curve_reader.key) from exc
    curve_reader.done()
    min_m = root.float('ir_min_range_m', positive=True)
    max_m = root.float('ir_max_range_m', positive=True)
    if max_m <= min_m:
        root.fail(f'must exceed ir_min_range_m ({min_m})', root.path('ir_max_range_m'))
    fov_deg = root.float('ir_field_of_view_deg', low=0.0, high=180.0)
    default = root.child('default_calibration')
    d_gain = default.float('gain_n_per_count')
    d_off = default.float('offset_counts', low=_INT16[0], high=_INT16[1])
    default.done()
    boards_reader = root.child('boards', optional=True)
    unknown = sorted(set(boards_reader.data) - set(robot.link_names), key=str)
    if unknown:
        boards_reader.fail(f'links {unknown} are not links of robot {robot.name!r} '
                           f'({robot.link_names[0]}..{robot.link_names[-1]})')
    boards = []
    for index, link in enumerate(robot.link_names, start=1):
        item = boards_reader.child(link, optional=True)   # absent or empty: the defaults
        boards.append(BoardCalibration(
            link=link, address=item.int('address', low=0, high=MAX_ADDRESS, default=index),
            gain_n_per_count=item.vector('gain_n_per_count', N_CELLS,
                                         default=(d_gain,) * N_CELLS),
            offset_counts=item.vector('offset_counts', N_CELLS, low=_INT16[0], high=_INT16[1],
                                      default=(d_off,) * N_CELLS)))
        item.done()
    boards_reader.done()
    addresses = [b.address for b in boards]
    if len(set(addresses)) != len(addresses):
        boards_reader.fail(f'board addresses must be unique, got {addresses}')
    root.done()
    return LinkSensorsConfig(cells=cells, ir_sensors=irs, ir_curve=curve, ir_min_range_m=min_m,
                             ir_max_range_m=max_m, ir_field_of_view_rad=math.radians(fov_deg),
                             boards=tuple(boards), source=source)


def load_link_sensors_config(path: str | Path | None, robot: RobotConfig) -> LinkSensorsConfig:
    """Load ``path`` (a path or a bare name looked up like the robot config; '' = default)."""
    resolved = resolve_config_path(path or DEFAULT_LINK_SENSORS_CONFIG)
    data = read_yaml(resolved, SensorsConfigError)
    return parse_link_sensors_config(data, robot, source=str(resolved))

"""The head camera's calibration: the standard camera_info YAML (camera_calibration_parsers
format) loaded and validated (pure)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.robot_config import read_yaml, resolve_config_path
from fumsnake_sensors.errors import SensorsConfigError

DEFAULT_CAMERA_INFO = 'head_camera.yaml'


@dataclass(frozen=True)
class CameraInfoData:
    """The fields of the standard camera_info YAML (camera_calibration_parsers format)."""

    image_width: int
    image_height: int
    camera_name: str
    camera_matrix: tuple[float, ...]          # K, 9
    distortion_model: str
    distortion_coefficients: tuple[float, ...]
    rectification_matrix: tuple[float, ...]   # R, 9
    projection_matrix: tuple[float, ...]      # P, 12


def parse_camera_info(data: Any, *, source: str = '<memory>') -> CameraInfoData:
    """Validate a parsed camera_info YAML (the keys camera_calibration writes, no others).

    Raises:
        SensorsConfigError: naming the key and the reason (an unknown key is one).
    """
    top = ConfigReader(data, '', source, error=SensorsConfigError)

    def matrix(name: str, rows: int, cols: int | None) -> tuple[float, ...]:
        m = top.child(name)
        got = (m.int('rows'), m.int('cols', low=1))
        if got[0] != rows or cols is not None and got[1] != cols:
            m.fail(f'must be {rows}x{cols}, got {got[0]}x{got[1]}')
        values = m.vector('data', rows * got[1])
        m.done()
        return values

    info = CameraInfoData(
        image_width=top.int('image_width', low=1), image_height=top.int('image_height', low=1),
        camera_name=top.str('camera_name', default=''),
        camera_matrix=matrix('camera_matrix', 3, 3),
        distortion_model=top.str('distortion_model'),
        distortion_coefficients=matrix('distortion_coefficients', 1, None),
        rectification_matrix=matrix('rectification_matrix', 3, 3),
        projection_matrix=matrix('projection_matrix', 3, 4))
    top.done()
    return info


def load_camera_info(path: str | Path | None) -> CameraInfoData:
    """Load a camera_info YAML (path or bare name looked up in the config folders)."""
    resolved = resolve_config_path(path or DEFAULT_CAMERA_INFO)
    data = read_yaml(resolved, SensorsConfigError)
    return parse_camera_info(data, source=str(resolved))

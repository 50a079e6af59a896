"""Exceptions of fumsnake_sensors."""

from fumsnake_description.errors import ConfigError


class SensorsError(Exception):
    """Base of every fumsnake_sensors error."""


class SensorsConfigError(ConfigError):
    """The link-sensor or camera calibration file is missing or invalid (names file and key)."""


class LinkPortError(SensorsError):
    """The link-board serial port cannot be opened, read or written (unplugged, wrong path)."""


class CameraError(SensorsError):
    """The camera stream cannot be opened or is not a stream this node understands."""


class CameraStreamError(CameraError):
    """The byte stream broke the MJPEG multipart framing (oversized part, bad headers)."""


class BackendUnavailableError(CameraError):
    """The requested stream kind needs a library that is not importable (OpenCV with FFmpeg)."""

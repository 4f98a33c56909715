"""One error root for camnet; subclasses also inherit the stdlib type where it fits.

Messages say what was expected, what was found, and where (file, line, key).
"""

from __future__ import annotations


class CamnetError(Exception):
    """Root of every error camnet raises on purpose."""


class InputError(CamnetError, ValueError):
    """A user-supplied file, option or value is wrong. ``where`` names the file and line or key."""

    def __init__(self, message: str, *, where: str | None = None) -> None:
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)


class ConfigError(InputError):
    """A configuration file or key is invalid."""


class CalibrationError(CamnetError, RuntimeError):
    """Calibration cannot proceed with the data given (e.g. nothing can be linked)."""


class DeviceError(CamnetError, OSError):
    """A device (camera, serial port) cannot be opened or has failed."""


class MissingPackageError(CamnetError, ImportError):
    """An optional package a driver needs is not installed."""

    def __init__(self, package: str, purpose: str) -> None:
        self.package = package
        super().__init__(f"{purpose} needs the Python package '{package}', which is not installed "
                         f"(pip install {package})")


class CaptureTimeoutError(CamnetError, TimeoutError):
    """A frame did not arrive in time."""


class WireError(CamnetError, ValueError):
    """A message did not decode (bad version, truncated, corrupt)."""

"""Errors a user can act on.

Why: every bad input must end in one clear line that names the file, the element and the
reason, with exit code 2 and no traceback (the CLI catches :class:`RadiosityError`).
"""

from __future__ import annotations


class RadiosityError(Exception):
    """Base class for errors reported to the user without a traceback (exit code 2)."""

    exit_code = 2


class SceneError(RadiosityError):
    """A scene file (or a file it references) is malformed or unsupported."""

    def __init__(self, path, reason: str, line: int | None = None, element: str | None = None):
        self.path = str(path) if path is not None else "<dict>"
        self.reason = reason
        self.line = line
        self.element = element
        where = self.path + (f":{line}" if line else "")
        what = f" <{element}>" if element else ""
        super().__init__(f"{where}:{what} {reason}")


class DeviceError(RadiosityError):
    """No usable OpenCL device, or a device request that cannot be satisfied."""


class KernelBuildError(RadiosityError):
    """An OpenCL program failed to build: the message carries the file, options and log."""


class SolutionError(RadiosityError):
    """A solution file is missing, corrupt, of another format version or for another scene."""

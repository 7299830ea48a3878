"""Atomic output files: write to a temporary name beside the target, then rename.

Why: a crash, Ctrl-C or a bad input must never leave a half-written image, solution
or report where the user expects a complete one. An output that cannot be written is
one clear :class:`~radiosity_cl.errors.OutputError` line, found before the work starts
(:func:`check_writable`), and the file gets the mode a plain ``open()`` would give it
(0666 minus the umask), not the 0600 of a temporary file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import RadiosityError


class OutputError(RadiosityError):
    """An output file cannot be written (exit code 2, one line)."""


def _umask() -> int:
    try:  # Linux: read it without changing it (other threads may be creating files)
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere the only way to read it is to set it and restore it
    os.umask(mask)
    return mask


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _parent(path: Path, what: str) -> Path:
    """The target's folder, created when missing; refuses a path whose folder is a file."""
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a directory (give a file name)")
    parent = path.parent
    for p in (parent, *parent.parents):
        if p.exists():
            if not p.is_dir():
                raise OutputError(f"{what} {path}: {p} is not a directory")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot create folder {parent}: {_why(exc)}") from None
    return parent


def _mkstemp(path: Path, what: str) -> Path:
    parent = _parent(path, what)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix or ".tmp", dir=parent)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot create a file in {parent}: {_why(exc)}") from None
    os.close(fd)
    return Path(tmp)


def check_writable(path, what: str = "output") -> None:
    """Raise :class:`OutputError` now if *path* could not be written later (before long work)."""
    _mkstemp(Path(path), what).unlink()


@contextlib.contextmanager
def atomic_path(path, what: str = "output"):
    """Yield a temporary path in the target's folder; rename it to *path* on success.

    On any exception the temporary file is removed and *path* is left untouched. The
    temporary name keeps the target's suffix so format-sniffing writers work. Errors of the
    file system (folder missing and not creatable, no permission, disk full) become
    :class:`OutputError`.
    """
    path = Path(path)
    tmp = _mkstemp(path, what)
    try:
        try:
            yield tmp
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputError(f"{what} {path}: cannot write: {_why(exc)}") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise

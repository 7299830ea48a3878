"""Atomic output files: write to a temporary name beside the target, then rename.

Why: a crash, Ctrl-C or a bad input must never leave a half-written image, solution
or report where the user expects a complete one.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path in the target's folder; rename it to *path* on success.

    On any exception the temporary file is removed and *path* is left untouched.
    The temporary name keeps the target's suffix so format-sniffing writers work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix + ".tmp" if not path.suffix else path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise

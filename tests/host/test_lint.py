"""The tree is clean under the project's linter and formatter (ruff; config in pyproject.toml).

Why a test: CI runs the test suite, so a change that breaks the style rules (line length 110,
imports at module tops unless a ``# noqa: PLC0415 (why)`` says otherwise, import order, the
pyflakes and bugbear checks) fails CI like any other regression. ruff is in the ``test`` extras.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

from conftest import ROOT


def _ruff(*args):
    exe = shutil.which("ruff")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "ruff", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)


def test_ruff_check_is_clean():
    r = _ruff("check", "--output-format", "concise", ".")
    assert r.returncode == 0, f"ruff check found problems:\n{r.stdout}{r.stderr}"


def test_ruff_format_is_clean():
    r = _ruff("format", "--check", ".")
    assert r.returncode == 0, f"files ruff format would change:\n{r.stdout}{r.stderr}"

"""Bad input through the command line (issue 7 §2): exit code 2, one clear line, no traceback,
no output file.

The loader-level messages of the corpus (tests/data/bad) are checked by
tests/host/test_scene_bad.py (its EXPECTED table: file and reason in the message). Here every
corpus file goes through ``radiosity-cl render`` and ``radiosity-cl solve`` (in process, through
``radiosity_cl.cli.main``, and a few through the installed entry point in a subprocess), plus the
requests that exceed the device: a resolution or an element count beyond device memory.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys

import pytest

from radiosity_cl import cli
from tests.conftest import DATA, ROOT
from tests.host.test_scene_bad import EXPECTED

BAD = DATA / "bad"
CORNELL_SMALL = DATA / "render" / "cornell_small.xml"


def _argv(command, scene, out):
    if command == "render":
        return [
            "render",
            str(scene),
            "--method",
            "direct",
            "--width",
            "8",
            "--height",
            "8",
            "--spp",
            "1",
            "--quiet",
            "-o",
            str(out),
        ]
    return ["solve", str(scene), "--elements", "20", "--rays-per-element", "16", "-o", str(out)]


def _check_one_clear_line(stderr, name):
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    line = lines[0]
    assert line.startswith("radiosity-cl: error: "), line
    assert "Traceback" not in stderr
    assert name in line, line
    return line


def _no_output(out):
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")], list(out.parent.iterdir())


@pytest.mark.parametrize("command", ["render", "solve"])
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_corpus_file_through_the_cli(tmp_path, capsys, command, name):
    out = tmp_path / ("out.exr" if command == "render" else "out.npz")
    rc = cli.main(_argv(command, BAD / name, out))
    err = capsys.readouterr().err
    assert rc == 2, err
    where, reasons = EXPECTED[name]
    line = _check_one_clear_line(err, where.partition(":")[0])
    for r in reasons:
        assert r in line, line
    _no_output(out)


def _limit_memory():
    # keep a runaway allocation from hurting the machine: 6 GiB of address space
    resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))


def run_cli(args, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "radiosity_cl.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
        preexec_fn=_limit_memory,
    )


@pytest.mark.parametrize("name", ["malformed.xml", "huge_ply_header.xml", "entity_expansion.xml"])
def test_corpus_file_through_the_entry_point(tmp_path, name):
    out = tmp_path / "out.png"
    p = run_cli(_argv("render", BAD / name, out))
    assert p.returncode == 2, p.stderr
    _check_one_clear_line(p.stderr, EXPECTED[name][0].partition(":")[0])
    _no_output(out)


def test_resolution_beyond_device_memory(tmp_path):
    out = tmp_path / "big.exr"
    p = run_cli(
        [
            "render",
            str(CORNELL_SMALL),
            "--method",
            "direct",
            "--width",
            "200000",
            "--height",
            "200000",
            "--spp",
            "1",
            "--quiet",
            "-o",
            str(out),
        ]
    )
    assert p.returncode == 2, p.stderr[-2000:]
    line = _check_one_clear_line(p.stderr, "200000")
    assert "memory" in line or "too large" in line, line
    _no_output(out)


@pytest.mark.slow
def test_element_count_beyond_device_memory(tmp_path):
    out = tmp_path / "big.npz"
    p = run_cli(
        ["solve", str(CORNELL_SMALL), "--elements", "1000000000", "--rays-per-element", "64", "-o", str(out)],
        timeout=60,
    )
    assert p.returncode == 2, p.stderr[-2000:]
    line = _check_one_clear_line(p.stderr, "1000000000")
    assert "memory" in line or "too many" in line, line
    _no_output(out)

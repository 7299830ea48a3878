"""Faults (issue 7 §3): a real Ctrl-C, a corrupted solution file, determinism across devices.

- SIGINT sent to a ``radiosity-cl render`` subprocess while it renders leaves either no file or a
  complete, readable image of the finished passes marked ``partial`` in its metadata (exit 130),
  never a truncated file or a temporary one. (tests/render/test_cli.py simulates the interrupt
  in process; here the signal is real.)
- A solution file modified after it was written (checksum) or cut short is refused by
  ``render --solution`` with one line and exit 2, and no image is written.
- Determinism: the same seed on the same device gives a bit-identical image (radiosity pass
  included); the same seed on the PoCL device as one device and as ``cpu:split=2`` gives images
  equal within float tolerance.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from radiosity_cl import cli
from radiosity_cl.render import api as render_api
from radiosity_cl.render.film import read_exr
from tests.conftest import DATA, ROOT
from tests.render.scenes import cornell

SCENE = DATA / "render" / "cornell_small.xml"


def _start_render(out, spp=200000):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radiosity_cl.cli",
            "-vv",
            "render",
            str(SCENE),
            "--method",
            "direct",
            "--width",
            "32",
            "--height",
            "32",
            "--spp",
            str(spp),
            "--quiet",
            "-o",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _check_interrupted_output(out, rc, spp):
    leftovers = [p for p in out.parent.iterdir() if p != out]
    assert not leftovers, leftovers
    if not out.exists():
        return None
    rgb, _, header = read_exr(out)  # complete and readable
    assert header["radiosity_cl.partial"] == "1", header
    assert 0 < int(header["radiosity_cl.spp"]) < spp
    assert rgb.shape == (32, 32, 3) and np.all(np.isfinite(rgb)) and rgb.mean() > 0
    assert rc == 130
    return int(header["radiosity_cl.spp"])


def _interrupt_after(out, seconds):
    """Start a render, wait until its kernel is built (debug log line) and *seconds* more, SIGINT it."""
    p = _start_render(out)
    t0 = time.time()
    seen = ""
    while time.time() - t0 < 120:
        line = p.stderr.readline()
        if not line:
            break
        seen += line
        if "built render.cl" in line:
            break
    assert "built render.cl" in seen, seen[-2000:]
    time.sleep(seconds)
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        raise
    return p.returncode, err


def test_sigint_during_render_leaves_partial_image(tmp_path):
    # "no file" is also a correct outcome (interrupted inside the first pass): then wait longer
    for attempt, seconds in enumerate((2.0, 6.0, 15.0)):
        out = tmp_path / f"p{attempt}" / "p.exr"
        out.parent.mkdir()
        rc, err = _interrupt_after(out, seconds)
        assert "Traceback" not in err, err[-2000:]
        spp_done = _check_interrupted_output(out, rc, 200000)
        if spp_done is not None:
            return
        assert rc == 130, err[-2000:]
    pytest.fail("no partial image after 15 s of rendering")


def test_sigint_at_start_leaves_no_file(tmp_path):
    out = tmp_path / "p.exr"
    p = _start_render(out)
    time.sleep(0.3)  # still importing / loading
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=60)
    assert p.returncode != 0
    assert _check_interrupted_output(out, p.returncode, 200000) is None or p.returncode == 130


@pytest.fixture(scope="module")
def solution_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sol") / "s.npz"
    assert (
        cli.main(["solve", str(SCENE), "--elements", "60", "--rays-per-element", "64", "-o", str(path)]) == 0
    )
    return path


def _render_with(solution, out, capsys):
    rc = cli.main(
        [
            "render",
            str(SCENE),
            "--method",
            "two-pass",
            "--solution",
            str(solution),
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
    )
    return rc, capsys.readouterr().err


def test_good_solution_file_is_used(tmp_path, solution_file, capsys):
    rc, err = _render_with(solution_file, tmp_path / "ok.exr", capsys)
    assert rc == 0, err
    assert (tmp_path / "ok.exr").exists()


def test_modified_solution_file_refused(tmp_path, solution_file, capsys):
    with np.load(solution_file) as z:
        d = {k: z[k] for k in z.files}
    d["B"] = d["B"].copy()
    d["B"].flat[0] = np.nextafter(d["B"].flat[0], np.float32(np.inf))  # one ulp of one value
    bad = tmp_path / "bad.npz"
    np.savez(bad, **d)
    out = tmp_path / "o.exr"
    rc, err = _render_with(bad, out, capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "bad.npz" in lines[0] and "checksum" in lines[0], err
    assert not out.exists()


def test_truncated_solution_file_refused(tmp_path, solution_file, capsys):
    data = solution_file.read_bytes()
    bad = tmp_path / "cut.npz"
    bad.write_bytes(data[: len(data) // 2])
    out = tmp_path / "o.exr"
    rc, err = _render_with(bad, out, capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "cut.npz" in lines[0], err
    assert not out.exists()


def _two_pass(ctx, seed=7):
    img, _ = render_api.render(
        ctx, cornell(width=12, height=12), method="two-pass", spp=4, elements=60, seed=seed
    )
    return img


def test_same_seed_same_device_bit_identical(ctx):
    a, b = _two_pass(ctx), _two_pass(ctx)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _two_pass(ctx, seed=8))  # the seed matters


def test_same_seed_one_device_vs_split(ctx, split_ctx):
    if "split" in repr(ctx) or len(ctx.devices) > 1:
        pytest.skip("already a split context")
    a, b = _two_pass(ctx), _two_pass(split_ctx)
    assert a.mean() > 0
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6 * float(a.max()))

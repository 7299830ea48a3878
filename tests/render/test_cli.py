"""`radiosity-cl render` / `profile` end to end on a tiny scene: files, layers, stats, errors, Ctrl-C.

Oracles: the files themselves (read back with OpenEXR / pillow), the API's own image for the
same arguments (the CLI must write exactly what render() returns), and the documented contract
(exit code 2 and one line for bad input; after Ctrl-C either no file or a complete image of
the finished passes marked partial).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import DATA

from radiosity_cl.cli import main
from radiosity_cl.render import api
from radiosity_cl.render.film import read_exr

SCENE = str(DATA / "render" / "cornell_small.xml")
SMALL = ["--width", "16", "--height", "12", "--quiet"]


def test_render_exr_with_aovs_and_stats(tmp_path):
    out, stats = tmp_path / "img.exr", tmp_path / "s.json"
    rc = main(
        [
            "render",
            SCENE,
            "--method",
            "direct",
            "--spp",
            "4",
            "--seed",
            "3",
            "--aov",
            "direct,albedo,normal,element,depth",
            "--stats",
            str(stats),
            "-o",
            str(out),
            *SMALL,
        ]
    )
    assert rc == 0
    rgb, layers, header = read_exr(out)
    assert rgb.shape == (12, 16, 3) and rgb.dtype == np.float32
    assert set(layers) >= {"direct", "albedo", "normal", "element", "depth"}
    el = layers["element"][..., 0]  # ids, not filtered averages
    assert np.array_equal(el, np.round(el)) and el.max() > el.min() >= -1
    assert header["radiosity_cl.partial"] == "0"
    # the CLI writes exactly what the API renders
    import radiosity_cl
    from radiosity_cl import Context

    ctx = Context()
    img, _ = api.render(
        ctx, radiosity_cl.load_file(SCENE), method="direct", spp=4, seed=3, width=16, height=12
    )
    assert np.array_equal(img, rgb)
    # direct AOV == image for the direct method (no indirect, no specular chains in this scene)
    assert np.allclose(layers["direct"], rgb, rtol=1e-5, atol=1e-6)
    # unit normals inside faces (pixels across an edge average two normals, as Mitsuba's AOVs do)
    n = np.linalg.norm(layers["normal"], axis=-1)
    assert np.all(n <= 1 + 1e-4) and np.mean(np.abs(n - 1) < 2e-2) > 0.7
    s = json.loads(stats.read_text())
    assert s["rays"] > 16 * 12 * 4 and s["spp_done"] == 4 and s["partial"] is False
    assert any(r["name"] == "render direct" and r["rays"] == s["rays"] for r in s["kernels"])
    assert "render" in s["phases"] and s["device_bytes"] > 0


def test_render_png(tmp_path):
    out = tmp_path / "img.png"
    assert main(["render", SCENE, "--method", "normals", "--spp", "1", "-o", str(out), *SMALL]) == 0
    from PIL import Image

    im = np.asarray(Image.open(out))
    assert im.shape == (12, 16, 3) and im.dtype == np.uint8 and im.max() > 100


@pytest.mark.parametrize(
    "args,msg",
    [
        (["--method", "nope"], None),
        (["--aov", "bogus"], "unknown layer"),
        (["--spp", "0"], "--spp must be at least 1"),
        (["--shadow-rays", "0"], "--shadow-rays must be at least 1"),
        (["--max-depth", "0"], "--max-depth"),
    ],
    ids=["method", "aov", "spp", "shadow-rays", "depth"],
)
def test_bad_arguments(tmp_path, capsys, args, msg):
    out = tmp_path / "x.exr"
    try:
        rc = main(["render", SCENE, *args, "-o", str(out), *SMALL])
    except SystemExit as exc:  # argparse choices
        rc = exc.code
    assert rc == 2
    assert not out.exists()
    if msg:
        assert msg in capsys.readouterr().err


def test_bad_output_and_missing_scene(tmp_path, capsys):
    assert main(["render", SCENE, "-o", str(tmp_path / "x.jpg"), *SMALL]) == 2
    assert main(["render", str(tmp_path / "missing.xml"), "-o", str(tmp_path / "x.exr"), *SMALL]) == 2
    err = capsys.readouterr().err
    assert "unsupported image type" in err and "missing.xml" in err


def _interrupt_after(passes, monkeypatch):
    real = api.render

    def render(*a, **kw):
        def on_pass(done):
            if done >= passes:
                raise KeyboardInterrupt

        kw["on_pass"] = on_pass
        return real(*a, **kw)

    monkeypatch.setattr(api, "render", render)
    monkeypatch.setattr(api, "SAMPLES_PER_LAUNCH", 16 * 12)  # one sample pass per launch


def test_ctrl_c_writes_complete_partial_image(tmp_path, monkeypatch):
    _interrupt_after(2, monkeypatch)
    out = tmp_path / "p.exr"
    rc = main(["render", SCENE, "--method", "direct", "--spp", "8", "-o", str(out), *SMALL])
    assert rc == 130
    rgb, _, header = read_exr(out)
    assert header["radiosity_cl.partial"] == "1" and header["radiosity_cl.spp"] == "2"
    assert np.all(np.isfinite(rgb)) and rgb.mean() > 0


def test_ctrl_c_in_first_pass_writes_nothing(tmp_path, monkeypatch):
    out = tmp_path / "p.exr"

    def render(*a, **kw):
        raise KeyboardInterrupt  # before any sample pass finished

    monkeypatch.setattr(api, "render", render)
    rc = main(["render", SCENE, "--method", "direct", "--spp", "8", "-o", str(out), *SMALL])
    assert rc == 130 and not out.exists()
    assert not list(tmp_path.iterdir())  # no temporary file left either


def test_profile_prints_table(capsys):
    assert main(["profile", SCENE, "--method", "direct", "--spp", "1", *SMALL]) == 0
    text = capsys.readouterr().out
    assert "render direct" in text and "film gather" in text and "program build" in text
    assert main(["profile", SCENE, "--method", "direct", "--spp", "1", "--json", *SMALL]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["method"] == "direct" and d["kernels"]


def test_film_too_large_for_the_device(tmp_path, capsys):
    out = tmp_path / "big.exr"
    assert (
        main(
            [
                "render",
                SCENE,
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
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "200000x200000" in err[0] and "too large" in err[0]
    assert not out.exists()


def test_non_finite_solution_refused_and_overflow_reported(caplog):
    import logging

    import radiosity_cl
    from radiosity_cl import Context
    from radiosity_cl.errors import SolutionError

    ctx = Context()
    s = radiosity_cl.load_file(SCENE)
    sol = ctx.solve(s, elements=40, seed=1, solver="jacobi")
    sol.vertex_H_indirect[3] = np.nan
    with pytest.raises(SolutionError, match="non-finite"):
        api.render(ctx, s, method="two-pass", solution=sol, spp=1, width=8, height=8)
    # overflowing radiance is kept in the image (not hidden) and reported
    for sh in s.shapes:
        if sh.is_emitter:
            sh.emission[:] = 3e38
    with caplog.at_level(logging.WARNING):
        img, _ = api.render(ctx, s, method="direct", spp=2, width=8, height=8)
    assert not np.all(np.isfinite(img))
    assert "non-finite" in caplog.text

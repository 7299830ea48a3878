"""``--denoise``: Open Image Denoise on a render, guided by its albedo and normal AOVs.

Oracles: the committed Mitsuba 3 reference of the bundled Cornell box (4096 spp, with its
per-pixel variance), against which a 4-spp `path` render must lose most of its error when
denoised (a no-op, a transposed or channel-swapped result, or an LDR filter that clips the light
all fail it); a flat field under flat guides, which any correct denoiser leaves flat. The CLI
cases check the one-line refusal without pyoidn and what an EXR keeps.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import DATA, ROOT

pytest.importorskip("pyoidn")

SCENE = ROOT / "scenes" / "cornell_box" / "scene.xml"
REF = DATA / "references" / "cornell_box_64_full.exr"


def _relmse(img, ref):
    return float(np.mean((img - ref) ** 2 / (ref**2 + 1e-2)))


def test_denoised_path_beats_noisy_against_mitsuba(ctx):
    import radiosity_cl
    from radiosity_cl.render import api, denoise
    from radiosity_cl.render.film import read_exr

    ref = np.asarray(read_exr(REF)[0], np.float64)[..., :3]
    scene = radiosity_cl.load_file(str(SCENE))
    errs, last = [], None
    for seed in (1, 2):
        img, aovs = api.render(
            ctx, scene, method="path", spp=4, width=64, height=64, seed=seed, aovs=denoise.GUIDES
        )
        clean, seconds = denoise.denoise(img, aovs)
        assert clean.shape == img.shape and clean.dtype == np.float32 and seconds > 0
        errs.append((_relmse(img, ref), _relmse(clean, ref)))
        last = clean
    e_noisy, e_clean = np.mean(errs, axis=0)
    # OIDN removes most of 4-spp noise; the ratio it reaches here is ~10x. Half an order of
    # magnitude is the claim: a filter that is not applied, or applied to a wrongly laid out
    # image, gives a ratio near or below 1.
    print(f"relMSE noisy {e_noisy:.4g} denoised {e_clean:.4g}")
    assert e_clean < e_noisy / 3, (e_noisy, e_clean)
    # the light (radiance 17 > 1) survives: an LDR filter would clip it
    lit = ref.max(axis=-1) > 2.0
    if lit.any():
        assert last[lit].mean() > 0.8 * ref[lit].mean()


def test_flat_field_stays_flat():
    from radiosity_cl.render import denoise

    rng = np.random.default_rng(3)
    img = (0.5 + 0.05 * rng.standard_normal((48, 40, 3))).astype(np.float32)
    aovs = dict(
        albedo=np.full((48, 40, 3), 0.7, np.float32),
        normal=np.tile(np.array([0, 0, 1], np.float32), (48, 40, 1)),
    )
    clean, _ = denoise.denoise(img, aovs)
    assert abs(clean.mean() - 0.5) < 0.01
    assert clean.std() < img.std() / 3


def test_refuses_missing_guides_and_nonfinite():
    from radiosity_cl.errors import RadiosityError
    from radiosity_cl.render import denoise

    img = np.ones((4, 4, 3), np.float32)
    with pytest.raises(RadiosityError, match="albedo"):
        denoise.denoise(img, {"normal": img})
    bad = img.copy()
    bad[1, 1, 0] = np.nan
    with pytest.raises(RadiosityError, match="non-finite"):
        denoise.denoise(bad, {"albedo": img, "normal": img})


def _cli(args, tmp_path, env_extra=None):
    import os

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [env_extra, str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-m", "radiosity_cl.cli", *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )


def test_cli_without_pyoidn_is_one_line_exit_2(tmp_path):
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "pyoidn.py").write_text("raise ImportError('no OIDN library here')\n")
    out = tmp_path / "x.png"
    r = _cli(["render", str(SCENE), "--denoise", "-o", str(out), "--quiet"], tmp_path, str(fake))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "pyoidn" in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()


def test_cli_exr_keeps_noisy_layer(tmp_path):
    from radiosity_cl.render.film import read_exr

    out = tmp_path / "d.exr"
    r = _cli(
        ["render", str(SCENE), "--method", "path", "--spp", "2", "--width", "24", "--height", "24"]
        + ["--denoise", "--aov", "depth", "-o", str(out), "--quiet"],
        tmp_path,
    )
    assert r.returncode == 0, r.stderr
    image, layers, meta = read_exr(out)
    # the guides that only the denoiser asked for are not kept
    assert set(layers) == {"noisy", "depth"}
    assert "Open Image Denoise" in str(meta.get("radiosity_cl.denoiser", ""))
    assert layers["noisy"].shape == image.shape and not np.array_equal(layers["noisy"], image)

"""`path` against Mitsuba 3 (scalar_rgb) rendering the same XML file.

Oracle: Mitsuba 3's own path tracer, an independent implementation. For each renderer K
independent seeds give per-pixel means and their variances; a per-pixel Welch t-test (Mitsuba's
render tests use the same idea, per-pixel z-tests against mean + variance references) must pass
on >= 99% of pixels at a per-channel alpha of 1e-3 (expected failures ~0.3% with no bias), and
the image means must agree within 1% (their standard error here is ~0.2%).
The default suite runs the direct-light comparison and the test's teeth; unbounded paths, the
materials, texture, reconstruction-filter and `direct` comparisons (~90 s, each a Mitsuba render set
of its own) run with ``-m slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA

SCENE = DATA / "render" / "cornell_small.xml"
#: the same box with plastic floor, GGX gold and Beckmann walls, a glass cube and a mirror
MATERIALS_SCENE = DATA / "render" / "materials_small.xml"
K = 8  # seeds per renderer
SPP = 128  # samples per pixel per seed


_CACHE = {}


def _cached(who, max_depth, make):
    key = (str(who), max_depth)
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


def mitsuba_images(max_depth, spp=SPP, k=K, scene=None, **params):
    mi = pytest.importorskip("mitsuba")
    try:
        mi.set_variant("scalar_rgb")
    except Exception as exc:  # pragma: no cover
        pytest.skip(f"mitsuba scalar_rgb unavailable: {exc}")
    sc = mi.load_file(str(scene or SCENE), spp=spp, max_depth=max_depth, **params)
    return np.stack([np.array(mi.render(sc, seed=1000 + i), np.float64)[..., :3] for i in range(k)])


def our_images(ctx, max_depth, spp=SPP, k=K, method="path", scene=None, **kw):
    import radiosity_cl
    from radiosity_cl.render import api

    scene = radiosity_cl.load_file(str(scene or SCENE))
    return np.stack(
        [
            api.render(ctx, scene, method=method, spp=spp, max_depth=max_depth, seed=i, **kw)[0]
            for i in range(k)
        ]
    ).astype(np.float64)


def welch_pass_fraction(a, b, alpha=1e-3):
    """Fraction of pixels whose three channels all pass a two-sided Welch t-test at alpha/3."""
    from scipy import stats

    ka, kb = len(a), len(b)
    ma, mb = a.mean(0), b.mean(0)
    va, vb = a.var(0, ddof=1) / ka, b.var(0, ddof=1) / kb
    se2 = va + vb
    const = se2 <= 1e-12 * np.maximum(ma, mb) ** 2 + 1e-30
    t = np.where(const, 0.0, (mb - ma) / np.sqrt(np.where(const, 1.0, se2)))
    dof = np.where(const, 1.0, se2**2 / np.maximum(va**2 / (ka - 1) + vb**2 / (kb - 1), 1e-300))
    p = 2 * stats.t.sf(np.abs(t), dof)
    ok_const = np.abs(ma - mb) <= 1e-4 * np.maximum(np.abs(ma), 1e-3)
    ok = np.where(const, ok_const, p > alpha / 3)
    return ok.all(-1).mean()


@pytest.mark.parametrize(
    "max_depth", [2, pytest.param(-1, marks=pytest.mark.slow)], ids=["direct_only", "unbounded"]
)
def test_path_matches_mitsuba(ctx, max_depth):
    ref = _cached("mitsuba", max_depth, lambda: mitsuba_images(max_depth))
    ours = _cached(ctx, max_depth, lambda: our_images(ctx, max_depth))
    assert ours.shape == ref.shape
    m_ref, m_ours = ref.mean(), ours.mean()
    assert abs(m_ours / m_ref - 1) < 0.01, (m_ours, m_ref)
    frac = welch_pass_fraction(ref, ours)
    assert frac >= 0.99, f"per-pixel t-test passed on only {frac:.2%} of pixels"


def test_welch_detects_a_ten_percent_bias(ctx):
    """The per-pixel test has teeth: the same images made 10% brighter fail it (a 2% bias is the
    image-mean check's job: 2% is ten standard errors of the mean here)."""
    ref = _cached("mitsuba", 2, lambda: mitsuba_images(2))
    ours = _cached(ctx, 2, lambda: our_images(ctx, 2))
    assert welch_pass_fraction(ref, ours) >= 0.99
    assert welch_pass_fraction(ref, ours * 1.10) < 0.99


@pytest.mark.slow
def test_path_matches_mitsuba_materials(ctx):
    """Glossy (GGX, Beckmann conductors), smooth plastic, glass and mirror: same checks."""
    ref = mitsuba_images(-1, scene=MATERIALS_SCENE)
    ours = our_images(ctx, -1, scene=MATERIALS_SCENE)
    assert abs(ours.mean() / ref.mean() - 1) < 0.01, (ours.mean(), ref.mean())
    frac = welch_pass_fraction(ref, ours)
    assert frac >= 0.99, f"per-pixel t-test passed on only {frac:.2%} of pixels"


@pytest.mark.slow
def test_textured_direct_matches_mitsuba(ctx):
    """Bitmap reflectance (sRGB PNG, bilinear, repeat) on the floor and back wall: the uv and
    colour conventions agree with Mitsuba's (direct light only keeps it cheap)."""
    scene = DATA / "render" / "textured_small.xml"
    ref = mitsuba_images(2, scene=scene)
    ours = our_images(ctx, 2, scene=scene)
    assert abs(ours.mean() / ref.mean() - 1) < 0.01, (ours.mean(), ref.mean())
    frac = welch_pass_fraction(ref, ours)
    assert frac >= 0.99, f"per-pixel t-test passed on only {frac:.2%} of pixels"
    # the test can fail: the texture flipped upside down is caught
    import radiosity_cl
    from radiosity_cl.render import api

    s = radiosity_cl.load_file(str(scene))
    for t in s.textures:
        t.image = np.ascontiguousarray(t.image[::-1])
    flipped = np.stack([api.render(ctx, s, method="path", spp=SPP, max_depth=2, seed=i)[0] for i in range(K)])
    assert welch_pass_fraction(ref, flipped.astype(np.float64)) < 0.99


@pytest.mark.slow
@pytest.mark.parametrize("rfilter", ["gaussian", "tent"])
def test_reconstruction_filters_match_mitsuba(ctx, rfilter):
    """Gaussian (stddev 0.5, radius 2) and tent (radius 1) film filters, splat-free on our side
    (each pixel gathers its neighbours' samples), splatted on Mitsuba's: same images. The light's
    filtered tail in the black ceiling pixels is what tells filters apart; the box-filtered image
    fails the same test."""
    import radiosity_cl
    from radiosity_cl.render import api

    ref = mitsuba_images(2, spp=64, rfilter=rfilter)
    s = radiosity_cl.load_file(str(SCENE), rfilter=rfilter)
    assert s.camera.rfilter == rfilter
    ours = np.stack([api.render(ctx, s, method="path", spp=64, max_depth=2, seed=i)[0] for i in range(K)])
    frac = welch_pass_fraction(ref, ours.astype(np.float64))
    assert frac >= 0.99, f"per-pixel t-test passed on only {frac:.2%} of pixels"
    box = np.stack(
        [
            api.render(ctx, s, method="path", spp=64, max_depth=2, seed=i, rfilter=("box", 0.5, 0.5))[0]
            for i in range(K)
        ]
    )
    assert welch_pass_fraction(ref, box.astype(np.float64)) < 0.99


@pytest.mark.slow
def test_direct_method_matches_mitsuba_single_bounce(ctx):
    """`direct` with max_depth 2 estimates exactly Mitsuba's path at max_depth 2 (emission plus
    one bounce of direct light, glossy and delta lobes included), but by a different estimator:
    shadow rays for the diffuse lobe without MIS, MIS only between shadow rays and the glossy
    continuation, delta lobes by continuation alone. Agreement checks that split."""
    ref = mitsuba_images(2, scene=MATERIALS_SCENE)
    ours = our_images(ctx, 2, method="direct", scene=MATERIALS_SCENE, shadow_rays=2)
    assert abs(ours.mean() / ref.mean() - 1) < 0.01, (ours.mean(), ref.mean())
    frac = welch_pass_fraction(ref, ours)
    assert frac >= 0.99, f"per-pixel t-test passed on only {frac:.2%} of pixels"

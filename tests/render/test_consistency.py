"""Methods against each other on the diffuse Cornell box (tests/data/render/cornell_small.xml).

1. No double counting: `two-pass` and `path` agree on the image mean within a bias bound.
   Justification of the bound: the two differ only in the indirect term (direct light is
   recomputed by the same shadow-ray code in both, checked against Lambert's formula in
   test_direct_lambert.py), so |two-pass - path| <= f_ind * e_ind, where f_ind = (path - direct)
   / path is the indirect share of the image (measured here, ~0.2) and e_ind the relative error
   of the radiosity pass's indirect irradiance. We allow e_ind = 10%: at ~450 elements constant
   elements and MC form factors (the pass reports ~6% per-element indirect error, which mostly
   averages out over an image) measured -0.5%, and published two-pass images carry a few percent.
   Double counting fails this by far: direct light counted twice gives +80%, H_direct added to
   the ambient +80%, B instead of B - E +80%, no ambient at all -20%.
2. `rushmeier` and `reichert` converge to `two-pass` on the same solution: their per-pixel error
   against a 512-spp two-pass reference falls like 1/sqrt(spp) (a factor ~2 per 4x samples; we
   require 1.5 from 1 to 4 spp, where noise dominates, then a steady fall over 16 and 64 spp)
   until the bias they share with two-pass (interpolation vs point evaluation of the same mesh
   solution; Reichert, with little noise, reaches it by ~16 spp): at 64 spp the error must be
   below 3% of the mean pixel value and the image means agree within 2%.
   The error statistic is the median absolute pixel error: the RMS is dominated by the few
   pixels that partly cover the light (radiance 17 against ~0.3), whose noise is the same in
   every method and would hide the indirect term's convergence.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA

from radiosity_cl.render import api, methods

SCENE = DATA / "render" / "cornell_small.xml"
_CACHE = {}


def scene_and_solution(ctx):
    key = id(ctx)
    if key not in _CACHE:
        import radiosity_cl

        s = radiosity_cl.load_file(str(SCENE))
        _CACHE[key] = (s, ctx.solve(s, elements=400, seed=1, solver="jacobi"))
    return _CACHE[key]


def test_two_pass_energy_matches_path(ctx):
    s, sol = scene_and_solution(ctx)
    K = 4
    path = np.array([api.render(ctx, s, method="path", spp=64, seed=k)[0].mean() for k in range(K)])
    direct = api.render(ctx, s, method="direct", spp=64, seed=9)[0].mean()
    two = np.array(
        [api.render(ctx, s, method="two-pass", spp=16, solution=sol, seed=k)[0].mean() for k in range(K)]
    )
    P, T = path.mean(), two.mean()
    se = np.sqrt(path.var(ddof=1) / K + two.var(ddof=1) / K)
    f_ind = (P - direct) / P
    assert 0.1 < f_ind < 0.4, f_ind  # the scene has a real indirect share
    bound = f_ind * 0.10 * P + 4 * se
    assert abs(T - P) <= bound, (T, P, bound)
    # what double counting would look like is far outside: adding the direct light again
    assert abs(T + direct - P) > 10 * bound


# Reichert's gathers at 1-64 spp over 24x24 pixels take ~15 s: -m slow
@pytest.mark.parametrize("method", ["rushmeier", pytest.param("reichert", marks=pytest.mark.slow)])
def test_converges_to_two_pass(ctx, method):
    s, sol = scene_and_solution(ctx)
    W = H = 24
    key = (id(ctx), "two-pass reference")  # the same reference for both methods
    if key not in _CACHE:
        _CACHE[key] = api.render(
            ctx, s, method="two-pass", spp=512, solution=sol, width=W, height=H, seed=77
        )[0]
    ref = _CACHE[key]
    err = []
    for n in (1, 4, 16, 64):
        im = api.render(ctx, s, method=method, spp=n, solution=sol, width=W, height=H, seed=5)[0]
        err.append(float(np.median(np.abs(im - ref))))
    # noise regime: 1 -> 4 spp halves the error (ratio >= 1.5); then it keeps falling towards the
    # shared bias floor, which must be small (3% of the mean pixel value at 64 spp)
    assert err[0] / err[1] >= 1.5, err
    assert err[1] > err[2] > err[3], err
    assert err[3] < 0.03 * ref.mean(), err
    im = api.render(
        ctx,
        s,
        method=method,
        spp=256 if method == "rushmeier" else 64,
        solution=sol,
        width=W,
        height=H,
        seed=6,
    )[0]
    # image means over the pixels that do not see the light (radiance 17 there: its antialiasing
    # noise, the same in every method, would dominate the mean's standard error)
    dark = ref.max(-1) < 2.0
    assert abs(im[dark].mean() / ref[dark].mean() - 1) < 0.02


# each method is a kernel variant of its own (AOVs and the materials' features): the default suite
# builds the three whose AOV bookkeeping differs most, rushmeier and reichert run with -m slow
@pytest.mark.parametrize(
    "method",
    [
        pytest.param(m, marks=pytest.mark.slow) if m in ("rushmeier", "reichert") else m
        for m in methods.names(debug=False)
    ],
)
def test_aov_components_sum_to_image(ctx, method):
    """direct + indirect + specular AOVs partition the image (each contribution lands in exactly
    one), on the materials scene where all three are non-zero for the methods that trace them."""
    import radiosity_cl

    s = radiosity_cl.load_file(str(DATA / "render" / "materials_small.xml"))
    sol = ctx.solve(s, elements=100, seed=2, solver="jacobi") if methods.get(method).needs_solution else None
    img, aov = api.render(
        ctx,
        s,
        method=method,
        spp=4,
        width=16,
        height=16,
        solution=sol,
        aovs=("direct", "indirect", "specular", "albedo"),
    )
    total = aov["direct"] + aov["indirect"] + aov["specular"]
    assert np.allclose(total, img, rtol=1e-4, atol=1e-5)
    assert aov["direct"].mean() > 0 and aov["specular"].mean() > 0
    if method != "direct":
        assert aov["indirect"].mean() > 0
    else:
        assert aov["indirect"].max() == 0
    assert aov["albedo"].max() <= 1.0

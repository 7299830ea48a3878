"""Reichert's method in closed furnaces rotated off the axes (issue 17, item 3).

Oracles, all from outside the code under test:
- a closed box is an enclosure: from any point on its inside the form factors to all its elements
  sum to 1 and every element is visible, so the gather of B = 1 over the whole box is exactly 1
  at every receiver point;
- in a closed box whose every face emits radiance L_e and reflects rho, every pixel is
  L_e / (1 - rho) (= E / (pi (1 - rho)) for emitted exitance E = pi L_e, the engine's
  convention: sol.E = pi * radiance).

The furnace is rendered two ways. "shadow rays" is the method as the renderer runs it: every
element emits, so the gather has nothing to sum and all the reflected light (B - E of the
emitters) arrives through the shadow rays (kernels/render.cl, ``light_reflected``). "gathered"
moves the emitters' reflected part into the gather (a stand-in solution whose mesh marks no
element as an emitter and whose per-vertex B - E is zero, so nothing is counted twice): then the
gather carries a fraction rho of every pixel, and any bias of its form factors shows almost
undiluted at rho = 0.99.

Tolerances come from the estimator's own spread over K independent sample passes (seeds):
- image mean: Student t over the K per-pass means, |t| <= t_{K-1}(1 - 5e-4), plus the radiosity
  pass's stated relative error bound, with the standard error bounded so that the check has
  teeth. "Within 1%" is asserted per run where the noise allows it (the gathered variant: its
  standard error is 0.004-0.07%); the shadow-ray variant's passes are heavy tailed (a run of 8
  passes without an outlier is ~1% low), so its 1% is asserted on the pooled mean of the slow
  test's 40 runs;
- per pixel: the per-pixel Student t over the same K passes, |t| > t_{K-1}(0.995) allowed at no
  more pixels than Binomial(npix, 0.01) exceeds with probability 1e-3. Unlike a bound from the
  pooled variance (5 standard errors: the noise is heavy tailed near the box's edges, where light
  sampling meets small, close triangles), a pixel's own t stays near 1 when one pass carries an
  outlier, so the count is calibrated; the slow test below measures the count over many seeds.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
from scipy import stats

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.render import api, gather
from scenes import furnace


def rotation(axis, degrees):
    """Rodrigues rotation matrix (float64 3x3) about *axis* by *degrees*."""
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    t = np.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


#: no axis of the box on a coordinate axis, angle not a round number
R_OFF = rotation([0.31, -0.52, 0.79], 37.3)

K = 8  # independent sample passes (seeds) per check
#: samples per pixel and pass: the shadow-ray variant is cheap (no gather) and noisier (its image-mean
#: standard error over K passes: median 0.29%, 20 seed sets at rho = 0.9)
SPP = {"shadow-rays": 128, "gathered": 64}
#: bound on the image-mean standard error (the check's teeth: t_7(1 - 5e-4) = 5.4 of these); the
#: shadow-ray variant's median is 0.29%, its largest of 40 seed sets 0.51%
SE_MAX = {"shadow-rays": 0.008, "gathered": 0.0015}
SIZE = 8  # image side (pixels)
ELEMENTS = 24  # 4 a face: few and large, where a form-factor rule's error is largest
ALPHA_PIX = 0.01  # per-pixel two-sided level
P_FALSE = 1e-3  # false-alarm probability of each of the two checks


def rotated_furnace(rho, R, size=SIZE):
    """tests/render/scenes.furnace with geometry and camera rotated by R about the box's centre."""
    sc = furnace(rho, 1.0, width=size, height=size)
    sc.vertices = (sc.vertices.astype(np.float64) @ np.asarray(R).T).astype(np.float32)
    M = sc.camera.to_world.copy()
    M[:3, :] = np.asarray(R) @ M[:3, :]
    sc.camera.to_world = M
    return sc


def gathered(sol):
    """The emitters' reflected part moved from the shadow rays into the gather."""
    mesh = dataclasses.replace(sol.mesh, emission=np.zeros_like(sol.mesh.emission))
    zero = np.zeros_like(sol.vertex_B_reflected)
    return dataclasses.replace(sol, mesh=mesh, vertex_B_reflected=zero, vertex_B_reflected_back=zero)


def furnace_stats(imgs, expected, bias_tol):
    """The two checks of the module docstring on renders (K, H, W, 3) of a furnace whose exact
    pixel value is *expected*: a dict with the image-mean relative error, its standard error and
    t, the per-pixel exceedance count, its allowance, and whether each check passes."""
    imgs = np.asarray(imgs, np.float64)
    assert np.allclose(imgs[..., 0], imgs[..., 2], rtol=1e-5)  # grey scene: channels equal
    rel = imgs.mean(-1) / expected  # (K, H, W), exact = 1
    k = len(rel)
    means = rel.mean(axis=(1, 2))
    err = means.mean() - 1
    se = means.std(ddof=1) / np.sqrt(k)
    t_mean = abs(err) / np.hypot(se, bias_tol)
    pix_se = np.sqrt(rel.var(0, ddof=1) / k + bias_tol**2)
    t_pix = np.abs(rel.mean(0) - 1) / pix_se
    n_out = int(np.sum(t_pix > stats.t.isf(ALPHA_PIX / 2, k - 1)))
    allow = int(stats.binom.isf(P_FALSE, rel[0].size, ALPHA_PIX))
    return {
        "err": err,
        "se": se,
        "t_mean": t_mean,
        "n_out": n_out,
        "allow": allow,
        "t_pix_max": float(t_pix.max()),
        "pix_ok": n_out <= allow,
        "mean_ok": t_mean <= stats.t.isf(P_FALSE / 2, k - 1),
    }


def render_passes(ctx, scene, sol, seeds, spp):
    return np.stack(
        [api.render(ctx, scene, method="reichert", solution=sol, seed=int(s), spp=spp)[0] for s in seeds]
    )


_SOLVED = {}


def furnace_case(ctx, rho, R):
    key = (id(ctx), rho, R is None)
    if key not in _SOLVED:
        scene = rotated_furnace(rho, np.eye(3) if R is None else R)
        _SOLVED[key] = (scene, ctx.solve(scene, elements=ELEMENTS, seed=3, solver="jacobi"))
    return _SOLVED[key]


def bias_tolerance(sol):
    """Relative error allowed for the radiosity pass (Jacobi's stated bound) and float32 sums."""
    return float(sol.stats["relative_error_bound"]) + 1e-5


CASES = [
    pytest.param(v, rho, R, id=f"{v}-{'rotated' if R is not None else 'axis'}-rho{rho}")
    for v, Rs in (("shadow-rays", (R_OFF, None)), ("gathered", (R_OFF,)))
    for R in Rs
    for rho in (0.5, 0.9, 0.99)
]


@pytest.mark.parametrize("variant,rho,R", CASES)
def test_furnace_matches_closed_form(ctx, variant, rho, R):
    scene, sol = furnace_case(ctx, rho, R)
    if variant == "gathered":
        sol = gathered(sol)
    imgs = render_passes(ctx, scene, sol, range(K), SPP[variant])
    s = furnace_stats(imgs, 1.0 / (1.0 - rho), bias_tolerance(sol))
    print(
        f"{variant} rho={rho}: image mean {s['err']:+.4%} (se {s['se']:.4%}), per-pixel |t| > crit at "
        f"{s['n_out']} of {imgs[0, ..., 0].size} (allowed {s['allow']}), max {s['t_pix_max']:.1f}"
    )
    assert s["se"] <= SE_MAX[variant], s
    assert s["mean_ok"], s
    assert s["pix_ok"], s
    if variant == "gathered":
        assert abs(s["err"]) <= 0.01, s


def closed_box_stand_in(R, elements):
    """Elements of a closed box of side 2 (rotated by R) with B = 1 and nothing emitting."""
    m = build_elements(testscenes.closed_box(size=2.0, rotation=R), elements=elements)
    mesh = types.SimpleNamespace(
        n_elements=m.n_elements,
        area=m.area,
        normal=m.normal,
        centroid=m.centroid,
        emission=np.zeros((m.n_elements, 3), np.float32),
        corners=m.corners,
        scene=m.scene,
    )
    return m, types.SimpleNamespace(
        mesh=mesh, B=np.ones((m.n_elements, 3), np.float32), E=np.zeros((m.n_elements, 3), np.float32)
    )


def points_on_elements(m, rng, n, margin=0.02):
    """*n* points on the quad elements of *m*, area-weighted, at least *margin* of an element's
    side from its edges (a float32 point within ~1e-5 of a box edge may fail the kernel's
    in-front tolerance against the adjacent face; that band is not what this test is about)."""
    assert (m.corners[:, 3] >= 0).all()
    V = m.scene.vertices.astype(np.float64)
    idx = rng.choice(m.n_elements, n, p=m.area / m.area.sum())
    c = m.corners[idx]
    u, v = rng.uniform(margin, 1 - margin, (2, n, 1))
    p0, p1, p3 = V[c[:, 0]], V[c[:, 1]], V[c[:, 3]]
    return p0 + u * (p1 - p0) + v * (p3 - p0), m.normal[idx].astype(np.float64)


@pytest.mark.parametrize("R", [None, R_OFF], ids=["axis", "rotated"])
@pytest.mark.parametrize("elements", [24, 96])
def test_gather_over_a_closed_box_sums_to_one(ctx, rng, R, elements):
    """sum_j F(x -> j) V(x, j) = 1 in an enclosure: the gather's form factors unbiased, with the
    visibility rays the renderer casts (one per pair). The centroid rule beyond near_factor = 2
    gives +1.1% (4 elements a face) and +0.66% (16) on average, up to +3% at single points."""
    m, sol = closed_box_stand_in(R, elements)
    x, n = points_on_elements(m, rng, 400)
    H = gather.gather_indirect(ctx, sol, x, n, seed=11, visibility_samples=1).astype(np.float64)
    assert np.allclose(H[:, 0], H[:, 2])
    err = H[:, 0] - 1
    print(f"{m.n_elements} elements: sum F V - 1 in [{err.min():+.2e}, {err.max():+.2e}]")
    # float32: ~2 ulp atan per edge, 4 edges per element, Kahan-summed over <= 96 elements
    assert np.abs(err).max() <= 2e-5, (err.min(), err.max())


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["shadow-rays", "gathered"])
def test_furnace_checks_are_calibrated(ctx, variant):
    """The checks of test_furnace_matches_closed_form over many independent seed sets: how often
    each fails on the (unbiased) method, and the per-pixel exceedance rate against ALPHA_PIX.
    With P_FALSE = 1e-3 per check, 2 or more failures of 40 runs has probability < 3e-3. The
    pooled mean of the 40 runs (320 passes) is within 1% of the closed form and within 4 of its
    standard errors."""
    rho, runs = 0.9, 40
    scene, sol = furnace_case(ctx, rho, R_OFF)
    if variant == "gathered":
        sol = gathered(sol)
    tol = bias_tolerance(sol)
    fails, outs, t_max, ses, errs = 0, [], [], [], []
    pooled_fails = 0  # the pooled-variance bound of tests/render/test_furnace.py, for contrast
    for r in range(runs):
        imgs = render_passes(ctx, scene, sol, 1000 * (r + 1) + np.arange(K), SPP[variant])
        s = furnace_stats(imgs, 1.0 / (1.0 - rho), tol)
        ok = s["mean_ok"] and s["pix_ok"] and s["se"] <= SE_MAX[variant]
        errs.append(s["err"])
        fails += not ok
        if not ok:
            print("fails:", s)
        outs.append(s["n_out"])
        t_max.append(s["t_pix_max"])
        ses.append(s["se"])
        lum = imgs.astype(np.float64).mean(-1) * (1 - rho)
        se_pix = np.sqrt(lum.var(0, ddof=1).mean() / K)
        pooled_fails += bool(np.any(np.abs(lum.mean(0) - 1) > 5 * se_pix + tol))
    outs = np.array(outs)
    npix = SIZE * SIZE
    rate = outs.sum() / (runs * npix)
    # the rate's own binomial band (pixels are independent: one sample per pixel per pass)
    band = ALPHA_PIX + 4 * np.sqrt(ALPHA_PIX * (1 - ALPHA_PIX) / (runs * npix))
    print(
        f"{variant}: {fails} of {runs} runs fail; per-pixel exceedance rate {rate:.4f} "
        f"(nominal {ALPHA_PIX}, band {band:.4f}), counts {np.bincount(outs).tolist()}, "
        f"max |t| {max(t_max):.1f}, image-mean se {np.median(ses):.4%} (median); "
        f"the pooled 5-se bound would fail {pooled_fails} of {runs}"
    )
    errs = np.array(errs)
    pooled_se = errs.std(ddof=1) / np.sqrt(runs)
    print(f"pooled image mean {errs.mean():+.4%} (se {pooled_se:.4%})")
    assert fails <= 1
    assert rate <= band
    assert abs(errs.mean()) <= min(0.01, 4 * np.hypot(pooled_se, tol))

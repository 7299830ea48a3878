"""The irradiance cache (``irradiance-cache``): its records against closed forms and finite
differences, its interpolation, its determinism, a furnace and the Cornell box against Mitsuba.

Oracles, none from the code under test:
- Ward's harmonic mean distance of a point under an infinite parallel plane at height h is
  1 / E_cos[cos(theta) / h] = 3 h / 2 (cosine-distributed directions); its irradiance from a
  plane of constant radiance L is pi L.
- the gradients (Ward and Heckbert 1992) against central finite differences of records computed
  with the same random numbers at displaced (and rotated) points;
- a furnace (closed box, every surface rho and emitting L_e): L = L_e / (1 - rho) everywhere;
- the Cornell box at 64 x 64 against a 4096-spp Mitsuba 3 reference with its per-pixel variance.
"""

from __future__ import annotations

import numpy as np

from radiosity_cl.geometry import raycast
from radiosity_cl.render import api, buffers, irrcache
from scenes import Builder, furnace

H_PLANE = 1.0
HALF = 400.0  # the "infinite" plane's half width: directions past it carry cos^2 < 1e-5


def plane_scene(values):
    """A point's world: a large plane at y = H_PLANE facing down; per-vertex B - E *values* (4, 3)
    at its corners (-x-z, +x-z, +x+z, -x+z)."""
    b = Builder()
    m = b.bsdf(0.5)
    y = H_PLANE
    b.quad("plane", [-HALF, y, -HALF], [HALF, y, -HALF], [HALF, y, HALF], [-HALF, y, HALF], m)
    return b.scene(), np.asarray(values, np.float32)


def make_cache(ctx, scene, vertex_values, **params):
    bvh = raycast.device_bvh(ctx, scene)
    sb = buffers.scene_buffers(ctx, scene, vertex_values=vertex_values)
    prog = ctx.program("irrcache.cl", scene=scene)
    cache = irrcache.IrradianceCache(
        ctx, prog, bvh.args, sb.args, seed=7, params=irrcache.CacheParams(**params)
    )
    return cache


def records_at(ctx, cache, points, normals):
    """New records at *points* with *normals* (each its own stream: record index 0 of a fresh cache
    gets the same random numbers wherever it is)."""
    pn = np.zeros((len(points), 2, 4), np.float32)
    pn[:, 0, :3] = points
    pn[:, 1, :3] = normals
    buf = cache._buf(pn.reshape(-1, 4))
    cache.add_records(buf, 2, np.arange(len(points), dtype=np.int32), np.asarray(points, np.float32))
    return cache.records


def test_harmonic_mean_and_irradiance_under_a_plane(ctx):
    L = 0.3
    scene, vals = plane_scene(np.full((4, 3), np.pi * L))  # (B - E) / pi = L everywhere
    cache = make_cache(ctx, scene, vals, rays=1024)
    rec = records_at(ctx, cache, [[0.0, 0.0, 0.0], [5.0, 0.5, -3.0]], [[0, 1, 0], [0, 1, 0]])
    h = np.array([H_PLANE, H_PLANE - 0.5])
    # stratified in cos^2 theta: 1/r = cos(theta)/h is smooth, the estimate is within 0.5 %
    np.testing.assert_allclose(rec[:, 1, 3], 1.5 * h, rtol=5e-3)
    np.testing.assert_allclose(rec[:, 2, :3], np.pi * L, rtol=1e-4)
    # constant radiance: no translation gradient; the rotation gradient's estimate is 0 only in
    # expectation (its -tan theta weights make horizon samples count heavily)
    assert np.abs(rec[:, 6:9, :3]).max() < 1e-4 * np.pi * L
    assert np.abs(rec[:, 3:6, :3]).max() < 0.1 * np.pi * L


def blocker_scene():
    """The plane (uniform, (B - E)/pi = (1, .5, .2)/pi) with a dark square below it, beside and
    above the point at the origin: irradiance there changes fast with position and tilt."""
    b = Builder()
    m = b.bsdf(0.5)
    b.quad("plane", [-HALF, 1, -HALF], [HALF, 1, -HALF], [HALF, 1, HALF], [-HALF, 1, HALF], m)
    b.quad("blocker", [0.3, 0.4, -0.5], [0.3, 0.4, 0.5], [1.3, 0.4, 0.5], [1.3, 0.4, -0.5], m)
    vals = np.array([[1.0, 0.5, 0.2]] * 4 + [[0.05, 0.05, 0.05]] * 4, np.float32)
    return b.scene(), vals


def test_translation_gradient_matches_finite_differences(ctx):
    scene, vals = blocker_scene()
    p0 = np.array([0.0, 0.0, 0.0])
    n = np.array([0.0, 1.0, 0.0])
    d = 0.02
    E = {}
    for name, off in (("0", 0), ("+x", d), ("-x", -d)):
        cache = make_cache(ctx, scene, vals, rays=4096)
        E[name] = records_at(ctx, cache, [p0 + [off, 0, 0]], [n])[0]
    fd = (E["+x"][2, :3] - E["-x"][2, :3]) / (2 * d)
    grad = E["0"][6:9, 0]  # d E_c / d x of each channel
    assert np.all(np.abs(fd) > 0.05), fd  # the blocker's edge is in reach: a real gradient
    np.testing.assert_allclose(grad, fd, rtol=0.15, atol=0.01 * np.abs(fd).max())


def test_rotation_gradient_matches_finite_differences(ctx):
    scene, vals = blocker_scene()
    p = np.array([[0.0, 0.0, 0.0]])
    a = 0.03
    E = {}
    for name, ang in (("0", 0.0), ("+", a), ("-", -a)):
        cache = make_cache(ctx, scene, vals, rays=4096)
        # tilt the normal about z: n = (-sin, cos, 0)
        E[name] = records_at(ctx, cache, p, [[-np.sin(ang), np.cos(ang), 0.0]])[0]
    fd = (E["+"][2, :3] - E["-"][2, :3]) / (2 * a)
    # a rotation by a about z changes E by (n0 x n) . grad_r = a (z . grad_r)
    pred = E["0"][3:6, 2]
    assert np.all(np.abs(fd) > 0.01), fd
    np.testing.assert_allclose(pred, fd, rtol=0.15, atol=0.02 * np.abs(fd).max())


def test_interpolation_with_gradients_beats_without(ctx):
    scene, vals = blocker_scene()
    n = [0.0, 1.0, 0.0]
    q = np.array([0.15, 0.0, 0.1])
    truth = records_at(ctx, make_cache(ctx, scene, vals, rays=4096), [q], [n])[0][2, :3]
    errs = {}
    for grads in (True, False):
        cache = make_cache(ctx, scene, vals, rays=4096, accuracy=0.5, gradients=grads)
        records_at(ctx, cache, [[0.0, 0.0, 0.0]], [n])
        g = np.zeros((1, 3, 4), np.float32)
        g[0, 0, :3], g[0, 0, 3], g[0, 1, :3] = q, 1.0, n
        out = cache.lookup(cache._buf(g.reshape(-1, 4)), np.array([0]))
        assert out[0, 3] > 0  # q is within the record's reach
        errs[grads] = np.abs(out[0, :3] - truth).max()
    assert errs[True] < 0.25 * errs[False], errs


def _cornell_small():
    from scenes import cornell

    return cornell(width=20, height=20)


def test_bit_identical_for_a_seed(ctx):
    scene = _cornell_small()
    sol = ctx.solve(scene, elements=60, seed=1)
    a = api.render(ctx, scene, method="irradiance-cache", spp=2, solution=sol, seed=3)[0]
    b = api.render(ctx, scene, method="irrcache", spp=2, solution=sol, seed=3)[0]
    c = api.render(ctx, scene, method="irradiance-cache", spp=2, solution=sol, seed=4)[0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


RHO, LE, K = 0.5, 1.0, 4


def test_furnace(ctx):
    scene = furnace(RHO, LE, width=8, height=8)
    sol = ctx.solve(scene, elements=96, seed=3)
    imgs = np.stack(
        [api.render(ctx, scene, method="irradiance-cache", solution=sol, seed=s, spp=64)[0] for s in range(K)]
    )
    lum = imgs.astype(np.float64).mean(-1)
    expected = LE / (1 - RHO)
    means = lum.mean(axis=(1, 2))
    se_mean = means.std(ddof=1) / np.sqrt(K)
    bias_tol = 2e-3 * expected  # the radiosity pass's tolerance (tests/render/test_furnace.py)
    assert abs(means.mean() - expected) <= 4 * se_mean + bias_tol, (means, expected)
    pix = lum.mean(0)
    se_pix = np.sqrt(lum.var(0, ddof=1).mean() / K)
    assert np.all(np.abs(pix - expected) <= 5 * se_pix + bias_tol), (pix.min(), pix.max(), se_pix)


def _exr(path):
    from radiosity_cl.bench.references import read_exr

    ch = read_exr(path)
    return np.asarray(ch["RGB"] if "RGB" in ch else next(iter(ch.values())), np.float64)


def test_cornell_box_against_mitsuba(ctx):
    """Per pixel against the 4096-spp Mitsuba reference (tests/data/references): |mean - ref| within
    4 standard errors (the seeds' spread over K renders, each with its own cache, plus the
    reference's variance) plus a bias allowance of 10 % of the pixel. The allowance is for the
    radiosity solution (250 elements), which the gather reads one bounce later: its error shows
    as smooth patches (up to ~8 % on the floor by the short box for every method that reads it:
    two-pass, rushmeier and this one), and the cache's interpolation error (Ward's accuracy 0.2).
    At least 97 % of the pixels must pass (4 seeds: a 4 sigma bound at 3 degrees of freedom leaves
    ~3 % outside by chance), more than two-pass on the same solution (the mesh it hides), and the
    image mean must be within 1.5 %."""
    from conftest import DATA, ROOT

    import radiosity_cl

    ref = _exr(DATA / "references" / "cornell_box_64_full.exr")
    var = _exr(DATA / "references" / "cornell_box_64_full.var.exr")
    scene = radiosity_cl.load_file(str(ROOT / "scenes" / "cornell_box" / "scene.xml"), width=64, height=64)
    sol = ctx.solve(scene, elements=250, seed=0)
    passed = {}
    for method in ("irradiance-cache", "two-pass"):
        imgs = np.stack(
            [api.render(ctx, scene, method=method, spp=16, solution=sol, seed=s)[0] for s in range(4)]
        ).astype(np.float64)
        mu = imgs.mean(0)
        se = np.sqrt(imgs.var(0, ddof=1) / len(imgs) + var)
        passed[method] = (np.abs(mu - ref) <= 4 * se + 0.1 * ref).all(-1).mean()
        if method == "irradiance-cache":
            assert abs(mu.mean() / ref.mean() - 1) < 0.015, mu.mean() / ref.mean()
    assert passed["irradiance-cache"] >= 0.97, passed
    assert passed["irradiance-cache"] > passed["two-pass"], passed


def test_closed_box_cover_and_apply_give_the_constant(ctx):
    """A closed box of constant B - E = c (no emitters: every gather ray reads c / pi): every
    record's E is c, the gradients vanish, and covering random wall points then applying the cache
    adds exactly w * c to every sample (the furnace of the cache itself; in the emitting furnace
    above the emitters' reflected light comes through the shadow rays instead)."""
    b = Builder()
    m = b.bsdf(0.5)
    b.quad("floor", [-1, -1, -1], [-1, -1, 1], [1, -1, 1], [1, -1, -1], m)
    b.quad("ceiling", [-1, 1, -1], [1, 1, -1], [1, 1, 1], [-1, 1, 1], m)
    b.quad("back", [-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1], m)
    b.quad("front", [-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], m)
    b.quad("left", [-1, -1, -1], [-1, 1, -1], [-1, 1, 1], [-1, -1, 1], m)
    b.quad("right", [1, -1, -1], [1, -1, 1], [1, 1, 1], [1, 1, -1], m)
    scene = b.scene()
    c = np.array([0.7, 0.4, 0.1], np.float32)
    cache = make_cache(ctx, scene, np.tile(c, (len(scene.vertices), 1)))
    cache.eye, cache.pixel_angle = np.zeros(3), 2 * np.tan(np.radians(30)) / 16  # a 16-pixel view
    rng = np.random.default_rng(5)
    P = 2000
    face = rng.integers(0, 6, P)
    axis, sign = face // 2, np.where(face % 2 == 0, -1.0, 1.0)
    pts = rng.uniform(-0.999, 0.999, (P, 3))
    pts[np.arange(P), axis] = sign
    nrm = np.zeros((P, 3))
    nrm[np.arange(P), axis] = -sign  # inwards
    g = np.zeros((P, 3, 4), np.float32)
    g[:, 0, :3], g[:, 0, 3], g[:, 1, :3] = pts, 1.0, nrm
    g[:, 2, :3] = rng.uniform(0.1, 1.0, (P, 3))  # the samples' weights w
    import pyopencl as cl

    b_g = cache._buf(g.reshape(-1, 4))
    cache.cover(b_g, g, chunk=1, width=40)
    assert len(cache.records) < P / 2  # records are shared
    np.testing.assert_allclose(
        cache.records[:, 2, :3], np.broadcast_to(c, (len(cache.records), 3)), rtol=1e-5
    )
    assert np.abs(cache.records[:, 6:9, :3]).max() < 1e-4
    samples = np.zeros((P, 4), np.float32)
    b_s = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=samples)
    cache.apply(b_g, b_s, P, 1)
    cl.enqueue_copy(ctx.queue, samples, b_s)
    ctx.queue.finish()
    # valid records share the point's face and normal: no rotation term, translation ~1e-9
    np.testing.assert_allclose(samples[:, :3], g[:, 2, :3] * c, rtol=1e-4)

"""Per-pixel check of the two-pass reconstruction against a host oracle.

`two-pass` shades the first diffuse hit with rho/pi x the radiosity mesh's indirect irradiance
H_ind, interpolated linearly over the hit triangle from per-vertex values (Cohen, Wallace 1993,
ch. 9; the ambient term of the two-pass method). On the all-diffuse Cornell box the `indirect`
AOV of the first hit is exactly that term, so it can be recomputed independently on the host:
pixel positions drawn uniformly in each pixel, camera rays from the float64 reference camera
(`Camera.generate_ray`, itself checked against Mitsuba 3), closest hits from the ray-cast API
(checked against brute force), and the interpolation in float64 numpy from the solution's
per-vertex arrays.

Tolerance: the two per-pixel means estimate the same pixel integral with independent samples:
S device samples (stratified or independent) and M host samples (independent). With sigma^2 the
within-pixel variance of the integrand (estimated from the host samples), the difference has
variance at most sigma^2 / S + sigma^2 / M (stratification only lowers the device's share), so
z = diff / sqrt(sigma^2 / S + sigma^2 / M + tau^2) is close to standard normal where the integrand
is smooth, and we use a Sidak bound for all pixels at alpha = 1e-3. tau = 1e-5 of the image's mean
value covers float32 rounding of the device's interpolation. That holds on *interior* pixels:
those whose host samples, and their 8 neighbours' samples, all land on one shape, where the
interpolated field is continuous. On silhouette pixels the integrand is Bernoulli-like (a sliver
of another surface covering 1/2000 of a pixel is found by one device sample in 3% of renders and
shifts the mean by 1/S of the jump), so the z-test does not apply there; they are held to
Popoviciu's bound instead, var <= (b - a)^2 / 4 with [a, b] the range of the host samples over
the pixel's 3x3 neighbourhood. Most pixels are interior (checked), so the test keeps its power.

Planted bugs this catches (checked when written): the interpolation weights b1/b2 swapped in
kernels/render.cl vertex_interp (up to 35% per pixel, image mean unchanged), the ambient scaled
by 0.9.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import ROOT
from scipy import stats

import radiosity_cl

SCENE = ROOT / "scenes" / "cornell_box" / "scene.xml"
W = H = 48
S = 64  # device samples per pixel
M = 1024  # host samples per pixel (cheap: ray casts only)
ALPHA = 1e-3
_CACHE = {}


def _scene_solution(ctx):
    if id(ctx) not in _CACHE:
        scene = radiosity_cl.load_file(str(SCENE))
        _CACHE[id(ctx)] = (scene, ctx.solve(scene, elements=300, seed=4, solver="jacobi"))
    return _CACHE[id(ctx)]


def _host_ambient(ctx, scene, sol, rng):
    """(H, W, M, 3) float64 samples of rho/pi * interpolated H_ind at the first hit, and the
    (H, W, M) triangle id of each sample (-1 for a miss)."""
    cam = copy.copy(scene.camera)
    cam.width, cam.height = W, H
    j, i = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    px = i[..., None] + rng.random((H, W, M))
    py = j[..., None] + rng.random((H, W, M))
    o, d = cam.generate_ray(px.ravel(), py.ravel())
    geo = sol.mesh.scene
    hit = ctx.intersect(geo, o, d, frame="render")  # generate_ray: the recentred frame
    prim = hit["prim"].astype(np.int64)
    ok = prim >= 0
    tris = np.asarray(geo.triangles, np.int64)[np.where(ok, prim, 0)]
    verts = np.asarray(geo.vertices, np.float64)
    a, b, c = (verts[tris[:, k]] for k in range(3))
    ng = np.cross(b - a, c - a)
    back = np.einsum("ij,ij->i", ng, d) > 0
    u = hit["u"].astype(np.float64)[:, None]
    v = hit["v"].astype(np.float64)[:, None]
    front_vals = np.asarray(sol.vertex_H_indirect, np.float64)
    back_vals = np.asarray(sol.vertex_H_indirect_back, np.float64)
    vals = np.where(back[:, None, None], back_vals[tris], front_vals[tris])  # (n, 3 vertices, 3)
    interp = (1 - u - v) * vals[:, 0] + u * vals[:, 1] + v * vals[:, 2]
    bsdf = np.asarray(geo.tri_bsdf())[np.where(ok, prim, 0)]
    rho = np.array([np.asarray(geo.bsdfs[k].reflectance, np.float64) for k in range(len(geo.bsdfs))])[bsdf]
    twosided = np.array([bool(geo.bsdfs[k].twosided) for k in range(len(geo.bsdfs))])[bsdf]
    seen = ok & (~back | twosided)  # the back of a one-sided surface is black
    amb = np.where(seen[:, None], rho / np.pi * interp, 0.0)
    return amb.reshape(H, W, M, 3), np.where(ok, prim, -1).reshape(H, W, M)


def _neighbourhood(a, reduce):
    """reduce() over each pixel's 3x3 neighbourhood of (H, W, ...) arrays (edges clamped)."""
    p = np.pad(a, [(1, 1), (1, 1)] + [(0, 0)] * (a.ndim - 2), mode="edge")
    stack = np.stack([p[dy : dy + a.shape[0], dx : dx + a.shape[1]] for dy in range(3) for dx in range(3)])
    return reduce(stack, axis=0)


def _z_scores(ctx, dev, samples, prims, geo):
    """Per-pixel |z| (H, W, 3) against the bound of the module docstring, and the interior mask."""
    host = samples.mean(axis=2)
    tau = 1e-5 * float(host.mean())
    shape = np.where(prims >= 0, np.asarray(geo.tri_shape)[np.maximum(prims, 0)], -1)  # (H, W, M)
    lo = _neighbourhood(shape.min(axis=2), np.min)
    hi = _neighbourhood(shape.max(axis=2), np.max)
    interior = lo == hi
    var = samples.var(axis=2, ddof=1)
    rng = _neighbourhood(samples.max(axis=2), np.max) - _neighbourhood(samples.min(axis=2), np.min)
    var = np.where(interior[..., None], var, np.maximum(var, rng * rng / 4))
    z = np.abs(dev - host) / np.sqrt(var / S + var / M + tau * tau)
    return z, host, interior


def _check(ctx, scene, sol, render_seed, host_seed):
    _, aovs = ctx.render(
        scene,
        method="two-pass",
        solution=sol,
        spp=S,
        width=W,
        height=H,
        seed=render_seed,
        aovs=("indirect",),
        rfilter=("box", 0.5, 0.5),
    )
    dev = aovs["indirect"].astype(np.float64)
    samples, prims = _host_ambient(ctx, scene, sol, np.random.default_rng(host_seed))
    z, host, interior = _z_scores(ctx, dev, samples, prims, sol.mesh.scene)
    zmax = stats.norm.isf(0.5 * (1 - (1 - ALPHA) ** (1.0 / z.size)))
    return z, zmax, dev, host, interior


def test_two_pass_ambient_matches_host_interpolation_per_pixel(ctx):
    scene, sol = _scene_solution(ctx)
    assert all(b.type == "diffuse" for b in sol.mesh.scene.bsdfs), "the oracle assumes a diffuse scene"
    z, zmax, dev, host, interior = _check(ctx, scene, sol, 11, 12)
    worst = np.unravel_index(np.argmax(z), z.shape)
    assert z.max() <= zmax, (
        f"two-pass ambient differs from the host interpolation at pixel (row, col, channel) {worst}: "
        f"device {dev[worst]:.6g}, host {host[worst]:.6g}, |z| = {z[worst]:.2f} > {zmax:.2f}"
    )
    # the test has power: most pixels are interior and the ambient is a large part of the image
    assert interior.mean() > 0.4, f"only {interior.mean():.0%} of pixels are interior"
    assert float(host.mean()) > 0.01


@pytest.mark.slow
def test_two_pass_ambient_bound_holds_over_seeds(ctx):
    """The bound is calibrated, not lucky: 20 render/host seed pairs all pass (each passes with
    probability >= 1 - 1e-3 if the bound is right)."""
    scene, sol = _scene_solution(ctx)
    fails = []
    for k in range(20):
        z, zmax, *_ = _check(ctx, scene, sol, 100 + k, 200 + k)
        if z.max() > zmax:
            fails.append((k, float(z.max())))
    assert not fails, f"seeds failing the per-pixel bound: {fails}"

"""Direct irradiance from the non-area lights on radiosity elements (the first pass's deposit).

Why: the radiosity system B = E + rho F B moves light between elements only; point, spot,
directional, constant and envmap emitters are not elements. Their light enters as a known
direct irradiance H_L per element, so B = (E + rho H_L) + rho F B: the solvers get the source
E + rho H_L in place of E (``radiosity/api.py``), while E stays the elements' own emission, so
B - E (what other surfaces reflect) and H_indirect = F (B - E) include the light these emitters put
on walls, and the render's direct-light stage recomputes their direct light at each point.

H_L of an element is the mean over ``points`` sample points, uniform by area over its triangles
(kernels/light_deposit.cl: one shadow ray per delta light, ``directions`` rays per infinite light),
back elements with the flipped normal. One-sided surfaces collect light on their front only.
"""

from __future__ import annotations

import math

import numpy as np
import pyopencl as cl

from ..device.launch import LOCAL_SIZE, padded
from ..geometry import raycast
from ..render.lights import light_records, ordered_lights

#: sample points per element and directions per point for the infinite lights
POINTS = 64
DIRECTIONS = 4


def _sample_points(mesh, points, rng):
    """(positions (N * points, 3), normals (N * points, 3)) uniform by area on each element,
    stratified: a jittered g x g grid (g^2 = points) over the unit square, whose first coordinate
    chooses the triangle by the element's area CDF and, rescaled within the triangle's share,
    with the second places the point (the uniform warp of sampling.h square_to_triangle), so the
    strata stay compact regions of the element."""
    g = max(int(round(math.sqrt(points))), 1)
    points = g * g
    sc = mesh.scene
    v = sc.vertices.astype(np.float64)
    tri = sc.triangles
    area = sc.tri_areas()
    tn = sc.tri_normals().astype(np.float64)
    N = mesh.n_elements
    start = mesh.elem_tri_start
    owner = np.repeat(np.arange(N), np.diff(start))
    ta = area[mesh.elem_tris]
    cum = np.cumsum(ta)
    base = np.r_[0.0, cum][start[:-1]]
    tot = np.maximum(np.bincount(owner, ta, N), 1e-300)
    i, j = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    u1 = (i.ravel()[None, :] + rng.random((N, points))) / g
    u2 = ((j.ravel()[None, :] + rng.random((N, points))) / g).ravel()
    target = (base[:, None] + u1 * tot[:, None]).ravel()
    k = np.searchsorted(cum, target, side="right")
    k = np.minimum(np.maximum(k, np.repeat(start[:-1], points)), np.repeat(start[1:] - 1, points))
    lo = cum[k] - ta[k]
    u1t = np.clip((target - lo) / np.maximum(ta[k], 1e-300), 0.0, 1.0)
    t = mesh.elem_tris[k]
    s = np.sqrt(u1t)
    b1, b2 = u2 * s, 1 - s
    a, b, c = v[tri[t, 0]], v[tri[t, 1]], v[tri[t, 2]]
    p = (1 - b1 - b2)[:, None] * a + b1[:, None] * b + b2[:, None] * c
    n = tn[t] * np.where(np.repeat(mesh.is_back, points), -1.0, 1.0)[:, None]
    return p, n


def _f4(a):
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out


def irradiance(ctx, mesh, seed=0, points=POINTS, directions=DIRECTIONS):
    """float64 (N, 3) irradiance H_L that the non-area lights of the mesh's scene put on each
    element, or None where the scene has none."""
    src = mesh.source_scene
    lights = ordered_lights(src)
    if not lights:
        return None
    sc = src  # the scene's own BVH answers visibility (the mesh only subdivides its surfaces)
    recs, env_data, env_cdf, _ = light_records(src, lights)
    rng = np.random.default_rng([int(seed), 0x11687])
    p, n = _sample_points(mesh, points, rng)
    mf = cl.mem_flags

    def buf(a):
        a = np.ascontiguousarray(a)
        return cl.Buffer(
            ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a if a.size else np.zeros(4, a.dtype)
        )

    pane = np.zeros((len(sc.triangles), 4), np.float32)
    tb = sc.tri_bsdf()
    for i, b in enumerate(sc.bsdfs):
        if b.type == "thindielectric":
            sel = tb == i
            pane[sel, :3] = b.specular_transmittance
            pane[sel, 3] = float(b.int_ior) / float(b.ext_ior)
    bvh = raycast.device_bvh(ctx, sc)
    prog = ctx.program("light_deposit.cl", scene=src)
    kern = cl.Kernel(prog, "light_deposit")
    M = len(p)
    out = np.zeros((M, 4), np.float32)
    ob = cl.Buffer(ctx.cl, mf.WRITE_ONLY, out.nbytes)
    args = (
        *bvh.args,
        buf(recs),
        buf(env_data),
        buf(env_cdf),
        np.int32(len(lights)),
        buf(pane),
        buf(_f4(sc.tri_normals())),
        buf(_f4(p)),
        buf(_f4(n)),
        np.int32(M),
        np.int32(directions),
        np.uint32(seed & 0xFFFFFFFF),
        ob,
    )
    rays = M * (sum(lt.is_delta for lt in lights) + directions * sum(not lt.is_delta for lt in lights))
    with ctx.launcher.host_phase("radiosity: light deposit"):
        ctx.launch("light_deposit", kern, (padded(M),), (LOCAL_SIZE,), *args, rays=rays)
        cl.enqueue_copy(ctx.queue, out, ob)
    return out[:, :3].astype(np.float64).reshape(mesh.n_elements, -1, 3).mean(1)

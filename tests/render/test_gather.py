"""The Reichert gather (radiosity_cl/render/gather.py, kernels/gather.cl) tested alone, on a
hand-made stand-in solution (types.SimpleNamespace with the solution contract), never the solver.

Oracles: a float64 numpy sum of the same point-kernel terms; Lambert's polygon formula (the float64
oracle of tests/kernels/test_lambert.py) and Howell B-3 near a shared edge; the exact visible
fraction behind a half-plane occluder by fine quadrature, with the binomial standard error of the
shadow-ray estimate; a float64 sum over 2^18 elements (and a naive float32 sum that misses it).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

from radiosity_cl.errors import RadiosityError
from radiosity_cl.render import gather
from radiosity_cl.scene.scene import Scene


def _load_lambert_oracle():
    path = Path(__file__).resolve().parent.parent / "kernels" / "test_lambert.py"
    spec = importlib.util.spec_from_file_location("_lambert_oracle", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


L = _load_lambert_oracle()


def random_squares(rng, M, half=0.05, spread=1.0):
    """M random squares (M, 4, 3), counter-clockwise about random unit normals."""
    c = rng.uniform(-spread, spread, (M, 3))
    nrm = rng.normal(size=(M, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    t1 = np.cross(nrm, rng.normal(size=(M, 3)))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(nrm, t1)
    h = np.broadcast_to(np.asarray(half, np.float64).reshape(-1, 1), (M, 1))
    return np.stack([c - h * t1 - h * t2, c + h * t1 - h * t2, c + h * t1 + h * t2, c - h * t1 + h * t2], 1)


def point_kernel_reference(sol, x, n, keep=None):
    """float64 sum_j W_j cos cos A_j / (pi r^2) from the float32 inputs (centroid rule)."""
    m = sol.mesh
    c = m.centroid.astype(np.float64)
    d = c[None] - np.asarray(x, np.float32).astype(np.float64)[:, None]
    d2 = (d * d).sum(-1)
    cr = np.einsum("pk,pmk->pm", np.asarray(n, np.float64), d)
    ce = -np.einsum("mk,pmk->pm", m.normal.astype(np.float64), d)
    F = np.where((cr > 0) & (ce > 0), cr * ce * m.area.astype(np.float64) / (np.pi * d2 * d2), 0.0)
    W = sol.B.astype(np.float64) - sol.E
    if keep is not None:
        W = W * keep[:, None]
    return F, F @ W


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture(params=[8, 16], ids=["w8", "w16"])
def width(request, monkeypatch):
    """Both vector widths of the kernel (GATHER_W)."""
    monkeypatch.setattr(gather, "WIDTH", request.param)
    return request.param


def test_unoccluded_point_kernel_matches_float64(ctx, rng, width):
    M, P = 700, 300
    polys = random_squares(rng, M)
    sol = L.stand_in_solution(polys, W=rng.uniform(0, 1, (M, 3)))
    # a few emitters: left out of the gather whatever their B
    emitters = rng.choice(M, 20, replace=False)
    sol.mesh.emission[emitters] = 5.0
    keep = np.ones(M)
    keep[emitters] = 0
    x = rng.uniform(-1.5, 1.5, (P, 3)).astype(np.float32)
    n = unit(rng.normal(size=(P, 3)))
    got = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=0.0)
    _, ref = point_kernel_reference(sol, x, n, keep)
    assert got.dtype == np.float32 and got.shape == (P, 3)
    assert (ref > 0).mean() > 0.9
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-7 * np.abs(ref).max())


def test_unoccluded_mixed_near_far_matches_float64(ctx, rng, width):
    # larger elements, so that many pairs fall inside near_factor*sqrt(A): reference uses the
    # Lambert oracle there and the point kernel elsewhere
    M, P, nf = 120, 64, 2.0
    polys = random_squares(rng, M, half=rng.uniform(0.05, 0.3, M))
    polys = polys.astype(np.float32).astype(np.float64)
    sol = L.stand_in_solution(polys, W=rng.uniform(0, 1, (M, 3)))
    x = rng.uniform(-1, 1, (P, 3)).astype(np.float32).astype(np.float64)
    n = unit(rng.normal(size=(P, 3)))
    F, _ = point_kernel_reference(sol, x, n)
    c = sol.mesh.centroid.astype(np.float64)
    dist = np.linalg.norm(c[None] - x[:, None], axis=-1)
    near = dist < nf * np.sqrt(sol.mesh.area.astype(np.float64))[None]
    height = np.einsum("pmk,mk->pm", x[:, None] - polys[None, :, 0], sol.mesh.normal.astype(np.float64))
    for i, j in zip(*np.nonzero(near)):
        F[i, j] = L.lambert_ff(x[i], n[i], polys[j]) if height[i, j] > 0 else 0.0
    assert near.sum() > 200
    # leave out receivers within float32 noise of a near element's plane or of the near/far boundary
    ok = ~np.any(near & (np.abs(height) < 1e-3), axis=1)
    ok &= ~np.any(np.abs(dist / (nf * np.sqrt(sol.mesh.area))[None] - 1) < 1e-4, axis=1)
    ref = F @ sol.B.astype(np.float64)
    got = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=nf)
    np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-4, atol=1e-6 * np.abs(ref).max())


def test_near_field_uses_lambert_not_point_kernel(ctx):
    # receiver on the floor at 1% of the wall's size from the edge it shares with a 1x1 wall:
    # the truth is Howell B-3 (two rectangles split at the foot point); the point kernel to the
    # wall's centroid is off by a large factor there (numerics.md: x0.05)
    b = 0.01
    wall = np.array([[-0.5, 0, 0], [0.5, 0, 0], [0.5, 0, 1], [-0.5, 0, 1]], np.float64)  # normal -y
    sol = L.stand_in_solution([wall])
    x, n = [[0.1, -b, 0.0]], [[0, 0, 1]]
    truth = L.howell_b3(0.6, b, 1.0) + L.howell_b3(0.4, b, 1.0)
    got = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0)[0, 0]
    point = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=0.0)[0, 0]
    assert got == pytest.approx(truth, rel=1e-4)
    assert abs(point / truth - 1) > 0.5


# {{{ visibility


def occluder_scene():
    """Element: square [-h, h]^2 at z = 3 facing down. Occluder: the half-plane x < 0 at z = 1.5
    (a large square). Receivers on z = 0 facing up: a shadow ray from x to y is blocked iff the
    midpoint's x-coordinate (x_x + y_x)/2 is negative."""
    h = 0.25
    elem = np.array([[-h, -h, 3], [-h, h, 3], [h, h, 3], [h, -h, 3]], np.float64)  # normal -z
    occ = np.array([[-20, -20, 1.5], [0, -20, 1.5], [0, 20, 1.5], [-20, 20, 1.5]], np.float64)
    verts = np.concatenate([elem, occ]).astype(np.float32)
    scene = Scene.from_triangles(verts, [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    sol = L.stand_in_solution([elem])
    sol.mesh.scene = scene
    sol.mesh.corners = np.array([[0, 1, 2, 3]], np.int32)
    return sol, elem, h


def exact_visible_fraction(x, h, gx=2000, gy=64):
    """Kernel-weighted visible fraction of the element from receivers x (P, 3), midpoint rule
    (fine across the shadow edge, which runs along y; the weight is smooth)."""
    yx = (np.arange(gx) + 0.5) / gx * 2 * h - h
    yy = (np.arange(gy) + 0.5) / gy * 2 * h - h
    out = []
    for p in x:
        dx = yx[:, None] - p[0]
        dy = yy[None, :] - p[1]
        dz = 3.0 - p[2]
        w = dz * dz / (dx * dx + dy * dy + dz * dz) ** 2  # cos_r cos_e / r^2 up to a constant
        vis = (p[0] + yx) / 2 >= 0
        out.append(w[vis].sum() / w.sum())
    return np.array(out)


# with visibility rays every pair takes Lambert's formula (gather.NEAR_FACTOR_UNOCCLUDED), so the
# unoccluded references below ask for it too (near_factor=inf)
def test_occlusion_fraction_within_binomial_error(ctx, rng):
    sol, elem, h = occluder_scene()
    P, S = 2048, 4
    x = np.stack([rng.uniform(-0.4, 0.4, P), rng.uniform(-0.3, 0.3, P), np.zeros(P)], 1).astype(np.float32)
    n = np.tile([0.0, 0.0, 1.0], (P, 1))
    free = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=np.inf)[:, 0]
    shadowed = gather.gather_indirect(ctx, sol, x, n, visibility_samples=S)[:, 0]
    v_est = shadowed / free
    v_true = exact_visible_fraction(x.astype(np.float64), h)
    assert np.all((v_est >= 0) & (v_est <= 1 + 1e-6))
    # receivers that see the whole element, or none of it, get exactly 1 or 0 (no noise)
    full, none = x[:, 0] > h + 1e-3, x[:, 0] < -h - 1e-3
    assert full.sum() > 100 and none.sum() > 100
    np.testing.assert_allclose(v_est[full], 1.0, rtol=1e-6)
    np.testing.assert_array_equal(v_est[none], 0.0)
    # the rest: the mean error against the exact fraction within 4 binomial standard errors of
    # the S-ray estimate (stratification only lowers the variance; the ratio estimator's bias is
    # O(CV(w)^2 / S) with CV(w) < 0.1 here, far below the bound)
    part = ~(full | none)
    se = np.sqrt(np.sum(v_true[part] * (1 - v_true[part]) / S)) / part.sum()
    err = np.mean(v_est[part] - v_true[part])
    assert abs(err) < 4 * se, (err, se)
    # the bound has teeth: ignoring the occluder (V = 1) would be off by many standard errors
    assert np.mean(1 - v_true[part]) > 20 * se


def test_visibility_deterministic_and_chunk_independent(ctx, rng):
    sol, elem, h = occluder_scene()
    P = 300
    x = np.stack([rng.uniform(-0.4, 0.4, P), rng.uniform(-0.3, 0.3, P), np.zeros(P)], 1).astype(np.float32)
    n = np.tile([0.0, 0.0, 1.0], (P, 1))
    a = gather.gather_indirect(ctx, sol, x, n, seed=7, visibility_samples=3)
    b = gather.gather_indirect(ctx, sol, x, n, seed=7, visibility_samples=3)
    c = gather.gather_indirect(ctx, sol, x, n, seed=8, visibility_samples=3)
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    # device-buffer API, in two chunks with point_offset: bit-identical to the one-call result
    el = gather.prepare_gather(ctx, sol)
    x4 = np.zeros((P, 4), np.float32)
    x4[:, :3] = x
    n4 = np.zeros((P, 4), np.float32)
    n4[:, :3] = n
    mf = cl.mem_flags
    out = np.empty((P, 4), np.float32)
    k = 128
    for lo, hi in ((0, k), (k, P)):
        pb = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x4[lo:hi].copy())
        nb = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=n4[lo:hi].copy())
        ob = cl.Buffer(ctx.cl, mf.WRITE_ONLY, 16 * (hi - lo))
        ev = gather.gather_indirect_device(
            ctx, el, pb, nb, hi - lo, ob, seed=7, visibility_samples=3, point_offset=lo
        )
        cl.enqueue_copy(ctx.queue, out[lo:hi], ob, wait_for=[ev])
    np.testing.assert_array_equal(out[:, :3], a)
    assert np.all(out[:, 3] == 0)
    rec = [r for r in ctx.launcher.records if r.name == "gather_visible"]
    assert rec and all(r.rays > 0 for r in rec)


def test_no_false_occlusion_at_a_shared_edge(ctx):
    # floor and wall meeting at an edge, both split into 4 x 4 elements and nothing else in the
    # scene: from receivers on the floor close to the wall, every shadow ray must get through
    # (offset_ray at both ends), so V = 1 exactly and the gather equals the unoccluded one
    k = 4
    g, gz = np.linspace(-1, 1, k + 1), np.linspace(0, 2, k + 1)
    polys = []
    for i in range(k):
        for j in range(k):
            polys.append([[g[i], g[j], 0], [g[i + 1], g[j], 0], [g[i + 1], g[j + 1], 0], [g[i], g[j + 1], 0]])
            polys.append(
                [[g[i + 1], 1, gz[j]], [g[i + 1], 1, gz[j + 1]], [g[i], 1, gz[j + 1]], [g[i], 1, gz[j]]]
            )
    polys = np.array(polys, np.float64)
    sol = L.stand_in_solution(polys)
    assert np.allclose(sol.mesh.normal[1], [0, -1, 0])
    c = np.arange(4 * len(polys)).reshape(-1, 4)
    sol.mesh.scene = Scene.from_triangles(
        polys.reshape(-1, 3), np.concatenate([c[:, [0, 1, 2]], c[:, [0, 2, 3]]])
    )
    for d in (0.1, 0.01, 0.001):
        P = 128
        x = np.stack([np.linspace(-0.9, 0.9, P), np.full(P, 1 - d), np.zeros(P)], 1).astype(np.float32)
        n = np.tile([0.0, 0.0, 1.0], (P, 1))
        free = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=np.inf)
        seen = gather.gather_indirect(ctx, sol, x, n, visibility_samples=16)
        assert np.all(free > 0.3)
        np.testing.assert_allclose(seen, free, rtol=1e-6)


def test_shadow_rays_use_each_points_shutter_time(ctx):
    # the occluder slides out of the way over the shutter (Scene.vertices_close): receivers fully
    # behind it see nothing at time 0 and the whole element at time 1
    sol, elem, h = occluder_scene()
    scene = sol.mesh.scene
    close = scene.vertices.copy()
    close[4:, 0] += 25.0
    scene.vertices_close = close
    P = 64
    x = np.stack([np.full(P, -0.5), np.zeros(P), np.zeros(P)], 1).astype(np.float32)
    n = np.tile([0.0, 0.0, 1.0], (P, 1))
    free = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=np.inf)
    times = np.where(np.arange(P) % 2 == 0, 0.0, 1.0)
    got = gather.gather_indirect(ctx, sol, x, n, visibility_samples=4, times=times)
    np.testing.assert_array_equal(got[0::2], 0.0)
    np.testing.assert_allclose(got[1::2], free[1::2], rtol=1e-6)


# }}}


# {{{ long gathers (issue 7): Kahan-compensated tile sums


def test_long_gather_matches_float64_sum(ctx, rng):
    # 2^18 small squares on a far shell, all facing the receivers near the origin: every term is
    # positive and far-field, so the only error is float32 rounding in the terms and the sum
    M, P = 1 << 18, 32
    direction = unit(rng.normal(size=(M, 3)))
    direction[:, 2] = np.abs(direction[:, 2]) + 0.05
    direction = unit(direction)
    radius = rng.uniform(20, 40, M)
    centre = direction * radius[:, None]
    nrm = -direction
    t1 = unit(np.cross(nrm, rng.normal(size=(M, 3))))
    t2 = np.cross(nrm, t1)
    s = 0.05
    polys = np.stack(
        [
            centre - s * t1 - s * t2,
            centre + s * t1 - s * t2,
            centre + s * t1 + s * t2,
            centre - s * t1 + s * t2,
        ],
        1,
    )
    sol = L.stand_in_solution(polys, W=rng.uniform(0.2, 1.0, (M, 3)))
    x = rng.uniform(-0.5, 0.5, (P, 3)).astype(np.float32)
    n = np.tile([0.0, 0.0, 1.0], (P, 1))
    got = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0)
    F, ref = point_kernel_reference(sol, x, n)
    assert np.all(F > 0)
    rel = np.abs(got.astype(np.float64) - ref) / ref
    assert rel.max() < 1e-5, rel.max()
    # the tolerance has teeth: plain sequential float32 summation of the same float32 terms misses it
    terms = (F * sol.B[:, 0].astype(np.float64)[None]).astype(np.float32)
    naive = np.cumsum(terms, axis=1, dtype=np.float32)[:, -1].astype(np.float64)
    naive_rel = np.abs(naive - ref[:, 0]) / ref[:, 0]
    assert naive_rel.max() > 1e-5, naive_rel.max()


def test_kahan_compensation_survives_the_build(ctx):
    # same build options as the gather: 1 + 2^20 * 2^-25 summed with KAHAN_ADD is exact, summed
    # plainly it never leaves 1 (each addend is below half an ulp of 1)
    prog = ctx.program("gather.cl", defines=gather.program_defines())
    out = np.zeros(4, np.float32)
    buf = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, out.nbytes)
    ctx.launch(
        "gather_kahan_probe",
        cl.Kernel(prog, "gather_kahan_probe"),
        (1,),
        (1,),
        np.int32(1 << 20),
        np.float32(2.0**-25),
        buf,
    )
    cl.enqueue_copy(ctx.queue, out, buf)
    assert out[1] == 1.0 and out[3] == 1.0
    assert out[0] == pytest.approx(1 + 2.0**-5, rel=1e-6)
    assert out[2] == pytest.approx(1 + 2.0**-5, rel=1e-6)


# }}}


def test_bad_arguments_are_refused(ctx, rng):
    sol = L.stand_in_solution(random_squares(rng, 4))
    with pytest.raises(RadiosityError, match="visibility_samples"):
        gather.gather_indirect(ctx, sol, [[0, 0, 0]], [[0, 0, 1]], visibility_samples=-1)
    with pytest.raises(RadiosityError, match="normals"):
        gather.gather_indirect(ctx, sol, [[0, 0, 0]], [[0, 0, 1], [0, 0, 1]], visibility_samples=0)
    with pytest.raises(RadiosityError, match="zero normal"):
        gather.gather_indirect(ctx, sol, [[0, 0, 0]], [[0, 0, 0]], visibility_samples=0)
    sol.B[2, 1] = np.nan
    with pytest.raises(RadiosityError, match="element 2"):
        gather.gather_indirect(ctx, sol, [[0, 0, 0]], [[0, 0, 1]], visibility_samples=0)


def test_emitters_only_and_repacking(ctx, rng):
    # a solution whose only elements are emitters gathers nothing; changing B re-packs (the
    # per-solution upload cache is keyed by the arrays' contents)
    polys = random_squares(rng, 8, spread=0.3)
    sol = L.stand_in_solution(polys)
    x = np.zeros((4, 3), np.float32) + [0, 0, -2]
    n = np.tile([0.0, 0.0, 1.0], (4, 1))
    first = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0)
    assert np.all(first > 0)
    sol.B *= 2
    np.testing.assert_allclose(
        gather.gather_indirect(ctx, sol, x, n, visibility_samples=0), 2 * first, rtol=1e-6
    )
    sol.mesh.emission[:] = 1.0
    np.testing.assert_array_equal(gather.gather_indirect(ctx, sol, x, n, visibility_samples=0), 0.0)
    np.testing.assert_array_equal(gather.gather_indirect(ctx, sol, x, n, visibility_samples=2), 0.0)

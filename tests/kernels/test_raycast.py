"""Device ray casting (kernels/bvh.h through radiosity_cl.geometry.raycast) against outside oracles.

Oracles: a brute-force float64 Moller-Trumbore over every triangle (random soups, a closed
Cornell-like box), embreex (100k rays x 100k triangles), closed meshes (a ray from inside a closed
surface must hit it: zero misses, even aimed exactly at shared edges and vertices), geometry (a ray
spawned off a surface must not re-hit its own face), and the closed-form motion of a triangle.
"""

import numpy as np
import pytest

from radiosity_cl.device.launch import LOCAL_SIZE
from radiosity_cl.geometry import raycast
from radiosity_cl.scene.scene import Scene

# {{{ helpers


def brute_force(vertices, triangles, org, dirs, tmax=np.inf):
    """Closest hit (0 < t < tmax) of each ray over every triangle, float64, edges inclusive.
    Returns t (inf on miss), prim (-1), u, v and the full (rays, tris) t matrix."""
    v = np.asarray(vertices, np.float64)
    o = np.asarray(org, np.float64)
    d = np.asarray(dirs, np.float64)
    a, b, c = v[triangles[:, 0]], v[triangles[:, 1]], v[triangles[:, 2]]
    e1, e2 = b - a, c - a
    n = len(o)
    tall = np.full((n, len(triangles)), np.inf)
    uall = np.zeros((n, len(triangles)))
    vall = np.zeros((n, len(triangles)))
    for i in range(len(triangles)):
        p = np.cross(d, e2[i])
        det = p @ e1[i]
        with np.errstate(all="ignore"):
            inv = 1.0 / det
            s = o - a[i]
            u = (s * p).sum(1) * inv
            q = np.cross(s, e1[i])
            w = (d * q).sum(1) * inv
            t = (q @ e2[i]) * inv
        ok = (det != 0) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0) & (t < tmax)
        tall[ok, i] = t[ok]
        uall[:, i] = u
        vall[:, i] = w
    prim = np.argmin(tall, axis=1)
    t = tall[np.arange(n), prim]
    miss = ~np.isfinite(t)
    prim[miss] = -1
    u = np.where(miss, 0, uall[np.arange(n), np.maximum(prim, 0)])
    w = np.where(miss, 0, vall[np.arange(n), np.maximum(prim, 0)])
    return t, prim, u, w, tall


def brute_force_one(vertices, triangles, o, d):
    """Closest hit of one ray over every triangle (vectorised over triangles), float64."""
    v = np.asarray(vertices, np.float64)
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    a, b, c = v[triangles[:, 0]], v[triangles[:, 1]], v[triangles[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = (p * e1).sum(1)
    with np.errstate(all="ignore"):
        s = o - a
        u = (s * p).sum(1) / det
        q = np.cross(s, e1)
        w = (q @ d) / det
        t = (q * e2).sum(1) / det
    ok = (det != 0) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
    if not ok.any():
        return np.inf, -1
    i = np.flatnonzero(ok)[np.argmin(t[ok])]
    return t[i], int(i)


def assert_same_hits(hit, t_ref, prim_ref, tall, dirs, extent, rel=1e-5):
    """Same triangle as the reference except exact ties (the device's triangle is also at the
    reference distance), t within *rel* relative plus the float32 rounding of the inputs
    (a few ulps of the scene's *extent*, over |dir|: matters only for hits very close to the origin)."""
    miss_ref = prim_ref < 0
    assert np.array_equal(hit["prim"] < 0, miss_ref), (
        f"{np.sum((hit['prim'] < 0) != miss_ref)} hit/miss disagreements"
    )
    h = ~miss_ref
    tol = rel * t_ref + 8 * 2.0**-24 * extent / np.linalg.norm(np.asarray(dirs, np.float64), axis=1)
    with np.errstate(invalid="ignore"):
        err = np.abs(hit["t"] - t_ref)
    assert np.all(err[h] <= tol[h]), f"t differs: worst {np.max(err[h] / tol[h]):.2f} x tolerance"
    differ = np.flatnonzero(h & (hit["prim"] != prim_ref))
    if len(differ):
        t_dev_prim = tall[differ, hit["prim"][differ]]
        assert np.all(np.abs(t_dev_prim - t_ref[differ]) <= tol[differ]), "different triangle, not a tie"
    return len(differ)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def box_mesh(lo, hi):
    """Closed axis-aligned box, 12 triangles, outward winding."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array(
        [
            [lo[0], lo[1], lo[2]],
            [hi[0], lo[1], lo[2]],
            [hi[0], hi[1], lo[2]],
            [lo[0], hi[1], lo[2]],
            [lo[0], lo[1], hi[2]],
            [hi[0], lo[1], hi[2]],
            [hi[0], hi[1], hi[2]],
            [lo[0], hi[1], hi[2]],
        ]
    )
    f = np.array(
        [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [2, 3, 7],
            [2, 7, 6],
            [1, 2, 6],
            [1, 6, 5],
            [3, 0, 4],
            [3, 4, 7],
        ]
    )
    return v, f


def cornell_like():
    """A closed Cornell-like box from arrays: the room (12 triangles), two rotated blocks, a light
    quad just under the ceiling. The room is closed, so every ray from inside hits something."""
    verts, faces = [], []

    def add(v, f):
        faces.append(np.asarray(f) + sum(len(x) for x in verts))
        verts.append(np.asarray(v, float))

    add(*box_mesh([-1, -1, -1], [1, 1, 1]))
    for centre, size, angle in (
        ([-0.35, -0.4, -0.3], [0.6, 1.2, 0.6], 0.3),
        ([0.4, -0.7, 0.35], [0.6, 0.6, 0.6], -0.3),
    ):
        v, f = box_mesh(-np.asarray(size) / 2, np.asarray(size) / 2)
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        add(v @ rot.T + centre, f)
    add(
        [[-0.25, 0.99, -0.25], [0.25, 0.99, -0.25], [0.25, 0.99, 0.25], [-0.25, 0.99, 0.25]],
        [[0, 1, 2], [0, 2, 3]],
    )
    return np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.int32)


def icosphere(subdiv=3):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdiv)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


# }}}


def test_random_soup_matches_brute_force(ctx, rng):
    n = 400
    centres = rng.uniform(-1, 1, (n, 3))
    v = (centres[:, None, :] + rng.normal(scale=0.15, size=(n, 3, 3))).reshape(-1, 3).astype(np.float32)
    f = np.arange(3 * n, dtype=np.int32).reshape(-1, 3)
    scene = Scene.from_triangles(v, f)
    m = 8000
    org = rng.uniform(-2.5, 2.5, (m, 3)).astype(np.float32)
    dirs = rng.normal(size=(m, 3)).astype(np.float32)
    hit = (
        ctx.intersect(scene, org, dirs)
        if hasattr(ctx, "intersect")
        else raycast.intersect(ctx, scene, org, dirs)
    )
    t, prim, u, w, tall = brute_force(v, f, org, dirs)
    assert (prim >= 0).sum() > m // 10
    assert_same_hits(hit, t, prim, tall, dirs, np.abs(v).max() + np.abs(org).max())
    h = prim >= 0
    np.testing.assert_allclose(hit["u"][h], u[h], atol=2e-5)
    np.testing.assert_allclose(hit["v"][h], w[h], atol=2e-5)
    assert np.all(np.isinf(hit["t"][~h])) and np.all(hit["prim"][~h] == -1)


def test_tmax_limits_hits(ctx, rng):
    v, f = cornell_like()
    scene = Scene.from_triangles(v, f)
    m = 4000
    org = rng.uniform(-0.9, 0.9, (m, 3)).astype(np.float32)
    dirs = rng.normal(size=(m, 3)).astype(np.float32)
    tmax = rng.uniform(0, 2, m).astype(np.float32)
    hit = raycast.intersect(ctx, scene, org, dirs, tmax=tmax)
    t, prim, _, _, tall = brute_force(v, f, org, dirs, tmax=tmax)
    assert 0 < (prim >= 0).sum() < m
    assert_same_hits(hit, t, prim, tall, dirs, np.abs(v).max() + np.abs(org).max())


def test_cornell_box_matches_brute_force_and_is_closed(ctx, rng):
    v, f = cornell_like()
    scene = Scene.from_triangles(v, f)
    m = 20000
    org = rng.uniform(-0.95, 0.95, (m, 3)).astype(np.float32)
    dirs = unit(rng.normal(size=(m, 3))).astype(np.float32)
    hit = raycast.intersect(ctx, scene, org, dirs)
    t, prim, _, _, tall = brute_force(v, f, org, dirs)
    inside_block = prim < 0  # origins inside a block still hit the block from inside
    assert not inside_block.any(), "brute force: every ray inside a closed room hits"
    assert_same_hits(hit, t, prim, tall, dirs, np.abs(v).max() + np.abs(org).max())


def test_occluded_agrees_with_intersect(ctx, rng):
    v, f = cornell_like()
    scene = Scene.from_triangles(v, f)
    m = 20000
    org = rng.uniform(-0.95, 0.95, (m, 3)).astype(np.float32)
    dirs = rng.normal(size=(m, 3)).astype(np.float32)
    hit = raycast.intersect(ctx, scene, org, dirs)
    t = hit["t"]
    assert np.all(np.isfinite(t))
    before = raycast.occluded(ctx, scene, org, dirs, t * np.float32(1 - 1e-4))
    after = raycast.occluded(ctx, scene, org, dirs, t * np.float32(1 + 1e-4))
    assert not before.any()
    assert after.all()
    # an open soup: occluded(inf) == hit
    n = 300
    sv = rng.uniform(-1, 1, (3 * n, 3)).astype(np.float32) * 0.3 + np.repeat(
        rng.uniform(-1, 1, (n, 3)), 3, 0
    ).astype(np.float32)
    sf = np.arange(3 * n, dtype=np.int32).reshape(-1, 3)
    soup = Scene.from_triangles(sv, sf)
    h2 = raycast.intersect(ctx, soup, org * 2, dirs)
    occ = raycast.occluded(ctx, soup, org * 2, dirs, np.inf)
    assert 0 < occ.sum() < m
    assert np.array_equal(occ, h2["prim"] >= 0)


def test_agrees_with_embreex_100k(ctx, rng):
    pytest.importorskip("embreex")
    from embreex import mesh_construction, rtcore_scene

    # a bumpy closed-ish height field of 100k triangles (224 x 224 cells x 2), rotated
    k = 224
    x, z = np.meshgrid(np.linspace(-1, 1, k + 1), np.linspace(-1, 1, k + 1))
    y = 0.1 * np.sin(7 * x) * np.cos(5 * z) + 0.02 * rng.normal(size=x.shape)
    grid = np.stack([x, y, z], -1).reshape(-1, 3) @ random_rotation(rng).T
    idx = np.arange((k + 1) * (k + 1)).reshape(k + 1, k + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    v = grid.astype(np.float32)
    assert len(f) >= 100_000
    scene = Scene.from_triangles(v, f)
    m = 100_000
    org = unit(rng.normal(size=(m, 3))) * 3
    target = rng.uniform(-1, 1, (m, 3)) * 0.9
    dirs = unit(target - org).astype(np.float32)
    org = org.astype(np.float32)
    hit = raycast.intersect(ctx, scene, org, dirs)
    es = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(es, v, f)
    ref = es.run(org, dirs, output=True)
    ref_prim = np.where(ref["geomID"] >= 0, ref["primID"], -1)
    ref_t = np.where(ref_prim >= 0, ref["tfar"], np.inf)
    hitm = ref_prim >= 0
    assert hitm.sum() > m // 4
    tol = 1e-5 * np.where(hitm, ref_t, 1.0)
    with np.errstate(invalid="ignore"):
        agree = (hit["prim"] == ref_prim) | (np.abs(hit["t"] - ref_t) <= tol)  # same triangle, or a tie
    agree &= (hit["prim"] >= 0) == hitm
    agree[hitm] &= np.abs(hit["t"][hitm] - ref_t[hitm]) <= tol[hitm]
    # embreex is not watertight (it reports some hits just outside a triangle's edge): where the two
    # disagree, an exact float64 test of every triangle decides, and it must side with the device
    bad = np.flatnonzero(~agree)
    assert len(bad) <= m * 1e-4, f"{len(bad)} disagreements with embreex"
    for j in bad:
        t_bf, prim_bf = brute_force_one(v, f, org[j], dirs[j])
        assert (hit["prim"][j] >= 0) == (prim_bf >= 0), (j, hit["prim"][j], prim_bf, ref_prim[j])
        if prim_bf >= 0:
            assert abs(hit["t"][j] - t_bf) <= 1e-5 * t_bf, (j, hit["t"][j], t_bf, ref_t[j])


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e5])
def test_watertight_edges_and_vertices(ctx, rng, scale):
    """Rays aimed exactly at shared edges (points on the float32 edge: its endpoints' midpoint
    and other float combinations) and vertices of a rotated closed mesh never slip through."""
    v64, f = icosphere(3)
    rot = random_rotation(rng)
    v = ((v64 @ rot.T) * scale).astype(np.float32)
    scene = Scene.from_triangles(v, f.astype(np.int32))
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    va, vb = v[edges[:, 0]], v[edges[:, 1]]
    targets = [v]
    for lam in (0.5, 0.25, 1 / 3, 0.9):
        targets.append((va * np.float32(1 - lam) + vb * np.float32(lam)).astype(np.float32))
    targets = np.concatenate(targets)
    for origin_kind in ("centre", "inside", "outside"):
        if origin_kind == "centre":
            org = np.zeros_like(targets)
        elif origin_kind == "inside":
            org = (rng.uniform(-0.5, 0.5, targets.shape) * scale).astype(np.float32)
        else:  # from outside, aimed through the target point
            org = (targets.astype(np.float64) * 3 + rng.uniform(-0.5, 0.5, targets.shape) * scale).astype(
                np.float32
            )
        dirs = (targets.astype(np.float64) - org).astype(np.float32)
        hit = raycast.intersect(ctx, scene, org, dirs)
        misses = int(np.sum(hit["prim"] < 0))
        assert misses == 0, f"{misses} of {len(org)} rays from {origin_kind} leaked at scale {scale}"
        occ = raycast.occluded(ctx, scene, org, dirs, np.inf)
        assert occ.all()


@pytest.mark.parametrize("where", ["centred", "far"])
def test_offset_ray_never_rehits_own_surface(ctx, rng, where):
    """Points on the faces of rotated closed boxes (|p| up to 1e5), spawned with offset_ray along
    the inward normal and shot into the box: they must hit another face of the box.
    (offset_ray steps 256 float32 ulps of |p|: ~2 units at |p| = 7e4, so a box far from the origin
    must be much larger than that to be resolvable at all; scenes are recentred at load.)"""
    cases = [(1.0, 0.0), (1e3, 0.0), (1e5 / 2, 0.0)] if where == "centred" else [(1e3, 7e4), (1e4, 8e4)]
    for half, dist in cases:
        rot = random_rotation(rng)
        bv, bf = box_mesh([-half] * 3, [half] * 3)
        shift = unit(rng.normal(size=3)) * dist
        v = (bv @ rot.T + shift).astype(np.float32)
        scene = Scene.from_triangles(v, bf.astype(np.int32))
        m = 20000
        tri = rng.integers(0, len(bf), m)
        r1, r2 = rng.random(m), rng.random(m)
        s = np.sqrt(r1)
        w0, w1, w2 = 1 - s, s * (1 - r2), s * r2
        V = v.astype(np.float64)
        p = (w0[:, None] * V[bf[tri, 0]] + w1[:, None] * V[bf[tri, 1]] + w2[:, None] * V[bf[tri, 2]]).astype(
            np.float32
        )
        ng = np.cross(V[bf[tri, 1]] - V[bf[tri, 0]], V[bf[tri, 2]] - V[bf[tri, 0]])
        n_in = -unit(ng)  # outward winding -> inward normal
        o = raycast.offset_points(ctx, p, n_in.astype(np.float32))
        # cosine-ish directions into the box
        d = unit(n_in + unit(rng.normal(size=(m, 3))) * 0.99)
        hit = raycast.intersect(ctx, scene, o, d.astype(np.float32))
        face = tri // 2  # box_mesh: triangles 2k, 2k+1 form face k (coplanar)
        assert np.all(hit["prim"] >= 0), f"{np.sum(hit['prim'] < 0)} escaped (half {half}, shift {dist})"
        rehit = np.sum(hit["prim"] // 2 == face)
        assert rehit == 0, f"{rehit} of {m} rays re-hit their own face (half {half}, shift {dist})"
        # shadow rays along the same path up to 0.9 of the way to the hit: no self-occlusion
        occ = raycast.occluded(ctx, scene, o, d.astype(np.float32), hit["t"] * np.float32(0.9))
        assert not occ.any()


def test_offset_ray_moves_off_the_point(ctx):
    p = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 3.0], [1e5, -1e5, 0.01]], np.float32)
    n = unit(np.array([[0.0, 0.0, 1.0], [1.0, 1.0, -1.0], [0.0, -1.0, 0.0]])).astype(np.float32)
    o = raycast.offset_points(ctx, p, n)
    step = (o.astype(np.float64) - p) * np.sign(n)
    assert np.all(step[n != 0] > 0), "moves along the normal in every component with n != 0"
    assert np.all((o - p)[n == 0] == 0)
    # at most 256 ulps (|p| 2^-15) away, or 2^-16 absolute near the origin (Waechter & Binder constants)
    assert np.all(np.abs(o.astype(np.float64) - p) <= np.abs(p) * 2.0**-15 + 2.0**-16)


def test_motion_blur_triangle(ctx):
    """A triangle translating by +2 in x over the shutter: a ray at x hits at time t iff the
    interpolated triangle covers x; a static triangle behind is hit otherwise."""
    v0 = np.array(
        [
            [-0.5, -0.5, 0.0],
            [0.5, -0.5, 0.0],
            [0.0, 0.5, 0.0],  # moving
            [-5, -5, 1.0],
            [5, -5, 1.0],
            [0, 5, 1.0],
        ],
        np.float32,
    )  # static backdrop
    v1 = v0.copy()
    v1[:3, 0] += 2.0
    f = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    scene = Scene.from_triangles(v0, f)
    scene.vertices_close = v1
    assert "motion" in scene.features()
    xs = np.array([0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 0.3, 0.3], np.float32)
    ts = np.array([0.0, 1.0, 0.5, 0.0, 1.0, 0.5, 0.5, 0.2, 0.8, 0.3, 0.0], np.float32)
    org = np.stack([xs, np.zeros_like(xs), np.full_like(xs, -1)], 1)
    dirs = np.tile(np.array([0, 0, 1], np.float32), (len(xs), 1))
    hit = raycast.intersect(ctx, scene, org, dirs, time=ts)
    centre = 2.0 * ts  # triangle centre x at time t; at y=0 it covers |x - c| < 0.25
    expect_moving = np.abs(xs - centre) < 0.25
    assert np.array_equal(hit["prim"] == 0, expect_moving), (hit["prim"], expect_moving)
    assert np.all(hit["prim"][~expect_moving] == 1)
    np.testing.assert_allclose(hit["t"], np.where(expect_moving, 1.0, 2.0), rtol=1e-6)
    occ = raycast.occluded(ctx, scene, org, dirs, np.full(len(xs), 1.5, np.float32), time=ts)
    assert np.array_equal(occ, expect_moving)
    # barycentrics at the interpolated position: ray through the moving triangle's vertex-0 corner region
    h = raycast.intersect(
        ctx,
        scene,
        np.array([[2.0 * 0.5 - 0.3, -0.4, -1]], np.float32),
        np.array([[0, 0, 1]], np.float32),
        time=0.5,
    )
    assert h["prim"][0] == 0
    # p = (1-u-v) v0 + u v1 + v v2 at time 0.5
    vt = v0[:3] + 0.5 * (v1[:3] - v0[:3])
    p = (1 - h["u"][0] - h["v"][0]) * vt[0] + h["u"][0] * vt[1] + h["v"][0] * vt[2]
    np.testing.assert_allclose(p[:2], [0.7, -0.4], atol=1e-5)


def test_device_bvh_cached_and_args(ctx):
    v, f = cornell_like()
    scene = Scene.from_triangles(v, f)
    a = raycast.device_bvh(ctx, scene)
    b = raycast.device_bvh(ctx, scene)
    assert a is b
    assert len(a.args) == 2 and a.nbytes > 0 and a.build_seconds >= 0


def test_empty_and_single_triangle_scenes(ctx):
    one = Scene.from_triangles(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), np.array([[0, 1, 2]]))
    h = raycast.intersect(
        ctx,
        one,
        np.array([[0.25, 0.25, -1], [0.25, 0.25, 1], [2, 2, -1]], np.float32),
        np.array([[0, 0, 1], [0, 0, -1], [0, 0, 1]], np.float32),
    )
    assert list(h["prim"]) == [0, 0, -1], "back-face hit is a hit"
    np.testing.assert_allclose(h["u"][:2], 0.25, atol=1e-6)
    np.testing.assert_allclose(h["v"][:2], 0.25, atol=1e-6)
    empty = Scene.from_triangles(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32))
    h = raycast.intersect(ctx, empty, np.zeros((3, 3), np.float32), np.ones((3, 3), np.float32))
    assert np.all(h["prim"] == -1)


def test_host_memory_buffers_and_split_devices(split_ctx, rng, monkeypatch):
    """The BVH in host memory (the huge-page path, forced on a small mesh) on a CPU split into two
    sub-devices: the kernel on each sub-device's queue gives the brute-force hits."""
    import pyopencl as cl

    monkeypatch.setattr(raycast, "_HUGE", 1 << 12)
    n = 600
    v = (
        (rng.uniform(-1, 1, (n, 1, 3)) + rng.normal(scale=0.1, size=(n, 3, 3)))
        .reshape(-1, 3)
        .astype(np.float32)
    )
    f = np.arange(3 * n, dtype=np.int32).reshape(-1, 3)
    scene = Scene.from_triangles(v, f)
    dev = raycast.device_bvh(split_ctx, scene)
    assert all(k is not None for k in dev.keep), "host-memory (USE_HOST_PTR) buffers"
    m = 4096
    org = rng.uniform(-2, 2, (m, 3)).astype(np.float32)
    dirs = rng.normal(size=(m, 3)).astype(np.float32)
    t, prim, _, _, tall = brute_force(v, f, org, dirs)
    ro, rd = raycast._pack_rays(org, dirs, None, None)
    mf = cl.mem_flags
    prog = split_ctx.program("raycast.cl", scene=scene)
    kernel = cl.Kernel(prog, "intersect_rays")
    for q in split_ctx.queues:
        b_o = cl.Buffer(split_ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=ro)
        b_d = cl.Buffer(split_ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=rd)
        b_h = cl.Buffer(split_ctx.cl, mf.WRITE_ONLY, m * 16)
        split_ctx.launch(
            "intersect_rays",
            kernel,
            (m,),
            (LOCAL_SIZE,),
            *dev.args,
            b_o,
            b_d,
            b_h,
            np.int32(m),
            queue=q,
            rays=m,
        )
        out = np.empty(m, raycast.layout.HIT)
        cl.enqueue_copy(q, out, b_h)
        q.finish()
        hit = dict(t=out["t"], prim=out["prim"])
        assert_same_hits(hit, t, prim, tall, dirs, np.abs(v).max() + np.abs(org).max())


def test_motion_soup_matches_brute_force_at_each_time(ctx, rng):
    """Moving random triangles (each vertex on its own straight path): closest hits at random shutter
    times equal a brute-force test of the triangles interpolated at that time."""
    n = 200
    v0 = (
        (rng.uniform(-1, 1, (n, 1, 3)) + rng.normal(scale=0.15, size=(n, 3, 3)))
        .reshape(-1, 3)
        .astype(np.float32)
    )
    v1 = (v0 + rng.normal(scale=0.3, size=v0.shape)).astype(np.float32)
    f = np.arange(3 * n, dtype=np.int32).reshape(-1, 3)
    scene = Scene.from_triangles(v0, f)
    scene.vertices_close = v1
    m = 3000
    org = rng.uniform(-2.5, 2.5, (m, 3)).astype(np.float32)
    dirs = rng.normal(size=(m, 3)).astype(np.float32)
    times = rng.choice(np.array([0.0, 1.0, 0.25, 0.5, 0.8], np.float32), m)
    hit = raycast.intersect(ctx, scene, org, dirs, time=times)
    for tm in np.unique(times):
        sel = times == tm
        vt = (1 - tm) * v0.astype(np.float64) + tm * v1.astype(np.float64)
        t, prim, _, _, tall = brute_force(vt, f, org[sel], dirs[sel])
        assert (prim >= 0).sum() > 0
        sub = {k: a[sel] for k, a in hit.items()}
        assert_same_hits(sub, t, prim, tall, dirs[sel], np.abs(vt).max() + np.abs(org).max())
    occ = raycast.occluded(ctx, scene, org, dirs, np.inf, time=times)
    assert np.array_equal(occ, hit["prim"] >= 0)


@pytest.mark.parametrize("builder", ["hlbvh", "sah"])
def test_mixed_sizes_match_brute_force(ctx, rng, builder, monkeypatch):
    """A bathroom-like room (walls of metres, tiny fittings of millimetres, big panels through
    it: tests/bvh_scenes.py) under both host builders: closest hits from inside the room, half
    of the rays aimed at the fittings, equal brute force up to ties; occlusion agrees."""
    from radiosity_cl.geometry import bvh
    from tests.bvh_scenes import bathroom_like

    build = bvh.build
    monkeypatch.setattr(bvh, "build", lambda *a, **k: build(*a, builder=builder, **k))
    v, f = bathroom_like(np.random.default_rng(4), fittings=6, per_fitting=300, panels=20)
    scene = Scene.from_triangles(v, f.astype(np.int32))
    m = 3000
    org = rng.uniform([-1.9, 0.1, -1.4], [1.9, 2.4, 1.4], (m, 3)).astype(np.float32)
    fit = v[f[12 + 40 :]].mean(1)  # triangle centroids of the fittings
    aim = fit[rng.integers(len(fit), size=m)] + rng.normal(0, 0.002, (m, 3))
    dirs = np.where(np.arange(m)[:, None] % 2 == 0, aim - org, rng.normal(size=(m, 3))).astype(np.float32)
    hit = raycast.intersect(ctx, scene, org, dirs, frame="render")
    t, prim, _, _, tall = brute_force(v, f, org, dirs)
    assert (prim >= 12 + 40).sum() > m // 4, "the fittings are hit"
    assert_same_hits(hit, t, prim, tall, dirs, np.abs(v).max() + np.abs(org).max())
    occ = raycast.occluded(ctx, scene, org, dirs, np.float32(0.5), frame="render")
    assert np.array_equal(occ, (t < 0.5) & (prim >= 0))


def test_rays_benchmark_compares_two_builders():
    """benchmarks/rays.py --compare REV traces this builder's tree and REV's on the same rays:
    against HEAD's own builder (identical trees) every closest hit agrees, visits too."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "rays.py"), "--smoke", "--compare", "HEAD"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if r.returncode != 0 and "not a git repository" in r.stderr:
        pytest.skip("not a git checkout")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "build speed-up" in r.stdout
    rows = [ln for ln in r.stdout.splitlines() if ln.split(" ")[0] in ("camera", "shadow", "cosine")]
    assert len(rows) == 3 and all("hits differ 0" in ln for ln in rows), r.stdout

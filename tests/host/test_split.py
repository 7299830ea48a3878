"""The cut along contact lines (radiosity_cl/geometry/split.py), checked by brute force.

Oracles (none from the code under test): points sampled densely on every true contact segment
(computed here in closed form, or by sampling the cutter's triangles against the surface's
plane) must lie in no output triangle's interior; triangle areas summed per surface; face
normals; positions of vertices against the cutting planes; T-junctions found by testing every
vertex against every edge.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import radiosity_cl
from radiosity_cl.geometry import split
from radiosity_cl.geometry.elements import build_elements

SCENE = Path(__file__).resolve().parent.parent / "data" / "scenes" / "two_rooms.xml"


def grid_floor(n, size=1.0):
    """An n x n grid of quads (2 triangles each) on z = 0, normal +z, one element per quad."""
    xs = np.linspace(-size, size, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange(V.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    T = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    el = np.r_[np.arange(n * n), np.arange(n * n)]
    return V, T, el


def add_shape(V, T, el, shape, V2, T2, el_offset):
    base = len(V)
    return (
        np.concatenate([V, V2]),
        np.concatenate([T, T2 + base]),
        np.concatenate([el, np.arange(len(T2)) + el_offset]),
        np.concatenate([shape, np.full(len(T2), shape.max() + 1)]),
    )


def wall(p0, p1, zlo, zhi):
    """A vertical rectangle over the segment p0-p1 (xy), from z = zlo to zhi (2 triangles)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    V = np.array([[*p0, zlo], [*p1, zlo], [*p1, zhi], [*p0, zhi]])
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def areas(V, T):
    P = V[T]
    return 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)


def apply(V, T, shape, el, n_el):
    res = split.split_contacts(V, T, shape, el, n_el)
    assert res is not None
    V2 = res.extend(V, T)
    return res, V2


def interior_hits(V, T, pts, eps):
    """For each point, whether it lies strictly inside some triangle of (V, T) in the z = 0 plane
    (all barycentric coordinates > eps relative)."""
    P = V[T][:, :, :2]
    a, b, c = P[:, 0], P[:, 1], P[:, 2]
    den = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    x, y = pts[:, None, 0], pts[:, None, 1]
    l1 = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / den
    l2 = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / den
    l3 = 1 - l1 - l2
    return ((l1 > eps) & (l2 > eps) & (l3 > eps)).any(1)


def t_junctions(V, T, tol):
    """Vertices lying strictly inside an edge of another triangle (same positions excluded)."""
    E = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    a, b = V[E[:, 0]], V[E[:, 1]]
    d = b - a
    L2 = (d * d).sum(1)
    used = np.unique(T)
    p = V[used]
    u = ((p[:, None] - a[None]) * d[None]).sum(2) / L2[None]
    q = a[None] + u[..., None] * d[None]
    dist = np.linalg.norm(q - p[:, None], axis=2)
    L = np.sqrt(L2)[None]
    return int(((dist < tol) & (u * L > tol) & ((1 - u) * L > tol)).sum())


def test_piercing_wall_across_a_grid():
    V, T, el = grid_floor(4)
    shape = np.zeros(len(T), np.int64)
    Vw, Tw = wall([-1.3, -0.77], [1.2, 0.61], -0.5, 0.5)  # oblique, through the whole floor
    V, T, el, shape = add_shape(V, T, el, shape, Vw, Tw, 16)
    res, V2 = apply(V, T, shape, el, 18)
    T2, sh2 = res.triangles, shape[res.tri_parent]
    # area per surface and normals are unchanged
    for s in (0, 1):
        a_in = areas(V, T[shape == s]).sum()
        assert abs(areas(V2, T2[sh2 == s]).sum() - a_in) < 1e-6 * a_in
    n_in = np.cross(*(V[T][:, k] - V[T][:, 0] for k in (1, 2)))[res.tri_parent]
    n_out = np.cross(*(V2[T2][:, k] - V2[T2][:, 0] for k in (1, 2)))
    cosang = (n_in * n_out).sum(1) / np.linalg.norm(n_in, axis=1) / np.linalg.norm(n_out, axis=1)
    assert cosang.min() > 1 - 1e-9
    # no floor triangle reaches across the wall's plane; the wall is cut at the floor
    wn = np.cross(Vw[1] - Vw[0], Vw[3] - Vw[0])
    wn /= np.linalg.norm(wn)
    d = (V2[T2[sh2 == 0]] - Vw[0]) @ wn
    assert not ((d.max(1) > 1e-9) & (d.min(1) < -1e-9)).any()
    z = V2[T2[sh2 == 1]][:, :, 2]
    assert not ((z.max(1) > 1e-9) & (z.min(1) < -1e-9)).any()
    # no vertex and no element is shared by floor triangles on both sides
    side = np.sign((V2[T2].mean(1) - Vw[0]) @ wn)
    floor = np.flatnonzero(sh2 == 0)
    for v in np.unique(T2[floor]):
        tv = floor[(T2[floor] == v).any(1)]
        assert len(set(side[tv])) == 1, v
    te = res.tri_element
    for e in np.unique(te[floor]):
        assert len(set(side[floor[te[floor] == e]])) == 1, e
    # the floor stays conforming: no T-junctions
    assert t_junctions(V2, T2[floor], 1e-9) == 0
    assert res.stats["triangles_cut"] > 0 and res.stats["elements_split"] > 0


@pytest.mark.parametrize("seed", range(6))
def test_boxes_standing_on_a_floor(seed):
    """Random boxes (4 walls each, standing exactly on z = 0, partly off the floor's edge):
    densely sampled points of their footprints' sides lie in no floor triangle's interior, no
    floor vertex on a footprint side is shared across it, area is kept, no T-junctions."""
    rng = np.random.default_rng(seed)
    V, T, el = grid_floor(int(rng.integers(2, 6)))
    shape = np.zeros(len(T), np.int64)
    n_el = int(el.max()) + 1
    sides = []
    for _ in range(3):
        c = rng.uniform(-1.1, 1.1, 2)
        h = rng.uniform(0.05, 0.4, 2)
        ang = rng.uniform(0, np.pi)
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        q = c + (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * h) @ R.T
        for k in range(4):
            Vw, Tw = wall(q[k], q[(k + 1) % 4], 0.0, 0.3)
            V, T, el, shape = add_shape(V, T, el, shape, Vw, Tw, n_el)
            n_el += 2
            sides.append((q[k], q[(k + 1) % 4]))
    res, V2 = apply(V, T, shape, el, n_el)
    T2, sh2 = res.triangles, shape[res.tri_parent]
    floor = np.flatnonzero(sh2 == 0)
    Tf = T2[floor]
    a0 = areas(V, T[shape == 0]).sum()
    assert abs(areas(V2, Tf).sum() - a0) < 1e-6 * a0
    u = np.linspace(0, 1, 401)
    pts = np.concatenate([p + u[:, None] * (q - p) for p, q in sides])
    assert not interior_hits(V2, Tf, pts, 1e-7).any()
    assert t_junctions(V2, Tf, 1e-9) == 0
    # a floor vertex strictly inside a footprint side (not at its ends) has all its triangles
    # on one side of that side's line
    cen = V2[Tf].mean(1)[:, :2]
    for p, q in sides:
        d = q - p
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        for v in np.unique(Tf):
            x = V2[v, :2]
            t = (x - p) @ d / (d @ d)
            if abs((x - p) @ nrm) < 1e-9 and 1e-6 < t < 1 - 1e-6:
                tv = (Tf == v).any(1)
                s = np.sign((cen[tv] - p) @ nrm)
                # triangles of v on the line itself (none: their centroids are off it)
                assert len(set(s)) == 1, (seed, v)


def test_no_contact_returns_none():
    V, T, el = grid_floor(2)
    shape = np.zeros(len(T), np.int64)
    # a rug on the floor (coplanar) and a box floating above it
    Vr = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]])
    V, T, el, shape = add_shape(V, T, el, shape, Vr, np.array([[0, 1, 2], [0, 2, 3]]), 4)
    Vw, Tw = wall([0, 0], [0.5, 0.2], 0.1, 0.5)
    V, T, el, shape = add_shape(V, T, el, shape, Vw, Tw, 6)
    assert split.split_contacts(V, T, shape, el, 8) is None


def test_walls_meeting_at_edges_are_unchanged():
    """A box's faces meet along their boundary edges (the Cornell box's walls): nothing to cut."""
    V, T, el = grid_floor(3)
    shape = np.zeros(len(T), np.int64)
    Vw, Tw = wall([-1, -1], [1, -1], 0, 1)
    V, T, el, shape = add_shape(V, T, el, shape, Vw, Tw, 9)
    Vw, Tw = wall([-1, 1], [-1, -1], 0, 1)
    V, T, el, shape = add_shape(V, T, el, shape, Vw, Tw, 11)
    assert split.split_contacts(V, T, shape, el, 13) is None


@pytest.mark.parametrize("wall_x", ["0", "0.1234", "-0.77"])
@pytest.mark.parametrize("elements", [100, 400])
def test_two_rooms_mesh(wall_x, elements):
    """The leak scene: no element and no vertex of the floor, ceiling, back and front wall spans
    the partition; the element budget is kept (within 10% of the mesh without the cut)."""
    s = radiosity_cl.load_file(str(SCENE), wall_x=wall_x)
    m = build_elements(s, elements=elements)
    m0 = build_elements(s, elements=elements, follow_contacts=False)
    assert m.n_elements <= 1.10 * m0.n_elements
    sc = m.scene
    ids = [i for i, sh in enumerate(sc.shapes) if sh.id in ("floor", "ceiling", "back", "front")]
    x0 = float(wall_x) - float(s.offset[0])
    P = sc.vertices[sc.triangles].astype(np.float64)
    side = np.sign(P.mean(1)[:, 0] - x0)
    onwall = np.isin(sc.tri_shape, ids)
    tris = np.flatnonzero(onwall)
    assert (np.abs(P[tris].mean(1)[:, 0] - x0) > 1e-6).all()
    e = m.tri_element[tris]
    for el in np.unique(e):
        assert len(set(side[tris[e == el]])) == 1
    v = sc.triangles[tris]
    side_of_v = {}
    for t, row in zip(tris, v):
        for x in row:
            side_of_v.setdefault(int(x), set()).add(side[t])
    assert all(len(x) == 1 for x in side_of_v.values())
    # area per shape kept
    A0 = np.bincount(s.tri_shape, s.tri_areas().astype(np.float64))
    A1 = np.bincount(sc.tri_shape, sc.tri_areas().astype(np.float64))
    assert np.allclose(A0, A1, rtol=1e-5)
    # the unsplit mesh does span the wall (the test scene exercises the cut)
    sc0 = m0.scene
    side0 = np.sign(sc0.vertices[sc0.triangles].astype(np.float64).mean(1)[:, 0] - x0)
    t0 = np.flatnonzero(np.isin(sc0.tri_shape, ids))
    v0 = {}
    for t, row in zip(t0, sc0.triangles[t0]):
        for x in row:
            v0.setdefault(int(x), set()).add(side0[t])
    assert any(len(x) > 1 for x in v0.values())


@pytest.mark.parametrize("seed", range(3))
def test_candidate_pairs_match_brute_force(seed):
    """The BVH self-descent finds exactly the box-overlapping pairs of different shapes (boxes of
    very different sizes and flat ones, as big walls and small fittings)."""
    rng = np.random.default_rng(seed)
    n = 1500
    c = rng.uniform(-10, 10, (n, 3))
    size = np.exp(rng.uniform(np.log(0.01), np.log(8), (n, 3)))
    size[rng.random(n) < 0.3, rng.integers(0, 3)] = 0.0  # flat boxes
    lo, hi = c - size / 2, c + size / 2
    shape = rng.integers(0, 12, n)
    a, b = split._candidate_pairs(lo, hi, shape)
    ov = ((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None])).all(2) & (shape[:, None] != shape[None])
    i, j = np.nonzero(np.triu(ov, 1))
    assert len(a) == len(set(zip(a.tolist(), b.tolist())))
    assert set(zip(a.tolist(), b.tolist())) == set(zip(i.tolist(), j.tolist()))


def test_candidate_pairs_of_boxes_that_just_touch():
    """Boxes that share a face exactly (hi of one == lo of the next, at values float32 cannot
    hold) pair up; boxes one float64 ulp apart do not (the float32 prefilter sees them equal,
    the exact test must part them). Brute force in float64 is the oracle."""
    rng = np.random.default_rng(5)
    n = 800
    x = np.cumsum(rng.uniform(0.05, 0.3, n + 1)) + 0.1  # box k: [x_k, x_k+1] on the x axis
    lo, hi = np.zeros((n, 3)), np.ones((n, 3))  # one row of boxes: the other axes overlap
    lo[:, 0], hi[:, 0] = x[:-1], x[1:]
    gap = rng.random(n) < 0.3  # these start one ulp after the previous box ends
    lo[gap, 0] = np.nextafter(x[:-1][gap], np.inf)
    shape = np.arange(n) % 5
    a, b = split._candidate_pairs(lo, hi, shape)
    ov = ((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None])).all(2) & (shape[:, None] != shape[None])
    i, j = np.nonzero(np.triu(ov, 1))
    assert (j == i + 1).all() and len(i) == n - 1 - gap[1:].sum()
    assert set(zip(a.tolist(), b.tolist())) == set(zip(i.tolist(), j.tolist()))


def test_cluster_parts_across_a_wall_are_separate():
    """A floor that is one cluster element, and apart from it two loose tiles (one per side):
    the cut gives one element per side of the wall (the loose tiles join one of them), not one
    per part."""
    V, T, el = grid_floor(4)
    el[:] = 0
    shape = np.zeros(len(T), np.int64)
    for x0 in (-3.0, 3.0):  # loose tiles of the same floor shape and cluster
        Vt = np.array([[x0, 0, 0], [x0 + 0.2, 0, 0], [x0 + 0.2, 0.2, 0]])
        V, T = np.concatenate([V, Vt]), np.concatenate([T, np.arange(3)[None] + len(V)])
        el, shape = np.r_[el, 0], np.r_[shape, 0]
    Vw, Tw = wall([0.1, -1.5], [0.1, 1.5], -0.5, 0.5)
    V, T, el, shape = add_shape(V, T, el, shape, Vw, Tw, 1)
    res = split.split_contacts(V, T, shape, el, 3, cluster_element=np.array([True, False, False]))
    floor = np.flatnonzero(shape[res.tri_parent] == 0)
    V2 = res.extend(V, T)
    side = np.sign(V2[res.triangles[floor]].mean(1)[:, 0] - 0.1)
    near = np.abs(V2[res.triangles[floor]].mean(1)[:, 0]) < 2
    els = res.tri_element[floor]
    assert len(np.unique(els)) == 2
    for e in np.unique(els):
        assert len(set(side[near & (els == e)])) == 1


def random_boxes(rng, n, n_shapes=12, extent=10.0):
    c = rng.uniform(-extent, extent, (n, 3))
    size = np.exp(rng.uniform(np.log(0.01), np.log(8), (n, 3)))
    size[rng.random(n) < 0.3, rng.integers(0, 3)] = 0.0  # flat boxes
    return c - size / 2, c + size / 2, np.sort(rng.integers(0, n_shapes, n))


@pytest.mark.parametrize("n", [4, 40, 700, 1500])
def test_traversal_order_restores_the_descents_order(n):
    """The descent's pairs, shuffled, are put back in exactly the descent's order (the order the
    cut depends on) by the closed-form key of :func:`split._traversal_order`."""
    rng = np.random.default_rng(n)
    lo, hi, shape = random_boxes(rng, n, 3, 0.1) if n < 50 else random_boxes(rng, n)
    if n < 50:
        shape = np.arange(n)  # n = 4: the root is the only leaf
    a, b = split._candidate_pairs(lo, hi, shape)
    assert len(a) > 0
    o = rng.permutation(len(a))
    a2, b2 = split._traversal_order(lo, hi, a[o], b[o])
    assert np.array_equal(a2, a) and np.array_equal(b2, b)


@pytest.mark.parametrize("seed", range(3))
def test_cached_pairs_match_a_full_search(seed):
    """Pairs searched again only for the shapes that changed since the cached call (as between
    the budget's rebuilds: some shapes re-meshed, with other triangle counts, the others the same)
    equal the full search's, pair for pair and in the same order; and the full search's set is
    the brute-force one."""
    rng = np.random.default_rng(seed)
    n_sh = 12

    def soup(counts, rng):
        P = np.concatenate([rng.uniform(-10, 10, (1, 1, 3)) + rng.uniform(-3, 3, (k, 3, 3)) for k in counts])
        return P, np.repeat(np.arange(n_sh), counts)

    counts = rng.integers(20, 200, n_sh)
    P, shape = soup(counts, rng)
    cache = {}
    tol = 1e-3
    lo, hi = P.min(1) - tol, P.max(1) + tol
    a, b = split._pairs(lo, hi, shape, P, tol, cache)
    assert np.array_equal(a, split._candidate_pairs(lo, hi, shape)[0])
    for _ in range(2):
        changed = rng.random(n_sh) < 0.4
        counts2 = np.where(changed, rng.integers(20, 200, n_sh), counts)
        P2, shape2 = soup(counts2, rng)
        keep = ~changed[shape2]
        P2[keep] = P[~changed[shape]]  # unchanged shapes: the same triangles
        lo, hi = P2.min(1) - tol, P2.max(1) + tol
        a, b = split._pairs(lo, hi, shape2, P2, tol, cache)
        a0, b0 = split._candidate_pairs(lo, hi, shape2)
        assert np.array_equal(a, a0) and np.array_equal(b, b0)
        ov = ((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None])).all(2)
        ov &= shape2[:, None] != shape2[None]
        i, j = np.nonzero(np.triu(ov, 1))
        assert set(zip(a.tolist(), b.tolist())) == set(zip(i.tolist(), j.tolist()))
        P, shape, counts = P2, shape2, counts2


def test_split_with_the_cache_equals_without():
    """The two-room scene meshed at two element sizes (as the budget's rebuilds do): the second
    cut with the contact cache of the first gives the same mesh as without it."""
    from radiosity_cl.geometry import elements as el

    s = radiosity_cl.load_file(str(SCENE), wall_x="0.1234")
    a = el._target_area(s, 300, None)
    cache = {}
    el._build_elements(s, a, True, cache)
    m1 = el._build_elements(s, a * 1.3, True, cache)
    m0 = el._build_elements(s, a * 1.3, True, None)
    assert m1.split_stats is not None and "pairs" in cache
    assert np.array_equal(m1.scene.triangles, m0.scene.triangles)
    assert np.array_equal(m1.scene.vertices, m0.scene.vertices)
    assert np.array_equal(m1.tri_element, m0.tri_element)
    assert np.array_equal(m1.corners, m0.corners)


@pytest.mark.parametrize("width_tol", [1.5, 2.5, 4.0])
@pytest.mark.parametrize("x_wall", [0.7, 2.2])
def test_sliver_cut_keeps_its_area(width_tol, x_wall):
    """A floor of two sliver triangles (width a few times the cut's tolerance) pierced by a
    wall: in a sliver every edge point lies within the tolerance of two edges, and must be
    inserted on its own edge only; inserted on both, the ring folds over itself, a piece turns
    over and area is lost. Oracle: the floor's area and orientation."""
    L = 3.0
    # the cut's tolerance is REL_TOL times the bounding box diagonal (x 0..3, y, z -0.5..0.5)
    w = width_tol * split.REL_TOL * np.sqrt(L * L + 2.0)
    V = np.array([[0, 0, 0], [L, 0, 0], [L, w, 0], [0, w, 0]], float)
    T = np.array([[0, 1, 2], [0, 2, 3]])
    V, T, el, shape = add_shape(
        V,
        T,
        np.zeros(2, np.int64),
        np.zeros(2, np.int64),
        *wall([x_wall, -0.5], [x_wall + 0.01, 0.5], -0.5, 0.5),
        1,
    )
    res, V2 = apply(V, T, shape, el, 3)
    floor = res.triangles[shape[res.tri_parent] == 0]
    a0 = areas(V, T[:2]).sum()
    assert abs(areas(V2, floor).sum() - a0) < 1e-9 * a0
    P = V2[floor]
    assert (np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 2] > 0).all()


def test_common_edge_of_every_pair_of_point_kinds():
    """_common_edge against its definition on sets: corner k lies on edges k - 1 and k, an edge
    point on its edge, an interior point on none; the common edge when exactly one is shared."""
    pts = [(("v", 10 + k, k), None, None, None) for k in range(3)]
    pts += [(("e", 1, 2, 0), None, None, e) for e in range(3)]
    pts += [(None, None, None, e) for e in (0, 1, 2, None)]

    def edges(p):
        if isinstance(p[0], tuple) and p[0][0] == "v":
            return {p[0][2], (p[0][2] + 2) % 3}
        return set() if p[3] is None else {p[3]}

    for p in pts:
        for q in pts:
            common = edges(p) & edges(q)
            assert split._common_edge(p, q) == (next(iter(common)) if len(common) == 1 else None)

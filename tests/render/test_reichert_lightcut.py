"""The lightcut through the element tree (radiosity_cl/render/lightcut.py, kernels/lightcut.h).

Oracles, from outside the code under test:
- the bound of a node must exceed Phi_k cos_x cos_y / (pi r^2) at every point y of every leaf in it,
  with the leaf's own normal (float64 numpy geometry at random points, random receivers, random nodes);
  the bound over a box of receivers must exceed it for every receiver in the box with a normal in
  the cone. Everything a cut sums (a cluster's estimate, a leaf's exact term) lies below that;
- a cut refined to the leaves is the full gather: the same terms, the same rays (Philox keys);
- the cut's error against that full sum, on the Cornell box at the renderer's gather points.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.render import api, gather, lightcut


def leaf_points(tree, slots, rng):
    """A uniform random point on each leaf slot's polygon (float64), and its normal."""
    li = tree.order[slots]
    c = tree.leaves.corners[li].astype(np.float64)
    a1 = np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
    a2 = np.linalg.norm(np.cross(c[:, 2] - c[:, 0], c[:, 3] - c[:, 0]), axis=1)
    second = rng.uniform(size=len(li)) * (a1 + a2) >= a1
    p1 = np.where(second[:, None], c[:, 2], c[:, 1])
    p2 = np.where(second[:, None], c[:, 3], c[:, 2])
    u, v = rng.uniform(size=(2, len(li), 1))
    su = np.sqrt(u)
    return (1 - su) * c[:, 0] + su * (1 - v) * p1 + su * v * p2, tree.leaves.normal[li].astype(np.float64)


def sample_leaves_of(tree, nodes, m, rng):
    """*m* leaf slots of each node, uniform among its non-empty leaves: (len(nodes), m)."""
    L, depth = tree.L, tree.depth
    lv = depth - np.floor(np.log2(nodes)).astype(int)  # levels below each node
    first = (nodes << lv) - L
    count = 1 << lv
    out = np.empty((len(nodes), m), np.int64)
    for i in range(len(nodes)):
        slots = np.arange(first[i], first[i] + count[i])
        slots = slots[tree.order[slots] >= 0]
        out[i] = rng.choice(slots, m)
    return out


def kernel_g(x, n, y, ny):
    d = y - x
    d2 = np.einsum("...i,...i", d, d)
    cr = np.einsum("...i,...i", n, d) / np.sqrt(d2)
    ce = -np.einsum("...i,...i", ny, d) / np.sqrt(d2)
    return np.where((cr > 0) & (ce > 0), cr * ce / (np.pi * d2), 0.0)


_SOLVED = {}


def cornell(ctx):
    if id(ctx) not in _SOLVED:
        from pathlib import Path

        import radiosity_cl as rc

        scene = rc.load_file(Path(__file__).resolve().parents[2] / "scenes" / "cornell_box" / "scene.xml")
        _SOLVED[id(ctx)] = (scene, ctx.solve(scene, elements=400, seed=1))
    return _SOLVED[id(ctx)]


def receivers(sol, rng, n):
    m = sol.mesh
    ids = rng.choice(m.n_elements, n, p=m.area / m.area.sum())
    return m.centroid[ids].astype(np.float64) + 1e-3 * m.normal[ids], m.normal[ids].astype(np.float64)


def test_bound_exceeds_every_point_of_the_node(ctx, rng):
    scene, sol = cornell(ctx)
    tree = lightcut.prepare_lightcut(ctx, sol)
    n_pairs, m = 3000, 24
    x, nx = receivers(sol, rng, n_pairs)
    nodes = rng.integers(1, tree.L, n_pairs)  # internal nodes, every level
    nodes = nodes[tree.nodes[0, nodes, 3] > 0][:n_pairs]
    x, nx = x[: len(nodes)], nx[: len(nodes)]
    # a box of receivers around each x (half side up to 1/20 of the scene) and a cone about its normal
    half = rng.uniform(0, 28, (len(nodes), 1)) * rng.integers(0, 2, (len(nodes), 1))
    theta = rng.uniform(0, 0.3, len(nodes))
    b, bb = lightcut.bound_probe(ctx, sol, x, nx, nodes, x - half, x + half, np.cos(theta))
    phi = tree.nodes[0, nodes, 3].astype(np.float64)
    slots = sample_leaves_of(tree, nodes, m, rng)
    y, ny = leaf_points(tree, slots.reshape(-1), rng)
    y, ny = y.reshape(len(nodes), m, 3), ny.reshape(len(nodes), m, 3)
    worst = (phi[:, None] * kernel_g(x[:, None], nx[:, None], y, ny)).max(axis=1)
    finite = np.isfinite(b)
    print(
        f"{len(nodes)} pairs: bound/point max {np.median(b[finite] / np.maximum(worst[finite], 1e-30)):.1f}x "
        f"median, {np.mean(~finite):.1%} infinite, {np.mean(b == 0):.1%} zero"
    )
    assert np.all(worst <= b * (1 + 1e-4) + 1e-12), np.flatnonzero(worst > b * (1 + 1e-4) + 1e-12)[:10]
    # receivers anywhere in the box, normals anywhere in the cone
    u = rng.uniform(-1, 1, (len(nodes), 3)) * half
    axis2 = np.cross(nx, rng.normal(size=(len(nodes), 3)))
    axis2 /= np.linalg.norm(axis2, axis=1, keepdims=True)
    t = rng.uniform(0, 1, (len(nodes), 1)) * theta[:, None]
    n2 = np.cos(t) * nx + np.sin(t) * np.cross(axis2, nx)
    worst_box = (phi[:, None] * kernel_g((x + u)[:, None], n2[:, None], y, ny)).max(axis=1)
    assert np.all(worst_box <= bb * (1 + 1e-4) + 1e-12), np.flatnonzero(worst_box > bb * (1 + 1e-4) + 1e-12)[
        :10
    ]


def closed_box(R, elements, rng):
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
    B = rng.uniform(0.2, 1.0, (m.n_elements, 3)).astype(np.float32)
    sol = types.SimpleNamespace(mesh=mesh, B=B, E=np.zeros_like(B))
    ids = rng.choice(m.n_elements, 300, p=m.area / m.area.sum())
    c = m.corners[ids]
    V = m.scene.vertices.astype(np.float64)
    u, v = rng.uniform(0.05, 0.95, (2, len(ids), 1))
    x = V[c[:, 0]] + u * (V[c[:, 1]] - V[c[:, 0]]) + v * (V[c[:, 3]] - V[c[:, 0]])
    return sol, x, m.normal[ids].astype(np.float64)


@pytest.mark.parametrize("samples", [0, 1])
def test_cut_to_the_leaves_is_the_full_gather(ctx, rng, monkeypatch, samples):
    """threshold 0 refines every node with a positive bound: the cut is then a partition of the leaves
    that contribute, each term exactly the full gather's (Lambert's formula; the same rays)."""
    from scipy.spatial.transform import Rotation

    sol, x, n = closed_box(Rotation.random(random_state=3).as_matrix(), 96, rng)
    monkeypatch.setattr(lightcut, "MAX_CUT", 256)
    full = gather.gather_indirect(ctx, sol, x, n, seed=9, visibility_samples=samples, near_factor=np.inf)
    full = full.astype(np.float64)
    cut, st = lightcut.gather_lightcut(ctx, sol, x, n, seed=9, visibility_samples=samples, threshold=0.0)
    assert st["capped"] == 0
    err = np.abs(cut - full) / full
    print(
        f"cut {st['cut_mean']:.0f} entries, {st['rays'] / len(x):.0f} rays a point; "
        f"rel err max {err.max():.2e}"
    )
    assert err.max() <= 2e-5


def gather_points(ctx, scene, sol, size, spp):
    """The renderer's gather points (first diffuse hits of its camera paths) and their pixel ids."""
    cap = {}
    orig = lightcut.gather_lightcut

    def spy(ctx_, sol_, p, n, **kw):
        cap.update(p=p, n=n, groups=kw.get("groups"))
        return orig(ctx_, sol_, p, n, **kw)

    lightcut.gather_lightcut = spy
    try:
        api.render(ctx, scene, method="reichert", solution=sol, spp=spp, width=size, height=size, seed=7)
    finally:
        lightcut.gather_lightcut = orig
    return cap["p"], cap["n"], cap["groups"]


@pytest.mark.parametrize("samples", [0, 1])
def test_cut_error_within_threshold_at_99_percent_of_pixels(ctx, monkeypatch, samples):
    """Against the full sum over the same leaves with the same rays (the cut refined to the leaves), the
    fraction of the Cornell box's pixels where the cut with the total-error test (confidence Z99) is
    within the threshold: the issue's goal, 99%. A cluster's term is its representative leaf's full
    gather term (same rays) scaled by power, so the difference is the cut's own sampling error. Walter
    et al.'s per-node rule alone (confidence 0) bounds each term, not the sum (printed)."""
    scene, sol = cornell(ctx)
    p, n, _ = gather_points(ctx, scene, sol, 40, 1)
    monkeypatch.setattr(lightcut, "MAX_CUT", 2048)
    ref, st = lightcut.gather_lightcut(ctx, sol, p, n, seed=5, threshold=0.0, visibility_samples=samples)
    assert st["capped"] == 0
    ref = ref.mean(1)
    lit = ref > 1e-3 * np.median(ref)  # points that receive nothing have no relative error
    eps = lightcut.DEFAULT_THRESHOLD
    frac = {}
    for z in (0.0, lightcut.Z99):
        cut, st = lightcut.gather_lightcut(
            ctx, sol, p, n, seed=5, threshold=eps, confidence=z, visibility_samples=samples
        )
        rel = np.abs(cut.mean(1) - ref)[lit] / ref[lit]
        frac[z] = float(np.mean(rel <= eps))
        print(
            f"confidence {z}: cut {st['cut_mean']:.0f} of {ref.size and sol.n_elements} elements, "
            f"{st['rays'] / len(p):.0f} rays a point; |error| <= {eps} at {frac[z]:.2%} of {lit.sum()} pixels"
        )
    # The goal, 99%. Measured (40 x 40 pixels, 1490 lit; seed 5 and pooled over seeds 100-109): 100%
    # unoccluded and with rays; the per-node rule alone 98.7% / 89.7% (seed 5) and 91.6% (pooled).
    # Asserted above the goal, at 99.5%: with the stop decided on the running sums (cancellation
    # left in them) it was 99.26% with rays, a bound that holds only just.
    assert frac[lightcut.Z99] >= 0.995
    assert frac[lightcut.Z99] > frac[0.0]


@pytest.mark.parametrize("samples", [0, 1])
def test_shared_cut_error_within_threshold_at_99_percent_of_points(ctx, monkeypatch, samples):
    """The renderer's shared cuts (a pixel block's points share one cut, lightcut.render_groups) with
    every point summing the cut as a one-point cut does (lightcut.POINT_TERMS) and a cut of its own
    where its own bounds fail the stop rule: against the full sum over the same leaves with the same
    rays, within the threshold at 99% of the Cornell box's points with confidence Z99, as per-point
    cuts are (test_cut_error_within_threshold_at_99_percent_of_pixels). The points are passed in the
    order gather_lightcut sorts a grouped call into, as a point's Philox key is its index there.
    Measured (40 x 40, 1 spp): 100% unoccluded and with rays; the shared evaluation (the first
    point's visibility tests shared, the other points' terms by one point on each entry) 66% / 54%."""
    scene, sol = cornell(ctx)
    p, n, groups = gather_points(ctx, scene, sol, 40, 1)
    tree = lightcut.prepare_lightcut(ctx, sol)
    cg = lightcut.coherent_groups(tree, np.asarray(groups), p, n)
    perm = np.argsort(cg, kind="stable")
    p, n, cg = p[perm], n[perm], cg[perm]
    monkeypatch.setattr(lightcut, "MAX_CUT", 2048)
    ref, st = lightcut.gather_lightcut(ctx, sol, p, n, seed=5, threshold=0.0, visibility_samples=samples)
    assert st["capped"] == 0
    monkeypatch.setattr(lightcut, "MAX_CUT", 512)
    ref = ref.mean(1)
    lit = ref > 1e-3 * np.median(ref)
    eps = lightcut.DEFAULT_THRESHOLD
    frac = {}
    for own in (False, True):
        monkeypatch.setattr(lightcut, "POINT_TERMS", own)
        cut, st = lightcut.gather_lightcut(
            ctx,
            sol,
            p,
            n,
            seed=5,
            threshold=eps,
            confidence=lightcut.Z99,
            visibility_samples=samples,
            groups=cg,
        )
        assert st["group_mean"] > 4
        rel = np.abs(cut.mean(1) - ref)[lit] / ref[lit]
        frac[own] = float(np.mean(rel <= eps))
        print(
            f"point terms {own}: {st['group_mean']:.1f} points a cut, {st['rays'] / len(p):.0f} rays a point,"
            f" |error| <= {eps} at {frac[own]:.2%} of {lit.sum()} points"
        )
    assert frac[True] >= 0.99


@pytest.mark.parametrize("shared", [False, True], ids=["own-cut", "shared-cut"])
def test_cut_estimate_is_unbiased(ctx, rng, shared):
    """Over independent seeds the cut's estimate at each point averages to the full gather (closed
    box, unoccluded: the full gather is exact there). With sharing, points on the same element share
    a cut and each evaluates every entry's term at its own position. Tolerance: each point's mean
    within 5 of its standard errors (Bonferroni over 300 points at ~1e-4 with the noise's heavy tail
    allowed for), the mean over points within 4."""
    from scipy.spatial.transform import Rotation

    sol, x, n = closed_box(Rotation.random(random_state=5).as_matrix(), 96, rng)
    order = np.lexsort(np.round(x, 1).T)  # nearby points next to each other
    x, n = x[order], n[order]
    groups = (np.arange(len(x)) // 8) if shared else None
    full = gather.gather_indirect(ctx, sol, x, n, visibility_samples=0, near_factor=np.inf).mean(1)
    K = 24
    est = np.stack(
        [
            lightcut.gather_lightcut(
                ctx, sol, x, n, seed=100 + k, visibility_samples=0, threshold=0.05, groups=groups
            )[0].mean(1)
            for k in range(K)
        ]
    ).astype(np.float64)
    se = est.std(0, ddof=1) / np.sqrt(K)
    z = (est.mean(0) - full) / np.maximum(se, 1e-7 * full)
    zm = (est.mean() - full.mean()) / (est.mean(1).std(ddof=1) / np.sqrt(K))
    print(
        f"per-point |z| max {np.abs(z).max():.2f}, mean over points z {zm:+.2f}, "
        f"rel se {np.median(se / full):.2e}"
    )
    assert np.abs(z).max() <= 5
    assert abs(zm) <= 4


def test_render_reports_the_cut_and_the_flag_is_checked(ctx):
    from radiosity_cl.errors import RadiosityError
    from radiosity_cl.render import cli

    scene, sol = cornell(ctx)
    kw = dict(method="reichert", solution=sol, spp=2, width=12, height=12, info=True)
    info = api.render(ctx, scene, **kw)[1]["_info"]
    assert info.gather["method"] == "lightcut" and info.gather["threshold"] == lightcut.DEFAULT_THRESHOLD
    assert 0 < info.gather["cut_mean"] <= lightcut.MAX_CUT and info.gather["rays"] > 0
    assert api.render(ctx, scene, lightcut_threshold=None, **kw)[1]["_info"].gather["method"] == "full gather"
    assert cli.lightcut_threshold(None) == lightcut.DEFAULT_THRESHOLD
    assert cli.lightcut_threshold("off") is None and cli.lightcut_threshold("0.1") == 0.1
    for bad in ("-1", "abc", "inf", "nan"):
        with pytest.raises(RadiosityError, match="--lightcut-threshold"):
            cli.lightcut_threshold(bad)


def blinds_scene(n_slats=8, width=1.0, depth=0.12, gap=0.1, tilt=60.0, nu=24, nv=4):
    """Venetian blinds: slats along x, stacked in z, each tilted about x by *tilt* degrees, facing +y;
    fine enough that the element mesh clusters them (elements.py), as the bathroom's blinds."""
    from radiosity_cl.scene.scene import Scene

    V, T = [], []
    t = np.radians(tilt)
    for k in range(n_slats):
        U, W = np.meshgrid(
            np.linspace(-width / 2, width / 2, nu + 1), np.linspace(-depth / 2, depth / 2, nv + 1)
        )
        U, W = U.T, W.T
        P = np.stack([U, W * np.sin(t), k * gap + W * np.cos(t)], -1).reshape(-1, 3)
        idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1) + sum(len(v) for v in V)
        q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
        V.append(P)
        T.append(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))
    V, T = np.concatenate(V), np.concatenate(T)
    if np.cross(V[T[0, 1]] - V[T[0, 0]], V[T[0, 2]] - V[T[0, 0]])[1] < 0:
        T = T[:, ::-1]
    return Scene.from_triangles(V, T, reflectance=0.5, kind="obj")


def test_bent_clusters_gather_from_their_triangles(ctx, rng):
    """Receivers in the near field of tilted slats that the element mesh clusters (B = 1 on every
    element, so the exact gather is the form factor to the slats' visible faces): the lightcut, whose
    leaves are the slats' triangles, matches a Monte Carlo integral over the real triangles with
    visibility (area sampling, independent rays), and so does the full gather, whose elements are the
    same triangles (with each cluster's flat proxy rectangle, the bathroom's bright patch, it was
    19-25% off here). Tolerance: 4 standard errors of the oracle and of the full gather's mean (its
    spread over 4 seeds), plus 1% for the cut's own noise."""
    from radiosity_cl.geometry import raycast

    m = build_elements(blinds_scene(), elements=6)
    assert (m.kind == 2).all()
    sol = unit_stand_in(m)
    P, M = 48, 2000
    x = np.stack([rng.uniform(-0.3, 0.3, P), np.full(P, 0.25), rng.uniform(0.1, 0.6, P)], 1)
    nrm = np.tile([0.0, -1.0, 0.0], (P, 1))
    V, T = m.scene.vertices.astype(np.float64), m.scene.triangles
    cr = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    A = 0.5 * np.linalg.norm(cr, axis=1)
    tn = cr / (2 * A[:, None])
    est, var = np.zeros(P), np.zeros(P)
    for i in range(P):
        t = rng.choice(len(T), M, p=A / A.sum())
        r1, r2 = rng.uniform(size=(2, M, 1))
        s = np.sqrt(r1)
        y = (1 - s) * V[T[t, 0]] + s * (1 - r2) * V[T[t, 1]] + s * r2 * V[T[t, 2]]
        d = y - x[i]
        d2 = (d * d).sum(1)
        dn = d / np.sqrt(d2)[:, None]
        g = np.clip(dn @ nrm[i], 0, None) * np.clip(-(dn * tn[t]).sum(1), 0, None) / (np.pi * d2) * A.sum()
        org = x[i] + 1e-4 * nrm[i]
        vis = ~raycast.occluded(ctx, m.scene, np.repeat(org[None], M, 0), (y - org) * 0.999, np.ones(M))
        est[i], var[i] = (g * vis).mean(), (g * vis).var() / M
    se = np.sqrt(var.sum()) / P
    fulls = [
        gather.gather_indirect(ctx, sol, x, nrm, seed=3 + k, visibility_samples=1).mean(1).mean()
        for k in range(4)
    ]
    full, se_full = float(np.mean(fulls)), float(np.std(fulls, ddof=1) / 2)
    cut, st = lightcut.gather_lightcut(ctx, sol, x, nrm, seed=3)
    cut = cut.mean(1).astype(np.float64)
    print(
        f"{len(T)} triangles in {m.n_elements} clusters; oracle mean {est.mean():.4f} "
        f"(se {se / est.mean():.2%}); "
        f"lightcut / oracle {cut.mean() / est.mean():.4f} (cut {st['cut_mean']:.0f}), "
        f"full gather / oracle {full / est.mean():.4f} (se {se_full / full:.2%})"
    )
    # the cut's own noise: its mean over 48 points, each with ~100 cluster terms, is well below 1%
    assert abs(cut.mean() - est.mean()) <= 4 * se + 0.01 * est.mean()
    assert abs(full - est.mean()) <= 4 * np.hypot(se, se_full)


def fine_closed_box(nq, size=2.0):
    """A closed cube of side *size*, normals inwards, each face an nq x nq grid of quads split into
    triangles: fine enough that the element mesh clusters them (elements.py)."""
    from radiosity_cl.scene.scene import Scene

    V, T = [], []
    g = np.linspace(-size / 2, size / 2, nq + 1)
    U, W = np.meshgrid(g, g, indexing="ij")
    idx = np.arange((nq + 1) ** 2).reshape(nq + 1, nq + 1)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    tri = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    for ax in range(3):
        for sgn in (-1.0, 1.0):
            P = np.zeros((nq + 1, nq + 1, 3))
            P[..., ax], P[..., (ax + 1) % 3], P[..., (ax + 2) % 3] = sgn * size / 2, U, W
            P = P.reshape(-1, 3)
            t = (
                tri
                if np.cross(P[tri[0, 1]] - P[tri[0, 0]], P[tri[0, 2]] - P[tri[0, 0]])[ax] * sgn < 0
                else tri[:, ::-1]
            )
            T.append(t + sum(len(v) for v in V))
            V.append(P)
    return Scene.from_triangles(np.concatenate(V), np.concatenate(T), reflectance=0.5, kind="obj")


def unit_stand_in(m):
    """A solution stand-in over element mesh *m* with B = 1 everywhere and nothing emitting."""
    keys = (
        "n_elements",
        "area",
        "normal",
        "centroid",
        "corners",
        "scene",
        "kind",
        "elem_tri_start",
        "elem_tris",
    )
    mesh = types.SimpleNamespace(**{k: getattr(m, k) for k in keys}, front_element=m.front_element)
    mesh.emission = np.zeros((m.n_elements, 3), np.float32)
    return types.SimpleNamespace(
        mesh=mesh, B=np.ones((m.n_elements, 3), np.float32), E=np.zeros((m.n_elements, 3), np.float32)
    )


@pytest.fixture
def split_clusters(monkeypatch):
    """Every cluster element gathered from as its triangles (gather.FLAT_TILT / FLAT_HEIGHT < 0): the
    exact mode these tests check. The default keeps flat clusters' proxy rectangles (their bias is in
    gather.py's comment: 4-10% low on these boxes), because split everywhere the bathroom's capped
    cuts make fireflies."""
    monkeypatch.setattr(gather, "FLAT_TILT", -1.0)
    monkeypatch.setattr(gather, "FLAT_HEIGHT", -1.0)


@pytest.mark.parametrize("nq,elements", [(12, 24), (16, 60)])
def test_full_gather_over_a_clustered_closed_box_sums_to_one(
    ctx, rng, monkeypatch, split_clusters, nq, elements
):
    """A closed box is an enclosure: from any point on its inside sum_j F(x -> j) V(x, j) = 1, so the
    gather of B = 1 is exactly 1 at every receiver. Here every element is a cluster of the faces'
    triangles: the full gather, with the rays the renderer casts, must sum the triangles' form
    factors (with each cluster's proxy rectangle it was 4-10% low on average, up to 48% at single
    points: the office's dark walls). The cut refined to the leaves is the full gather, ray for ray;
    the default cut with confidence Z99 is within its threshold at 99% of the receivers."""
    m = build_elements(fine_closed_box(nq), elements=elements)
    assert (m.kind == 2).all()
    sol = unit_stand_in(m)
    P = 300
    ax, sgn = rng.integers(0, 3, P), rng.choice([-1.0, 1.0], P)
    # off the box's edges by 1% of its side: the band where a float32 point fails the in-front
    # tolerance against the adjacent face is not what this test is about
    x = rng.uniform(-0.98, 0.98, (P, 3))
    x[np.arange(P), ax] = sgn
    n = np.zeros((P, 3))
    n[np.arange(P), ax] = -sgn
    H = gather.gather_indirect(ctx, sol, x, n, seed=11, visibility_samples=1).astype(np.float64)
    err = H[:, 0] - 1
    print(
        f"{len(m.scene.triangles)} triangles in {m.n_elements} clusters: sum F V - 1 in "
        f"[{err.min():+.2e}, {err.max():+.2e}], mean {err.mean():+.2e}"
    )
    # float32: ~2 ulp atan per edge, 3 edges per triangle, Kahan-summed over the tiles
    assert np.abs(err).max() <= 2e-5, (err.min(), err.max())
    monkeypatch.setattr(lightcut, "MAX_CUT", 4096)
    cut0, st = lightcut.gather_lightcut(ctx, sol, x, n, seed=11, threshold=0.0)
    monkeypatch.setattr(lightcut, "MAX_CUT", 512)
    assert st["capped"] == 0
    assert np.abs(cut0.astype(np.float64) - H).max() <= 2e-5
    eps = lightcut.DEFAULT_THRESHOLD
    cut, st = lightcut.gather_lightcut(ctx, sol, x, n, seed=11, threshold=eps, confidence=lightcut.Z99)
    frac = float(np.mean(np.abs(cut[:, 0] - H[:, 0]) <= eps * H[:, 0]))
    print(f"cut {st['cut_mean']:.0f} entries: within {eps} of the full gather at {frac:.1%}")
    assert frac >= 0.99


@pytest.mark.parametrize("threshold", [None, lightcut.DEFAULT_THRESHOLD], ids=["full-gather", "lightcut"])
def test_clustered_furnace_renders_its_closed_form(ctx, split_clusters, threshold):
    """A furnace (closed box, every face emitting radiance 1 and reflecting rho = 0.9: every pixel is
    1 / (1 - rho)) whose faces are fine triangle meshes that the element mesh clusters, rendered by
    reichert with the emitters' reflected light moved into the gather (test_reichert_bias.gathered):
    the gather carries 90% of every pixel. The full gather (--lightcut-threshold off) and the
    lightcut must both render the closed form; tolerance and per-pixel check as
    test_reichert_bias.test_furnace_matches_closed_form (Student t over K seeds, the solve's error
    bound). With each cluster's proxy rectangle the full gather rendered 0.92 of it."""
    from test_reichert_bias import SE_MAX, K, bias_tolerance, furnace_stats, gathered

    from radiosity_cl.scene.scene import Scene
    from scenes import furnace

    rho = 0.9
    box = fine_closed_box(12)
    scene = Scene.from_triangles(
        box.vertices, box.triangles, reflectance=rho, emission=np.ones(3, np.float32)
    )
    scene.camera = furnace(rho, 1.0, width=8, height=8).camera
    sol = ctx.solve(scene, elements=24, seed=3, solver="jacobi")
    assert (sol.mesh.kind == 2).all()
    g = gathered(sol)
    kw = dict(method="reichert", solution=g, spp=16, lightcut_threshold=threshold)
    imgs = np.stack([api.render(ctx, scene, seed=s, **kw)[0] for s in range(K)])
    st = furnace_stats(imgs, 1.0 / (1.0 - rho), bias_tolerance(sol))
    print(
        f"{threshold}: image mean {st['err']:+.4%} (se {st['se']:.4%}), per-pixel |t| > crit at "
        f"{st['n_out']} of {imgs[0, ..., 0].size} (allowed {st['allow']})"
    )
    # the lightcut's noise at 16 spp: 0.17% (measured); the proxies' error was 8%
    assert st["se"] <= 2 * SE_MAX["gathered"], st
    assert st["mean_ok"], st
    assert st["pix_ok"], st
    assert abs(st["err"]) <= 0.01, st


@pytest.mark.slow
@pytest.mark.parametrize("samples", [0, 1])
def test_cut_error_fraction_over_seeds(ctx, monkeypatch, samples):
    """The fraction of test_cut_error_within_threshold_at_99_percent_of_pixels over independent seeds
    (with rays: the full gather and the cut with the same seed, so the same visibility samples): how
    often a cut with the total-error test misses the threshold. Printed per seed; asserted on the
    pooled fraction and the worst seed (measured: 100% at every seed, 10 x 1490 pixels)."""
    scene, sol = cornell(ctx)
    p, n, _ = gather_points(ctx, scene, sol, 40, 1)
    eps = lightcut.DEFAULT_THRESHOLD
    fr = []
    for seed in range(10):
        monkeypatch.setattr(lightcut, "MAX_CUT", 2048)
        ref = lightcut.gather_lightcut(
            ctx, sol, p, n, seed=1000 + seed, threshold=0.0, visibility_samples=samples
        )[0].mean(1)
        monkeypatch.setattr(lightcut, "MAX_CUT", 512)
        lit = ref > 1e-3 * np.median(ref)
        cut = lightcut.gather_lightcut(
            ctx,
            sol,
            p,
            n,
            seed=1000 + seed,
            threshold=eps,
            confidence=lightcut.Z99,
            visibility_samples=samples,
        )[0].mean(1)
        fr.append(float(np.mean(np.abs(cut - ref)[lit] / ref[lit] <= eps)))
    print("within the threshold:", " ".join(f"{f:.2%}" for f in fr), f"pooled {np.mean(fr):.2%}")
    assert np.mean(fr) >= 0.997 and min(fr) >= 0.993


@pytest.mark.parametrize("width,height,spp", [(16, 16, 4), (33, 17, 3), (7, 5, 1)])
def test_kernel_stays_inside_its_buffers(ctx, monkeypatch, width, height, spp):
    """The index-checking build (lightcut.CHECK: every index into the tree, the leaf slots, the points,
    the cut heap and a group's sums against its array's size, and canaries after the output and stats
    buffers, every entry of which must be written) over renders of a scene with occluders, at odd
    image sizes (pixel blocks cut by the border; at 4 spp 8 x 8 blocks, groups of 128 points
    bounded over their box) and spp 1/3/4. On the materials scene the
    running total of a cut whose remaining terms are all occluded rounds below 0 at some receivers;
    unclamped, the traversal then refines a leaf and reads nodes past the tree (the segfault under
    xdist in test_consistency's AOV test, which renders this scene at 16 x 16 and 4 spp)."""
    import radiosity_cl as rc

    monkeypatch.setattr(lightcut, "CHECK", True)
    from pathlib import Path

    s = rc.load_file(Path(__file__).resolve().parents[1] / "data" / "render" / "materials_small.xml")
    sol = ctx.solve(s, elements=100, seed=2, solver="jacobi")
    for seed in range(3):
        img, _ = api.render(
            ctx, s, method="reichert", spp=spp, width=width, height=height, solution=sol, seed=seed
        )
        assert np.isfinite(img).all()
    # the full cut and the one-point groups too (threshold 0, no sharing)
    p = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 5), np.linspace(-0.5, 0.5, 5), [0.05]), -1).reshape(-1, 3)
    nrm = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    for thr in (0.0, 0.02):
        lightcut.gather_lightcut(ctx, sol, p, nrm, seed=4, threshold=thr)

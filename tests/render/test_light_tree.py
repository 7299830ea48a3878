"""The light tree (render/lights.py build_tree, kernels/light_tree.h): its structure, and the
probabilities with which the device chooses emitters through it.

Oracles: the tree's invariants checked on the arrays it is packed into (every emitter in exactly
one leaf, each node's box and cone holding its emitters', a node's power the sum of its
children's, each emitter's bit trail leading to its leaf), on the 19,840 emissive triangles of
the corpus' Veach MIS scene and on random emitter sets with point and spot lights; and a numpy
brute force of pbrt-v4's BVHLightSampler probabilities (Pharr, Jakob & Humphreys 2023, sec.
12.6.3): every node's importance at the point, the product of the branch shares down to each leaf,
which must sum to 1 and equal what the device's tree_pmf gives for every emitter, and what its
tree_pick returns with the emitter it chose (one descent serves both, so that MIS weighs a hit
with the probability its shadow rays were chosen with). The probabilities sum to 1 with that of
choosing nothing, where the descent meets a node whose children both have importance 0 at the
point (pbrt-v4 too).
"""

from __future__ import annotations

import math

import numpy as np
import pyopencl as cl
import pytest
from conftest import DATA
from scipy import stats

from radiosity_cl.render import lights as lt

VEACH = DATA / "corpus" / "mitsuba-data" / "docs" / "scenes" / "integrator_direct_both.xml"


def random_bounds(n, rng):
    """n emitters: 70% one-sided triangles (cos_o 1, cos_e 0), 20% point lights (cos_o -1), 10%
    spots (cone about their axis), boxes spread over a 10-unit cube with a few clusters."""
    centre = rng.uniform(-5, 5, (n, 3))
    centre[: n // 3] = rng.normal(0, 0.3, (n // 3, 3)) + [2, 1, 0]
    kind = rng.choice(3, n, p=[0.7, 0.2, 0.1])
    size = np.where(kind[:, None] == 0, rng.uniform(0.01, 0.3, (n, 3)), 0.0)
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    cos_o = np.where(kind == 0, 1.0, np.where(kind == 1, -1.0, np.cos(rng.uniform(0.1, 0.8, n))))
    cos_e = np.where(kind == 0, 0.0, np.where(kind == 1, 0.0, np.cos(rng.uniform(0.05, 0.3, n))))
    return lt.Bounds(
        centre - size,
        centre + size,
        rng.lognormal(0, 1.5, n),
        w,
        cos_o,
        cos_e,
        np.zeros(n, bool),
    )


def veach_bounds():
    import radiosity_cl

    s = radiosity_cl.load_file(str(VEACH))
    t = lt.tables(s, use_tree=False)
    return s, lt.emitter_bounds(s, t["light_tris"], lt.ordered_lights(s))


def unpack(nodes):
    f = nodes.reshape(-1, lt.NODE_STRIDE, 4).astype(np.float64)
    i = nodes.reshape(-1, lt.NODE_STRIDE, 4).view(np.int32)
    return f, i[:, 3, 0], i[:, 3, 1] == 1


def subtree_end(child, leaf):
    """end[k]: one past the last node of k's subtree in the depth-first layout."""
    end = np.arange(1, len(child) + 1)
    for k in range(len(child) - 1, -1, -1):
        if not leaf[k]:
            end[k] = end[child[k]]
    return end


def check_invariants(B, nodes, bits):
    f, child, leaf = unpack(nodes)
    n = len(B.phi)
    assert len(f) == 2 * n - 1
    # every emitter in exactly one leaf
    assert np.array_equal(np.sort(child[leaf]), np.arange(n))
    inner = np.flatnonzero(~leaf)
    second = child[inner]
    assert np.all(second > inner + 1) and np.all(second < len(f))
    # a node's first child follows it; its power is the sum of its children's
    np.testing.assert_allclose(f[inner, 0, 3], f[inner + 1, 0, 3] + f[second, 0, 3], rtol=2e-6)
    for c in (inner + 1, second):
        assert np.all(f[inner, 0, :3] <= f[c, 0, :3]) and np.all(f[inner, 1, :3] >= f[c, 1, :3])
    # leaves hold their emitter's bounds
    e = child[leaf]
    np.testing.assert_allclose(f[leaf, 0, :3], B.lo[e], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(f[leaf, 1, :3], B.hi[e], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(f[leaf, 0, 3], B.phi[e], rtol=1e-6)
    # each node's cone holds the cones of all its emitters (the pairs of node and member emitter)
    end = subtree_end(child, leaf)
    leaf_at = np.flatnonzero(leaf)  # leaves in depth-first order
    lo_i, hi_i = np.searchsorted(leaf_at, np.arange(len(f))), np.searchsorted(leaf_at, end)
    cnt = hi_i - lo_i
    node = np.repeat(np.arange(len(f)), cnt)
    member = child[leaf_at[np.concatenate([np.arange(a, b) for a, b in zip(lo_i, hi_i)])]]
    assert np.array_equal(cnt[leaf], np.ones(n, int))
    whole = f[node, 1, 3] <= -1 + 1e-6
    # (angles by atan2, which keeps its precision near 0, from the stored float32 axis)
    a = f[node, 2, :3] / np.linalg.norm(f[node, 2, :3], axis=1, keepdims=True)
    ang = np.arctan2(np.linalg.norm(np.cross(a, B.w[member]), axis=1), (a * B.w[member]).sum(1))
    ang += np.arccos(B.cos_o[member])
    assert np.all(whole | (ang <= np.arccos(np.clip(f[node, 1, 3], -1, 1)) + 1e-6))
    assert np.all(np.arccos(np.clip(f[node, 2, 3], -1, 1)) >= np.arccos(B.cos_e[member]) - 1e-4)
    # bit k of an emitter's trail: the second child at depth k, down to its leaf
    k = np.zeros(n, np.int64)
    b = bits.copy()
    for _ in range(64):
        go = ~leaf[k]
        if not go.any():
            break
        k = np.where(go, np.where(b & np.uint64(1), child[k], k + 1), k)
        b = b >> np.uint64(1)
    assert np.array_equal(child[k], np.arange(n)) and np.all(leaf[k])


def test_tree_of_the_corpus_emissive_spheres():
    """19,840 emitting triangles (the Veach MIS scene's four spheres and its plates) get a tree."""
    s, B = veach_bounds()
    assert len(B.phi) == 19840 and "lighttree" in s.features()
    nodes, bits = lt.build_tree(B)
    check_invariants(B, nodes, bits)
    # no leaf deeper than 3 log2(n) (a build that peeled emitters off one at a time would be)
    depth = int(math.log2(len(B.phi)) * 3)
    assert np.all(bits < np.uint64(1) << np.uint64(depth)), "a tree far from balanced"


@pytest.mark.parametrize("n", [2, 3, 17, 1000])
def test_tree_invariants_on_random_emitters(n):
    B = random_bounds(n, np.random.default_rng(n))
    check_invariants(B, *lt.build_tree(B))


def test_tree_of_coincident_emitters():
    """Emitters at one point (no spread of centroids) still get one leaf each."""
    rng = np.random.default_rng(3)
    B = random_bounds(40, rng)
    B.lo[:] = B.hi[:] = 1.0
    check_invariants(B, *lt.build_tree(B))


# {{{ probabilities, on the device


def importance_np(f, p, n):
    """pbrt-v4's LightBounds::Importance of every node (f: unpacked float64 nodes) at p, normal n."""
    lo, hi = f[:, 0, :3], f[:, 1, :3]
    phi, cos_o, w, cos_e = f[:, 0, 3], f[:, 1, 3], f[:, 2, :3], f[:, 2, 3]
    pc = 0.5 * (lo + hi)
    dp = p - pc
    dd = (dp * dp).sum(1)
    half = 0.5 * np.linalg.norm(hi - lo, axis=1)
    d2 = np.maximum(dd, half)
    wi = np.where(dd[:, None] > 0, dp / np.sqrt(np.where(dd > 0, dd, 1))[:, None], [0, 0, 1.0])
    cos_w = (w * wi).sum(1)
    sin_w = np.sqrt(np.maximum(0, 1 - cos_w**2))
    cos_b = np.where(dd < half**2, -1.0, np.sqrt(np.maximum(0, 1 - half**2 / np.where(dd > 0, dd, 1))))
    sin_b = np.sqrt(np.maximum(0, 1 - cos_b**2))
    sin_o = np.sqrt(np.maximum(0, 1 - cos_o**2))

    def csub(sa, ca, sb, cb):
        return np.where(ca > cb, 1.0, ca * cb + sa * sb)

    def ssub(sa, ca, sb, cb):
        return np.where(ca > cb, 0.0, sa * cb - ca * sb)

    cos_x, sin_x = csub(sin_w, cos_w, sin_o, cos_o), ssub(sin_w, cos_w, sin_o, cos_o)
    cos_p = csub(sin_x, cos_x, sin_b, cos_b)
    imp = phi * cos_p / d2
    if np.any(n != 0):
        ci = np.abs((wi * n).sum(1))
        imp *= csub(np.sqrt(np.maximum(0, 1 - ci**2)), ci, sin_b, cos_b)
    return np.where(cos_p <= cos_e, 0.0, np.maximum(imp, 0))


def pmf_np(nodes, p, n, with_failure=False):
    """Brute force: the probability of every emitter (the product of branch shares), and the
    probability that the descent meets a node whose children both have importance 0 there (it
    then chooses nothing: their emitters cannot reach the point, the importance being a bound)."""
    f, child, leaf = unpack(nodes)
    imp = importance_np(f, np.asarray(p, np.float64), np.asarray(n, np.float64))
    prob = np.zeros(len(f))
    prob[0] = 1.0 if not leaf[0] or imp[0] > 0 else 0.0
    fail = 1.0 - prob[0]
    for k in range(len(f)):
        if leaf[k] or prob[k] == 0:
            continue
        c0, c1 = imp[k + 1], imp[child[k]]
        if c0 + c1 > 0:
            prob[k + 1], prob[child[k]] = prob[k] * c0 / (c0 + c1), prob[k] * c1 / (c0 + c1)
        else:
            fail += prob[k]
    out = np.zeros(int(leaf.sum()))
    out[child[leaf]] = prob[leaf]
    return (out, fail) if with_failure else out


def _buf(ctx, a):
    return cl.Buffer(
        ctx.cl, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a)
    )


def device_pmf(ctx, nodes, bits, p, n):
    prog = ctx.program("light_tree_probe.cl")
    m = len(bits)
    out = np.zeros(m, np.float32)
    b_out = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, out.nbytes)
    v = [np.array([*x, 0], np.float32) for x in (p, n)]
    k = ctx.kernel(prog, "probe_tree_pmf")
    ctx.launch("probe_tree_pmf", k, (m,), None, _buf(ctx, nodes), _buf(ctx, bits), *v, np.int32(m), b_out)
    cl.enqueue_copy(ctx.queue, out, b_out)
    ctx.queue.finish()
    return out


def device_pick(ctx, nodes, bits, p, n, u):
    prog = ctx.program("light_tree_probe.cl")
    m = len(u)
    P = np.zeros((m, 4), np.float32)
    P[:, :3], P[:, 3] = p, u
    N = np.zeros((m, 4), np.float32)
    N[:, :3] = n
    e = np.zeros(m, np.int32)
    q = np.zeros((m, 2), np.float32)
    b_e = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, e.nbytes)
    b_q = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, q.nbytes)
    k = ctx.kernel(prog, "probe_tree_pick")
    ctx.launch(
        "probe_tree_pick", k, (m,), None, _buf(ctx, nodes), _buf(ctx, bits), _buf(ctx, P), _buf(ctx, N),
        np.int32(m), b_e, b_q,
    )  # fmt: skip
    cl.enqueue_copy(ctx.queue, e, b_e)
    cl.enqueue_copy(ctx.queue, q, b_q)
    ctx.queue.finish()
    return e, q


QUERIES = [
    ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ([2.1, 0.9, 0.2], [0.0, 0.0, 1.0]),  # inside the cluster
    ([-6.0, 3.0, 7.0], [0.6, 0.0, -0.8]),  # outside every box
    ([1.0, -4.0, 2.0], [0.0, 0.0, 0.0]),  # no receiver term
]


@pytest.fixture(scope="module")
def random_tree():
    B = random_bounds(600, np.random.default_rng(11))
    return lt.build_tree(B)


@pytest.mark.parametrize("p, n", QUERIES)
def test_tree_pmf_matches_brute_force(ctx, random_tree, p, n):
    nodes, bits = random_tree
    ref, fail = pmf_np(nodes, p, n, with_failure=True)
    assert abs(ref.sum() + fail - 1) < 1e-9 and fail < 0.5
    got = device_pmf(ctx, nodes, bits, p, n).astype(np.float64)
    assert abs(got.sum() + fail - 1) < 1e-4
    np.testing.assert_allclose(got, ref, rtol=2e-4, atol=1e-9)


@pytest.mark.parametrize("p, n", QUERIES[:3])
def test_tree_pick_returns_the_pmf_that_tree_pmf_gives(ctx, random_tree, p, n):
    """Choosing by u: the probability returned with each choice is the one tree_pmf recomputes for
    that emitter at the same (p, n), and the choices follow it (chi-square, alpha 1e-4)."""
    nodes, bits = random_tree
    m = 200_000
    u = (np.arange(m) + np.random.default_rng(1).random(m)) / m  # stratified
    e, q = device_pick(ctx, nodes, bits, p, n, u.astype(np.float32))
    ref, fail = pmf_np(nodes, p, n, with_failure=True)
    ok = e >= 0
    assert np.array_equal(q[ok, 0], q[ok, 1])
    np.testing.assert_allclose(q[ok, 0], ref[e[ok]], rtol=2e-4)
    # expected counts, a last cell for no choice; the rare emitters pooled into one cell
    exp = np.append(ref, fail) * m
    obs = np.bincount(np.where(ok, e, len(ref)), minlength=len(ref) + 1)
    big = exp >= 20
    o = np.append(obs[big], obs[~big].sum())
    x = np.append(exp[big], exp[~big].sum())
    assert stats.chisquare(o, x * o.sum() / x.sum()).pvalue > 1e-4


def test_corpus_tree_probabilities(ctx):
    """On the 19,840-emitter tree: the device's probabilities over all emitters, and the chance of
    no choice, sum to 1 and equal the brute force's."""
    _, B = veach_bounds()
    nodes, bits = lt.build_tree(B)
    p, n = B.lo.mean(0) + [0.1, 0.2, 0.3], np.array([0.0, 1.0, 0.0])
    ref, fail = pmf_np(nodes, p, n, with_failure=True)
    got = device_pmf(ctx, nodes, bits, p, n).astype(np.float64)
    assert abs(got.sum() + fail - 1) < 1e-3
    # float32 importance differs from float64 where a cone's edge passes near the point (at 0.4%
    # of these emitters, by up to 4%); harmless, as choice and pmf share it; in total it is small
    assert np.abs(got - ref).sum() < 1e-3
    assert np.mean(np.abs(got - ref) <= 1e-3 * ref + 1e-9) > 0.99


# }}}

# {{{ MIS through the tree, in the render kernels


def mis_scene():
    """A floor lit by a 0.9 x 0.9 light overhead and by 16 bright small lights far along +x, low
    over the floor and facing it: at the floor near the origin the receiver's cosine bound makes
    the far cluster's share of the tree's choice 5x smaller than without it, so a BSDF ray that
    hits the overhead light is weighted (MIS) very differently if its pick probability is
    recomputed without the receiver's normal (+11% on the image, measured)."""
    from radiosity_cl.scene.scene import Camera
    from scenes import Builder, lookat

    b = Builder()
    b.quad("floor", [-5, 0, -5], [-5, 0, 5], [5, 0, 5], [5, 0, -5], b.bsdf(0.5))
    black = b.bsdf(0.0)
    for k in range(16):
        z, y = -0.5 + 0.125 * (k % 8), 0.02 + 0.1 * (k // 8)
        b.quad(
            f"low{k}",
            [4, y, z],
            [4, y, z + 0.1],
            [4, y + 0.08, z + 0.1],
            [4, y + 0.08, z],
            black,
            emission=200.0,
        )
    y = 0.8
    b.quad("top", [-0.45, y, -0.45], [0.45, y, -0.45], [0.45, y, 0.45], [-0.45, y, 0.45], black, emission=1.0)
    sc = b.scene()
    sc.camera = Camera(
        to_world=lookat([0, 3.0, 1.5], [0, 0, 0], [0, 1, 0]), fov=40, width=24, height=24, rfilter="box"
    )
    return sc


def _renders(ctx, tree, seeds, spp, monkeypatch):
    import radiosity_cl.scene.scene as scene_mod
    from radiosity_cl.render import api

    monkeypatch.setattr(scene_mod, "LIGHT_TREE_MIN_EMITTERS", 16 if tree else 1 << 30)
    sc = mis_scene()
    assert ("lighttree" in sc.features()) == tree
    out = [
        api.render(ctx, sc, method="path", spp=spp, seed=s, max_depth=2, shadow_rays=1)[0]
        for s in range(seeds)
    ]
    return np.array(out, np.float64)


def test_tree_mis_is_unbiased_against_power_sampling(ctx, monkeypatch):
    """path (direct light by shadow rays and BSDF rays, power-heuristic MIS) through the tree
    against the same render choosing emitters by power alone: equal in expectation per pixel and
    in the image mean, within tolerances from the seeds' spread."""
    from test_path_mitsuba import welch_pass_fraction

    k = 6
    a = _renders(ctx, True, k, 32, monkeypatch)
    b = _renders(ctx, False, k, 32, monkeypatch)
    ma, mb = a.mean((1, 2, 3)), b.mean((1, 2, 3))
    se = math.sqrt(ma.var(ddof=1) / k + mb.var(ddof=1) / k)
    assert abs(ma.mean() - mb.mean()) <= 4 * se, (ma.mean(), mb.mean(), se)
    # per pixel: Welch's t of each pixel (luminance), their sum over the P pixels is about normal
    # with variance P nu / (nu - 2) (t with nu = 2 (k - 1) degrees of freedom) under no bias
    la, lb = a.mean(3), b.mean(3)
    s2 = la.var(0, ddof=1) / k + lb.var(0, ddof=1) / k
    live = s2 > 0
    t = (la.mean(0) - lb.mean(0))[live] / np.sqrt(s2[live])
    nu = 2 * (k - 1)
    z = t.sum() / math.sqrt(len(t) * nu / (nu - 2))
    assert abs(z) <= 4, z
    assert welch_pass_fraction(b, a) >= 0.99


# }}}

"""Host BVH build (radiosity_cl.geometry.bvh), no OpenCL: structure, bounds and SAH quality.

Oracles: set equality (every triangle in exactly one leaf), containment of the float32 boxes
(exact comparisons), a lower bound on the SAH cost (each triangle's own box must be paid for in
some leaf), and a tree built by splitting at the median of the input order (no SAH) as the
cost to beat.
"""

import numpy as np
import pytest

from radiosity_cl.geometry import bvh
from radiosity_cl.geometry.raycast import BVH_NODE8
from tests.bvh_scenes import bathroom_like


def soup(rng, n, clustered=True):
    if clustered:  # uneven sizes and density, as real scenes have
        centres = np.concatenate([rng.normal(0, 0.05, (n // 2, 3)), rng.uniform(-3, 3, (n - n // 2, 3))])
        size = np.exp(rng.uniform(np.log(1e-3), np.log(0.5), n))[:, None, None]
    else:
        centres = rng.uniform(-1, 1, (n, 3))
        size = np.full((n, 1, 1), 0.05)
    v = (centres[:, None, :] + rng.normal(size=(n, 3, 3)) * size).reshape(-1, 3).astype(np.float32)
    return v, np.arange(3 * n).reshape(-1, 3)


def subtree_tris(wide, w):
    """Triangles (prim ids) below lane ``j`` of wide node ``w``: dict lane -> set."""
    out = {}
    nodes, packets = wide.nodes, wide.packets
    prims = packets[:, 9, :].view(np.int32)
    valid = bvh.node_boxes(nodes)[2]
    for j in range(bvh.WIDTH):
        if not valid[w, j]:
            continue
        stack, got = [(nodes["child"][w, j], nodes["count"][w, j])], []
        while stack:
            c, k = stack.pop()
            if k > 0:
                p = prims[c : c + k].ravel()
                got.extend(p[p >= 0].tolist())
            else:
                for jj in range(bvh.WIDTH):
                    if valid[c, jj]:
                        stack.append((nodes["child"][c, jj], nodes["count"][c, jj]))
        out[j] = got
    return out


@pytest.mark.parametrize("n", [1, 3, 4, 5, 37, 2000])
def test_every_triangle_in_exactly_one_leaf(rng, n):
    v, f = soup(rng, n)
    wide = bvh.build(v, f)
    prims = wide.packets[:, 9, :].view(np.int32).ravel()
    prims = prims[prims >= 0]
    assert np.array_equal(np.sort(prims), np.arange(n))
    # and reachable from the root
    reach = sum(subtree_tris(wide, 0).values(), [])
    assert sorted(reach) == list(range(n))
    # packet vertices are the triangles' vertices
    pk = wide.packets.reshape(len(wide.packets), -1, 4)
    lanes = wide.packets[:, 9, :].view(np.int32)
    for p, lane in zip(*np.nonzero(lanes >= 0)):
        t = lanes[p, lane]
        np.testing.assert_array_equal(pk[p, 0:9, lane], v[f[t]].ravel())


def test_node_boxes_contain_their_triangles_and_children(rng):
    v, f = soup(rng, 3000)
    wide = bvh.build(v, f)
    nodes = wide.nodes
    dlo, dhi, valid = bvh.node_boxes(nodes)
    tri_lo, tri_hi = v[f].min(1), v[f].max(1)
    assert np.all(nodes["child"][~valid] == -1)
    for w in range(len(nodes)):
        step = nodes["scale"][w, :3]
        for j, tris in subtree_tris(wide, w).items():
            lo, hi = dlo[w, :, j], dhi[w, :, j]
            assert np.all(tri_lo[tris] >= lo) and np.all(tri_hi[tris] <= hi)
            # nearly tight: the decoded (8-bit, rounded outwards) box is within ~one step of the union
            assert np.all(tri_lo[tris].min(0) - lo <= 1.01 * step + 1e-30)
            assert np.all(hi - tri_hi[tris].max(0) <= 1.01 * step + 1e-30)
    b = wide.binary
    internal = np.flatnonzero(b.count == 0)
    for c in (b.left[internal], b.left[internal] + 1):
        assert np.all(b.lo[c] >= b.lo[internal]) and np.all(b.hi[c] <= b.hi[internal])


def test_motion_boxes_cover_open_and_close(rng):
    v, f = soup(rng, 500)
    vc = v + rng.normal(0, 0.2, v.shape).astype(np.float32)
    wide = bvh.build(v, f, vc)
    assert wide.motion and wide.packets.shape[1] == 19
    dlo, dhi, _ = bvh.node_boxes(wide.nodes)
    for w in range(len(wide.nodes)):
        for j, tris in subtree_tris(wide, w).items():
            lo, hi = dlo[w, :, j], dhi[w, :, j]
            for vv in (v, vc):
                assert np.all(vv[f[tris]].min(1) >= lo) and np.all(vv[f[tris]].max(1) <= hi)


def test_wide_nodes_are_full_and_stack_fits(rng):
    v, f = soup(rng, 20000)
    wide = bvh.build(v, f)
    valid = bvh.node_boxes(wide.nodes)[2].sum(1)
    assert valid[0] == 8
    assert valid.mean() > 4.0, (
        "the collapse fills most lanes (small subtrees leave the last levels part-full)"
    )
    assert len(wide.nodes) < (wide.binary.count == 0).sum() / 3, "the collapse removes most binary levels"
    assert wide.stack_bound <= bvh.STACK_SIZE
    assert np.all(wide.binary.count <= 8)
    assert wide.nodes.dtype == BVH_NODE8


def test_sah_cost_between_lower_bound_and_median_split(rng):
    v, f = soup(rng, 20000)
    lo, hi = bvh.triangle_bounds(v, f)
    b = bvh.build_binary(lo, hi)
    cost = bvh.sah_cost(b)
    root_area = bvh._area(b.lo[:1], b.hi[:1])[0]
    lower = bvh._area(lo, hi).sum() / root_area  # every triangle's box is paid for in some leaf
    # no SAH: every node splits at the median of the (random) input order
    median = bvh.sah_cost(bvh.build_binary(lo, hi, split="median"))
    assert lower < cost < median / 3, (lower, cost, median)
    assert cost < 20 * lower


def test_degenerate_inputs_build(rng):
    # many identical triangles (no valid SAH split: median fallback), and zero-area ones
    v = np.tile(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), (100, 1))
    f = np.arange(300).reshape(-1, 3)
    wide = bvh.build(v, f)
    prims = wide.packets[:, 9, :].view(np.int32).ravel()
    assert np.array_equal(np.sort(prims[prims >= 0]), np.arange(100))
    assert wide.stack_bound <= bvh.STACK_SIZE
    v2 = np.zeros((30, 3), np.float32)
    wide = bvh.build(v2, np.arange(30).reshape(-1, 3))
    prims = wide.packets[:, 9, :].view(np.int32).ravel()
    assert np.array_equal(np.sort(prims[prims >= 0]), np.arange(10))


def test_empty_mesh():
    wide = bvh.build(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64))
    assert len(wide.nodes) == 1 and not bvh.node_boxes(wide.nodes)[2].any()


def test_quantised_boxes_are_conservative_far_from_the_origin(rng):
    """8-bit child boxes decoded in float32 contain the float boxes exactly, also where float32
    spacing is coarse (|p| ~ 1e5) and for flat (zero-extent) and tiny children."""
    n = 64
    lo8 = np.full((n, 3, 8), np.inf, np.float32)
    hi8 = np.full((n, 3, 8), -np.inf, np.float32)
    for i in range(n):
        k = rng.integers(1, 9)
        c = rng.uniform(-1, 1, 3) * 10.0 ** rng.uniform(-3, 5)
        size = 10.0 ** rng.uniform(-6, 3)
        lo = (c + rng.uniform(-1, 1, (k, 3)) * size).astype(np.float32)
        hi = (lo + rng.uniform(0, 1, (k, 3)) * size * (rng.random((k, 3)) < 0.8)).astype(np.float32)
        lo8[i, :, :k] = lo.T
        hi8[i, :, :k] = hi.T
    nodes = np.zeros(n, BVH_NODE8)
    nodes["child"] = np.where(np.isfinite(lo8[:, 0]), 0, -1)
    bvh.quantize_nodes(nodes, lo8, hi8)
    dlo, dhi, valid = bvh.node_boxes(nodes)
    assert np.array_equal(valid, np.isfinite(lo8[:, 0]))
    assert np.all(
        dlo[:, :, :][np.broadcast_to(valid[:, None], dlo.shape)]
        <= lo8[np.broadcast_to(valid[:, None], lo8.shape)]
    )
    assert np.all(
        dhi[np.broadcast_to(valid[:, None], dhi.shape)] >= hi8[np.broadcast_to(valid[:, None], hi8.shape)]
    )


def test_hlbvh_sah_cost_near_the_full_sah_builder():
    """The default builder (HLBVH: Morton clusters, SAH over them and inside them) against binned
    SAH over all triangles (the builder before it) on a bathroom-like room of 20k triangles
    mixing 2 m panels with 1-20 mm fittings. Measured 2026-12-20 on seeds 0, 1, 2: cost ratios
    1.009, 0.986, 0.953 (without the big triangles as clusters of one: 1.012, 1.081, 1.014)."""
    v, f = bathroom_like(np.random.default_rng(1), fittings=40, per_fitting=500, panels=80)
    lo, hi = bvh.triangle_bounds(v, f)
    ratio = bvh.sah_cost(bvh.build_hlbvh(lo, hi)) / bvh.sah_cost(bvh.build_binary(lo, hi))
    assert ratio < 1.03, ratio


def test_build_is_deterministic():
    """Same input, same tree (renders stay bit-identical run to run), also from copies of the
    arrays and with motion."""
    v, f = bathroom_like(np.random.default_rng(2), fittings=6, per_fitting=300)
    vc = v + np.float32(0.01)
    a = bvh.build(v, f)
    b = bvh.build(v.copy(), f.copy())
    for x, y in ((a, b), (bvh.build(v, f, vc), bvh.build(v.copy(), f.copy(), vc.copy()))):
        assert x.nodes.tobytes() == y.nodes.tobytes()
        assert x.packets.tobytes() == y.packets.tobytes()


@pytest.mark.parametrize("builder", ["hlbvh", "sah"])
def test_mixed_sizes_every_triangle_once_and_boxes_contain_them(builder):
    """Huge walls, big panels and tiny fittings (the big ones become clusters of one): each
    triangle in exactly one leaf, every decoded child box holds its subtree's triangles."""
    v, f = bathroom_like(np.random.default_rng(3), fittings=8, per_fitting=300)
    wide = bvh.build(v, f, builder=builder)
    prims = wide.packets[:, 9, :].view(np.int32).ravel()
    assert np.array_equal(np.sort(prims[prims >= 0]), np.arange(len(f)))
    dlo, dhi, _ = bvh.node_boxes(wide.nodes)
    tri_lo, tri_hi = v[f].min(1), v[f].max(1)
    for w in range(len(wide.nodes)):
        for j, tris in subtree_tris(wide, w).items():
            assert np.all(tri_lo[tris] >= dlo[w, :, j]) and np.all(tri_hi[tris] <= dhi[w, :, j])
    b = wide.binary
    assert np.array_equal(np.sort(b.order), np.arange(len(f)))
    internal = np.flatnonzero(b.count == 0)
    for c in (b.left[internal], b.left[internal] + 1):
        assert np.all(b.lo[c] >= b.lo[internal]) and np.all(b.hi[c] <= b.hi[internal])
    assert np.all(b.left[internal] > internal), "breadth-first: children after their parent"


def test_radix_clusters_partition_the_codes(rng):
    """Clusters cover the sorted codes once, in order, each within the size bound and sharing
    one Morton cell (prefix) unless all codes are equal; big codes (top bit) alone."""
    codes = np.sort(
        np.concatenate([rng.integers(0, 2**40, 3000, dtype=np.uint64), np.full(200, 12345, np.uint64)])
    )
    codes[-50:] |= np.uint64(1) << np.uint64(63)
    codes = np.sort(codes)
    s, e = bvh.radix_clusters(codes, 16)
    assert s[0] == 0 and e[-1] == len(codes) and np.array_equal(s[1:], e[:-1])
    assert np.all((e - s >= 1) & (e - s <= 16))
    big = (codes[s] >> np.uint64(63)) == 1
    assert np.all(e[big] - s[big] == 1) and big.sum() == 50

"""Host-side BVH build with numpy: binned SAH, level by level, collapsed to 8-wide nodes.

Why this algorithm
- **Binned SAH** (Wald 2007, 16 bins per axis) rather than an LBVH: an LBVH (Morton order) builds
  faster, but Morton splits ignore triangle sizes, and scenes like the bathroom mix big walls with
  tiny fittings, where the literature reports LBVH trees tracing markedly slower than SAH ones
  (not measured here). The engine spends its time tracing rays, not building, and binned SAH is
  within a few percent of full-sweep SAH quality.
- **Level-synchronous**: a recursive per-node build would make one Python call per node
  (~10^5-10^6 for 600k triangles: minutes). Instead every node of one tree level is processed
  in the same numpy pass: bins of all nodes at once (1-D ``np.minimum.at`` on a key
  ``node*bins + bin``), prefix/suffix sweeps over the (nodes, bins) array, then a stable
  partition by ``2*node + side`` in O(n) with cumulative sums (the triangles' data moves with
  them, so every pass streams memory). ~30 passes build the 592k-triangle bathroom in ~8 s on a
  quiet core of this machine (longer when it is shared: see benchmarks/README.md).
- **8-wide nodes**: PoCL does not vectorise a kernel with an inner loop across work-items, so
  the SIMD of the traversal comes from testing the 8 children of a node with ``float8`` ops in
  one work-item. The binary tree is collapsed greedily (expand the child with the largest
  surface area until 8 children; Wald et al. 2008 / Ylitie et al. 2017 use the same idea).
- **Leaves as 4-triangle packets** (structure of arrays, ``float4`` per coordinate), tested
  with the watertight test on four triangles at once.

Device layout (``kernels/bvh.h`` declares it; ``raycast.py`` registers the numpy mirror):
``BVHNode8 {float4 origin, scale; int8 child; uchar8 qlo_x, qhi_x, qlo_y, qhi_y, qlo_z, qhi_z;
uchar8 count; uchar8 pad;}`` = 128 bytes (two cache lines; float boxes took four, and incoherent
rays on big scenes are bound by those misses). Child boxes are 8-bit, rounded outwards
(:func:`quantize_nodes`, as in Ylitie et al. 2017's compressed wide BVH). Per lane,
``count == 0`` -> internal child (``child`` = node index), ``count > 0`` -> leaf of ``count``
packets starting at packet ``child``; empty lanes have ``child = -1`` and an inverted box.
Packets: ``PACKET_FLOAT4`` float4 each:
v0.xyz, v1.xyz, v2.xyz (each a float4 over the four lanes), the prim ids (int4 bits), and with
motion v0.xyz, v1.xyz, v2.xyz at shutter close. Padding lanes have prim = -1.
"""

from __future__ import annotations

import dataclasses
import heapq
import time

import numpy as np

from ..errors import RadiosityError

WIDTH = 8  # children per wide node (float8 lanes)
PACKET = 4  # triangles per leaf packet (float4 lanes)
STACK_SIZE = 128  # traversal stack entries in kernels/bvh.h (BVH_STACK_SIZE)


@dataclasses.dataclass
class BinaryBVH:
    """Binary tree in breadth-first order. Node i: bounds lo[i], hi[i]; leaf iff count[i] > 0
    (triangles order[first[i] : first[i]+count[i]]); else children left[i], left[i]+1."""

    lo: np.ndarray  # float32 (n, 3)
    hi: np.ndarray
    left: np.ndarray  # int64 (n,), -1 for leaves
    first: np.ndarray  # int64 (n,)
    count: np.ndarray  # int64 (n,), 0 for internal nodes
    order: np.ndarray  # int64 (T,) original triangle index of each leaf slot


@dataclasses.dataclass
class WideBVH:
    """Flattened 8-wide BVH ready for the device."""

    nodes: np.ndarray  # structured array, dtype BVHNode8 (see raycast.BVH_NODE8)
    packets: np.ndarray  # float32 (P, PACKET_FLOAT4, 4)
    binary: BinaryBVH
    stack_bound: int  # worst-case traversal stack occupancy
    depth: int  # wide-tree depth (root = 1)
    build_seconds: float
    motion: bool


def triangle_bounds(vertices, triangles, vertices_close=None):
    """float32 (T, 3) lo, hi of each triangle; with motion the union over open and close
    positions, widened by a few ulps because float lerp may round just outside that box."""
    v = vertices[triangles]  # (T, 3, 3)
    lo, hi = v.min(axis=1), v.max(axis=1)
    if vertices_close is not None:
        vc = vertices_close[triangles]
        lo = np.minimum(lo, vc.min(axis=1))
        hi = np.maximum(hi, vc.max(axis=1))
        pad = (np.maximum(np.abs(lo), np.abs(hi)) * np.float32(4 * 2.0**-23)).astype(np.float32) + np.float32(
            1e-30
        )
        lo = lo - pad
        hi = hi + pad
    return lo.astype(np.float32), hi.astype(np.float32)


def _area(lo, hi):
    d = np.maximum(hi.astype(np.float64) - lo, 0.0)
    return d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0]


def _sweep(op, x):
    """Prefix ``op`` along axis 0 of a (bins, nodes) array, one vector op per row (numpy's
    ``ufunc.accumulate(axis=0)`` runs column by column here: ~10x slower)."""
    out = np.empty_like(x)
    out[0] = x[0]
    for i in range(1, len(x)):
        op(out[i - 1], x[i], out=out[i])
    return out


def _area_c(lo, hi):
    """Surface area from per-component arrays (lists of 3 equal-shape float32 arrays)."""
    dx, dy, dz = (np.maximum(h - l, 0).astype(np.float64) for l, h in zip(lo, hi))
    return dx * dy + dy * dz + dz * dx


def build_binary(lo, hi, max_leaf=8, bins=16, c_trav=2.0, c_tri=1.0, max_depth=64, split="sah"):
    """Binned-SAH binary BVH over boxes (lo, hi), built level by level (see module docstring).
    ``split="median"`` splits every node at the median of the input order instead (a reference
    tree for tests)."""
    lo = np.ascontiguousarray(lo, np.float32)
    hi = np.ascontiguousarray(hi, np.float32)
    n = len(lo)
    cent = (lo + hi) * np.float32(0.5)
    order = np.empty(n, np.int64)
    out_pos = 0
    levels = []  # per level: (lo, hi, left, first, count) arrays
    if n == 0:
        return BinaryBVH(
            np.full((1, 3), np.inf, np.float32),
            np.full((1, 3), -np.inf, np.float32),
            np.array([-1]),
            np.array([0]),
            np.array([0]),
            order,
        )
    # per-triangle data, component-major (rows: lo xyz, hi xyz, centroid xyz): 1-D gathers are fast
    data = np.concatenate([lo.T, hi.T, cent.T]).astype(np.float32)
    tri = np.arange(n, dtype=np.int64)  # active triangles, grouped by segment
    E = data  # their data, in the same order (moved with them)
    seg_count = np.array([n], np.int64)
    node_base = 0
    depth = 0
    while len(seg_count):
        k = len(seg_count)
        starts = np.concatenate([[0], np.cumsum(seg_count)[:-1]])
        sid = np.repeat(np.arange(k, dtype=np.int32), seg_count)
        red = (
            [np.minimum.reduceat(E[r], starts) for r in (0, 1, 2)]
            + [np.maximum.reduceat(E[r], starts) for r in (3, 4, 5)]
            + [np.minimum.reduceat(E[r], starts) for r in (6, 7, 8)]
            + [np.maximum.reduceat(E[r], starts) for r in (6, 7, 8)]
        )
        nlo, nhi = np.stack(red[0:3], 1), np.stack(red[3:6], 1)
        clo, chi = np.stack(red[6:9], 1), np.stack(red[9:12], 1)
        # binning of every node along every axis
        best_cost = np.full(k, np.inf)
        best_axis = np.zeros(k, np.int64)
        best_bin = np.zeros(k, np.int64)
        # fewer bins when the nodes of this level are small (the (bins, nodes) arrays would
        # otherwise outgrow the triangle arrays at the deep levels)
        nb = int(min(bins, max(4, 2 * np.ceil(len(tri) / k))))
        scales = []
        for a in range(3 if split == "sah" else 0):
            ext = (chi[:, a] - clo[:, a]).astype(np.float64)
            scale = np.where(ext > 0, nb * (1 - 1e-6) / np.where(ext > 0, ext, 1), 0.0).astype(np.float32)
            scales.append(scale)
            b = ((E[6 + a] - clo[sid, a]) * scale[sid]).astype(np.int32)
            np.clip(b, 0, nb - 1, out=b)
            key = sid * np.int32(nb) + b  # node-major: the scatter stays local (grouped by node)
            cnt = np.ascontiguousarray(np.bincount(key, minlength=k * nb).reshape(k, nb).T)
            llo, lhi, rlo, rhi = [], [], [], []
            for c in range(3):
                blo = np.full(k * nb, np.inf, np.float32)
                bhi = np.full(k * nb, -np.inf, np.float32)
                np.minimum.at(blo, key, E[c])
                np.maximum.at(bhi, key, E[3 + c])
                blo = np.ascontiguousarray(blo.reshape(k, nb).T)  # (bins, nodes): sweeps along axis 0
                bhi = np.ascontiguousarray(bhi.reshape(k, nb).T)
                llo.append(_sweep(np.minimum, blo)[:-1])
                lhi.append(_sweep(np.maximum, bhi)[:-1])
                rlo.append(_sweep(np.minimum, blo[::-1])[::-1][1:])
                rhi.append(_sweep(np.maximum, bhi[::-1])[::-1][1:])
            lc = _sweep(np.add, cnt)[:-1]
            rc = seg_count[None, :] - lc
            ok = (lc > 0) & (rc > 0)
            with np.errstate(invalid="ignore"):
                cost = np.where(ok, _area_c(llo, lhi) * lc + _area_c(rlo, rhi) * rc, np.inf)
            i = np.argmin(cost, axis=0)
            cbest = cost[i, np.arange(k)]
            better = cbest < best_cost
            best_cost = np.where(better, cbest, best_cost)
            best_axis = np.where(better, a, best_axis)
            best_bin = np.where(better, i, best_bin)
        parea = _area(nlo, nhi)
        with np.errstate(invalid="ignore", divide="ignore"):
            split_cost = c_trav + c_tri * best_cost / np.where(parea > 0, parea, 1.0)
        leaf_cost = c_tri * seg_count
        force_depth = depth >= max_depth - int(np.ceil(np.log2(max(n, 2)))) - 1
        no_split = ~np.isfinite(best_cost)
        is_leaf = (seg_count <= 1) | ((seg_count <= max_leaf) & ((leaf_cost <= split_cost) | no_split))
        median = ~is_leaf & (no_split | force_depth)
        is_split = ~is_leaf
        # record this level's nodes
        left = np.full(k, -1, np.int64)
        nsplit = int(is_split.sum())
        child_base = node_base + k
        left[is_split] = child_base + 2 * np.arange(nsplit)
        first = np.zeros(k, np.int64)
        count = np.where(is_leaf, seg_count, 0)
        lc_ = np.cumsum(count)
        first[is_leaf] = out_pos + (lc_ - count)[is_leaf]
        levels.append((nlo, nhi, left, first, count))
        # leaves: write their triangles to the output order
        eleaf = is_leaf[sid]
        if eleaf.any():
            m = int(count.sum())
            order[out_pos : out_pos + m] = tri[eleaf]  # grouped by segment, same order as `first`
            out_pos += m
        # split the others: side 0 (left) / 1 (right)
        esplit = ~eleaf
        if not esplit.any():
            break
        s_idx = np.flatnonzero(esplit)  # the split elements, in order
        s_sid = sid[s_idx]
        seg_first = starts_of(s_sid)
        if split == "sah":
            ax = best_axis[s_sid]
            scale_sel = np.stack(scales)[ax, s_sid]
            # each element's centroid on its node's split axis: one gather, not three rows
            eb = ((E[6 + ax, s_idx] - clo[s_sid, ax]) * scale_sel).astype(np.int32)
            np.clip(eb, 0, nb - 1, out=eb)
            side = (eb > best_bin[s_sid]).astype(np.int64)
        else:
            side = np.zeros(len(s_sid), np.int64)
        med = median[s_sid]
        if med.any():
            rank = np.arange(len(s_sid)) - seg_first
            side = np.where(med, (rank >= (seg_count[s_sid] // 2)).astype(np.int64), side)
        split_rank = np.cumsum(is_split) - 1  # index of each split segment among splits
        newseg = 2 * split_rank[s_sid] + side
        new_count = np.bincount(newseg, minlength=2 * nsplit)
        new_start = np.concatenate([[0], np.cumsum(new_count)[:-1]])
        # stable rank of each element inside its new segment (O(n), no sort)
        cs1 = np.cumsum(side)  # right-side elements so far
        before1 = np.where(seg_first > 0, cs1[np.maximum(seg_first - 1, 0)], 0)
        right_rank = cs1 - 1 - before1
        left_rank = (np.arange(len(side)) - seg_first) - (cs1 - before1 - side)
        rank_in = np.where(side == 1, right_rank, left_rank)
        dest = new_start[newseg] + rank_in  # a move inside each node's range: cache-friendly
        src = np.empty_like(s_idx)  # the element that moves to each new position
        src[dest] = s_idx
        tri, E = tri[src], np.take(E, src, axis=1)  # one gather each (not a masked copy then a scatter)
        seg_count = new_count
        node_base = child_base
        depth += 1
    lo_all = np.concatenate([lv[0] for lv in levels])
    hi_all = np.concatenate([lv[1] for lv in levels])
    return BinaryBVH(
        lo_all,
        hi_all,
        np.concatenate([lv[2] for lv in levels]),
        np.concatenate([lv[3] for lv in levels]),
        np.concatenate([lv[4] for lv in levels]),
        order,
    )


def starts_of(sorted_ids):
    """For a grouped (non-decreasing) id array, the index where each element's group starts."""
    n = len(sorted_ids)
    if n == 0:
        return np.zeros(0, np.int64)
    change = np.ones(n, bool)
    change[1:] = sorted_ids[1:] != sorted_ids[:-1]
    idx = np.where(change, np.arange(n), 0)
    return np.maximum.accumulate(idx)


def collapse(binary: BinaryBVH, width=WIDTH):
    """Greedy collapse of the binary tree: each wide node takes a binary node and repeatedly
    opens its internal child of largest surface area until it has *width* children.
    Returns (children per wide node as lists of binary node ids, wide child index or -1)."""
    neg_area = (-_area(binary.lo, binary.hi)).tolist()  # Python lists: scalar reads ~5x faster than numpy's
    left = binary.left.tolist()
    wide = []  # list of lists of binary node ids
    queue = [0]
    wide_of = {}  # binary node id -> wide node index (for internal children)
    head = 0
    while head < len(queue):
        b = queue[head]
        head += 1
        if left[b] < 0:  # a leaf as root: one-child wide node
            kids = [b]
        else:
            lb = left[b]
            heap = [(neg_area[lb], lb), (neg_area[lb + 1], lb + 1)]
            leaves = []
            while heap and len(heap) + len(leaves) < width:
                na, c = heapq.heappop(heap)
                if left[c] < 0:
                    leaves.append(c)
                    continue
                l = left[c]
                heapq.heappush(heap, (neg_area[l], l))
                heapq.heappush(heap, (neg_area[l + 1], l + 1))
            kids = leaves + [c for _, c in heap]
        wide.append(kids)
        for c in kids:
            if left[c] >= 0:
                wide_of[c] = len(queue)
                queue.append(c)
    return wide, wide_of


def pack(binary: BinaryBVH, wide, wide_of, vertices, triangles, vertices_close=None, node_dtype=None):
    """Flatten to device arrays: BVHNode8 records and 4-triangle SoA packets."""
    motion = vertices_close is not None
    nf4 = 19 if motion else 10
    # packets in the order the wide nodes reference their leaves: one node's leaves sit together
    sizes = np.fromiter((len(k) for k in wide), np.int64, len(wide))
    kids = np.fromiter((c for k in wide for c in k), np.int64, int(sizes.sum()))
    leaf_ids = kids[binary.count[kids] > 0]
    npk = (binary.count[leaf_ids] + PACKET - 1) // PACKET
    pk_start = np.concatenate([[0], np.cumsum(npk)[:-1]]).astype(np.int64)
    packet_of_leaf = np.full(len(binary.count), -1, np.int64)
    packet_of_leaf[leaf_ids] = pk_start
    total_pk = int(npk.sum())
    packets = np.zeros((total_pk, nf4, 4), np.float32)
    prim = np.full((total_pk, PACKET), -1, np.int32)
    # every triangle slot -> (packet, lane)
    leaf_rep = np.repeat(leaf_ids, binary.count[leaf_ids])
    firsts = binary.first[leaf_rep]
    order_idx = np.concatenate([[0], np.cumsum(binary.count[leaf_ids])[:-1]])
    local = np.arange(len(leaf_rep)) - np.repeat(order_idx, binary.count[leaf_ids])
    slots = firsts + local
    tri_ids = binary.order[slots]
    pk = packet_of_leaf[leaf_rep] + local // PACKET
    lane = local % PACKET
    prim[pk, lane] = tri_ids.astype(np.int32)
    v = vertices[triangles[tri_ids]]  # (m, 3 verts, 3 coords)
    packets[pk, 0:9, lane] = v.reshape(-1, 9)
    if motion:
        vc = vertices_close[triangles[tri_ids]]
        packets[pk, 10:19, lane] = vc.reshape(-1, 9)
    packets[:, 9, :] = prim.view(np.float32)

    nodes = np.zeros(len(wide), dtype=node_dtype)
    lo8 = np.full((len(wide), 3, WIDTH), np.inf, np.float32)
    hi8 = np.full((len(wide), 3, WIDTH), -np.inf, np.float32)
    child = np.full((len(wide), WIDTH), -1, np.int32)
    count = np.zeros((len(wide), WIDTH), np.int32)
    w_of = np.repeat(np.arange(len(wide)), sizes)
    lane = np.arange(len(kids)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    lo8[w_of, :, lane] = binary.lo[kids]
    hi8[w_of, :, lane] = binary.hi[kids]
    is_leaf = binary.count[kids] > 0
    wide_index = np.full(len(binary.count), -1, np.int64)
    if wide_of:
        wide_index[np.fromiter(wide_of.keys(), np.int64, len(wide_of))] = np.fromiter(
            wide_of.values(), np.int64, len(wide_of)
        )
    child[w_of, lane] = np.where(is_leaf, packet_of_leaf[kids], wide_index[kids])
    count[w_of, lane] = np.where(is_leaf, (binary.count[kids] + PACKET - 1) // PACKET, 0)
    quantize_nodes(nodes, lo8, hi8)
    nodes["child"] = child
    nodes["count"] = count
    return nodes, packets


def quantize_nodes(nodes, lo8, hi8):
    """Store child boxes (n, 3, 8) as 8-bit offsets from the node's box corner in power-of-two
    steps, rounded outwards: the box the device decodes, ``origin + q * scale`` in float32
    (exact product, one rounding, so an FMA gives the same value), always contains the child's
    float box. Empty lanes (lo = +inf) get q_lo = 255 > q_hi = 0: an inverted box never hits."""
    valid = np.isfinite(lo8)
    p = np.where(valid, lo8, np.inf).min(axis=2)  # (n, 3) node corner
    top = np.where(valid, hi8, -np.inf).max(axis=2)
    p = np.where(np.isfinite(p), p, 0).astype(np.float32)
    top = np.where(np.isfinite(top), top, 0).astype(np.float32)
    ext = top.astype(np.float64) - p
    with np.errstate(divide="ignore"):
        e = np.exp2(np.ceil(np.log2(np.where(ext > 0, ext / 255.0, 1.0))))
    e = np.maximum(e, 2.0**-100)
    lo64 = np.where(valid, lo8, 0).astype(np.float64)
    hi64 = np.where(valid, hi8, 0).astype(np.float64)
    for _ in range(64):
        e32 = e.astype(np.float32)[:, :, None]
        qlo = np.clip(np.floor((lo64 - p[:, :, None]) / e[:, :, None]), 0, 255)
        qhi = np.clip(np.ceil((hi64 - p[:, :, None]) / e[:, :, None]), 0, 255)
        for _fix in range(4):  # undo float32 rounding of the decoded box, step by step outwards
            dlo = p[:, :, None] + qlo.astype(np.float32) * e32
            dhi = p[:, :, None] + qhi.astype(np.float32) * e32
            bad_lo = valid & (dlo > lo8)
            bad_hi = valid & (dhi < hi8)
            if not (bad_lo.any() or bad_hi.any()):
                break
            qlo = np.where(bad_lo, np.maximum(qlo - 1, 0), qlo)
            qhi = np.where(bad_hi, qhi + 1, qhi)
        dlo = p[:, :, None] + np.minimum(qlo, 255).astype(np.float32) * e32
        dhi = p[:, :, None] + np.minimum(qhi, 255).astype(np.float32) * e32
        bad = (valid & ((dlo > lo8) | (dhi < hi8) | (qhi > 255))).any(axis=2)  # (n, 3)
        if not bad.any():
            break
        e = np.where(bad, e * 2, e)
    else:
        raise AssertionError("BVH node quantisation did not converge")
    qlo = np.where(valid, qlo, 255).astype(np.uint8)
    qhi = np.where(valid, qhi, 0).astype(np.uint8)
    nodes["origin"][:, :3] = p
    nodes["scale"][:, :3] = e.astype(np.float32)
    for a, ax in enumerate("xyz"):
        nodes["qlo_" + ax] = qlo[:, a]
        nodes["qhi_" + ax] = qhi[:, a]


def node_boxes(nodes):
    """Decoded child boxes lo, hi (n, 3, 8) float32 as the device sees them, and the lane mask."""
    o = nodes["origin"][:, :3, None]
    e = nodes["scale"][:, :3, None]
    qlo = np.stack([nodes["qlo_" + ax] for ax in "xyz"], 1)
    qhi = np.stack([nodes["qhi_" + ax] for ax in "xyz"], 1)
    valid = (qlo <= qhi).all(axis=1)
    return o + qlo.astype(np.float32) * e, o + qhi.astype(np.float32) * e, valid


def _wide_stats(nodes):
    """(depth, worst-case stack occupancy) of a packed wide tree."""
    n = len(nodes)
    depth = np.zeros(n, np.int64)
    stack = np.zeros(n, np.int64)
    depth[0], stack[0] = 1, 0
    internal = (nodes["count"] == 0) & node_boxes(nodes)[2]  # (n, WIDTH): lanes holding a wide child
    k = internal.sum(axis=1)
    child = nodes["child"].astype(np.int64)
    level = np.zeros(1, np.int64)
    while len(level):  # one tree level at a time, from the root
        w, lane = np.nonzero(internal[level])
        w = level[w]
        kids = child[w, lane]
        depth[kids] = depth[w] + 1
        stack[kids] = stack[w] + k[w] - 1  # siblings left on the stack while a child's subtree runs
        level = kids
    return int(depth.max()), int(stack.max()) + WIDTH


def build(vertices, triangles, vertices_close=None, max_leaf=8, bins=16, node_dtype=None, **sah) -> WideBVH:
    """Build the device BVH of a triangle mesh (float32 vertices, int triangles)."""
    if node_dtype is None:
        from .raycast import BVH_NODE8 as node_dtype  # noqa: PLC0415 (raycast imports this module)
    t0 = time.perf_counter()
    vertices = np.ascontiguousarray(vertices, np.float32)
    triangles = np.ascontiguousarray(triangles, np.int64).reshape(-1, 3)
    vc = None if vertices_close is None else np.ascontiguousarray(vertices_close, np.float32)
    if len(triangles) == 0:  # empty scene: a root with no children (every ray misses)
        nodes = np.zeros(1, dtype=node_dtype)
        quantize_nodes(
            nodes, np.full((1, 3, WIDTH), np.inf, np.float32), np.full((1, 3, WIDTH), -np.inf, np.float32)
        )
        nodes["child"] = -1
        binary = build_binary(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))
        return WideBVH(
            nodes,
            np.zeros((0, 19 if vc is not None else 10, 4), np.float32),
            binary,
            WIDTH,
            1,
            time.perf_counter() - t0,
            vc is not None,
        )
    lo, hi = triangle_bounds(vertices, triangles, vc)
    binary = build_binary(lo, hi, max_leaf=max_leaf, bins=bins, **sah)
    wide, wide_of = collapse(binary)
    nodes, packets = pack(binary, wide, wide_of, vertices, triangles, vc, node_dtype)
    depth, stack = _wide_stats(nodes)
    if stack > STACK_SIZE:
        raise RadiosityError(f"BVH too deep for the traversal stack ({stack} > {STACK_SIZE} entries)")
    return WideBVH(nodes, packets, binary, stack, depth, time.perf_counter() - t0, vc is not None)


def sah_cost(binary: BinaryBVH, c_trav=1.0, c_tri=1.0) -> float:
    """SAH cost of a binary tree relative to its root's surface area."""
    area = _area(binary.lo, binary.hi)
    root = area[0] if area[0] > 0 else 1.0
    internal = binary.count == 0
    return float((c_trav * area[internal].sum() + c_tri * (area * binary.count).sum()) / root)

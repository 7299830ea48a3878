"""Host-side BVH build with numpy: HLBVH with binned SAH on top and below, collapsed to 8-wide nodes.

Why this algorithm
- **Binned SAH** (Wald 2007) decides every split that shapes the tree: an LBVH (Morton order
  alone, Karras 2012) builds faster, but its splits ignore triangle sizes, and the bathroom
  mixes walls of metres with fittings of millimetres. Measured here (benchmarks/README.md,
  issue 15): Morton clusters of <= 16 under a radix-tree bottom took 10% more node visits per
  camera ray and 13% more per shadow ray than binned SAH over all triangles.
- **HLBVH** (Pantaleoni & Luebke 2010; Garanzha, Pantaleoni & McAllister 2011), because binned SAH
  over all 592k triangles made ~30 level passes over all of them (7-8 s for the bathroom on a
  quiet core, the largest fixed cost of a render). :func:`build_hlbvh`: one sort of 63-bit
  Morton codes of the centroids; :func:`radix_clusters` cuts the sorted codes into clusters of
  <= 64 triangles along their radix tree (one ``searchsorted`` per node, no data movement);
  binned SAH over the ~17k cluster boxes (16 bins, 3 axes, cluster sizes as weights) builds the
  top; binned SAH again over the triangles of each top leaf (a forest: all leaves in the same
  passes, 8 bins along each node's longest centroid axis, the node boxes taken from the
  parents' chosen bins) builds the bottom, ~5 passes instead of ~30. Triangles wider than 1/8
  of the scene sort apart (the codes' top bit) and are clusters of one, so a wall never joins
  a cluster of screws (as Vinkler et al. 2017's size bits; without it the SAH cost of a
  generated bathroom rose from 0.99 to 1.08 of the full build's). Bathroom: SAH cost 34.6
  against 33.9; node visits per ray +5% / -2% / +1.5% and packet tests -12% / +9% / -5%
  (camera / shadow / cosine rays): the same traversal work (benchmarks/README.md); 2.2-3.4x
  faster to build on a loaded machine.
  ``build(builder="sah")`` keeps the single binned-SAH build over all triangles as reference.
- **Level-synchronous**: a recursive per-node build would make one Python call per node
  (~10^5-10^6 for 600k triangles: minutes). Instead every node of one tree level is processed
  in the same numpy pass: bins of all nodes at once (1-D ``np.minimum.at`` on a key
  ``node*bins + bin``), prefix/suffix sweeps over the (nodes, bins) array, then a stable
  partition by ``2*node + side`` in O(n) with cumulative sums (the triangles' data moves with
  them, so every pass streams memory). Stable partitions and a stable sort keep the build
  deterministic: the same input gives the same tree (renders stay bit-identical run to run).
- **8-wide nodes**: PoCL does not vectorise a kernel with an inner loop across work-items, so
  the SIMD of the traversal comes from testing the 8 children of a node with ``float8`` ops in
  one work-item. The binary tree is collapsed greedily (open the child with the largest
  surface area until 8 children; Wald et al. 2008 / Ylitie et al. 2017 use the same idea), all
  wide nodes of a level at once.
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
    corners = [vertices[triangles[:, i]] for i in range(3)]  # three (T, 3) gathers: no (T, 3, 3) reduce
    if vertices_close is not None:
        corners += [vertices_close[triangles[:, i]] for i in range(3)]
    lo, hi = corners[0].copy(), corners[0].copy()
    for c in corners[1:]:
        np.minimum(lo, c, out=lo)
        np.maximum(hi, c, out=hi)
    if vertices_close is not None:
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


def _area_c32(lo, hi):
    """:func:`_area_c` in float32 (half the memory traffic; for small boxes)."""
    dx, dy, dz = (np.maximum(h - l, np.float32(0)) for l, h in zip(lo, hi))
    return dx * dy + dy * dz + dz * dx


def build_binary(
    lo,
    hi,
    max_leaf=8,
    bins=16,
    c_trav=2.0,
    c_tri=1.0,
    max_depth=64,
    split="sah",
    weights=None,
    segments=None,
    axes="all",
):
    """Binned-SAH binary BVH over boxes (lo, hi), built level by level (see module docstring).
    ``split="median"`` splits every node at the median of the input order instead (a reference
    tree for tests). ``weights`` (triangles per box, for clusters of triangles) replace the
    count of boxes in the SAH cost and in the leaf size bound ``max_leaf``. ``segments`` (box
    counts, the boxes grouped by segment in the input order) builds a forest: one tree per
    segment, whose roots are nodes 0 .. len(segments)-1. ``axes="longest"`` bins each node
    along the longest axis of its centroids' box only (Wald 2007), not along all three."""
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
    seg_count = np.array([n], np.int64) if segments is None else np.asarray(segments, np.int64)
    W = None if weights is None else np.asarray(weights, np.float64)  # moved with `tri`
    seg_w = seg_count if W is None else np.add.reduceat(W, np.cumsum(seg_count) - seg_count)
    node_base = 0
    depth = 0
    boxes = None  # node boxes of the next level, when the split bins give them
    while len(seg_count):
        k = len(seg_count)
        starts = np.concatenate([[0], np.cumsum(seg_count)[:-1]])
        sid = np.repeat(np.arange(k, dtype=np.int32), seg_count)
        longest = split == "sah" and axes == "longest"
        if boxes is None:  # the node boxes, unless the parents' chosen bins gave them
            nlo = np.stack([np.minimum.reduceat(E[r], starts) for r in (0, 1, 2)], 1)
            nhi = np.stack([np.maximum.reduceat(E[r], starts) for r in (3, 4, 5)], 1)
        else:
            nlo, nhi = boxes
        clo = np.stack([np.minimum.reduceat(E[r], starts) for r in (6, 7, 8)], 1)
        chi = np.stack([np.maximum.reduceat(E[r], starts) for r in (6, 7, 8)], 1)
        # binning of every node along every axis (or its longest one)
        best_cost = np.full(k, np.inf)
        best_axis = np.zeros(k, np.int64)
        best_bin = np.zeros(k, np.int64)
        # fewer bins when the nodes of this level are small (the (bins, nodes) arrays would
        # otherwise outgrow the triangle arrays at the deep levels)
        nb = int(min(bins, max(4, 2 * np.ceil(len(tri) / k))))
        scales = np.zeros((3, k), np.float32)
        if longest:  # one pass along each node's longest centroid axis
            passes = [np.argmax(chi - clo, axis=1)]
        else:
            passes = [np.full(k, a) for a in range(3 if split == "sah" else 0)]
        for a in passes:
            ar = np.arange(k)
            ext = (chi[ar, a] - clo[ar, a]).astype(np.float64)
            scale = np.where(ext > 0, nb * (1 - 1e-6) / np.where(ext > 0, ext, 1), 0.0).astype(np.float32)
            scales[a, ar] = scale
            coord = E[6 + a[0]] if len(passes) == 3 else E[6 + a[sid], np.arange(len(sid))]
            b = ((coord - clo[ar, a][sid]) * scale[sid]).astype(np.int32)
            np.clip(b, 0, nb - 1, out=b)
            key = sid * np.int32(nb) + b  # node-major: the scatter stays local (grouped by node)
            cnt = np.bincount(key, None if W is None else W, minlength=k * nb)
            cnt = np.ascontiguousarray(cnt.reshape(k, nb).T)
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
            rc = seg_w[None, :] - lc
            ok = (lc > 0) & (rc > 0)
            with np.errstate(invalid="ignore"):
                area = _area_c32 if longest else _area_c  # (float32: the bottom's small nodes)
                cost = np.where(ok, area(llo, lhi) * lc + area(rlo, rhi) * rc, np.inf)
            i = np.argmin(cost, axis=0)
            cbest = cost[i, np.arange(k)]
            better = cbest < best_cost
            best_cost = np.where(better, cbest, best_cost)
            best_axis = np.where(better, a, best_axis)
            best_bin = np.where(better, i, best_bin)
            if longest:  # the children's boxes: the sweeps at the chosen bin
                child_lo = [np.stack([x[c][i, ar] for c in range(3)], 1) for x in (llo, rlo)]
                child_hi = [np.stack([x[c][i, ar] for c in range(3)], 1) for x in (lhi, rhi)]
        parea = _area(nlo, nhi)
        with np.errstate(invalid="ignore", divide="ignore"):
            split_cost = c_trav + c_tri * best_cost / np.where(parea > 0, parea, 1.0)
        leaf_cost = c_tri * seg_w
        force_depth = depth >= max_depth - int(np.ceil(np.log2(max(n, 2)))) - 1
        no_split = ~np.isfinite(best_cost)
        is_leaf = (seg_count <= 1) | ((seg_w <= max_leaf) & ((leaf_cost <= split_cost) | no_split))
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
        split_ids = np.flatnonzero(is_split)
        split_n = seg_count[split_ids]
        s_sid = np.repeat(split_ids, split_n)
        seg_first = np.repeat(np.cumsum(split_n) - split_n, split_n)  # where each one's node starts
        if longest:  # one pass: its bins are the sides
            side = (b[s_idx] > best_bin[s_sid]).astype(np.int64)
        elif split == "sah":
            ax = best_axis[s_sid]
            scale_sel = scales[ax, s_sid]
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
        ex = np.cumsum(side) - side  # right-side elements before each one
        right_rank = ex - ex[seg_first]  # ... in its node
        left_rank = (np.arange(len(side)) - seg_first) - right_rank
        rank_in = np.where(side == 1, right_rank, left_rank)
        dest = new_start[newseg] + rank_in  # a move inside each node's range: cache-friendly
        src = np.empty_like(s_idx)  # the element that moves to each new position
        src[dest] = s_idx
        tri, E = tri[src], np.take(E, src, axis=1)  # one gather each (not a masked copy then a scatter)
        seg_count = new_count
        boxes = None
        if longest and not med.any():  # (median splits do not follow the bins)
            sp = np.flatnonzero(is_split)
            boxes = tuple(np.stack([b2[0][sp], b2[1][sp]], 1).reshape(-1, 3) for b2 in (child_lo, child_hi))
        if W is None:
            seg_w = seg_count
        else:
            W = W[src]
            seg_w = np.bincount(newseg, W[dest], minlength=2 * nsplit)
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


def _spread21(x):
    """Bits 0..20 of *x* moved to bits 0, 3, 6, ..., 60 (uint64)."""
    x = x.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in (
        (32, 0x1F00000000FFFF),
        (16, 0x1F0000FF0000FF),
        (8, 0x100F00F00F00F00F),
        (4, 0x10C30C30C30C30C3),
        (2, 0x1249249249249249),
    ):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def morton_codes(cent):
    """63-bit Morton codes (21 bits per axis) of points (n, 3), quantised in the cube around
    their bounding box (cubical cells split a room's walls and floor alike)."""
    lo = cent.min(0).astype(np.float64)
    ext = float((cent.max(0) - lo).max())
    s = 2.0**21 / ext if ext > 0 else 0.0
    q = np.clip(((cent - lo) * s).astype(np.int64), 0, 2**21 - 1)
    one, two = np.uint64(1), np.uint64(2)
    return (_spread21(q[:, 0]) << two) | (_spread21(q[:, 1]) << one) | _spread21(q[:, 2])


def _bit_length(x):
    """Bit length of uint64 values (0 for 0), exact: each 32-bit half is exact in float64."""
    hi = (x >> np.uint64(32)).astype(np.float64)
    lo = (x & np.uint64(0xFFFFFFFF)).astype(np.float64)
    return np.where(hi > 0, 32 + np.frexp(hi)[1], np.frexp(lo)[1]).astype(np.int64)


def build_hlbvh(
    lo,
    hi,
    max_leaf=8,
    bins=16,
    c_trav=2.0,
    c_tri=1.0,
    cluster=64,
    big_depth=3,
    bottom_axes="longest",
    bottom_bins=8,
    **sah,
):
    """HLBVH (Pantaleoni & Luebke 2010; Garanzha et al. 2011): one Morton sort, clusters of at
    most *cluster* triangles from the radix tree of the codes, a binned-SAH tree over the
    clusters' boxes, then binned SAH again over the triangles of each of its leaves (see the
    module docstring). Triangles wider than 2**-big_depth of the scene are clusters of one."""
    lo = np.ascontiguousarray(lo, np.float32)
    hi = np.ascontiguousarray(hi, np.float32)
    n = len(lo)
    if n <= cluster:  # one cluster: the SAH build over all triangles is the same work
        return build_binary(lo, hi, max_leaf, bins, c_trav, c_tri, **sah)
    cent = (lo + hi) * np.float32(0.5)
    codes = morton_codes(cent)
    if big_depth is not None:  # the top bit: big triangles sort after the others
        ext = float((cent.max(0) - cent.min(0)).max())
        big = (hi - lo).max(1) > ext * 2.0**-big_depth
        codes |= big.astype(np.uint64) << np.uint64(63)
    perm = np.argsort(codes, kind="stable")  # stable: equal codes keep the input order
    codes = codes[perm]
    start, end = radix_clusters(codes, cluster)
    slo, shi = lo[perm], hi[perm]
    clo = np.stack([np.minimum.reduceat(slo[:, a], start) for a in range(3)], 1)
    chi = np.stack([np.maximum.reduceat(shi[:, a], start) for a in range(3)], 1)
    size = end - start
    top = build_binary(clo, chi, max_leaf, bins, c_trav, c_tri, weights=size, **sah)
    # the triangles of each top leaf, leaf after leaf (breadth-first)
    tleaf = np.flatnonzero(top.left < 0)
    cl = top.order[_ranges(top.first[tleaf], top.count[tleaf])]
    tris = perm[_ranges(start[cl], size[cl])]
    per_leaf = np.add.reduceat(size[cl], np.cumsum(top.count[tleaf]) - top.count[tleaf])
    bottom = build_binary(
        lo[tris], hi[tris], max_leaf, bottom_bins, c_trav, c_tri, segments=per_leaf, axes=bottom_axes, **sah
    )
    bottom.order = tris[bottom.order]
    return _join(top, tleaf, bottom)


def radix_clusters(codes, cluster):
    """Clusters of sorted codes: the nodes of their radix tree (Karras 2012's LBVH hierarchy)
    that hold at most *cluster* codes under a parent with more, found top down one level at a
    time (a range splits where its highest differing bit turns to 1: one ``searchsorted`` on
    the sorted codes; a range of equal codes at its middle). Codes with the top bit set (big
    triangles) split down to one code each. Returns (start, end) ranges, in code order."""
    n = len(codes)
    s, e = np.zeros(1, np.int64), np.full(1, n, np.int64)
    done_s, done_e = [], []
    top = np.uint64(63)
    while len(s):
        first, last = codes[s], codes[e - 1]
        big = (first >> top) == 1
        split = (e - s > 1) & (((first >> top) != (last >> top)) | big | (e - s > cluster))
        done_s.append(s[~split])
        done_e.append(e[~split])
        ss, ee, first, last = s[split], e[split], first[split], last[split]
        x = first ^ last
        sh = np.maximum(_bit_length(x) - 1, 0).astype(np.uint64)
        m = np.searchsorted(codes, (last >> sh) << sh)  # first code with the differing bit set
        m = np.where(x == 0, (ss + ee) // 2, m)
        s, e = np.stack([ss, m], 1).ravel(), np.stack([m, ee], 1).ravel()
    s, e = np.concatenate(done_s), np.concatenate(done_e)
    o = np.argsort(s)
    return s[o], e[o]


def _join(top, tleaf, bottom):
    """One breadth-first BinaryBVH from the top tree and the forest below it (tree j of the
    forest replaces top leaf tleaf[j])."""
    nt = len(top.left)
    nb = len(bottom.left)
    # combined node ids: top nodes [0, nt), forest nodes nt + [0, nb)
    redirect = np.arange(nt + nb)
    redirect[tleaf] = nt + np.arange(len(tleaf))
    c0 = np.concatenate([top.left, np.where(bottom.left >= 0, nt + bottom.left, -1)])
    lo_all = np.concatenate([top.lo, bottom.lo])
    hi_all = np.concatenate([top.hi, bottom.hi])
    first = np.concatenate([np.zeros(nt, np.int64), bottom.first])
    count = np.concatenate([np.zeros(nt, np.int64), bottom.count])
    ids = redirect[:1]
    out_ids, out_left = [], []
    base = 0
    while len(ids):
        k = len(ids)
        inn = c0[ids] >= 0
        lf = np.full(k, -1, np.int64)
        lf[inn] = base + k + 2 * np.arange(int(inn.sum()))
        out_ids.append(ids)
        out_left.append(lf)
        base += k
        kids = c0[ids[inn]]
        ids = redirect[np.stack([kids, kids + 1], 1).ravel()]
    ids = np.concatenate(out_ids)
    new_left = np.concatenate(out_left)
    cnt = count[ids]
    new_first = np.cumsum(cnt) - cnt
    order = bottom.order[_ranges(first[ids], cnt)]
    return BinaryBVH(lo_all[ids], hi_all[ids], new_left, new_first, cnt, order)


def _ranges(starts, counts):
    """Concatenated aranges [s, s+c) for each pair (s, c)."""
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    off = np.cumsum(counts) - counts
    return np.repeat(np.asarray(starts, np.int64) - off, counts) + np.arange(total)


def collapse(binary: BinaryBVH, width=WIDTH):
    """Greedy collapse of the binary tree: each wide node takes a binary node and repeatedly
    opens its internal child of largest surface area until it has *width* children (ties: the
    lowest lane). All wide nodes of one wide level open their children together.
    Returns (binary node id per lane, (W, width), -1 for empty lanes; wide node of each binary
    node that heads one, else -1)."""
    area = _area(binary.lo, binary.hi)
    left = binary.left
    nb = len(left)
    wide_index = np.full(nb, -1, np.int64)
    wide_index[0] = 0
    rows = []
    level = np.zeros(1, np.int64)
    base = 0
    while len(level):
        k = len(level)
        lanes = np.full((k, width), -1, np.int64)
        root_leaf = left[level] < 0  # a leaf as root: one-child wide node
        lanes[:, 0] = np.where(root_leaf, level, left[level])
        lanes[:, 1] = np.where(root_leaf, -1, left[level] + 1)
        r = np.arange(k)
        for j in range(2, width):
            valid = lanes >= 0
            inner = valid & (left[np.maximum(lanes, 0)] >= 0)
            score = np.where(inner, area[np.maximum(lanes, 0)], -1.0)
            best = np.argmax(score, axis=1)
            has = inner[r, best]
            if not has.any():
                break
            c = lanes[r[has], best[has]]
            lanes[r[has], best[has]] = left[c]
            lanes[r[has], j] = left[c] + 1
        # lane order: leaves, then internal children by decreasing area, then empty lanes.
        # Occlusion rays push internal children unsorted and pop the last first, so the
        # smallest boxes are tried first (measured: 1% fewer node visits than the reverse
        # order on the office's shadow rays, 10% fewer than by increasing area)
        valid = lanes >= 0
        inner = valid & (left[np.maximum(lanes, 0)] >= 0)
        by_area = np.argsort(-area[np.maximum(lanes, 0)], axis=1, kind="stable")
        cls = np.where(~valid, 2, np.where(inner, 1, 0))
        by_cls = np.argsort(np.take_along_axis(cls, by_area, 1), axis=1, kind="stable")
        lanes = np.take_along_axis(lanes, np.take_along_axis(by_area, by_cls, 1), axis=1)
        rows.append(lanes)
        flat = lanes.ravel()
        kids = flat[(flat >= 0) & (left[np.maximum(flat, 0)] >= 0)]  # row-major: wide order
        wide_index[kids] = base + k + np.arange(len(kids))
        base += k
        level = kids
    return np.concatenate(rows), wide_index


def pack(binary: BinaryBVH, lanes, wide_index, vertices, triangles, vertices_close=None, node_dtype=None):
    """Flatten to device arrays: BVHNode8 records and 4-triangle SoA packets."""
    motion = vertices_close is not None
    nf4 = 19 if motion else 10
    nw = len(lanes)
    valid = lanes >= 0
    kids = lanes[valid]  # row-major: one node's leaves sit together in the packets
    w_of, lane = np.nonzero(valid)
    is_leaf = binary.count[kids] > 0
    leaf_ids = kids[is_leaf]
    leaf_count = binary.count[leaf_ids]
    npk = (leaf_count + PACKET - 1) // PACKET
    pk_start = np.cumsum(npk) - npk
    packet_of_leaf = np.full(len(binary.count), -1, np.int64)
    packet_of_leaf[leaf_ids] = pk_start
    total_pk = int(npk.sum())
    # every triangle slot -> (packet, lane)
    local = np.arange(int(leaf_count.sum())) - np.repeat(np.cumsum(leaf_count) - leaf_count, leaf_count)
    tri_ids = binary.order[np.repeat(binary.first[leaf_ids], leaf_count) + local]
    slot = np.repeat(pk_start, leaf_count) * PACKET + local  # packet * PACKET + lane
    prim = np.full(total_pk * PACKET, -1, np.int32)
    prim[slot] = tri_ids
    packets = np.zeros((nf4, 4 * total_pk), np.float32)  # field-major while filling: row scatters
    tv = np.ascontiguousarray(triangles[tri_ids].T)  # component-major: contiguous 1-D gathers
    for base, verts in ((0, vertices), (10, vertices_close)) if motion else ((0, vertices),):
        vt = np.ascontiguousarray(verts.T)
        for vi in range(3):
            for c in range(3):
                packets[base + 3 * vi + c, slot] = vt[c][tv[vi]]
    packets[9] = prim.view(np.float32)
    packets = np.ascontiguousarray(packets.reshape(nf4, total_pk, 4).transpose(1, 0, 2))

    nodes = np.zeros(nw, dtype=node_dtype)
    lo8 = np.full((nw, 3, WIDTH), np.inf, np.float32)
    hi8 = np.full((nw, 3, WIDTH), -np.inf, np.float32)
    child = np.full((nw, WIDTH), -1, np.int32)
    count = np.zeros((nw, WIDTH), np.int32)
    lo8[w_of, :, lane] = binary.lo[kids]
    hi8[w_of, :, lane] = binary.hi[kids]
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


def build(
    vertices, triangles, vertices_close=None, max_leaf=8, bins=16, node_dtype=None, builder="hlbvh", **sah
) -> WideBVH:
    """Build the device BVH of a triangle mesh (float32 vertices, int triangles). *builder*:
    ``"hlbvh"`` (:func:`build_hlbvh`) or ``"sah"`` (:func:`build_binary` over all triangles:
    the slower reference whose tree it matches in quality)."""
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
    if builder == "hlbvh":
        binary = build_hlbvh(lo, hi, max_leaf=max_leaf, bins=bins, **sah)
    elif builder == "sah":
        binary = build_binary(lo, hi, max_leaf=max_leaf, bins=bins, **sah)
    else:
        raise ValueError(f"unknown BVH builder {builder!r}")
    lanes, wide_index = collapse(binary)
    nodes, packets = pack(binary, lanes, wide_index, vertices, triangles, vc, node_dtype)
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

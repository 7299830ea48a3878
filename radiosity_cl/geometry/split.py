"""Meshing that follows the geometry: surfaces cut where other surfaces touch or pierce them.

Why: an element that straddles the base of a wall averages the lit and the dark side into one
radiosity, and a vertex shared by elements on both sides averages them again when values are
interpolated: light leaks under walls, table legs and boxes (Baum, Mann, Smith, Winget 1991,
"Making radiosity usable"; Lischinski, Tampieri, Greenberg 1992, "Discontinuity meshing", whose
D0 discontinuities these contact lines are). This module finds those lines on the refined
element mesh and makes them element boundaries with separate vertices on each side.

How (:func:`split_contacts`, called by ``elements.build_elements`` on the refined triangles):
1. Contacts. Triangle pairs of DIFFERENT shapes whose bounding boxes (grown by ``tol``) overlap
   are found by descending an implicit BVH (Morton-sorted leaves) against itself, all numpy;
   between the budget's rebuilds only pairs with a triangle of a re-meshed shape are searched
   for again (:func:`_pairs_with_origin`), and the other pairs keep their segments. Each pair's
   intersection segment follows
   Moeller 1997: the two triangles' intervals on the line where their planes meet, overlapped.
   Vertices within ``tol`` of the other plane count as on it, so a wall standing exactly on a
   floor touches it along its base. Coplanar pairs (a rug on a floor) are skipped. Each of the
   two triangles gets the segment.
2. Cuts. A triangle whose segment's supporting line crosses its interior (vertices farther than
   ``tol`` on both sides) is cut along that line (the chord, clipped to the triangle) into convex
   cells. Points where chords cross the triangle's edges are inserted in the neighbour across
   the edge too, and segment end points on the chords too, so the mesh stays conforming (no
   T-junctions inside a surface). Cells with more than 3 corners are fanned from a corner that
   gives no degenerate triangle (else from their centroid). A triangle cut by an earlier call
   with the same cache, from the same inputs (corners, vertex order, segments, edge points:
   :func:`_cut_key`), gets that cut again, renumbered (clusters keep their triangles between
   the budget's rebuilds; stats ``triangles_cut_reused``).
3. Sharp edges and vertices. An edge lying on a contact segment is SHARP. Every vertex on a sharp
   edge gets one copy per wedge of its triangle fan between sharp edges (an "edge split"): the
   two sides of a wall's base never share a vertex, so per-vertex averages do not cross it,
   while a vertex at the free end of a contact line (a wall ending in a room) stays shared.
4. Elements. The triangles of an element are grouped into pieces connected across non-sharp
   edges; each piece becomes an element. (Cluster elements, which may already be disconnected,
   keep their parts that touch no sharp edge together in one element.)

Limits: at most ``MAX_CUTS`` chords per triangle (the longest contacts), and contacts of one
shape shorter in total than ``MIN_REL_LENGTH`` element sizes within an element are ignored
(stats ``segments_ignored``); coplanar overlaps are not cut; contacts inside one shape (a
self-intersecting mesh) are not looked for.

Cost (process CPU seconds of ``build_elements``, 2-core machine shared with other jobs, load 3-5,
default 1000 elements): Cornell box 0.07-0.08 (two builds); office 2-3 (2 builds); bathroom (592k
triangles, ~3.3k rebuilt per cut) ~15-20 (2 builds; the BSDF albedos ~3 of it), of which the cut of
the first build ~8 (contacts ~4, the pair search ~2.3 of them; the per-triangle loop ~2: plain Python
floats per point, numpy's per-call overhead on 3-vectors cost 10x more), of the second ~4.7 (its
contacts and most of its cuts reused). What to speed up next: the first build's pair search and
loop (a cut of the source triangles shared by the budget's builds), then the whole-mesh passes
restricted to the triangles near contacts.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

#: contact tolerance relative to the scene's bounding-box diagonal (float32 coordinates carry
#: ~1e-7 relative error; a wall modelled "on" a floor after a rotation is off by a few of those)
REL_TOL = 1e-5

#: most chords one triangle is cut along (the longest contacts)
MAX_CUTS = 8

#: contacts shorter than this times the target element size are ignored (elements.py passes it)
MIN_REL_LENGTH = 0.25

#: set False to build meshes that ignore contacts (the behaviour the leak tests guard against)
ENABLED = True


@dataclasses.dataclass
class SplitResult:
    triangles: np.ndarray  # int64 (T', 3) into the extended vertex list
    tri_parent: np.ndarray  # int64 (T',): input triangle each output triangle lies in
    new_parent_tri: np.ndarray  # int64 (M,): triangle in which new vertex V+k lies
    new_bary: np.ndarray  # float64 (M, 3): its barycentric coordinates there
    copy_of: np.ndarray  # int64 (C,): vertex V+M+k is a copy of this vertex (after new ones)
    tri_element: np.ndarray  # int64 (T',): new element of each output triangle
    elem_parent: np.ndarray  # int64 (N',): input element each new element comes from
    elem_changed: np.ndarray  # bool (N',): the element's region differs from its parent's
    elem_retri: np.ndarray  # bool (N',): same region as its parent, but other triangles
    stats: dict

    def extend(self, attr, tris_in, normalize=False):
        """*attr* (V, k) per input vertex -> per output vertex (new points interpolated)."""
        if attr is None:
            return None
        a = np.asarray(attr, np.float64)
        p = a[tris_in[self.new_parent_tri]]  # (M, 3, k)
        new = np.einsum("mi,mik->mk", self.new_bary, p)
        if normalize and len(new):
            new /= np.maximum(np.linalg.norm(new, axis=1, keepdims=True), 1e-30)
        ext = np.concatenate([a, new])
        return np.concatenate([ext, ext[self.copy_of]]).astype(np.asarray(attr).dtype)


# {{{ contacts


def _candidate_pairs(lo, hi, tri_shape):
    """Pairs (i, j), i < j, of triangles of different shapes with overlapping boxes: a
    simultaneous descent of one BVH against itself, one numpy pass per level over all node pairs
    in flight. The BVH is implicit (an LBVH): triangles sorted by the Morton code of their box
    centre, leaves of LEAF consecutive ones, a complete binary tree over the leaves in heap order
    (node k has children 2k, 2k + 1), bounds reduced level by level; node pairs whose subtrees
    hold one and the same shape are pruned."""
    from .elements import _morton  # noqa: PLC0415 (elements imports this module)

    T = len(lo)
    if T < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    LEAF = 4
    order = np.argsort(_morton((lo + hi) / 2), kind="stable")
    n_leaves = 1 << max(0, int(np.ceil(np.log2(-(-T // LEAF)))))
    slots = n_leaves * LEAF
    tri_of_slot = np.full(slots, -1, np.int64)
    tri_of_slot[:T] = order
    slo = np.full((slots, 3), np.inf)
    shi = np.full((slots, 3), -np.inf)
    slo[:T], shi[:T] = lo[order], hi[order]
    ssh = np.full(slots, -1, np.int64)
    ssh[:T] = tri_shape[order]
    nlo = np.empty((2 * n_leaves, 3))
    nhi = np.empty((2 * n_leaves, 3))
    smin = np.empty(2 * n_leaves, np.int64)
    smax = np.empty(2 * n_leaves, np.int64)
    big = np.iinfo(np.int64).max
    # leaf bounds: min / max over the LEAF slots as elementwise ops on slices (exact, and many
    # times faster than a reduction over a short middle axis)
    nlo[n_leaves:] = functools.reduce(np.minimum, [slo[k::LEAF] for k in range(LEAF)])
    nhi[n_leaves:] = functools.reduce(np.maximum, [shi[k::LEAF] for k in range(LEAF)])
    ssh_min = np.where(ssh < 0, big, ssh)
    smin[n_leaves:] = functools.reduce(np.minimum, [ssh_min[k::LEAF] for k in range(LEAF)])
    smax[n_leaves:] = functools.reduce(np.maximum, [ssh[k::LEAF] for k in range(LEAF)])
    k = n_leaves
    while k > 1:
        h = k // 2
        c = np.arange(k, 2 * k)
        nlo[h:k] = np.minimum(nlo[c[0::2]], nlo[c[1::2]])
        nhi[h:k] = np.maximum(nhi[c[0::2]], nhi[c[1::2]])
        smin[h:k] = np.minimum(smin[c[0::2]], smin[c[1::2]])
        smax[h:k] = np.maximum(smax[c[0::2]], smax[c[1::2]])
        k = h
    # one contiguous array per axis: gathers from them are faster than from a column
    nloT, nhiT = nlo.T.copy(), nhi.T.copy()
    sloT, shiT = slo.T.copy(), shi.T.copy()
    A, B = np.ones(1, np.int64), np.ones(1, np.int64)
    while True:
        sA = smin[A]
        keep = ~((sA == smax[A]) & (smin[B] == smax[B]) & (sA == smin[B]))
        A, B = A[keep], B[keep]
        for k in range(3):  # one axis at a time, on the survivors
            keep = (nloT[k][A] <= nhiT[k][B]) & (nloT[k][B] <= nhiT[k][A])
            A, B = A[keep], B[keep]
        if len(A) == 0 or A[0] >= n_leaves:
            break
        same = A == B
        sa, A, B = A[same], A[~same], B[~same]
        A = np.concatenate([2 * sa, 2 * sa, 2 * sa + 1, 2 * A, 2 * A, 2 * A + 1, 2 * A + 1])
        B = np.concatenate([2 * sa, 2 * sa + 1, 2 * sa + 1, 2 * B, 2 * B + 1, 2 * B, 2 * B + 1])
    if len(A) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pa, pb = A - n_leaves, B - n_leaves
    # slot pairs of the leaf pairs, row-major (leaf pair, slot of a, slot of b), of the slots of
    # a whose box meets b's leaf box and the slots of b whose box meets a's (necessary
    # conditions, so the order is kept); then the exact tests on the slot pairs (empty slots
    # have shape -1 and empty boxes, so they fail the box test). Leaves' slots are gathered as
    # (LEAF, 3) blocks, in chunks of leaf pairs
    # (the two necessary conditions on float32 copies, see _f32: half the memory traffic)
    SL, SH = _f32(slo).reshape(n_leaves, LEAF, 3), _f32(shi).reshape(n_leaves, LEAF, 3)
    nlo, nhi = _f32(nlo), _f32(nhi)
    below = np.arange(LEAF)[:, None] < np.arange(LEAF)[None, :]  # ka < kb
    out_a, out_b = [], []
    chunk = 1 << 18
    for c0 in range(0, len(pa), chunk):
        ca, cb = pa[c0 : c0 + chunk], pb[c0 : c0 + chunk]
        la, ha, lb, hb = SL[ca], SH[ca], SL[cb], SH[cb]  # (n, LEAF, 3)
        nla, nha = nlo[ca + n_leaves][:, None], nhi[ca + n_leaves][:, None]  # (n, 1, 3)
        nlb, nhb = nlo[cb + n_leaves][:, None], nhi[cb + n_leaves][:, None]
        ma = (la <= nhb) & (nlb <= ha)
        mb = (lb <= nha) & (nla <= hb)
        ma = ma[..., 0] & ma[..., 1] & ma[..., 2]  # (n, LEAF): slot of a meets leaf b
        mb = mb[..., 0] & mb[..., 1] & mb[..., 2]
        m = ma[:, :, None] & mb[:, None, :]
        m &= (ca != cb)[:, None, None] | below[None]
        i, ka, kb = np.nonzero(m)
        sa, sb = ca[i] * LEAF + ka, cb[i] * LEAF + kb
        ok = ssh[sa] != ssh[sb]
        sa, sb = sa[ok], sb[ok]
        for k in range(3):
            ok = (sloT[k][sa] <= shiT[k][sb]) & (sloT[k][sb] <= shiT[k][sa])
            sa, sb = sa[ok], sb[ok]
        out_a.append(sa)
        out_b.append(sb)
    sa, sb = np.concatenate(out_a), np.concatenate(out_b)
    ta, tb = tri_of_slot[sa], tri_of_slot[sb]
    return np.minimum(ta, tb), np.maximum(ta, tb)


def _f32(x):
    """float32 copies for a prefilter of ``<=`` tests on float64 values: rounding to nearest is
    monotone, so a <= b implies f32(a) <= f32(b) (no pair that meets is lost; the exact tests
    follow on the survivors)."""
    return x.astype(np.float32)


def _traversal_order(lo, hi, a, b, with_order=False):
    """Sort pairs (a, b) (a < b) into the order in which :func:`_candidate_pairs` lists them.

    That order is a function of the leaves the two triangles lie in: each level of the descent
    appends the children of the surviving node pairs in 7 groups (3 for a node paired with
    itself, 4 for two nodes), each group in the order of the parents, so a leaf pair's rank is
    its group at the deepest level, then at the level above, and so on up to the root (digits in
    base 7, the deepest most significant), and within a leaf pair the slots row-major. Returns
    (a, b) sorted (and the permutation, *with_order*), or None when the key would not fit in 63
    bits."""
    from .elements import _morton  # noqa: PLC0415 (elements imports this module)

    LEAF = 4
    T = len(lo)
    order = np.argsort(_morton((lo + hi) / 2), kind="stable")
    n_leaves = 1 << max(0, int(np.ceil(np.log2(-(-T // LEAF)))))
    depth = n_leaves.bit_length() - 1
    if depth > 20:
        return None
    slot = np.empty(T, np.int64)
    slot[order] = np.arange(T)
    sa, sb = slot[a], slot[b]
    swap = sa > sb  # the first of a pair is the one in the lower slot
    sa, sb = np.where(swap, sb, sa), np.where(swap, sa, sb)
    na, nb = sa // LEAF + n_leaves, sb // LEAF + n_leaves  # heap indices of the leaves
    key = np.zeros(len(a), np.int64)
    for level in range(depth):  # from the leaves up: the first digit is the most significant
        ca, cb = na & 1, nb & 1
        na, nb = na >> 1, nb >> 1
        g = np.where(na == nb, ca + cb, 3 + 2 * ca + cb)
        key += g * 7 ** (depth - 1 - level)
    key = key * 16 + (sa % LEAF) * 4 + sb % LEAF
    o = np.argsort(key, kind="stable")
    return (a[o], b[o], o) if with_order else (a[o], b[o])


def _pairs(lo, hi, tri_shape, P, tol, cache):
    """:func:`_candidate_pairs`, reusing the pairs of the previous call made with *cache* (see
    :func:`_pairs_with_origin`)."""
    return _pairs_with_origin(lo, hi, tri_shape, P, tol, cache)[:2]


def _pairs_with_origin(lo, hi, tri_shape, P, tol, cache):
    """:func:`_candidate_pairs`, reusing the pairs of the previous call made with *cache*; and
    per pair its index among that call's pairs (-1: searched for by this call).

    Between the budget's rebuilds (``elements.build_elements``) only some shapes are meshed anew
    (subdivided ones); clusters keep their triangles as they are. A shape whose triangles are
    exactly those of the previous call keeps its pairs with other such shapes; only pairs with
    a triangle of a changed shape are searched for (:func:`_changed_pairs`). The merged pairs
    are put in the order a full search gives (:func:`_traversal_order`), so the cut is the same."""
    T = len(lo)
    if cache is None or T < 2:
        a, b = _candidate_pairs(lo, hi, tri_shape)
        return a, b, np.full(len(a), -1, np.int64)
    n_sh = int(tri_shape.max()) + 1
    by_shape = np.argsort(tri_shape, kind="stable")
    first = np.searchsorted(tri_shape[by_shape], np.arange(n_sh + 1))
    local = np.empty(T, np.int64)
    local[by_shape] = np.arange(T) - first[tri_shape[by_shape]]
    Ps = P[by_shape]
    prev = cache.get("pairs")
    stable = np.zeros(n_sh, bool)
    if prev is not None and prev["n_shapes"] == n_sh and prev["tol"] == tol:
        for k in range(n_sh):
            a0, a1 = prev["first"][k], prev["first"][k + 1]
            b0, b1 = first[k], first[k + 1]
            stable[k] = a1 - a0 == b1 - b0 and b1 > b0 and np.array_equal(prev["P"][a0:a1], Ps[b0:b1])
    res = None
    if stable.any():
        st = stable[tri_shape]
        a1, b1 = _changed_pairs(lo, hi, np.where(st, n_sh, tri_shape), ~st)
        # the previous call's pairs between unchanged shapes, in this call's numbering
        ps_a, pl_a, ps_b, pl_b = prev["pairs"]
        keep = stable[ps_a] & stable[ps_b]
        a0 = by_shape[first[ps_a[keep]] + pl_a[keep]]
        b0 = by_shape[first[ps_b[keep]] + pl_b[keep]]
        a = np.r_[np.minimum(a0, b0), a1]
        b = np.r_[np.maximum(a0, b0), b1]
        origin = np.r_[np.flatnonzero(keep), np.full(len(a1), -1, np.int64)]
        res = _traversal_order(lo, hi, a, b, with_order=True)
        if res is not None:
            res = (res[0], res[1], origin[res[2]])
    if res is None:
        a, b = _candidate_pairs(lo, hi, tri_shape)
        res = (a, b, np.full(len(a), -1, np.int64))
    a, b, origin = res
    cache["pairs"] = {
        "n_shapes": n_sh,
        "first": first,
        "P": Ps,
        "tol": tol,
        "pairs": (tri_shape[a], local[a], tri_shape[b], local[b]),
    }
    return a, b, origin


#: :func:`_changed_pairs` tests the changed triangles against all by brute force up to this many
#: box tests (beyond, the descent)
BRUTE_PAIR_TESTS = 50_000_000


def _changed_pairs(lo, hi, sid, changed):
    """Pairs (i, j), i < j, of triangles of different *sid* with overlapping boxes and at least
    one of them *changed*, in no particular order: the pairs :func:`_candidate_pairs` finds
    when every unchanged triangle has one and the same *sid*. A few changed triangles (a
    re-meshed small shape among large clusters) are tested against all triangles directly,
    without building a tree over all of them."""
    c = np.flatnonzero(changed)
    T = len(lo)
    if len(c) * T > BRUTE_PAIR_TESTS:
        return _candidate_pairs(lo, hi, sid)
    out_a, out_b = [], []
    if len(c) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # only triangles whose boxes meet the changed triangles' bounding box can pair with them
    near = np.ones(T, bool)
    for k in range(3):
        near &= (lo[:, k] <= hi[c, k].max()) & (hi[:, k] >= lo[c, k].min())
    cand = np.flatnonzero(near)
    clo, chi = lo[cand], hi[cand]
    rows = max(1, 4_000_000 // max(len(cand), 1))
    for s0 in range(0, len(c), rows):
        ci = c[s0 : s0 + rows]
        ok = sid[ci][:, None] != sid[cand][None, :]
        for k in range(3):
            ok &= (lo[ci, k][:, None] <= chi[None, :, k]) & (clo[None, :, k] <= hi[ci, k][:, None])
        # a pair of two changed triangles once, from the lower one
        ok &= ~changed[cand][None, :] | (cand[None, :] > ci[:, None])
        i, j = np.nonzero(ok)
        i, j = ci[i], cand[j]
        out_a.append(np.minimum(i, j))
        out_b.append(np.maximum(i, j))
    if not out_a:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_a).astype(np.int64), np.concatenate(out_b).astype(np.int64)


def _member(x, keys):
    """np.isin(x, keys) for int64 codes, by binary search in the sorted (few) *keys* instead of
    a sort of all of *x*."""
    k = np.unique(keys)
    if len(k) == 0:
        return np.zeros(x.shape, bool)
    i = np.minimum(np.searchsorted(k, x), len(k) - 1)
    return k[i] == x


def _occurrences(x, keys):
    """How often each of *keys* occurs in *x* (int64 codes)."""
    k, inv = np.unique(keys, return_inverse=True)
    if len(k) == 0:
        return np.zeros(len(keys), np.int64)
    i = np.minimum(np.searchsorted(k, x), len(k) - 1)
    hit = k[i] == x
    return np.bincount(i[hit], minlength=len(k))[inv.ravel()]


def _pair_segments(Pa, Pb, tol):
    """Per triangle pair (Pa[i], Pb[i]): whether they meet in a segment (Moeller 1997; see
    :func:`contact_segments`) and its end points (zeros where not). Row by row."""
    M = len(Pa)
    ok_out, p0_out, p1_out = np.zeros(M, bool), np.zeros((M, 3)), np.zeros((M, 3))
    if M == 0:
        return ok_out, p0_out, p1_out
    na, offa = _unit_normals(Pa)
    nb, offb = _unit_normals(Pb)
    db = np.einsum("mkc,mc->mk", Pb, na) - offa[:, None]
    da = np.einsum("mkc,mc->mk", Pa, nb) - offb[:, None]
    db = np.where(np.abs(db) < tol, 0.0, db)
    da = np.where(np.abs(da) < tol, 0.0, da)

    def straddles(d):
        return ~((d > 0).all(1) | (d < 0).all(1)) & (d != 0).any(1)

    ok = straddles(da) & straddles(db)
    direction = np.cross(na, nb)
    dn = np.linalg.norm(direction, axis=1)
    ok &= dn > 1e-9
    rows = np.flatnonzero(ok)
    Pa, Pb, da, db = Pa[ok], Pb[ok], da[ok], db[ok]
    direction = direction[ok] / dn[ok][:, None]
    amin, amax, pamin, pamax = _plane_interval(Pa, da, direction)
    bmin, bmax, pbmin, pbmax = _plane_interval(Pb, db, direction)
    s0, s1 = np.maximum(amin, bmin), np.minimum(amax, bmax)
    ok = s1 - s0 > tol
    p0 = np.where((amin >= bmin)[:, None], pamin, pbmin)
    p1 = np.where((amax <= bmax)[:, None], pamax, pbmax)
    ok_out[rows] = ok
    p0_out[rows], p1_out[rows] = p0, p1
    return ok_out, p0_out, p1_out


def _unit_normals(P):
    """Unit normals of triangles P (M, 3, 3) and their planes' offsets n . P[:, 0] (row by row:
    the same values for a row whatever other rows are computed with it)."""
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return n, np.einsum("ij,ij->i", n, P[:, 0])


def _plane_interval(P, d, direction):
    """Where triangles P (M, 3, 3) with signed distances d (M, 3) (snapped: 0 = on the plane)
    meet the plane: (min, max) of the projection on *direction*, and the two points."""
    cand, valid = [], []
    for k in range(3):
        cand.append(P[:, k])
        valid.append(d[:, k] == 0)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        da, db = d[:, a], d[:, b]
        cross = da * db < 0
        t = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
        cand.append(P[:, a] + t[:, None] * (P[:, b] - P[:, a]))
        valid.append(cross)
    C = np.stack(cand, 1)  # (M, 6, 3)
    V = np.stack(valid, 1)
    s = np.einsum("mkc,mc->mk", C, direction)
    smin = np.where(V, s, np.inf)
    smax = np.where(V, s, -np.inf)
    kmin, kmax = smin.argmin(1), smax.argmax(1)
    r = np.arange(len(P))
    return smin[r, kmin], smax[r, kmax], C[r, kmin], C[r, kmax]


def contact_segments(V, T, tri_shape, tol, cache=None, P=None):
    """Segments where triangles of different shapes touch or cross: (tri (S,), p0 (S, 3), p1 (S, 3),
    other (S,)), each segment listed once for each of the two triangles it lies in (``other``: the
    triangle it meets there). *cache*: see :func:`_pairs`; *P*: ``V[T]`` when at hand."""
    P = V[T] if P is None else P
    # per-corner min / max: the same values as P.min(1) / P.max(1), 10x faster on (T, 3, 3)
    lo = np.minimum(np.minimum(P[:, 0], P[:, 1]), P[:, 2]) - tol
    hi = np.maximum(np.maximum(P[:, 0], P[:, 1]), P[:, 2]) + tol
    a, b, origin = _pairs_with_origin(lo, hi, tri_shape, P, tol, cache)
    prev = None if cache is None else cache.pop("segments", None)
    fresh = np.flatnonzero(origin < 0) if prev is not None else np.arange(len(a))
    ok = np.zeros(len(a), bool)
    p0, p1 = np.zeros((len(a), 3)), np.zeros((len(a), 3))
    ok[fresh], p0[fresh], p1[fresh] = _pair_segments(P[a[fresh]], P[b[fresh]], tol)
    if prev is not None:  # pairs of unchanged shapes: their segments as the previous call found
        old = np.flatnonzero(origin >= 0)
        ok[old], p0[old], p1[old] = prev[0][origin[old]], prev[1][origin[old]], prev[2][origin[old]]
    if cache is not None:
        cache["segments"] = (ok, p0, p1)  # aligned with cache["pairs"]
    a, b, p0, p1 = a[ok], b[ok], p0[ok], p1[ok]
    return np.r_[a, b], np.r_[p0, p0], np.r_[p1, p1], np.r_[b, a]


# }}}


# {{{ cutting one triangle


_EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _lerp(a, b, t):
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))


def _clip(poly, m, c, tol):
    """Split convex polygon *poly* (list of (key, xyz, bary, edge), xyz and bary 3-tuples) by
    the line m.x = c. Returns the non-empty sides (one if the line does not cross it)."""
    d = [_dot(m, p[1]) - c for p in poly]
    d = [0.0 if abs(x) < tol else x for x in d]
    if all(x >= 0 for x in d) or all(x <= 0 for x in d):
        return [poly]
    pos, neg = [], []
    n = len(poly)
    for k in range(n):
        p, q = poly[k], poly[(k + 1) % n]
        dp, dq = d[k], d[(k + 1) % n]
        if dp >= 0:
            pos.append(p)
        if dp <= 0:
            neg.append(p)
        if dp * dq < 0:
            t = dp / (dp - dq)
            e = _common_edge(p, q)
            x = (None, _lerp(p[1], q[1], t), _lerp(p[2], q[2], t), e)
            pos.append(x)
            neg.append(x)
    return [pos, neg]


def _cut_cells(t, tv, Pt, cells, segs, edge_pts, sp0, sp1, end_inside, tol):
    """The triangles of triangle *t* (vertex ids *tv*, corners *Pt*) cut into convex *cells*:
    cell points identified (corners stay; points on the original edges snap to the canonical
    edge points of *edge_pts*; interior points are shared between the cells by position), the
    edge points and segment ends that lie on a cell's sides inserted there, each cell fanned.
    Returns triangles of points (key, xyz, bary, edge)."""
    tol2 = tol * tol
    box = 2 * tol
    # extra points on each cell's boundary: canonical edge points and segment ends
    extras = []
    ex_edge = ([], [], [])
    for k in range(3):
        a_, b_ = tv[k], tv[(k + 1) % 3]
        lo_, hi_ = min(a_, b_), max(a_, b_)
        pa, pb = Pt[k], Pt[(k + 1) % 3]
        for j, tt in enumerate(edge_pts.get((lo_, hi_), ())):
            lam = tt if a_ == lo_ else 1 - tt  # from corner k towards k+1
            bary = [0.0, 0.0, 0.0]
            bary[k] = 1 - lam
            bary[(k + 1) % 3] = lam
            x = tuple((1 - lam) * pa[i] + lam * pb[i] for i in range(3))
            ex_edge[k].append(len(extras))
            extras.append((("e", lo_, hi_, j), x, tuple(bary), k))
    for s in segs:
        for j, end in enumerate((sp0[s], sp1[s])):
            # ends on t's edges are edge points already; the others lie on t's chords
            if end_inside[j][s]:
                extras.append((("s", s, j), tuple(end), None, None))
    interior = []
    in_edge = ([], [], [])  # interior points on each of t's edges (edge e not None)
    # the extras on each of t's edges, as points
    ex_pts = tuple([extras[i] for i in ex_edge[k]] for k in range(3))

    def first_near(pts, x):
        x0_, x1_, x2_ = x
        for q in pts:
            y = q[1]
            dx = y[0] - x0_
            dx *= dx
            if dx >= tol2:  # the sum of squares would not be below tol2 either
                continue
            dy, dz = y[1] - x1_, y[2] - x2_
            if dx + dy * dy + dz * dz < tol2:
                return q
        return None

    def canon(p):
        key, x, bary, e = p
        if key is not None:
            return p
        if e is not None:
            q = first_near(ex_pts[e], x)
            if q is not None:
                return q
        q = first_near(interior, x)
        if q is not None:
            return q
        q = (("i", t, len(interior)), x, bary, e)
        if e is not None:
            in_edge[e].append(len(interior))
        interior.append(q)
        return q

    cells = [[canon(p) for p in cell] for cell in cells]
    tris_t = []
    for cell in cells:
        ring = []
        n = len(cell)
        for k in range(n):
            p, q = cell[k], cell[(k + 1) % n]
            ring.append(p)
            x0, x1 = p[1], q[1]
            d = (x1[0] - x0[0], x1[1] - x0[1], x1[2] - x0[2])
            L2 = _dot(d, d)
            if L2 <= tol2:
                continue
            n_ex, n_in = len(extras), len(interior)  # the candidates: extras, then interior
            sq = L2**0.5
            # a point on one of t's edges belongs only on a side along that edge, and a point
            # inside t only on a chord: in a sliver (width ~ tol) every point is within tol
            # of two edges, and a point put on both makes a ring that folds over itself
            side_edge = _common_edge(p, q)
            # the candidates a side can take (the test below: y[3] == side_edge), in order
            if side_edge is not None:
                idx = ex_edge[side_edge] + [n_ex + j for j in in_edge[side_edge] if j < n_in]
            else:
                idx = range(n_ex + n_in)
            found = []
            # a point within tol of the side lies in its bounding box grown by tol (2 tol: a
            # margin for rounding), so the box rejects most candidates before the exact test
            bx0, bx1 = min(x0[0], x1[0]) - box, max(x0[0], x1[0]) + box
            by0, by1 = min(x0[1], x1[1]) - box, max(x0[1], x1[1]) + box
            bz0, bz1 = min(x0[2], x1[2]) - box, max(x0[2], x1[2]) + box
            for i in idx:
                y = extras[i] if i < n_ex else interior[i - n_ex]
                X = y[1]
                if X[0] < bx0 or X[0] > bx1 or X[1] < by0 or X[1] > by1 or X[2] < bz0 or X[2] > bz1:
                    continue
                if y[0] == p[0] or y[0] == q[0] or y[3] != side_edge:
                    continue
                r0, r1, r2 = X[0] - x0[0], X[1] - x0[1], X[2] - x0[2]
                uu = (r0 * d[0] + r1 * d[1] + r2 * d[2]) / L2
                if not (uu * sq > tol and (1 - uu) * sq > tol):
                    continue
                e0, e1, e2 = uu * d[0] - r0, uu * d[1] - r1, uu * d[2] - r2
                if e0 * e0 + e1 * e1 + e2 * e2 < tol2:
                    found.append((uu, i))
            found.sort(key=lambda f: f[0])  # stable: equal parameters keep the candidates' order
            for _, i in found:
                x = extras[i] if i < n_ex else interior[i - n_ex]
                if x[2] is None:  # a segment end: interior point of t
                    x = canon((None, x[1], _bary(Pt, x[1]), None))
                if ring[-1][0] != x[0]:
                    ring.append(x)
        ring = [r for k, r in enumerate(ring) if r[0] != ring[k - 1][0]] if len(ring) > 1 else ring
        tris_t.extend(_fan(ring, tol))
    return tris_t


def _cut_key(tv, Pt, segs, edge_pts, cuts, m, c, sp0, sp1, end_inside, tol):
    """Everything :func:`_clip` and :func:`_cut_cells` read of triangle *tv*, its vertex ids
    replaced by their order (a shape's vertices are renumbered between the budget's builds, in
    the same order): equal keys, equal cuts. None for a triangle with a repeated vertex."""
    a, b, c_ = tv
    if a == b or b == c_ or c_ == a:
        return None
    edges = []
    for k in range(3):
        u, v = tv[k], tv[(k + 1) % 3]
        edges.append((u < v, tuple(edge_pts.get((min(u, v), max(u, v)), ()))))
    seg = tuple(
        (cuts[s], tuple(m[s]), c[s], tuple(sp0[s]), tuple(sp1[s]), end_inside[0][s], end_inside[1][s])
        for s in segs
    )
    return (tuple(Pt), tuple(edges), seg, tol)


class _Renumber:
    """Point keys of :func:`_cut_cells` for triangle *t0* (vertex ids *tv0*, segments *segs0*)
    -> the same points of triangle *t* (*tv*, *segs*), cut alike (equal :func:`_cut_key`)."""

    def __init__(self, t0, tv0, segs0, t, tv, segs):
        self.t = t
        self.v = dict(zip(tv0, tv))
        self.s = dict(zip(segs0, segs))

    def key(self, key):
        kind = key[0]
        if kind == "v":
            return ("v", self.v[key[1]], key[2])
        if kind == "e":
            a, b = self.v[key[1]], self.v[key[2]]
            return ("e", min(a, b), max(a, b), key[3])
        if kind == "s":
            return ("s", self.s[key[1]], key[2])
        if kind == "i":
            return ("i", self.t, key[2])
        return ("c",) + tuple(self.key(k) for k in key[1:])


def _common_edge(p, q):
    """The original edge (0, 1, 2) that both points lie on, or None. Corner k lies on edges k-1, k."""
    return _EDGE_OF_BIT.get(_edge_bits(p) & _edge_bits(q))


#: the edges a corner lies on, as bits (corner k: edges k and k - 1); the edge of a single bit
_CORNER_EDGE_BITS = (0b101, 0b011, 0b110)
_EDGE_OF_BIT = {1: 0, 2: 1, 4: 2}


def _edge_bits(p):
    key = p[0]
    if isinstance(key, tuple) and key[0] == "v":
        return _CORNER_EDGE_BITS[key[2]]
    return 0 if p[3] is None else 1 << p[3]


# }}}


def split_contacts(
    vertices,
    triangles,
    tri_shape,
    tri_element,
    n_elements,
    cluster_element=None,
    tol=None,
    min_length=0.0,
    cache=None,
):
    """Cut the refined mesh along contact lines (see the module docstring). Contacts shorter
    than *min_length* are ignored. Returns a :class:`SplitResult`, or None when no surface
    touches or pierces another (mesh unchanged). *cache*: a dict kept between calls on meshes of
    one scene (the contact search reuses what it can, see :func:`_pairs`)."""
    t_start = time.perf_counter()
    V = np.asarray(vertices, np.float64)
    T = np.asarray(triangles, np.int64)
    tri_shape = np.asarray(tri_shape, np.int64)
    nT, nV = len(T), len(V)
    if nT == 0:
        return None
    P = V[T]
    if tol is None:
        from .elements import _col_max, _col_min  # noqa: PLC0415 (elements imports this module)

        corners = P.reshape(-1, 3)  # the extremes a column at a time (see _col_min)
        diag = float(np.linalg.norm(_col_max(corners) - _col_min(corners)))
        tol = REL_TOL * max(diag, 1e-30)
    seg_tri, sp0, sp1, seg_other = contact_segments(V, T, tri_shape, tol, cache, P=P)
    t_contacts = time.perf_counter() - t_start
    if len(seg_tri) == 0:
        return None
    # the chord line of each segment in its triangle's plane: m.x = c, m in the plane
    m = np.cross(_unit_normals(P[seg_tri])[0], sp1 - sp0)
    m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
    c = np.einsum("ij,ij->i", m, sp0)
    dv = np.einsum("skc,sc->sk", P[seg_tri], m) - c[:, None]
    cuts = (dv.max(1) > tol) & (dv.min(1) < -tol)
    # at most MAX_CUTS chords per triangle, the longest contacts first: a triangle touched by
    # many short contacts (the legs of a chair: cylinders of 64 facets) would be cut into
    # O(cuts^2) cells for little gain; the others are ignored in it (stats ``segments_ignored``)
    length = np.linalg.norm(sp1 - sp0, axis=1)
    o = np.lexsort((-length, ~cuts, seg_tri))
    st_o = seg_tri[o]
    run_start = np.r_[0, np.flatnonzero(st_o[1:] != st_o[:-1]) + 1]
    rank = np.arange(len(o)) - np.repeat(run_start, np.diff(np.r_[run_start, len(o)]))
    ignored = np.zeros(len(seg_tri), bool)
    ignored[o] = cuts[o] & (rank >= MAX_CUTS)
    # contacts much shorter than an element (a chair leg under a floor element) are not worth the
    # pieces they cost (what leaks past them is of the order of their length): the length that
    # counts is that of all the contacts of the other shape within the element
    if min_length > 0:
        key = np.asarray(tri_element, np.int64)[seg_tri] * (tri_shape.max() + 1) + tri_shape[seg_other]
        uk, inv = np.unique(key, return_inverse=True)
        total = np.bincount(inv.ravel(), length, len(uk))
        ignored |= total[inv.ravel()] < min_length
    cuts &= ~ignored

    # points where cutting chords cross triangle edges, and segment ends on edges (inserted in
    # both triangles of the edge): per undirected edge (lo, hi), parameters from lo
    # segment ends matter only on edges that two triangles share (there they bound a sharp part)
    T1 = np.roll(T, -1, 1)
    code_all = (np.minimum(T, T1) * nV + np.maximum(T, T1)).ravel()  # undirected edge (t, k)
    # (S, 3): edge k of a segment's triangle is shared with another triangle (its code occurs
    # twice); counted only for the segments' triangles' edges, not sorted over the whole mesh
    seg_codes = code_all.reshape(-1, 3)[seg_tri]
    shared = _occurrences(code_all, seg_codes.ravel()).reshape(-1, 3) > 1
    ek_lo, ek_hi, ek_t = [], [], []
    for k in range(3):
        va, vb = T[seg_tri, k], T[seg_tri, (k + 1) % 3]
        da, db = dv[:, k], dv[:, (k + 1) % 3]
        pa, pb = P[seg_tri, k], P[seg_tri, (k + 1) % 3]
        cross = cuts & (((da > tol) & (db < -tol)) | ((da < -tol) & (db > tol)))
        t = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
        for end in (None, sp0, sp1):
            if end is None:
                sel, tt = cross, t
            else:
                e = pb - pa
                L2 = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
                tt = np.einsum("ij,ij->i", end - pa, e) / L2
                dist = np.linalg.norm(pa + tt[:, None] * e - end, axis=1)
                L = np.sqrt(L2)
                sel = (dist < tol) & (tt * L > tol) & ((1 - tt) * L > tol) & shared[:, k] & ~ignored
            lo_first = va < vb
            ek_lo.append(np.where(lo_first, va, vb)[sel])
            ek_hi.append(np.where(lo_first, vb, va)[sel])
            ek_t.append(np.where(lo_first, tt, 1 - tt)[sel])
    ek_lo, ek_hi, ek_t = np.concatenate(ek_lo), np.concatenate(ek_hi), np.concatenate(ek_t)
    edge_pts = {}
    if len(ek_lo):
        o = np.lexsort((ek_t, ek_hi, ek_lo))
        lengths = np.linalg.norm(V[ek_hi[o]] - V[ek_lo[o]], axis=1).tolist()
        for lo_, hi_, t_, L in zip(ek_lo[o].tolist(), ek_hi[o].tolist(), ek_t[o].tolist(), lengths):
            lst = edge_pts.setdefault((lo_, hi_), [])
            if not lst or (t_ - lst[-1]) * L > tol:
                lst.append(t_)

    # triangles to rebuild: those with segments, and those with inserted edge points
    segs_of = {}
    for s, t in enumerate(seg_tri.tolist()):
        if not ignored[s]:
            segs_of.setdefault(t, []).append(s)
    work = set(segs_of)
    has_edge_pt = np.zeros(nT, bool)
    if edge_pts:
        ekeys = np.array(list(edge_pts), np.int64)
        hit = _member(code_all, ekeys[:, 0] * nV + ekeys[:, 1])
        work |= set((np.flatnonzero(hit) // 3).tolist())
        has_edge_pt = hit.reshape(-1, 3).any(1)

    end_inside = [np.ones(len(seg_tri), bool), np.ones(len(seg_tri), bool)]
    for j, end in enumerate((sp0, sp1)):
        for k in range(3):
            end_inside[j] &= _dist_seg_v(end, P[seg_tri, k], P[seg_tri, (k + 1) % 3]) > tol
    # triangles whose segments all lie on their edges, with no point to insert: they stay as
    # they are (only their edges are needed, for the sharp test), with no per-triangle work
    busy = has_edge_pt.copy()
    live = ~ignored
    busy[seg_tri[live & (cuts | end_inside[0] | end_inside[1])]] = True
    work_arr = np.array(sorted(work), np.int64)
    kept = work_arr[~busy[work_arr]]
    work = work_arr[busy[work_arr]].tolist()
    end_inside = [x.tolist() for x in end_inside]
    point_id = {}  # symbolic point key -> new vertex index (>= nV)
    new_parent, new_bary = [], []

    def pid(key, t, bary):
        if key[0] == "v":
            return key[1]
        if key not in point_id:
            point_id[key] = nV + len(new_parent)
            new_parent.append(t)
            new_bary.append(bary)
        return point_id[key]

    out_tris = {}  # t -> list of (a, b, c) output triangles
    # every new triangle's edges, for the sharp test: triangle, end ids and end points (flat)
    edge_t, edge_ids, edge_pq = [], [], []
    n_cut = 0
    t_loop = time.perf_counter()
    # the per-triangle work is on a few points at a time: plain Python floats (tuples), which
    # cost a tenth of what numpy's per-call overhead does on 3-vectors
    Pl = P[work].tolist() if len(work) else []
    Tl = T[work].tolist() if len(work) else []
    ml, cl = m.tolist(), c.tolist()
    sp0l, sp1l = sp0.tolist(), sp1.tolist()
    cutsl = cuts.tolist()
    # a triangle cut before (a budget's earlier build) with the same inputs is cut the same way;
    # its cut is kept as its distinct points (key, xyz, bary) and triangles of their indices
    done = cache.setdefault("cells", {}) if cache is not None else {}
    n_reused = 0
    for wi, t in enumerate(work):
        tv, Pt = Tl[wi], [tuple(x) for x in Pl[wi]]
        segs = segs_of.get(t, [])
        key = _cut_key(tv, Pt, segs, edge_pts, cutsl, ml, cl, sp0l, sp1l, end_inside, tol)
        got = done.get(key) if key is not None else None
        if got is None:
            cells = [[(("v", tv[k], k), Pt[k], _EYE[k], None) for k in range(3)]]
            for s_ in segs:
                if cutsl[s_]:
                    nxt = []
                    for cell in cells:
                        nxt.extend(_clip(cell, ml[s_], cl[s_], tol))
                    cells = nxt
            tris_t = _cut_cells(t, tv, Pt, cells, segs, edge_pts, sp0l, sp1l, end_inside, tol)
            index, pts, tri_idx = {}, [], []
            for tri in tris_t:
                row = []
                for p in tri:
                    i = index.get(p[0])
                    if i is None:
                        i = index[p[0]] = len(pts)
                        pts.append(p)
                    row.append(i)
                tri_idx.append(row)
            was_cut = len(cells) > 1
            # the triangles' edges (k, k + 1) as point indices, and their end points, flat
            ends = [x for i, j, k in tri_idx for x in (i, j, j, k, k, i)]
            pq = [c_ for e in ends for c_ in pts[e][1]]
            if key is not None:
                done[key] = (pts, tri_idx, was_cut, t, tv, segs, ends, pq)
        else:
            pts, tri_idx, was_cut, t0, tv0, segs0, ends, pq = got
            if t0 != t or tv0 != tv or segs0 != segs:
                ren = _Renumber(t0, tv0, segs0, t, tv, segs)
                pts = [(ren.key(p[0]),) + tuple(p[1:]) for p in pts]
            n_reused += 1
        if was_cut:
            n_cut += 1
        pt_ids = [pid(p[0], t, p[2]) for p in pts]
        out_tris[t] = [(pt_ids[i], pt_ids[j], pt_ids[k]) for i, j, k in tri_idx]
        edge_t.extend([t] * (3 * len(tri_idx)))
        edge_ids.extend([pt_ids[e] for e in ends])
        edge_pq.extend(pq)

    t_loop = time.perf_counter() - t_loop
    if len(kept):
        edge_t = np.r_[np.asarray(edge_t, np.int64), np.repeat(kept, 3)]
        ring = np.stack([T[kept], np.roll(T[kept], -1, 1)], -1)  # (K, 3, 2)
        edge_ids = np.concatenate([np.asarray(edge_ids, np.int64).reshape(-1, 2), ring.reshape(-1, 2)])
        pq = np.stack([P[kept], np.roll(P[kept], -1, 1)], 2).reshape(-1, 2, 3)
        edge_pq = np.concatenate([np.asarray(edge_pq, np.float64).reshape(-1, 2, 3), pq])

    # sharp edges: edges of the new triangles lying on one of their triangle's segments (both
    # ends and the midpoint within tol of it)
    if len(edge_t):
        edge_t = np.asarray(edge_t, np.int64)
        edge_ids = np.asarray(edge_ids, np.int64).reshape(-1, 2)
        pq = np.asarray(edge_pq, np.float64).reshape(-1, 2, 3)  # (E, 2, 3)
        o = np.argsort(seg_tri, kind="stable")
        st_sorted = seg_tri[o]
        lo_ = np.searchsorted(st_sorted, edge_t, "left")
        cnt = np.searchsorted(st_sorted, edge_t, "right") - lo_
        ei = np.repeat(np.arange(len(edge_t)), cnt)
        si = o[np.repeat(lo_ - np.cumsum(np.r_[0, cnt[:-1]]), cnt) + np.arange(cnt.sum())]
        # the three tests in turn, each on the survivors of the one before
        for which in (0, 1, 2):
            x = pq[ei, which] if which < 2 else pq[ei].mean(1)
            ok = _dist_seg_v(x, sp0[si], sp1[si]) < tol
            ei, si = ei[ok], si[ok]
        sharp_edges = edge_ids[np.unique(ei)]
    else:
        sharp_edges = np.zeros((0, 2), np.int64)

    n_new = len(new_parent)
    # output triangles in input order, each input triangle replaced by its pieces
    counts = np.ones(nT, np.int64)
    rebuilt = np.fromiter(out_tris.keys(), np.int64, len(out_tris))
    n_out = np.fromiter((len(x) for x in out_tris.values()), np.int64, len(out_tris))
    counts[rebuilt] = n_out
    tri_parent = np.repeat(np.arange(nT), counts)
    newT = T[tri_parent].copy()
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    changed_tri = np.zeros(nT, bool)
    if len(rebuilt):
        pieces = np.array([tri for lst in out_tris.values() for tri in lst], np.int64).reshape(-1, 3)
        first = np.r_[0, np.cumsum(n_out)[:-1]]
        rows = np.repeat(starts[rebuilt] - first, n_out) + np.arange(len(pieces))
        newT[rows] = pieces
        one = n_out == 1
        changed_tri[rebuilt] = ~one
        same = np.all(pieces[first[one]] == T[rebuilt[one]], 1)
        changed_tri[rebuilt[one]] = ~same
    nV1 = nV + n_new

    # sharp edge set (undirected codes)
    if len(sharp_edges):
        se = sharp_edges
        sharp_codes = np.unique(np.minimum(se[:, 0], se[:, 1]) * nV1 + np.maximum(se[:, 0], se[:, 1]))
    else:
        sharp_codes = np.zeros(0, np.int64)
    nT1 = len(newT)
    # edges of every output triangle: (triangle, k) -> undirected code
    ea, eb = newT, np.roll(newT, -1, 1)
    ecode = np.minimum(ea, eb) * nV1 + np.maximum(ea, eb)  # (T', 3)
    is_sharp = _member(ecode, sharp_codes)

    # 3. vertex wedges: corner slots (t, k) of vertices on sharp edges, joined across non-sharp
    # edges of the same vertex
    sharp_v = np.unique(np.r_[sharp_codes // nV1, sharp_codes % nV1])
    copy_of = []
    if len(sharp_v):
        on_v = np.zeros(nV1, bool)
        on_v[sharp_v] = True
        on = on_v[newT]  # (T', 3) corner slots concerned
        slot_t, slot_k = np.nonzero(on)
        S = len(slot_t)
        slot_index = np.full(newT.shape, -1, np.int64)
        slot_index[slot_t, slot_k] = np.arange(S)
        # each edge (t, k) joins corners k and k+1 of t with the same corners of the other
        # triangles across the edge (if not sharp): group edge instances by code
        ti, ki = np.nonzero(~is_sharp & (on | np.roll(on, -1, 1)))
        codes = ecode[ti, ki]
        o = np.argsort(codes, kind="stable")
        ti, ki, codes = ti[o], ki[o], codes[o]
        same = codes[1:] == codes[:-1]
        rows, cols = [], []
        for src_t, src_k, dst_t, dst_k in ((ti[:-1][same], ki[:-1][same], ti[1:][same], ki[1:][same]),):
            for a_off in (0, 1):
                va = newT[src_t, (src_k + a_off) % 3]
                # the same vertex in the other triangle: corner of dst with vertex va
                dst_corner = np.where(newT[dst_t, dst_k] == va, dst_k, (dst_k + 1) % 3)
                s1 = slot_index[src_t, (src_k + a_off) % 3]
                s2 = slot_index[dst_t, dst_corner]
                ok = (s1 >= 0) & (s2 >= 0)
                rows.append(s1[ok])
                cols.append(s2[ok])
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(S, S))
        _, comp = connected_components(g, directed=False)
        vert = newT[slot_t, slot_k]
        # per vertex, its first component keeps the index; the others get copies
        key = vert * (S + 1) + comp
        uk, inv = np.unique(key, return_inverse=True)
        uv = uk // (S + 1)
        first_of_vertex = np.r_[True, uv[1:] != uv[:-1]]
        new_index = np.empty(len(uk), np.int64)
        extra = np.flatnonzero(~first_of_vertex)
        new_index[first_of_vertex] = uv[first_of_vertex]
        new_index[extra] = nV1 + np.arange(len(extra))
        copy_of = uv[extra]
        newT = newT.copy()
        newT[slot_t, slot_k] = new_index[inv.ravel()]
    copy_of = np.asarray(copy_of, np.int64)

    # 4. elements: pieces of each element connected across non-sharp edges
    tri_el = np.asarray(tri_element, np.int64)[tri_parent]
    touched = np.zeros(n_elements, bool)
    touched[tri_el[is_sharp.any(1)]] = True
    touched[np.asarray(tri_element, np.int64)[changed_tri]] = True
    sel = np.flatnonzero(touched[tri_el])
    label = np.zeros(nT1, np.int64)
    if len(sel):
        loc = np.full(nT1, -1, np.int64)
        loc[sel] = np.arange(len(sel))
        ti, ki = np.nonzero(~is_sharp[sel])
        codes = ecode[sel][ti, ki] * (n_elements + 1) + tri_el[sel][ti]  # same edge, same element
        # any sort will do (twice as fast as a stable one on ~1M codes): the pairs of neighbours
        # in a run of equal codes connect the same triangles whatever their order, and the
        # components' labels depend only on which triangles are connected
        o = np.argsort(codes)
        ti, codes = ti[o], codes[o]
        same = codes[1:] == codes[:-1]
        r, cc = ti[:-1][same], ti[1:][same]
        g = coo_matrix((np.ones(len(r)), (r, cc)), shape=(len(sel), len(sel)))
        _, comp = connected_components(g, directed=False)
        if cluster_element is not None:
            comp = _colour_cluster_parts(
                comp, tri_el[sel], np.asarray(cluster_element, bool), ecode[sel], is_sharp[sel], n_elements
            )
        label[sel] = comp + 1
    # new element ids: the pairs (parent element, label) in order. An untouched element keeps
    # one (label 0); a touched one has all its triangles in *sel*, labelled from 1
    n_new_of = (np.bincount(tri_el, minlength=n_elements) > 0).astype(np.int64)
    if len(sel):
        uk, inv = np.unique(tri_el[sel] * (nT1 + 1) + label[sel], return_inverse=True)
        inv = inv.ravel()
        par = uk // (nT1 + 1)
        n_new_of[touched] = 0
        n_new_of += np.bincount(par, minlength=n_elements)
    offset = np.r_[0, np.cumsum(n_new_of)[:-1]]
    new_tri_element = offset[tri_el]
    if len(sel):
        rank = np.arange(len(uk)) - np.searchsorted(par, par)  # label's rank within its parent
        new_tri_element[sel] = offset[par[inv]] + rank[inv]
    elem_parent = np.repeat(np.arange(n_elements), n_new_of)
    pieces = np.bincount(elem_parent, minlength=n_elements)
    elem_changed = pieces[elem_parent] > 1
    retri = np.zeros(n_elements, bool)
    retri[np.asarray(tri_element, np.int64)[changed_tri]] = True
    elem_retri = retri[elem_parent] & ~elem_changed
    stats = dict(
        contact_segments=int(len(seg_tri) // 2),
        segments_ignored=int(ignored.sum()),
        triangles_cut=int(n_cut),
        triangles_rebuilt=len(out_tris) + len(kept),
        triangles_in=int(nT),
        triangles_out=int(nT1),
        sharp_edges=len(sharp_codes),
        vertices_added=int(n_new),
        vertices_unshared=len(copy_of),
        elements_split=int((pieces > 1).sum()),
        elements_in=int(n_elements),
        elements_out=len(elem_parent),
        tolerance=float(tol),
        seconds_contacts=t_contacts,
        seconds_cut_loop=t_loop,
        triangles_cut_reused=n_reused,
        seconds=time.perf_counter() - t_start,
    )
    if not changed_tri.any() and len(copy_of) == 0 and len(elem_parent) == n_elements:
        return None
    return SplitResult(
        triangles=newT,
        tri_parent=tri_parent,
        new_parent_tri=np.asarray(new_parent, np.int64),
        new_bary=np.asarray(new_bary, np.float64).reshape(-1, 3),
        copy_of=copy_of,
        tri_element=new_tri_element,
        elem_parent=elem_parent,
        elem_changed=elem_changed,
        elem_retri=elem_retri,
        stats=stats,
    )


def _colour_cluster_parts(comp, el, is_cluster, ecode, is_sharp, n_elements):
    """Merge the parts (*comp*) of each cluster element that do not meet across a sharp edge.

    Clusters need not be connected to begin with, and one element per part would turn a chair
    with ten feet on the floor into ten elements; what must not share an element is two parts
    on the two sides of one contact line. So the parts of a cluster are coloured greedily
    (smallest colour no neighbour across a sharp edge has) and each colour is one element.
    Returns new part labels (0..)."""
    cl = is_cluster[el]
    if not cl.any():
        return comp
    ti, ki = np.nonzero(is_sharp & cl[:, None])
    codes = ecode[ti, ki] * (n_elements + 1) + el[ti]
    o = np.argsort(codes, kind="stable")
    ti, codes = ti[o], codes[o]
    same = codes[1:] == codes[:-1]
    ca, cb = comp[ti[:-1][same]], comp[ti[1:][same]]
    nbr = {}
    for x, y in zip(ca.tolist(), cb.tolist()):
        if x != y:
            nbr.setdefault(x, set()).add(y)
            nbr.setdefault(y, set()).add(x)
    parts = np.unique(comp[cl])
    el_of_part = np.zeros(comp.max() + 1, np.int64)
    el_of_part[comp[cl]] = el[cl]
    colour = {}
    for p in parts.tolist():
        used = {colour[q] for q in nbr.get(p, ()) if q in colour}
        c = 0
        while c in used:
            c += 1
        colour[p] = c
    col = np.array([colour.get(p, 0) for p in range(comp.max() + 1)], np.int64)
    n_parts = comp.max() + 1
    new = np.where(cl, n_parts + el_of_part[comp] * 64 + np.minimum(col[comp], 63), comp)
    return np.unique(new, return_inverse=True)[1].ravel()


def _bary(tri, x):
    """Barycentric coordinates of point x in the plane of triangle tri (three 3-tuples)."""
    a, b, c = tri
    v0 = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    v1 = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    v2 = (x[0] - a[0], x[1] - a[1], x[2] - a[2])
    d00, d01, d11 = _dot(v0, v0), _dot(v0, v1), _dot(v1, v1)
    d20, d21 = _dot(v2, v0), _dot(v2, v1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return (1 - v - w, v, w)


def _dist_seg(x, a, b):
    d = b - a
    u = min(max(float((x - a) @ d) / max(float(d @ d), 1e-300), 0.0), 1.0)
    return float(np.linalg.norm(a + u * d - x))


def _dist_seg_v(x, a, b):
    """Distances of points x (n, 3) to segments a-b (n, 3)."""
    d = b - a
    u = np.clip(np.einsum("ij,ij->i", x - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(a + u[:, None] * d - x, axis=1)


def _fan(ring, tol):
    """Triangles of the convex polygon *ring* (points with collinear ones on its sides): a fan
    from the first corner that makes no degenerate triangle, else from the centroid."""
    n = len(ring)
    if n < 3:
        return []
    if n == 3:
        return [tuple(ring)]
    X = [p[1] for p in ring]
    x0, s2 = X[0], 0.0
    for y in X:
        d0, d1, d2 = y[0] - x0[0], y[1] - x0[1], y[2] - x0[2]
        s2 = max(s2, d0 * d0 + d1 * d1 + d2 * d2)
    scale = s2**0.5
    lim = tol * scale
    for a in range(n):
        xa = X[a]
        good = True
        for i in range(1, n - 1):
            u, w = X[(a + i) % n], X[(a + i + 1) % n]
            ax, ay, az = u[0] - xa[0], u[1] - xa[1], u[2] - xa[2]
            bx, by, bz = w[0] - xa[0], w[1] - xa[1], w[2] - xa[2]
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            if not (cx * cx + cy * cy + cz * cz) ** 0.5 > lim:
                good = False
                break
        if good:
            return [(ring[a], ring[(a + i) % n], ring[(a + i + 1) % n]) for i in range(1, n - 1)]
    cx = tuple(sum(p[1][i] for p in ring) / n for i in range(3))
    bary = tuple(sum(p[2][i] for p in ring if p[2] is not None) / n for i in range(3))
    key = ("c",) + tuple(p[0] for p in ring)
    centre = (key, cx, bary, None)
    return [(centre, ring[k], ring[(k + 1) % n]) for k in range(n)]

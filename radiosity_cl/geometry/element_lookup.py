"""Which refined triangle (and so which element) a hit on a SOURCE triangle lands on.

Why: elements are pieces of the scene's own triangles (``geometry.elements``), so the first pass
traces against the scene's BVH, built once per scene and shared with everything else that traces
the scene, and finds the element from the triangle id and the hit's barycentrics (``kernels/
element_hit.h``, ``eh_refined_tri``) instead of building and uploading a second BVH over the
refined triangles for every element mesh.

The table: in the barycentric square (b1, b2) in [0, 1]^2 of every source triangle s, the refined
triangles that cover s (its "children": their corners mapped into s's barycentrics) and a G x G
grid of cells, G ~ sqrt(n / 2) for n children (the triangle fills half of the square: about four
children per cell), each cell listing the children whose bounding box, grown by ``EPS``, meets it.
A hit looks up its cell and returns the first child containing the point, else the one it is
nearest to inside of (a point on a shared edge, or rounded just outside every child).

Children: a refined triangle lies in one source triangle (``mesh.tri_source``) except on the
grids of rectangles and cubes, whose cells are cut along their own diagonals and may cross their
quad's: those are children of every coplanar source triangle of their shape that they overlap.

A loaded solution does not record its refined triangles' source triangles (``mesh.tri_source`` is
None): :func:`cached` with a context finds them again (:func:`recover_tri_source`), by a short ray
from each refined triangle's centroid onto the scene's BVH. The renderer uses the same table
(``render/buffers.py``): :func:`cached` builds it once per mesh for the first pass and every render.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from ..device.scene_cache import IdentityWeakMap
from ..errors import RadiosityError

log = logging.getLogger(__name__)

#: growth of the children's bounding boxes in barycentric units (rounding of the hit's u, v)
EPS = 1e-5
#: cells per child (x 2: the triangle fills half of its square): few cells per child keep the table small
#: (a child meets about (1 + 1/sqrt(GRID_FILL/2))^2 cells), a few candidates per cell keep lookups short
GRID_FILL = 0.5
#: the largest grid side per source triangle
MAX_GRID = 1024


@dataclasses.dataclass
class ElementLookup:
    tri_info: np.ndarray  # int32 (T, 2): per source triangle (first cell, grid side G; 0 = no children)
    cell_start: np.ndarray  # int32 (C + 1,): candidates of cell c are cand[cell_start[c]:cell_start[c+1]]
    cand: np.ndarray  # int32: (child, parent) pair ids
    child: np.ndarray  # float32 (M, 2, 4): per pair the child's corners (x0 y0 x1 y1) (x2 y2 tri flip), CCW,
    #                    tri = the refined triangle's id, flip = 1 where the corners are its vertices
    #                    0, 2, 1 (int32 bits; kernels/element_lookup.h)
    seconds: float = 0.0

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in (self.tri_info, self.cell_start, self.cand, self.child)))


def _dot3(x, y):
    """Row dot products of (M, 3) arrays, bit for bit as ``(x * y).sum(1)`` sums them (without its
    slow strided reduction over an axis of 3): numpy adds the three products in order to its
    identity, ((+0 + p0) + p1) + p2, which equals ((p0 + p1) + p2) + 0.0 (they differ only in the
    sign of a zero result: -0 + -0 + -0 is -0, +0 + -0 is +0)."""
    return ((x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1]) + x[:, 2] * y[:, 2]) + 0.0


def _bary_map_rows(tv):
    """Per triangle (M, 3, 3) the affine map to its barycentrics (b1, b2) = Q (p - a), as rows:
    (a (M, 3), q1 (M, 3), q2 (M, 3), ok (M,)); ok False for degenerate triangles."""
    a = tv[:, 0]
    e1, e2 = tv[:, 1] - a, tv[:, 2] - a
    d00, d01, d11 = _dot3(e1, e1), _dot3(e1, e2), _dot3(e2, e2)
    det = d00 * d11 - d01 * d01
    ok = det > 0
    det = np.where(ok, det, 1.0)[:, None]
    q1 = (d11[:, None] * e1 - d01[:, None] * e2) / det
    q2 = (d00[:, None] * e2 - d01[:, None] * e1) / det
    return a, q1, q2, ok


def _bary_maps(tv):
    """Per triangle (M, 3, 3) the affine map to its barycentrics (b1, b2): (a (M, 3), Q (M, 2, 3),
    ok (M,)) with (b1, b2) = Q (p - a); ok False for degenerate triangles."""
    a, q1, q2, ok = _bary_map_rows(tv)
    return a, np.stack([q1, q2], 1), ok


def _quad_children(mesh, src, V, tri_src_shape_mask):
    """(refined tri, source tri) pairs for the refined triangles of rectangle/cube grids: every
    coplanar source triangle of their shape that their barycentric bounding box meets."""
    sc, rs = mesh.source_scene, mesh.scene
    out_r, out_s = [], []
    rtri = rs.triangles.astype(np.int64)
    for si in np.unique(rs.tri_shape[tri_src_shape_mask]):
        rr = np.flatnonzero(tri_src_shape_mask & (rs.tri_shape == si))
        sh = sc.shapes[si]
        ss = np.arange(sh.first_tri, sh.first_tri + sh.tri_count)
        if len(ss) == 0:
            continue
        sv = src[sc.triangles[ss].astype(np.int64)]  # (S, 3, 3)
        sn = np.cross(sv[:, 1] - sv[:, 0], sv[:, 2] - sv[:, 0])
        sn /= np.maximum(np.linalg.norm(sn, axis=1, keepdims=True), 1e-300)
        p = V[rtri[rr]]  # (R, 3, 3)
        rn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        rn /= np.maximum(np.linalg.norm(rn, axis=1, keepdims=True), 1e-300)
        scale = max(float(np.ptp(sv.reshape(-1, 3), axis=0).max()), 1e-30)
        a_s, q_s, ok_s = _bary_maps(sv)
        for k, s in enumerate(ss):
            dist = np.abs((p.reshape(-1, 3) - sv[k, 0]) @ sn[k]).reshape(-1, 3).max(1)
            cop = (rn @ sn[k] > 0.999) & (dist <= 1e-4 * scale)
            if not cop.any() or not ok_s[k]:
                continue
            bb = (p[cop] - a_s[k]) @ q_s[k].T  # (R', 3, 2)
            b1, b2 = bb[..., 0], bb[..., 1]
            meets = (b1.max(1) >= -EPS) & (b2.max(1) >= -EPS) & ((b1 + b2).min(1) <= 1 + EPS)
            sel = rr[cop][meets]
            out_r.append(sel)
            out_s.append(np.full(len(sel), s, np.int64))
    if not out_r:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_r), np.concatenate(out_s)


#: mesh -> (key, ElementLookup): the host builds, shared by the first pass and the renderer
_CACHE = IdentityWeakMap()


def _key(mesh):
    rs, sc = mesh.scene, mesh.source_scene
    return (
        id(rs.vertices),
        id(rs.triangles),
        id(mesh.tri_source),
        id(sc),
        id(sc.vertices),
        id(sc.triangles),
        len(rs.triangles),
    )


def cached(mesh, ctx=None) -> ElementLookup:
    """:func:`build` once per *mesh* object while its arrays are the same objects; *ctx* (a context)
    lets a mesh without ``tri_source`` (a loaded solution) find its source triangles."""
    key = _key(mesh)
    hit = _CACHE.get(mesh)
    if hit is not None and hit[0] == key:
        return hit[1]
    lk = build(mesh, ctx)
    _CACHE.set(mesh, (key, lk))
    return lk


#: recover_tri_source: a refined triangle that no ray placed (left out of the table)
UNPLACED = -2


def recover_tri_source(ctx, mesh) -> np.ndarray:
    """int32 (T',): the source triangle each refined triangle of *mesh* lies in, as the element
    builder records it: -1 on the shapes with quads (rectangles, cubes: their grids' cells may cross
    the quads' diagonals, and :func:`build` finds their source triangles geometrically), else the
    triangle of the same shape and orientation that a ray from just above the refined triangle's
    centroid, along its reversed normal, hits on the scene's BVH. Where that finds none (slivers
    of contact cuts, whose computed normal is poor; coincident surfaces), rays from farther on
    both sides take a hit on the same shape, parallel (either winding: the table's flip bit
    covers it) and then any; :data:`UNPLACED` where none hits the shape."""
    from . import raycast  # noqa: PLC0415 (raycast imports pyopencl)

    sc, rs = mesh.source_scene, mesh.scene
    T = len(rs.triangles)
    out = np.full(T, -1, np.int32)
    if T == 0:
        return out
    quad_shape = np.array([s.quads is not None for s in sc.shapes] or [False], bool)
    rshape = np.asarray(rs.tri_shape, np.int64)
    todo = np.flatnonzero(~quad_shape[rshape])
    if len(todo) == 0:
        return out
    V = rs.vertices.astype(np.float64)
    p = V[rs.triangles.astype(np.int64)[todo]]
    c = p.mean(1)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 0
    n = n / np.maximum(ln, 1e-300)[:, None]
    # far enough above the plane for float32 rounding of the coordinates, close enough that no
    # other surface fits in between (a fraction of the triangle's own size)
    eps = np.maximum(1e-3 * np.sqrt(0.5 * ln), 4e-6 * np.abs(c).max(1) + 1e-7)
    hit = raycast.intersect(ctx, sc, c + eps[:, None] * n, -n, tmax=3.0 * eps, frame="render")
    prim = hit["prim"].astype(np.int64)
    good = ok & (prim >= 0)
    sn = sc.tri_normals()
    same = np.zeros(len(todo), bool)
    same[good] = (np.asarray(sc.tri_shape, np.int64)[prim[good]] == rshape[todo[good]]) & (
        np.einsum("ij,ij->i", sn[prim[good]].astype(np.float64), n[good]) > 0.99
    )
    out[todo[same]] = prim[same]
    left = ~same
    if left.any():
        sh = np.asarray(sc.tri_shape, np.int64)
        scale = max(float(np.ptp(rs.vertices, axis=0).max()), 1e-30)
        far = np.maximum(30.0 * eps[left], 1e-5 * scale)
        cl_, nl, want = c[left], n[left], rshape[todo[left]]
        best = np.full(int(left.sum()), -1, np.int64)
        score = np.zeros(len(best))  # 2: same shape and parallel, 1: same shape
        for side in (1.0, -1.0):
            h = raycast.intersect(
                ctx, sc, cl_ + (side * far)[:, None] * nl, -side * nl, tmax=3.0 * far, frame="render"
            )
            pr = h["prim"].astype(np.int64)
            hit = pr >= 0
            s_new = np.zeros(len(best))
            s_new[hit] = (sh[pr[hit]] == want[hit]) * (
                1.0 + (np.abs(np.einsum("ij,ij->i", sn[pr[hit]].astype(np.float64), nl[hit])) > 0.9)
            )
            better = s_new > score
            best[better], score[better] = pr[better], s_new[better]
        out[todo[left]] = np.where(best >= 0, best, UNPLACED)
    return out


def build(mesh, ctx=None) -> ElementLookup:
    """The lookup table of *mesh* (an :class:`~radiosity_cl.geometry.elements.ElementMesh`); a mesh
    without ``tri_source`` (a loaded solution) needs *ctx* (:func:`recover_tri_source`)."""
    t0 = time.perf_counter()
    ts = mesh.tri_source
    if ts is None:
        if ctx is None:
            raise RadiosityError(
                "this element mesh does not record its source triangles (a loaded solution): build "
                "its element lookup with a context"
            )
        ts = recover_tri_source(ctx, mesh)
    sc, rs = mesh.source_scene, mesh.scene
    src = sc.vertices.astype(np.float64)
    V = rs.vertices.astype(np.float64)
    ts = np.asarray(ts, np.int64)
    unplaced = ts == UNPLACED
    if unplaced.any():  # a loaded solution's slivers that no ray placed: their hits take a neighbour
        log.warning(
            "element lookup: %d of %d refined triangles of the loaded solution lie in no source "
            "triangle found; hits there read the nearest refined triangle",
            int(unplaced.sum()),
            len(ts),
        )
    grid = ts == -1
    r_direct = np.flatnonzero(ts >= 0)
    r_quad, s_quad = _quad_children(mesh, src, V, grid)
    r_all = np.concatenate([r_direct, r_quad])
    s_all = np.concatenate([ts[r_direct], s_quad])
    if grid.any() and len(np.unique(r_quad)) < int(grid.sum()):
        missing = int(grid.sum()) - len(np.unique(r_quad))
        raise RadiosityError(
            f"element lookup: {missing} refined triangles of rectangles/cubes lie in no source triangle"
        )
    T = len(sc.triangles)
    # corners of every (child, parent) pair in the parent's barycentrics
    rtri = rs.triangles.astype(np.int64)[r_all]  # (M, 3)
    a_p, q1, q2, ok = _bary_map_rows(src[sc.triangles.astype(np.int64)[s_all]])
    b1, b2 = np.empty((len(r_all), 3)), np.empty((len(r_all), 3))
    for j in range(3):  # corner j: d = its offset from the parent's first corner
        d = V[rtri[:, j]] - a_p
        b1[:, j], b2[:, j] = _dot3(d, q1), _dot3(d, q2)
    # degenerate source triangles get no children (a hit on one is taken as a miss)
    r_all, s_all, b1, b2 = r_all[ok], s_all[ok], b1[ok], b2[ok]
    # counter-clockwise in (b1, b2)
    area2 = (b1[:, 1] - b1[:, 0]) * (b2[:, 2] - b2[:, 0]) - (b2[:, 1] - b2[:, 0]) * (b1[:, 2] - b1[:, 0])
    flip = area2 < 0
    b1[flip] = b1[flip][:, [0, 2, 1]]
    b2[flip] = b2[flip][:, [0, 2, 1]]
    order = np.argsort(s_all, kind="stable")
    r_all, s_all, b1, b2 = r_all[order], s_all[order], b1[order], b2[order]
    n_child = np.bincount(s_all, minlength=T)
    G = np.where(n_child > 0, np.minimum(np.ceil(np.sqrt(GRID_FILL * n_child)), MAX_GRID), 0).astype(np.int64)
    cell_base = np.r_[0, np.cumsum(G * G)]
    Gc = G[s_all]

    def lo_hi(b):  # the corners' min and max (exact in any order), as grid cells
        lo = np.minimum(np.minimum(b[:, 0], b[:, 1]), b[:, 2])
        hi = np.maximum(np.maximum(b[:, 0], b[:, 1]), b[:, 2])
        return tuple(np.clip(np.floor(x * Gc), 0, Gc - 1).astype(np.int64) for x in (lo - EPS, hi + EPS))

    lo_x, hi_x = lo_hi(b1)
    lo_y, hi_y = lo_hi(b2)
    nx, ny = hi_x - lo_x + 1, hi_y - lo_y + 1
    cnt = nx * ny
    entry = np.repeat(np.arange(len(r_all)), cnt)
    k = np.arange(len(entry)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    cx = lo_x[entry] + k % nx[entry]
    cy = lo_y[entry] + k // nx[entry]
    cell = cell_base[s_all[entry]] + cy * Gc[entry] + cx
    o = np.argsort(cell, kind="stable")
    cell, entry = cell[o], entry[o]
    C = int(cell_base[-1])
    cell_start = np.r_[0, np.cumsum(np.bincount(cell, minlength=C))].astype(np.int32)
    child = np.zeros((len(r_all), 2, 4), np.float32)
    child[:, 0, 0], child[:, 0, 1] = b1[:, 0], b2[:, 0]
    child[:, 0, 2], child[:, 0, 3] = b1[:, 1], b2[:, 1]
    child[:, 1, 0], child[:, 1, 1] = b1[:, 2], b2[:, 2]
    child.view(np.int32)[:, 1, 2] = r_all
    child.view(np.int32)[:, 1, 3] = flip[order]
    tri_info = np.stack([cell_base[:-1], G], 1).astype(np.int32)
    if C >= 2**31 or len(entry) >= 2**31:
        raise RadiosityError("element lookup: more than 2^31 cells or entries")
    return ElementLookup(
        tri_info=tri_info,
        cell_start=cell_start,
        cand=entry.astype(np.int32),
        child=child,
        seconds=time.perf_counter() - t0,
    )

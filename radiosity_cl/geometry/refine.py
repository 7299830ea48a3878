"""Adaptive refinement of an element mesh where a first solution varies most between neighbours.

Why: a uniform mesh spends as many elements on a flat, evenly lit wall as on the corner where
two walls meet or the edge of a box's indirect shadow; the interpolated radiosity is only as good
as the elements where it changes fastest. Refining elements whose radiosity differs most from
their neighbours' (Cohen, Greenberg, Immel, Brock 1986, "An efficient radiosity approach for
realistic image synthesis": subdivide where the gradient between adjacent patches is large;
Cohen, Wallace 1993, ch. 6) and making the uniform mesh coarser by as much keeps the count.

How (:func:`refine_elements`):
1. Score. Per front element, the largest difference of the luminance of the given per-element
   exitance (what the renders interpolate; ``radiosity.api`` passes the reflected indirect
   light rho x H_indirect, as the direct light is recomputed per pixel) with an element across
   one of its edges (of either side, for two-sided surfaces),
   times its area: the power an error of that size moves. Elements of kind quad (two triangles
   (a, b, c), (a, c, d) over its corners) and triangle are candidates; clusters and emitters are
   not.
2. Select, best score first, while the element count (back sides included) stays within
   *n_target*: each refined element becomes four (three more, six for two-sided surfaces).
3. Split. A refined element's triangles are cut 1 -> 4 at their edge midpoints; a quad's four
   children are the quads of its corners, edge midpoints and the midpoint of its diagonal (each
   two of the eight sub-triangles), a triangle's four children its sub-triangles. A midpoint
   vertex is keyed by its edge's two vertex ids, so both triangles of the edge use one vertex,
   and the two sides of a contact line (separate vertices, ``geometry.split``) stay apart.
4. No T-vertices. A triangle of an element that is NOT refined but has a midpoint on one of its
   edges is cut there too (into 2, 3 or 4 triangles; its element keeps its region, corners
   and id: a triangle element becomes a cluster of its triangles, as the contact cut does), so
   the triangulation stays conforming and the per-vertex interpolation continuous across the
   boundary between refined and unrefined elements: a midpoint on the unrefined side is a vertex
   of its triangles, with one value, not a point where two linear pieces disagree.

Back elements are dropped and made again for the refined front elements.

Measured (``radiosity.api.solve(adaptive=True)``, 70% uniform + refinement, against a uniform
mesh of the same count; two-pass 48x48 at 256 spp vs path at 1024 spp, 4096 rays per element,
relMSE mean +- standard error over 3 solve seeds): Cornell box 250 elements 0.00164 +- 0.00004
uniform, 0.00164 +- 0.00004 adaptive; 510: 0.00105 +- 0.00001 and 0.00111 +- 0.00005; the lit
room of tests/data/scenes/two_rooms.xml 250: 0.00079 +- 0.00005 and 0.00082 +- 0.00009; 505:
0.00062 +- 0.00010 and 0.00045 +- 0.00002. (Scoring B - E instead of rho H_indirect: Cornell
250 0.00176 +- 0.00003, worse.) No clear win, and the coarse solve costs time: not the default.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import elements as el

#: luminance weights (Rec. 709) for the score
_LUM = np.array([0.2126, 0.7152, 0.0722])


def _front_only(mesh: el.ElementMesh) -> el.ElementMesh:
    """The mesh without its back elements (they are the last ``n_back``)."""
    nf = mesh.n_elements - mesh.n_back
    if nf == mesh.n_elements:
        return mesh
    return dataclasses.replace(
        mesh,
        area=mesh.area[:nf],
        normal=mesh.normal[:nf],
        centroid=mesh.centroid[:nf],
        shape=mesh.shape[:nf],
        bsdf=mesh.bsdf[:nf],
        rho=mesh.rho[:nf],
        emission=mesh.emission[:nf],
        corners=mesh.corners[:nf],
        kind=mesh.kind[:nf],
        elem_tri_start=mesh.elem_tri_start[: nf + 1],
        elem_tris=mesh.elem_tris[: mesh.elem_tri_start[nf]],
        tri_element_back=None,
        back_element=None,
        front_element=None,
    )


def element_scores(mesh: el.ElementMesh, values: np.ndarray) -> np.ndarray:
    """Per FRONT element: area x the largest luminance difference of *values* (N, 3) per element,
    both sides) with an element across one of its edges."""
    nf = mesh.n_elements - mesh.n_back
    y = np.asarray(values, np.float64) @ _LUM
    T = mesh.scene.triangles.astype(np.int64)
    ecode = np.sort(np.stack([T, np.roll(T, -1, 1)], -1), -1).reshape(-1, 2)
    V = int(T.max()) + 1 if len(T) else 1
    code = ecode[:, 0] * V + ecode[:, 1]
    tri = np.repeat(np.arange(len(T)), 3)
    o = np.argsort(code, kind="stable")
    code, tri = code[o], tri[o]
    same = np.flatnonzero(code[1:] == code[:-1])
    ta, tb = tri[same], tri[same + 1]
    ea, eb = mesh.tri_element[ta].astype(np.int64), mesh.tri_element[tb].astype(np.int64)
    diff = ea != eb
    ea, eb, ta, tb = ea[diff], eb[diff], ta[diff], tb[diff]
    d = np.abs(y[ea] - y[eb])
    gap = np.zeros(nf)
    np.maximum.at(gap, ea, d)
    np.maximum.at(gap, eb, d)
    ba, bb = mesh.tri_element_back[ta].astype(np.int64), mesh.tri_element_back[tb].astype(np.int64)
    both = (ba >= 0) & (bb >= 0)
    d = np.abs(y[ba[both]] - y[bb[both]])
    np.maximum.at(gap, ea[both], d)
    np.maximum.at(gap, eb[both], d)
    return gap * mesh.area[:nf].astype(np.float64)


def refine_elements(mesh: el.ElementMesh, values: np.ndarray, n_target: int) -> el.ElementMesh:
    """*mesh* with its highest-scoring elements (:func:`element_scores`) cut in four, as many
    as keep the element count (back sides included) within *n_target* (see the module
    docstring). ``element_rules["adaptive_refinement"]`` counts the elements it added."""
    rules = dict(mesh.element_rules or {})
    nf = mesh.n_elements - mesh.n_back
    score = element_scores(mesh, values)
    front = _front_only(mesh)
    T = front.scene.triangles.astype(np.int64)
    starts, etris = front.elem_tri_start, front.elem_tris
    ntri = np.diff(starts)
    twosided = el._twosided(front.scene)[front.bsdf]
    emitter = (front.emission > 0).any(1)
    c = front.corners.astype(np.int64)
    ok = np.zeros(nf, bool)
    quad = np.flatnonzero((front.kind == el.KIND_QUAD) & (ntri == 2))
    t0, t1 = etris[starts[quad]], etris[starts[quad] + 1]
    exact = np.all(T[t0] == c[quad][:, [0, 1, 2]], 1) & np.all(T[t1] == c[quad][:, [0, 2, 3]], 1)
    ok[quad[exact]] = True
    tri_el = np.flatnonzero((front.kind == el.KIND_TRIANGLE) & (ntri == 1))
    ok[tri_el[np.all(T[etris[starts[tri_el]]] == c[tri_el][:, :3], 1)]] = True
    ok &= ~emitter & (score > 0)
    cand = np.flatnonzero(ok)
    cand = cand[np.argsort(-score[cand], kind="stable")]
    cost = 3 * np.where(twosided[cand], 2, 1)
    room = max(int(n_target) - mesh.n_elements, 0)
    pick = cand[np.cumsum(cost) <= room]
    if len(pick) == 0:
        out = el._add_back_elements(front)
        out.element_rules = dict(rules, adaptive_refinement=0)
        return out
    out = _split(front, pick)
    out = el._add_back_elements(out)
    added = out.n_elements - mesh.n_elements
    rules["adaptive_refinement"] = int(added)
    rules["back_sides"] = int(out.n_back)
    out.element_rules = rules
    out.split_stats = mesh.split_stats
    return out


def _on_edges(slot):
    """The edges of a triangle that corner (0..2) or edge midpoint (3..5) *slot* lies on."""
    return {slot, (slot + 2) % 3} if slot < 3 else {slot - 3}


def _closure_fan(ring):
    n = len(ring)
    for a in range(n):
        tris = [(ring[a], ring[(a + i) % n], ring[(a + i + 1) % n]) for i in range(1, n - 1)]
        if all(not (_on_edges(x) & _on_edges(y) & _on_edges(z)) for x, y, z in tris):
            return tris
    raise AssertionError(f"no fan for {ring}")


def _split(m: el.ElementMesh, pick: np.ndarray) -> el.ElementMesh:
    """Cut the elements *pick* of front-only mesh *m* in four (module docstring, steps 3-4)."""
    sc = m.scene
    T = sc.triangles.astype(np.int64)
    nT, nV = len(T), len(sc.vertices)
    starts, etris = m.elem_tri_start, m.elem_tris
    refined_tri = np.zeros(nT, bool)
    for e in pick.tolist():
        refined_tri[etris[starts[e] : starts[e + 1]]] = True
    # midpoints: one new vertex per edge (by vertex ids) of a refined triangle
    ea, eb = T, np.roll(T, -1, 1)  # edge k of t: (T[t, k], T[t, k + 1])
    lo, hi = np.minimum(ea, eb), np.maximum(ea, eb)
    code = lo * nV + hi  # (T, 3)
    mid_codes = np.unique(code[refined_tri])
    has_mid = np.isin(code, mid_codes)  # (T, 3)
    mid_id = np.full(code.shape, -1, np.int64)
    idx = np.searchsorted(mid_codes, code[has_mid])
    mid_id[has_mid] = nV + idx
    m_lo, m_hi = mid_codes // nV, mid_codes % nV

    def extend(a, normalize=False):
        if a is None:
            return None
        a64 = np.asarray(a, np.float64)
        new = 0.5 * (a64[m_lo] + a64[m_hi])
        if normalize and len(new):
            new /= np.maximum(np.linalg.norm(new, axis=1, keepdims=True), 1e-30)
        return np.concatenate([a64, new]).astype(np.asarray(a).dtype)

    verts = extend(sc.vertices)
    normals = extend(sc.normals, normalize=True)
    uvs = extend(sc.uvs)
    vclose = extend(sc.vertices_close)

    # each triangle replaced in place by its pieces (so that shapes stay contiguous); piece lists
    # of corner slots: 0..2 the corners, 3..5 the midpoints of edges 0..2 (edge k: corners k, k+1)
    nmid = has_mid.sum(1)
    pieces, piece_tri, piece_child = [], [], []  # child: which quarter of a refined element
    full = [(0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)]
    tri_elem = m.tri_element.astype(np.int64)
    is_quad = m.kind == el.KIND_QUAD
    first_of = np.full(m.n_elements, -1, np.int64)
    first_of[pick] = etris[starts[pick]]
    for t in range(nT):
        if nmid[t] == 0:
            pieces.append((0, 1, 2))
            piece_tri.append(t)
            piece_child.append(-1)
            continue
        e = tri_elem[t]
        if refined_tri[t]:
            # quarters of the element: a triangle's are its sub-triangles 0..3; a quad (a, b, c)
            # + (a, c, d): child 0 = (a, mab, mac) + (a, mac, mda), child 1 = (mab, b, mbc) +
            # (mab, mbc, mac), child 2 = (mbc, c, mac) + (mac, c, mcd), child 3 = (mac, mcd, mda)
            # + (mcd, d, mda); with edges ab = 0, bc = 1, ca = 2 of (a, b, c) and ac = 0, cd = 1,
            # da = 2 of (a, c, d)
            if is_quad[e]:
                kids = (0, 1, 2, 1) if first_of[e] == t else (0, 2, 3, 3)
                for p, k in zip(full, kids):
                    pieces.append(p)
                    piece_tri.append(t)
                    piece_child.append(k)
            else:
                for k, p in enumerate(full):
                    pieces.append(p)
                    piece_tri.append(t)
                    piece_child.append(k)
            continue
        # closure of an unrefined triangle: fan its ring (corners and midpoints in order) from
        # the first point that gives no degenerate triangle (three points on one edge)
        ring = []
        for k in range(3):
            ring.append(k)
            if has_mid[t, k]:
                ring.append(3 + k)
        pl = full if nmid[t] == 3 else _closure_fan(ring)
        for p in pl:
            pieces.append(p)
            piece_tri.append(t)
            piece_child.append(-1)
    pieces = np.asarray(pieces, np.int64)
    piece_tri = np.asarray(piece_tri, np.int64)
    piece_child = np.asarray(piece_child, np.int64)
    slots = np.concatenate([T, mid_id], 1)  # (T, 6)
    newT = np.take_along_axis(slots[piece_tri], pieces, 1)
    assert (newT >= 0).all()

    # elements: child 0 keeps the parent's id, children 1..3 are appended
    N = m.n_elements
    new_el = tri_elem[piece_tri].copy()
    child_base = np.full(N, -1, np.int64)
    child_base[pick] = N + 3 * np.arange(len(pick))
    kid = piece_child > 0
    new_el[kid] = child_base[new_el[kid]] + piece_child[kid] - 1
    parent = np.r_[np.arange(N), np.repeat(pick, 3)]
    kind = m.kind[parent].copy()
    corners = m.corners[parent].astype(np.int64).copy()
    # corners of the children (CCW like their parents): from the midpoints of the parent's edges
    for j, e in enumerate(pick.tolist()):
        ts = etris[starts[e] : starts[e + 1]]
        ids = [e, N + 3 * j, N + 3 * j + 1, N + 3 * j + 2]
        if is_quad[e]:
            a, b, c_, d = m.corners[e].tolist()
            t_abc, t_acd = ts[0], ts[1]
            mab, mbc, _ = mid_id[t_abc].tolist()
            mac, mcd, mda = mid_id[t_acd].tolist()
            quads = [(a, mab, mac, mda), (mab, b, mbc, mac), (mac, mbc, c_, mcd), (mda, mac, mcd, d)]
            for i, q in zip(ids, quads):
                corners[i] = q
        else:
            a, b, c_ = T[ts[0]].tolist()
            mab, mbc, mca = mid_id[ts[0]].tolist()
            tris = [(a, mab, mca), (mab, b, mbc), (mca, mbc, c_), (mab, mbc, mca)]
            for i, q in zip(ids, tris):
                corners[i] = (*q, -1)
    # unrefined triangle elements whose triangle was cut by the closure: a cluster of its
    # triangles with its exact corners (as geometry.split does)
    ntri_new = np.bincount(new_el, minlength=len(parent))
    kind[(kind == el.KIND_TRIANGLE) & (ntri_new > 1)] = el.KIND_CLUSTER

    tri_shape = sc.tri_shape[piece_tri].astype(np.int32)
    counts = np.bincount(tri_shape, minlength=len(sc.shapes))
    first = np.r_[0, np.cumsum(counts)[:-1]]
    changed = np.zeros(len(sc.shapes), bool)
    changed[sc.tri_shape[nmid > 0]] = True
    shapes = [
        dataclasses.replace(
            sh, first_tri=int(first[i]), tri_count=int(counts[i]), quads=None if changed[i] else sh.quads
        )
        for i, sh in enumerate(sc.shapes)
    ]
    refined = dataclasses.replace(
        sc,
        vertices=verts,
        triangles=newT.astype(np.int32),
        tri_shape=tri_shape,
        shapes=shapes,
        normals=normals,
        uvs=uvs,
        vertices_close=vclose,
        warnings=list(sc.warnings),
    )
    # per-element geometry from the triangles
    P = verts.astype(np.float64)[newT]
    tn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    ta = 0.5 * np.linalg.norm(tn, axis=1)
    tc = P.mean(1)
    M = len(parent)
    area = np.bincount(new_el, ta, M)
    nsum = np.stack([np.bincount(new_el, tn[:, k], M) for k in range(3)], 1)
    csum = np.stack([np.bincount(new_el, tc[:, k] * ta, M) for k in range(3)], 1)
    normal = nsum / np.maximum(np.linalg.norm(nsum, axis=1, keepdims=True), 1e-300)
    centroid = csum / np.maximum(area, 1e-300)[:, None]
    # clusters keep their proxy rectangle or their exact outline (their region is unchanged)
    order = np.argsort(new_el, kind="stable")
    elem_tri_start = np.r_[0, np.cumsum(ntri_new)].astype(np.int32)
    # barycentric coordinates of the pieces in the source triangles
    sb = m.tri_origin_bary.astype(np.float64)[piece_tri]  # (T', 3, 3)
    mids = np.stack([0.5 * (sb[:, k] + sb[:, (k + 1) % 3]) for k in range(3)], 1)
    sb6 = np.concatenate([sb, mids], 1)  # (T', 6, 3)
    src_bary = np.take_along_axis(sb6, pieces[:, :, None], 1).astype(np.float32)
    out = el.ElementMesh(
        scene=refined,
        source_scene=m.source_scene,
        tri_element=new_el.astype(np.int32),
        area=area.astype(np.float32),
        normal=normal.astype(np.float32),
        centroid=centroid.astype(np.float32),
        shape=m.shape[parent],
        bsdf=m.bsdf[parent],
        rho=m.rho[parent],
        emission=m.emission[parent],
        corners=corners.astype(np.int32),
        kind=kind,
        elem_tri_start=elem_tri_start,
        elem_tris=order.astype(np.int32),
        target_area=m.target_area,
    )
    out.tri_source = None if m.tri_source is None else m.tri_source[piece_tri]
    out.tri_origin = m.tri_origin[piece_tri]
    out.tri_origin_bary = src_bary
    return out

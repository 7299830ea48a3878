"""The radiosity element mesh: every surface cut into patches of a target size.

Why: the radiosity pass solves for one radiosity value per element, so the element mesh fixes
what the first pass can resolve. The renderer also needs the refined geometry (a hit on the scene's
own triangles finds its refined triangle, and so its element, through ``geometry.element_lookup``)
and per-vertex values for smooth interpolation, so vertices are shared within a surface and there
are no T-junctions inside a surface.

How a shape is cut
- Rectangles and cubes (``Shape.quads``): each source quad becomes an ``nu x nv`` grid of quad
  elements (each quad element is two triangles of the refined scene). The count along an edge
  depends only on that edge's length, so quads sharing an edge (by vertex index) agree on it.
- Spheres, disks and meshes: each triangle is cut into ``n^2`` triangles by a uniform barycentric
  grid, with one ``n`` per shape (so shared edges always match).
- Large fine meshes, whose triangle count exceeds the shape's element target by more than
  ``CLUSTER_RATIO`` (1.25x), are NOT subdivided: their triangles are grouped into clusters (one
  element = many triangles, contiguous runs in (dominant normal axis, Morton order of the
  centroid), of about equal area).
  ``tri_element`` then maps many triangles to one element. Such an element's ``corners`` name a
  planar PROXY rectangle (same centroid, mean normal and area, long side along the principal
  axis of its triangles), whose 4 vertices are appended to ``mesh.scene.vertices`` after the
  surface vertices and are used by no triangle: polygon formulas (the renderer's Lambert form
  factor) then treat the cluster as that rectangle. The form-factor kernel samples the cluster's
  real triangles, never the proxy.

Two-sided surfaces (a ``twosided`` BSDF): ONE ELEMENT PER SIDE. The front elements are made as
above; then every element of a two-sided surface gets a BACK element, appended after all front
elements (indices ``n_front .. n_elements-1``): the same triangles, area and centroid, the
flipped normal, the corners in reverse order (counter-clockwise seen from the back), emission 0
(emission is one-sided). Each side has its own radiosity, so a thin two-sided wall does not
carry one room's light into the other. ``tri_element`` keeps naming the FRONT element of each
triangle; ``tri_element_back`` names its back element (-1 on one-sided surfaces): a ray that
hits a triangle's back face lands on ``tri_element_back`` where that is >= 0.
``back_element[e]`` / ``front_element[e]`` link the two sides (-1 where there is none).
One-sided surfaces are exactly as before.

Contacts (``geometry.split``): after the elements are made, they are cut along the lines where
other surfaces touch or pierce them (a wall's base on the floor, a box on a table), and the
vertices on those lines get one copy per side, so that neither an element nor a vertex average
reaches across (light leaks). A cut element's pieces are new elements of kind cluster (their
triangles sampled by area), outlined by ``corners`` = their convex hull, or its largest inscribed
quad of hull corners, so that the outline stays on its side of the line (pieces of clusters get
a proxy rectangle as clusters do); an element that keeps its region but got more triangles (a
point inserted on its edge) keeps its corners (a triangle element becomes a cluster of its
triangles). The pieces count against the element target (see :func:`build_elements`).

Element target: ``elements=N`` asks for about N elements in total (target element area
``A_total / N``); ``element_size=L`` asks for elements of about ``L x L`` (area ``L^2``). Without
either, :data:`DEFAULT_ELEMENTS`.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import numpy as np

from ..errors import RadiosityError
from ..scene.scene import Scene
from . import split

DEFAULT_ELEMENTS = 1000

#: element kinds (ElementMesh.kind)
KIND_QUAD, KIND_TRIANGLE, KIND_CLUSTER = 0, 1, 2


@dataclasses.dataclass
class ElementMesh:
    """Elements over a refined copy of the scene. All per-element arrays have length ``n_elements``."""

    scene: Scene  # refined render geometry (same shapes/bsdfs/textures/camera/offset)
    source_scene: Scene  # the scene it was built from (its content_hash keys a solution)
    tri_element: np.ndarray  # int32 (T',): element of each refined triangle
    area: np.ndarray  # float32 (N,)
    normal: np.ndarray  # float32 (N, 3)
    centroid: np.ndarray  # float32 (N, 3)
    shape: np.ndarray  # int32 (N,)
    bsdf: np.ndarray  # int32 (N,)
    rho: np.ndarray  # float32 (N, 3): diffuse albedo (texture mean where textured)
    emission: np.ndarray  # float32 (N, 3): emitted EXITANCE E = pi * radiance
    corners: np.ndarray  # int32 (N, 4): CCW vertex indices into scene.vertices; [3] = -1 for triangles;
    #                              clusters: a proxy rectangle (see the module docstring)
    kind: np.ndarray  # int8 (N,): KIND_QUAD | KIND_TRIANGLE | KIND_CLUSTER
    elem_tri_start: np.ndarray  # int32 (N+1,): elem_tris[start[e]:start[e+1]] are element e's triangles
    elem_tris: np.ndarray  # int32 (T',): refined triangles grouped by element
    target_area: float = 0.0  # the target element area used
    # two-sided surfaces (see the module docstring); None: no back elements (build_elements makes the
    # front elements so, then _add_back_elements sets all three)
    tri_element_back: np.ndarray | None = (
        None  # int32 (T',): back element of each triangle, -1 where one-sided
    )
    back_element: np.ndarray | None = None  # int32 (N,): e's back element (front elements of two-sided
    #                                              surfaces), else -1
    front_element: np.ndarray | None = None  # int32 (N,): e's front element (back elements), else -1
    split_stats: dict | None = None  # what geometry.split did (None: nothing was cut)
    # int32 (T',): the source triangle (index into source_scene.triangles) each refined triangle lies
    # in; -1 on the grids of rectangles and cubes, whose cells may cross their quads' diagonals
    # (geometry.element_lookup finds those geometrically). None: not known (a loaded solution)
    tri_source: np.ndarray | None = None
    element_rules: dict | None = None  # how many elements each rule made (see build_elements)
    # element -> source geometry: refined triangle t has its centroid in source triangle
    # tri_origin[t] (an index into source_scene.triangles, also on the quad grids), its corners at
    # barycentric coordinates tri_origin_bary[t] (3 corners x 3) there; with elem_tris / tri_element
    # this says which source triangle and which barycentric region each element covers
    tri_origin: np.ndarray | None = None  # int32 (T',)
    tri_origin_bary: np.ndarray | None = None  # float32 (T', 3, 3)

    def __post_init__(self):
        N, T = len(self.area), len(self.tri_element)
        if self.tri_element_back is None:
            self.tri_element_back = np.full(T, -1, np.int32)
        if self.back_element is None:
            self.back_element = np.full(N, -1, np.int32)
        if self.front_element is None:
            self.front_element = np.full(N, -1, np.int32)

    @property
    def n_back(self) -> int:
        """Number of back elements (they are the last ``n_back`` elements)."""
        return int((self.front_element >= 0).sum())

    @property
    def is_back(self) -> np.ndarray:
        return self.front_element >= 0

    @property
    def n_elements(self) -> int:
        return int(len(self.area))

    def nbytes(self) -> int:
        """Host bytes of the per-element and refined-geometry arrays."""
        arrays = [
            self.tri_element,
            self.area,
            self.normal,
            self.centroid,
            self.shape,
            self.bsdf,
            self.rho,
            self.emission,
            self.corners,
            self.kind,
            self.elem_tri_start,
            self.elem_tris,
            self.tri_element_back,
            self.back_element,
            self.front_element,
            self.scene.vertices,
            self.scene.triangles,
            self.scene.tri_shape,
        ]
        arrays += [a for a in (self.tri_source, self.tri_origin, self.tri_origin_bary) if a is not None]
        return int(sum(a.nbytes for a in arrays))

    def tri_normals(self) -> np.ndarray:
        return self.scene.tri_normals()


# {{{ subdivision helpers


def _quad_grid(q, nu, nv, qid):
    """Key rows, source indices and weights for an nu x nv grid on quad q (4 vertex indices)."""
    i, j = np.meshgrid(np.arange(nu + 1), np.arange(nv + 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    s, t = i / nu, j / nv
    w = np.stack([(1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t], 1)
    keys = np.zeros((len(i), 4), np.int64)
    keys[:, 0] = 2
    keys[:, 1] = qid
    keys[:, 2] = i
    keys[:, 3] = j
    # corners
    corner_ij = {(0, 0): 0, (nu, 0): 1, (nu, nv): 2, (0, nv): 3}
    for (ci, cj), c in corner_ij.items():
        m = (i == ci) & (j == cj)
        keys[m] = (0, q[c], 0, 0)
    # edges: (a, b, steps, position-along-edge from a)
    edges = [
        ((i > 0) & (i < nu) & (j == 0), 0, 1, i, nu),
        ((j > 0) & (j < nv) & (i == nu), 1, 2, j, nv),
        ((i > 0) & (i < nu) & (j == nv), 3, 2, i, nu),
        ((j > 0) & (j < nv) & (i == 0), 0, 3, j, nv),
    ]
    for m, a, b, pos, n in edges:
        va, vb = q[a], q[b]
        lo, hi = min(va, vb), max(va, vb)
        p = pos[m] if va == lo else n - pos[m]
        keys[m, 0] = 1
        keys[m, 1] = lo
        keys[m, 2] = hi
        keys[m, 3] = p * 100000 + n  # the count is part of the key: a mismatch would not silently merge
    src = np.broadcast_to(np.asarray(q, np.int64), (len(i), 4))
    local = (i * (nv + 1) + j).reshape(nu + 1, nv + 1)
    cells = np.stack([local[:-1, :-1], local[1:, :-1], local[1:, 1:], local[:-1, 1:]], -1).reshape(-1, 4)
    return keys, src, w, cells


def _tri_template(n):
    """Barycentric template of a uniform n-subdivision: (i, j) points and sub-triangles (local ids)."""
    pts = [(i, j) for j in range(n + 1) for i in range(n + 1 - j)]
    index = {p: k for k, p in enumerate(pts)}
    tris = []
    for j in range(n):
        for i in range(n - j):
            tris.append((index[(i, j)], index[(i + 1, j)], index[(i, j + 1)]))
            if i + j < n - 1:
                tris.append((index[(i + 1, j)], index[(i + 1, j + 1)], index[(i, j + 1)]))
    return np.array(pts, np.int64), np.array(tris, np.int64)


def _tri_grid(tris, n, first_id):
    """Key rows, sources and weights for a uniform n-subdivision of every triangle in *tris* (T, 3)."""
    pts, sub = _tri_template(n)
    T, P = len(tris), len(pts)
    bi, bj = pts[:, 0], pts[:, 1]
    bk = n - bi - bj  # weights (bk, bi, bj)/n on vertices (a, b, c)
    wts = np.stack([bk, bi, bj], 1)  # (P, 3) integers
    keys = np.zeros((T, P, 4), np.int64)
    keys[:, :, 0] = 2
    keys[:, :, 1] = (first_id + np.arange(T))[:, None]
    keys[:, :, 2] = np.arange(P)[None, :]
    nz = wts > 0
    cnt = nz.sum(1)
    for p in range(P):
        if cnt[p] == 1:
            c = int(np.argmax(wts[p]))
            keys[:, p, 0] = 0
            keys[:, p, 1] = tris[:, c]
            keys[:, p, 2] = 0
        elif cnt[p] == 2:
            a, b = np.flatnonzero(nz[p])
            va, vb = tris[:, a], tris[:, b]
            lo, hi = np.minimum(va, vb), np.maximum(va, vb)
            pos_b = wts[p, b]  # steps from a towards b
            pos = np.where(va == lo, pos_b, n - pos_b)
            keys[:, p, 0] = 1
            keys[:, p, 1] = lo
            keys[:, p, 2] = hi
            keys[:, p, 3] = pos * 100000 + n
    src = np.zeros((T, P, 4), np.int64)
    src[:, :, :3] = tris[:, None, :]
    w = np.zeros((T, P, 4))
    w[:, :, :3] = (wts / n)[None]
    cells = (np.arange(T)[:, None, None] * P + sub[None]).reshape(-1, 3)
    return keys.reshape(-1, 4), src.reshape(-1, 4), w.reshape(-1, 4), cells


def _col_min(p):
    """``p.min(0)`` of an (M, C) array, a column at a time (numpy's reduction over axis 0 of a
    narrow array is a call per row; the minimum does not depend on the order)."""
    return np.array([p[:, k].min() for k in range(p.shape[1])], p.dtype)


def _col_max(p):
    """``p.max(0)``, a column at a time (see :func:`_col_min`)."""
    return np.array([p[:, k].max() for k in range(p.shape[1])], p.dtype)


def _corner_mean(p):
    """``p.mean(1)`` of (M, 3, C) corners bit for bit, without its strided reduction: numpy adds
    the three to its identity, ((+0 + p0) + p1) + p2, i.e. ((p0 + p1) + p2) + 0.0 (the two differ
    only in the sign of a zero), then divides by 3."""
    return (((p[:, 0] + p[:, 1]) + p[:, 2]) + 0.0) / 3


def _norm_rows(x):
    """``np.linalg.norm(x, axis=1)`` of (M, 3) rows bit for bit: ((+0 + x0^2) + x1^2) + x2^2 is
    (x0^2 + x1^2) + x2^2 for squares (never -0)."""
    return np.sqrt((x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1]) + x[:, 2] * x[:, 2])


def _tri_areas(vertices, triangles):
    """``Scene.tri_areas()`` bit for bit (float64 (T,)), with its norm per component."""
    v = np.asarray(vertices).astype(np.float64)
    t = np.asarray(triangles)
    a = v[t[:, 0]]
    return 0.5 * _norm_rows(np.cross(v[t[:, 1]] - a, v[t[:, 2]] - a))


def _morton(p):
    lo, hi = _col_min(p), _col_max(p)
    q = ((p - lo) / np.maximum(hi - lo, 1e-30) * 1023).astype(np.uint64)

    def spread(x):
        x = (x | (x << 16)) & 0x030000FF
        x = (x | (x << 8)) & 0x0300F00F
        x = (x | (x << 4)) & 0x030C30C3
        x = (x | (x << 2)) & 0x09249249
        return x

    return spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1)) | (spread(q[:, 2]) << np.uint64(2))


# }}}


def _cluster_proxies(cl, tri_element, tc, ta, normal, centroid, area):
    """A planar rectangle per cluster element: centred at its centroid, perpendicular to its mean
    normal, of its area, its long side along the principal in-plane axis of its triangles."""
    N = len(area)
    n = normal.astype(np.float64)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = np.cross(n, helper)
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(n, t1)
    d = tc - centroid[tri_element]
    x = np.einsum("ij,ij->i", d, t1[tri_element])
    y = np.einsum("ij,ij->i", d, t2[tri_element])
    w = np.maximum(area, 1e-300)
    cxx = np.bincount(tri_element, ta * x * x, N) / w
    cyy = np.bincount(tri_element, ta * y * y, N) / w
    cxy = np.bincount(tri_element, ta * x * y, N) / w
    cov = np.stack([np.stack([cxx, cxy], -1), np.stack([cxy, cyy], -1)], -2)[cl]
    lam, vec = np.linalg.eigh(cov)  # ascending: major axis = last column
    major = vec[:, :, 1]
    u = major[:, :1] * t1[cl] + major[:, 1:] * t2[cl]
    v = np.cross(n[cl], u)
    aspect = np.clip(np.sqrt(np.maximum(lam[:, 1], 0) / np.maximum(lam[:, 0], 1e-300)), 1.0, 10.0)
    a = np.sqrt(area[cl] * aspect)
    b = area[cl] / np.maximum(a, 1e-300)
    c = centroid[cl]
    hu, hv = (a / 2)[:, None] * u, (b / 2)[:, None] * v
    return np.stack([c - hu - hv, c + hu - hv, c + hu + hv, c - hu + hv], 1)


def unique_ints(a) -> np.ndarray:
    """``np.unique(a)`` for integer arrays (flattened, sorted, each value once), by a sort and a
    comparison of neighbours: numpy's hash-based unique takes ~10x as long on the 1.8M vertex and
    element keys of a 600k-triangle mesh as its SIMD sort does."""
    s = np.sort(np.ravel(a))
    if s.size == 0:
        return s
    return s[np.concatenate(([True], s[1:] != s[:-1]))]


def _sides(scene) -> np.ndarray:
    """Per source triangle: 2 on two-sided surfaces (they get one element per side), else 1."""
    if not len(scene.shapes):
        return np.ones(len(scene.triangles))
    bsdf_of_shape = np.array([s.bsdf for s in scene.shapes], np.int64)
    return np.where(_twosided(scene)[bsdf_of_shape[scene.tri_shape]], 2.0, 1.0)


def _target_area(scene, elements, element_size, tri_areas=None):
    """The target element area: ``element_size ** 2``, or the area of all element sides (two-sided
    surfaces counted twice) over the element count (*tri_areas*: ``scene.tri_areas()``, if known)."""
    if element_size is not None:
        if not element_size > 0:
            raise RadiosityError(f"element size must be > 0 (got {element_size})")
        return float(element_size) ** 2
    n = DEFAULT_ELEMENTS if elements is None else elements
    if not n >= 1:
        raise RadiosityError(f"element count must be >= 1 (got {elements})")
    ta = _tri_areas(scene.vertices, scene.triangles) if tri_areas is None else tri_areas
    total = float((ta.astype(np.float64) * _sides(scene)).sum())
    if total <= 0:
        raise RadiosityError("the scene has no surface area to mesh")
    return total / float(n)


#: host bytes per element while building (float64 and int64 temporaries of the grids, keys, sorts)
#: and kept (the mesh's arrays and the refined geometry): a bound used to refuse requests up front
BUILD_BYTES_PER_ELEMENT = 1024


def estimate_element_count(
    scene: Scene, elements: int | None = None, element_size: float | None = None
) -> int:
    """About how many elements :func:`build_elements` makes for this target (before building):
    total area / target area, plus the back sides of two-sided surfaces, at least one per
    source triangle. Used to refuse requests beyond memory before allocating anything."""
    ta = _tri_areas(scene.vertices, scene.triangles)  # float64, = scene.tri_areas()
    a_target = _target_area(scene, elements, element_size, ta)
    if len(ta) == 0:
        return 0
    n = float((ta / a_target * _sides(scene)).sum())
    return int(min(max(n, float(len(ta))), 2.0**62))


#: an element count asked for (``elements=N``) is honoured within this fraction; the first build
#: is kept when it lands within BUDGET_AIM of N, else the mesh is rebuilt (at most MAX_REBUILDS
#: times) with a target corrected by what the first build made beyond the planner's prediction
BUDGET = 0.10
BUDGET_AIM = 0.05
MAX_REBUILDS = 2


def build_elements(
    scene: Scene,
    elements: int | None = None,
    element_size: float | None = None,
    follow_contacts: bool | None = None,
) -> ElementMesh:
    """Cut *scene* into radiosity elements (see the module docstring for how).

    Returns an :class:`ElementMesh` whose ``scene`` is the refined render geometry: vertices
    (and uvs, shading normals, shutter-close positions) interpolated from the source, shapes'
    ``first_tri``/``tri_count`` updated (``quads`` of rectangle/cube shapes become the quad
    elements), and ``tri_element`` mapping each refined triangle to its element.

    *follow_contacts* (default ``split.ENABLED``): cut the elements along the lines where other
    surfaces touch or pierce them (``geometry.split``).

    Element budget: with ``elements=N`` (or the default) the mesh has N elements within
    :data:`BUDGET` (10%), back elements and the contact cut's pieces included, wherever the
    scene's shapes allow that many (each source quad, triangle or cluster bin is at least one
    element). Element counts are step functions of the target area, so the target is fitted
    (:func:`_fit_scale`) to the count the planner predicts (:func:`_plan`, exact without the
    cut); the pieces the contact cut adds are measured and the target refitted with them, at
    most :data:`MAX_REBUILDS` times, keeping the build closest to N.
    ``mesh.split_stats`` says what the cut did (None when nothing was cut);
    ``mesh.element_rules`` how many elements each rule made.
    """
    if elements is not None and element_size is not None:
        raise RadiosityError("give an element count or an element size, not both")
    # = scene.tri_areas(), once: the target and the planner read it
    ta = _tri_areas(scene.vertices, scene.triangles)
    a_target = _target_area(scene, elements, element_size, ta)
    follow = split.ENABLED if follow_contacts is None else bool(follow_contacts)
    cache = {}  # what the contact search can reuse between the builds below
    prep = _Prep(scene, ta)
    alb = _diffuse_albedos(scene)
    if element_size is not None:
        return _finish(_build_elements(scene, a_target, follow, cache, alb, prep, exact_size=True), None)
    want = float(DEFAULT_ELEMENTS if elements is None else elements)
    f = _fit_scale(prep, a_target, want, 0.0, 1.0)
    builds = []
    for _ in range(1 + MAX_REBUILDS):
        steps = _build_steps(scene, a_target * f, follow, cache, alb, prep)
        total = next(steps)  # the count; the rest of the build only for the one kept
        builds.append((abs(math.log(total / want)), len(builds), steps, f, total))
        if abs(total / want - 1) <= BUDGET_AIM:
            break
        # what the build made beyond the prediction: the cut's pieces (they scale with the
        # contact length over the element size, 1 / sqrt(f))
        extra = total - _plan(prep, a_target * f)[1]
        f = _fit_scale(prep, a_target, want, extra, f)
        if any(abs(f / b[3] - 1) < 1e-9 for b in builds):
            break
    _, _, steps, _, _ = min(builds, key=lambda b: b[:2])
    return _finish(_complete(steps), dict(elements_asked=int(want), builds=[b[4] for b in builds]))


def _twosided(scene) -> np.ndarray:
    """Per BSDF: two-sided (its surfaces get one element per side)."""
    return np.array([bool(b.twosided) for b in scene.bsdfs], bool) if scene.bsdfs else np.zeros(1, bool)


def _fit_scale(prep, a_target, want, extra, f_extra):
    """The scale f of the target area whose predicted count (:func:`_plan`, plus *extra*
    elements measured at scale *f_extra*, scaled by sqrt(f_extra / f)) is closest to *want*
    (in ratio). Counts fall as f grows (steps); bisection in log space on where they cross
    *want*, then the better of the two sides."""

    def count(f):
        return _plan(prep, a_target * f)[1] + extra * math.sqrt(f_extra / f)

    lo, hi = -12.0, 12.0  # log2 f; 20 halvings resolve it to 24 / 2^20 ~ 2e-5
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        if count(2.0**mid) > want:
            lo = mid
        else:
            hi = mid
    cands = [2.0**lo, 2.0**hi]
    return min(cands, key=lambda f: (abs(math.log(max(count(f), 1e-300) / want)), -f))


def _finish(mesh: ElementMesh, budget) -> ElementMesh:
    """Back elements appended; ``element_rules``: how many elements each rule made."""
    st = mesh.split_stats
    n_front = mesh.n_elements
    src = mesh.source_scene
    mesh.tri_origin, mesh.tri_origin_bary = _source_barycentrics(
        src.vertices, src.triangles, mesh.scene.vertices, mesh.scene.triangles, mesh._tri_cand
    )
    del mesh._tri_cand
    out = _add_back_elements(mesh)
    cut = 0 if st is None else int(st["elements_out"] - st["elements_in"])
    out.element_rules = dict(
        subdivision=int(n_front - cut),  # the target area's grids and clusters
        contact_cuts=cut,  # pieces the cut along contact lines added
        back_sides=int(out.n_back),  # one per element of a two-sided surface
        adaptive_refinement=0,
    )
    if budget is not None:
        out.element_rules["budget"] = budget
    return out


class _Prep:
    """What the element counts of a scene depend on besides the target area, computed once per
    :func:`build_elements` call (the budget search evaluates many targets)."""

    def __init__(self, scene: Scene, tri_areas=None):
        V0 = scene.vertices.astype(np.float64)
        if tri_areas is None:
            tri_areas = _tri_areas(scene.vertices, scene.triangles)
        ta = self.tri_areas = tri_areas  # float64, read only
        twosided = _twosided(scene)
        self.sides = []  # 2 on two-sided surfaces (their elements get a back element)
        self.quad_lu, self.quad_lv = [], []  # per quad shape: the longer of each pair of edges
        self.n_tris, self.area = [], []
        self.bin_frac = []  # cluster shapes: area fraction of each normal bin (see _cluster_bins)
        self._bins = {}
        self._cluster_counts = {}
        self._scene = scene
        for sh in scene.shapes:
            self.sides.append(2 if twosided[sh.bsdf] else 1)
            self.n_tris.append(sh.tri_count)
            self.area.append(float(ta[sh.first_tri : sh.first_tri + sh.tri_count].sum()))
            if sh.quads is not None and len(sh.quads):
                p = V0[np.asarray(sh.quads, np.int64)]
                n = np.linalg.norm
                self.quad_lu.append(np.maximum(n(p[:, 1] - p[:, 0], axis=1), n(p[:, 2] - p[:, 3], axis=1)))
                self.quad_lv.append(np.maximum(n(p[:, 3] - p[:, 0], axis=1), n(p[:, 2] - p[:, 1], axis=1)))
            else:
                self.quad_lu.append(None)
                self.quad_lv.append(None)
        q = [i for i, x in enumerate(self.quad_lu) if x is not None]
        self.q_lu = np.concatenate([self.quad_lu[i] for i in q]) if q else np.zeros(0)
        self.q_lv = np.concatenate([self.quad_lv[i] for i in q]) if q else np.zeros(0)
        self.q_start = np.r_[0, np.cumsum([len(self.quad_lu[i]) for i in q])[:-1]].astype(np.int64)
        if not q:
            self.q_start = np.zeros(0, np.int64)

    def cluster_count(self, si, n_cl):
        """Elements cluster shape *si* makes when asked for *n_cl* clusters (the budget search
        asks for the same counts many times)."""
        key = (si, n_cl)
        if key not in self._cluster_counts:
            _, _, _, _, frac, _, xs = self.bins(si)
            count = 0
            for fb, x in zip(frac, xs):
                nb = _bin_clusters(n_cl, fb)
                v = np.minimum(x * nb, nb - 1).astype(np.int64)
                count += 1 + int(np.count_nonzero(v[1:] != v[:-1]))
            self._cluster_counts[key] = count
        return self._cluster_counts[key]

    def bins(self, si):
        """Cluster shape *si*: (normal bin of each triangle, sorted by (bin, Morton code)), the
        triangle order, the bins, each bin's area fraction, its triangles (masks) and their
        positions in it."""
        if si not in self._bins:
            sc, sh = self._scene, self._scene.shapes[si]
            V0 = sc.vertices.astype(np.float64)
            tris = sc.triangles[sh.first_tri : sh.first_tri + sh.tri_count].astype(np.int64)
            p = V0[tris]
            nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
            ax = np.argmax(np.abs(nrm), 1)
            sign = np.take_along_axis(nrm, ax[:, None], 1)[:, 0] < 0
            bin_ = (ax * 2 + sign).astype(np.uint64)
            code = (bin_ << np.uint64(32)) | _morton(_corner_mean(p))
            order = np.argsort(code, kind="stable")
            ar = self.tri_areas[sh.first_tri : sh.first_tri + sh.tri_count][order]
            bins_sorted = bin_[order].astype(np.int64)
            ub = np.unique(bins_sorted)
            masks = [bins_sorted == b for b in ub]
            frac = np.array([ar[m].sum() for m in masks]) / max(float(ar.sum()), 1e-300)
            # each triangle's position in its bin (area up to its middle / the bin's area): a
            # cluster of nb per bin is a run of equal floor(x nb)
            xs = []
            for m in masks:
                ab = ar[m]
                cum = np.cumsum(ab)
                xs.append((cum - ab / 2) / cum[-1])
            self._bins[si] = (bins_sorted, order, ar, ub, frac, masks, xs)
        return self._bins[si]


#: a triangle shape with more triangles than this times its element share is clustered, not
#: subdivided: subdividing makes at least one element per triangle, so a shape just under the
#: threshold gets up to this many times its share (and the count jumps where shapes switch)
CLUSTER_RATIO = 1.25

#: edge lengths tried for a quad shape, relative to the target's (see _plan)
_SIDE_STEPS = 2.0 ** (np.arange(-8, 9) / 16.0)


def _bin_clusters(n_cl, frac):
    """Clusters asked of a normal bin holding *frac* of a shape's area."""
    return max(1, int(round(n_cl * frac)))


def _plan(prep: _Prep, a_target: float, exact_size: bool = False):
    """Per shape, how :func:`_build_elements` cuts it at target area *a_target*: ("quad",
    nu (Q,), nv (Q,)), ("cluster", n_clusters) or ("tri", n), and the element count that gives
    (back elements included; exact, before the contact cut).
    *exact_size*: quads are cut at the target's edge length (``element_size``), not fitted to a
    count."""
    plans, total = [], 0
    carry = 0.0  # elements wanted but not yet made
    side = np.sqrt(a_target)
    # per-edge counts from lengths (opposite edges of a parallelogram agree), with one edge
    # length per quad shape: of the lengths within a factor 2^(1/2) of the target's, the one
    # whose count is nearest the shape's share plus what earlier shapes left over (quads of a
    # shape share edges; different shapes share no vertex); all shapes and steps at once
    steps = np.ones(1) if exact_size else _SIDE_STEPS
    if len(prep.q_start):
        sides = side * steps[:, None]
        NU = np.maximum(1, np.ceil(prep.q_lu[None] / sides - 1e-6)).astype(np.int64)
        NV = np.maximum(1, np.ceil(prep.q_lv[None] / sides - 1e-6)).astype(np.int64)
        QC = np.add.reduceat(NU * NV, prep.q_start, axis=1).T.tolist()  # (quad shapes, steps)
    tie = np.abs(steps - 1.0).tolist()
    qj = 0
    for si in range(len(prep.sides)):
        lu = prep.quad_lu[si]
        if lu is not None:
            wanted = prep.area[si] / a_target + carry
            counts = QC[qj]
            k, best = 0, None
            for i, c in enumerate(counts):
                d = abs(c - wanted)
                if best is None or d < best or (d == best and tie[i] < tie[k]):
                    k, best = i, d
            q0 = prep.q_start[qj]
            plans.append(("quad", NU[k, q0 : q0 + len(lu)], NV[k, q0 : q0 + len(lu)]))
            qj += 1
            count = int(counts[k])
            carry = wanted - count
        elif prep.n_tris[si]:
            n_target = prep.area[si] / a_target
            nt = prep.n_tris[si]
            if nt > CLUSTER_RATIO * max(n_target, 1.0):
                n_cl = max(1, int(round(n_target + carry)))
                plans.append(("cluster", n_cl))
                count = prep.cluster_count(si, n_cl)
                carry += n_target - count
            else:
                # wanted n^2 = r, rounded in log space; the rounding error is carried over to
                # the next subdivided shape so that the total stays near the target
                r = max(n_target + carry, 0.0) / nt
                n = max(1, int(np.floor(np.sqrt(r))))
                if r > n * (n + 1):
                    n += 1
                carry += n_target - nt * n * n
                plans.append(("tri", n))
                count = nt * n * n
        else:
            plans.append(None)
            count = 0
        total += count * prep.sides[si]
    return plans, total


def _diffuse_albedos(scene: Scene) -> np.ndarray:
    """(B, 3) float32: each BSDF's diffuse albedo. Computed once per :func:`build_elements`
    and shared by its rebuilds: a rough plastic's tabulated microfacet albedo costs ~0.4 s."""
    if not scene.bsdfs:
        return np.zeros((1, 3), np.float32)
    return np.stack([np.asarray(b.diffuse_albedo(scene.textures), np.float32) for b in scene.bsdfs])


def _build_steps(
    scene: Scene,
    a_target: float,
    follow_contacts: bool,
    cache=None,
    alb=None,
    prep=None,
    exact_size: bool = False,
) -> ElementMesh:
    V0 = scene.vertices.astype(np.float64)
    if prep is None:
        prep = _Prep(scene)
    plans, _ = _plan(prep, a_target, exact_size)

    new_src, new_w = [], []  # per new vertex: 4 source indices and weights
    new_tris, tri_elem = [], []
    tri_src = []  # per refined triangle: its source triangle (-1: a quad grid's)
    el_kind, el_shape, el_corners = [], [], []
    elem_tris_lists = []  # per element: list of refined triangle ids (local to the arrays we build)
    tri_cand = []  # per refined triangle: the source triangle(s) it lies in (2 for quads, else -1)
    shapes_out = []
    nv_total = 0
    nt_total = 0
    ne_total = 0

    for si, sh in enumerate(scene.shapes):
        tris = scene.triangles[sh.first_tri : sh.first_tri + sh.tri_count].astype(np.int64)
        first_tri = nt_total
        plan = plans[si]
        if plan is not None and plan[0] == "quad":
            rows, srcs, ws, cells_all = [], [], [], []
            base = 0
            qsrc = _quad_source_triangles(tris, np.asarray(sh.quads, np.int64)) + sh.first_tri
            tri_cand.append(np.repeat(qsrc, 2 * plan[1] * plan[2], 0))
            for qi, q in enumerate(np.asarray(sh.quads, np.int64)):
                k, s_, w_, cells = _quad_grid(q, int(plan[1][qi]), int(plan[2][qi]), qi)
                rows.append(k)
                srcs.append(s_)
                ws.append(w_)
                cells_all.append(cells + base)
                base += len(k)
            keys = np.concatenate(rows)
            uniq, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
            inv = inv.ravel()
            order = np.argsort(first, kind="stable")  # keep vertices in generation order
            rank = np.empty_like(order)
            rank[order] = np.arange(len(order))
            src = np.concatenate(srcs)[first[order]]
            w = np.concatenate(ws)[first[order]]
            cells = rank[inv[np.concatenate(cells_all)]] + nv_total
            new_src.append(src)
            new_w.append(w)
            quads_new = cells.astype(np.int32)
            t = np.concatenate([quads_new[:, [0, 1, 2]], quads_new[:, [0, 2, 3]]], 1).reshape(-1, 3)
            new_tris.append(t)
            tri_src.append(np.full(len(t), -1, np.int64))
            ne = len(cells)
            tri_elem.append(np.repeat(np.arange(ne) + ne_total, 2))
            el_kind.append(np.full(ne, KIND_QUAD, np.int8))
            el_shape.append(np.full(ne, si, np.int32))
            el_corners.append(quads_new)
            elem_tris_lists.append(np.arange(2 * ne).reshape(ne, 2) + nt_total)
            nv_total += len(src)
            nt_total += len(t)
            ne_total += ne
            sh_new = dataclasses.replace(sh, first_tri=first_tri, tri_count=len(t), quads=quads_new)
        elif plan is not None:
            used = unique_ints(tris)
            if plan[0] == "cluster":
                # cluster: group the source triangles, keep them as they are
                n_cl = plan[1]
                remap = np.full(len(V0), -1, np.int64)
                remap[used] = np.arange(len(used)) + nv_total
                src = np.zeros((len(used), 4), np.int64)
                src[:, 0] = used
                w = np.zeros((len(used), 4))
                w[:, 0] = 1
                t = remap[tris].astype(np.int32)
                bins_sorted, order, ar, _, frac, masks, xs = prep.bins(si)
                cl_sorted = np.zeros(len(order), np.int64)
                next_id = 0
                for m, fb, x in zip(masks, frac, xs):  # clusters never straddle normal bins
                    nb = _bin_clusters(n_cl, fb)
                    local = np.minimum(x * nb, nb - 1).astype(np.int64)
                    local = np.cumsum(np.r_[True, np.diff(local) != 0]) - 1
                    cl_sorted[m] = local + next_id
                    next_id += int(local[-1]) + 1
                t = t[order]  # refined triangles grouped by cluster
                tri_src.append(sh.first_tri + order)
                tri_cand.append(np.stack([sh.first_tri + order, np.full(len(order), -1)], 1))
                ne = int(cl_sorted[-1]) + 1
                new_src.append(src)
                new_w.append(w)
                new_tris.append(t)
                tri_elem.append(cl_sorted + ne_total)
                el_kind.append(np.full(ne, KIND_CLUSTER, np.int8))
                el_shape.append(np.full(ne, si, np.int32))
                el_corners.append(np.full((ne, 4), -1, np.int32))
                starts = np.searchsorted(cl_sorted, np.arange(ne + 1))
                elem_tris_lists.append([np.arange(starts[e], starts[e + 1]) + nt_total for e in range(ne)])
            else:
                n = plan[1]
                keys, srcs, ws, cells = _tri_grid(tris, n, 0)
                uniq, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
                inv = inv.ravel()
                order = np.argsort(first, kind="stable")
                rank = np.empty_like(order)
                rank[order] = np.arange(len(order))
                src = srcs[first[order]]
                w = ws[first[order]]
                t = (rank[inv[cells]] + nv_total).astype(np.int32)
                tri_src.append(
                    sh.first_tri + np.repeat(np.arange(len(tris)), len(cells) // max(len(tris), 1))
                )
                ne = len(t)
                parent = sh.first_tri + np.repeat(np.arange(len(tris)), n * n)
                tri_cand.append(np.stack([parent, np.full(ne, -1)], 1))
                new_src.append(src)
                new_w.append(w)
                new_tris.append(t)
                tri_elem.append(np.arange(ne) + ne_total)
                el_kind.append(np.full(ne, KIND_TRIANGLE, np.int8))
                el_shape.append(np.full(ne, si, np.int32))
                c = np.full((ne, 4), -1, np.int32)
                c[:, :3] = t
                el_corners.append(c)
                elem_tris_lists.append((np.arange(ne) + nt_total)[:, None])
            nv_total += len(new_src[-1])
            nt_total += len(new_tris[-1])
            ne_total += ne
            sh_new = dataclasses.replace(sh, first_tri=first_tri, tri_count=len(new_tris[-1]))
        else:
            sh_new = dataclasses.replace(sh, first_tri=first_tri, tri_count=0)
        shapes_out.append(sh_new)

    if ne_total == 0:
        raise RadiosityError("the scene has no surfaces to mesh into elements")
    src = np.concatenate(new_src)
    w = np.concatenate(new_w)

    def interp(attr):
        if attr is None:
            return None
        a = attr.astype(np.float64)
        return np.einsum("vk,vkc->vc", w, a[src])

    verts = interp(scene.vertices).astype(np.float32)
    triangles = np.concatenate(new_tris).astype(np.int32)
    tri_cand = np.concatenate(tri_cand).astype(np.int64)
    tri_element = np.concatenate(tri_elem).astype(np.int32)
    tri_source = np.concatenate(tri_src).astype(np.int32)
    tri_shape = np.concatenate([np.full(s.tri_count, i, np.int32) for i, s in enumerate(shapes_out)])
    kind = np.concatenate(el_kind)
    corners = np.concatenate(el_corners).astype(np.int32)
    shape = np.concatenate(el_shape).astype(np.int32)
    split_stats = None
    res = None
    if follow_contacts:
        res = split.split_contacts(
            verts,
            triangles,
            tri_shape,
            tri_element,
            ne_total,
            cluster_element=kind == KIND_CLUSTER,
            min_length=split.MIN_REL_LENGTH * math.sqrt(a_target),
            cache=cache,
        )
    # the element count, back elements included: the budget search decides from it whether this
    # build is the one kept, and only that one goes on from here
    el_shape_cut = shape if res is None else shape[res.elem_parent]
    bsdf_of_shape = np.array([s.bsdf for s in scene.shapes], np.int32)
    yield int(len(el_shape_cut) + _twosided(scene)[bsdf_of_shape[el_shape_cut]].sum())

    normals = interp(scene.normals)
    if normals is not None:
        normals = (normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)).astype(
            np.float32
        )
    uvs = interp(scene.uvs)
    uvs = None if uvs is None else uvs.astype(np.float32)
    vclose = interp(scene.vertices_close)
    vclose = None if vclose is None else vclose.astype(np.float32)
    if follow_contacts:
        if res is not None:
            cut = _apply_split(
                res, verts, normals, uvs, vclose, triangles, tri_shape, shapes_out, kind, corners, shape
            )
            verts, normals, uvs, vclose = cut.verts, cut.normals, cut.uvs, cut.vclose
            triangles, tri_shape, shapes_out = cut.triangles, cut.tri_shape, cut.shapes
            tri_element, kind, corners, shape = cut.tri_element, cut.kind, cut.corners, cut.shape
            elem_tris_lists = cut.elem_tris_lists
            ne_total = len(kind)
            split_stats = res.stats
            tri_source = tri_source[res.tri_parent]
            tri_cand = tri_cand[res.tri_parent]

    refined = dataclasses.replace(
        scene,
        vertices=verts,
        triangles=triangles,
        tri_shape=tri_shape,
        shapes=shapes_out,
        normals=normals,
        uvs=uvs,
        vertices_close=vclose,
        dropped_triangles=scene.dropped_triangles,
        warnings=list(scene.warnings),
        source_emitters=scene.n_finite_emitters(),
    )

    # per-element geometry from the refined triangles (float64, then float32)
    vv = verts.astype(np.float64)
    p = vv[triangles]
    tn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # 2 * area * normal
    ta = 0.5 * _norm_rows(tn)  # = refined.tri_areas(), from the same cross products
    tc = _corner_mean(p)
    N = ne_total
    area = np.bincount(tri_element, ta, N)
    nsum = np.stack([np.bincount(tri_element, tn[:, k], N) for k in range(3)], 1)
    csum = np.stack([np.bincount(tri_element, tc[:, k] * ta, N) for k in range(3)], 1)
    normal = nsum / np.maximum(np.linalg.norm(nsum, axis=1, keepdims=True), 1e-300)
    centroid = csum / np.maximum(area, 1e-300)[:, None]

    # clusters get a proxy rectangle (corners -1 until here); pieces cut along a contact line
    # that keep their element's exact outline (corners >= 0) keep it
    cl = np.flatnonzero((kind == KIND_CLUSTER) & (corners[:, 0] < 0))
    if len(cl):
        proxy = _cluster_proxies(cl, tri_element, tc, ta, normal, centroid, area)  # (M, 4, 3)
        base = len(verts)
        corners[cl] = base + np.arange(4 * len(cl), dtype=np.int32).reshape(-1, 4)
        extra = proxy.reshape(-1, 3)
        refined.vertices = np.concatenate([verts, extra.astype(np.float32)])
        if refined.normals is not None:
            refined.normals = np.concatenate(
                [refined.normals, np.repeat(normal[cl], 4, 0).astype(np.float32)]
            )
        if refined.uvs is not None:
            refined.uvs = np.concatenate([refined.uvs, np.zeros((len(extra), 2), np.float32)])
        if refined.vertices_close is not None:
            refined.vertices_close = np.concatenate([refined.vertices_close, extra.astype(np.float32)])

    bsdf_of_shape = np.array([s.bsdf for s in scene.shapes], np.int32)
    bsdf = bsdf_of_shape[shape]
    if alb is None:
        alb = _diffuse_albedos(scene)
    rho = alb[bsdf].astype(np.float32)
    em_shape = np.stack([np.asarray(s.emission, np.float32) for s in scene.shapes])
    with np.errstate(over="ignore"):  # exitance beyond float32 becomes inf: the solve refuses it, by name
        emission = (np.pi * em_shape[shape]).astype(np.float32)

    lists = []
    for L in elem_tris_lists:
        lists.extend(list(L))
    counts = np.array([len(x) for x in lists], np.int64)
    elem_tri_start = np.r_[0, np.cumsum(counts)].astype(np.int32)
    elem_tris = np.concatenate(lists).astype(np.int32)

    mesh = ElementMesh(
        scene=refined,
        source_scene=scene,
        tri_element=tri_element,
        area=area.astype(np.float32),
        normal=normal.astype(np.float32),
        centroid=centroid.astype(np.float32),
        shape=shape,
        bsdf=bsdf,
        rho=rho,
        emission=emission,
        corners=corners,
        kind=kind,
        elem_tri_start=elem_tri_start,
        elem_tris=elem_tris,
        target_area=a_target,
        tri_source=tri_source,
    )
    mesh.split_stats = split_stats
    mesh._tri_cand = tri_cand  # the source map is made for the build that is kept (_finish)
    return mesh


def _build_elements(*args, **kwargs) -> ElementMesh:
    """The element mesh at one target area (arguments of :func:`_build_steps`)."""
    steps = _build_steps(*args, **kwargs)
    next(steps)
    return _complete(steps)


def _complete(steps) -> ElementMesh:
    """Run a :func:`_build_steps` generator that has given its count to its mesh."""
    try:
        next(steps)
    except StopIteration as done:
        return done.value
    raise AssertionError("_build_steps yields once")


def _quad_source_triangles(tris, quads):
    """(Q, 2): the shape's triangles (indices into *tris*) (a, b, c) and (a, c, d) of each quad
    (a, b, c, d), matched by vertex set (-1 where one was dropped)."""
    key = np.sort(tris, 1)
    n = int(max(tris.max(initial=0), quads.max(initial=0))) + 1
    code = (key[:, 0] * n + key[:, 1]) * n + key[:, 2]
    o = np.argsort(code, kind="stable")
    out = np.full((len(quads), 2), -1, np.int64)
    for j, cols in enumerate(([0, 1, 2], [0, 2, 3])):
        k = np.sort(quads[:, cols], 1)
        c = (k[:, 0] * n + k[:, 1]) * n + k[:, 2]
        i = np.minimum(np.searchsorted(code[o], c), len(o) - 1)
        hit = code[o][i] == c
        out[hit, j] = o[i[hit]]
    out[:, 0] = np.where(out[:, 0] < 0, out[:, 1], out[:, 0])
    out[:, 1] = np.where(out[:, 1] < 0, out[:, 0], out[:, 1])
    return out


def _source_barycentrics(V0, T0, V, T, cand):
    """Per refined triangle: the source triangle it lies in (of its candidates, the one whose
    barycentric coordinates of the refined centroid are least negative) and the barycentric
    coordinates (T', 3, 3) of its corners there, in the source triangle's plane (a refined
    triangle of a quad may reach across the quad's diagonal: its coordinates in either source
    triangle then extend that triangle's linear map)."""
    P = np.asarray(V, np.float64)[np.asarray(T, np.int64)]  # (T', 3, 3)
    best, best_b, best_score = None, None, None
    # the scores decide between candidates: needed only where a triangle has a second one
    more = [j for j in range(1, cand.shape[1]) if (cand[:, j] >= 0).any()]
    for j in [0, *more]:
        rows = np.arange(len(cand)) if j == 0 else np.flatnonzero(cand[:, j] >= 0)
        c = cand[rows, j]
        S = np.asarray(V0, np.float64)[np.asarray(T0, np.int64)[c]]  # (R, 3, 3)
        e1, e2 = S[:, 1] - S[:, 0], S[:, 2] - S[:, 0]
        d00 = np.einsum("ij,ij->i", e1, e1)
        d01 = np.einsum("ij,ij->i", e1, e2)
        d11 = np.einsum("ij,ij->i", e2, e2)
        den = d00 * d11 - d01 * d01
        den = np.where(np.abs(den) > 0, den, 1.0)
        r = (P if j == 0 else P[rows]) - S[:, :1]
        d20 = np.einsum("ikj,ij->ik", r, e1)
        d21 = np.einsum("ikj,ij->ik", r, e2)
        v = (d11[:, None] * d20 - d01[:, None] * d21) / den[:, None]
        w = (d00[:, None] * d21 - d01[:, None] * d20) / den[:, None]
        b = np.stack([1 - v - w, v, w], -1)  # (T', 3 corners, 3)
        score = b.mean(1).min(1) if more else None
        if best is None:
            best, best_b, best_score = c.copy(), b, score
        else:
            better = score > best_score[rows]
            r_ = rows[better]
            best[r_], best_b[r_], best_score[r_] = c[better], b[better], score[better]
    return best.astype(np.int32), best_b.astype(np.float32)


@dataclasses.dataclass
class _CutMesh:
    """The refined arrays after the contact cut (see :func:`_apply_split`)."""

    verts: np.ndarray  # float32 (V', 3): vertices, the cut's new points and per-side copies appended
    normals: np.ndarray | None  # float32 (V', 3) shading normals, or None
    uvs: np.ndarray | None  # float32 (V', 2), or None
    vclose: np.ndarray | None  # float32 (V', 3) shutter-close positions, or None
    triangles: np.ndarray  # int32 (T', 3)
    tri_shape: np.ndarray  # int32 (T',)
    shapes: list  # the shapes, first_tri / tri_count updated (quads dropped where cut)
    tri_element: np.ndarray  # int32 (T',): element of each triangle
    kind: np.ndarray  # int8 (N',)
    corners: np.ndarray  # int32 (N', 4): -1 rows get a proxy rectangle later
    shape: np.ndarray  # int32 (N',)
    elem_tris_lists: list  # [[triangles of element e for e in 0..N'-1]]


def _apply_split(res, verts, normals, uvs, vclose, triangles, tri_shape, shapes_out, kind, corners, shape):
    """The refined arrays after ``split.split_contacts``: vertices extended, triangles replaced,
    elements renumbered (pieces of a cut element are clusters of their triangles with a proxy
    outline, or triangles when they are one triangle)."""
    tris_in = np.asarray(triangles, np.int64)
    verts = res.extend(verts, tris_in)
    normals = res.extend(normals, tris_in, normalize=True)
    uvs = res.extend(uvs, tris_in)
    vclose = res.extend(vclose, tris_in)
    triangles = res.triangles.astype(np.int32)
    tri_shape = np.asarray(tri_shape, np.int32)[res.tri_parent]
    counts = np.bincount(tri_shape, minlength=len(shapes_out))
    first = np.r_[0, np.cumsum(counts)[:-1]]
    changed_shape = np.zeros(len(shapes_out), bool)
    pieces_of_parent = np.bincount(res.tri_parent, minlength=len(tris_in))[res.tri_parent]
    changed_shape[tri_shape[pieces_of_parent > 1]] = True
    changed_shape[shape[np.unique(res.elem_parent[res.elem_changed | res.elem_retri])]] = True
    shapes_out = [
        dataclasses.replace(
            sh,
            first_tri=int(first[i]),
            tri_count=int(counts[i]),
            quads=None if changed_shape[i] else sh.quads,
        )
        for i, sh in enumerate(shapes_out)
    ]
    tri_element = res.tri_element.astype(np.int32)
    parent = res.elem_parent
    kind = kind[parent].copy()
    corners = corners[parent].copy()
    shape = shape[parent]
    ntri = np.bincount(tri_element, minlength=len(parent))
    cut = res.elem_changed
    single = cut & (ntri == 1)
    from_cluster = kind == KIND_CLUSTER
    kind[cut] = KIND_CLUSTER
    corners[cut] = -1
    kind[single] = KIND_TRIANGLE
    first_tri_of = np.full(len(parent), -1, np.int64)
    first_tri_of[tri_element[::-1]] = np.arange(len(tri_element))[::-1]
    corners[single, :3] = triangles[first_tri_of[single]]
    retri = res.elem_retri & (kind == KIND_TRIANGLE)
    kind[retri] = KIND_CLUSTER  # one region, several triangles: corners stay exact
    order = np.argsort(tri_element, kind="stable")
    starts = np.r_[0, np.cumsum(ntri)]
    outline = np.flatnonzero(cut & ~single & ~from_cluster)
    c = _inscribed_outlines(verts, triangles, tri_element, outline)
    ok = c[:, 0] >= 0  # else (degenerate piece) the proxy rectangle
    corners[outline[ok]] = c[ok]
    elem_tris_lists = [[order[starts[e] : starts[e + 1]] for e in range(len(parent))]]
    return _CutMesh(
        verts=verts,
        normals=normals,
        uvs=uvs,
        vclose=vclose,
        triangles=triangles,
        tri_shape=tri_shape,
        shapes=shapes_out,
        tri_element=tri_element,
        kind=kind,
        corners=corners,
        shape=shape,
        elem_tris_lists=elem_tris_lists,
    )


def _add_back_elements(mesh: ElementMesh) -> ElementMesh:
    """Append one back element per element of a two-sided surface (see the module docstring)."""
    bsdfs = mesh.scene.bsdfs
    twosided = np.array([bool(b.twosided) for b in bsdfs], bool) if bsdfs else np.zeros(1, bool)
    fronts = np.flatnonzero(twosided[mesh.bsdf]).astype(np.int32)
    N = mesh.n_elements
    if len(fronts) == 0:
        return mesh
    M = len(fronts)
    backs = (N + np.arange(M)).astype(np.int32)
    corners_b = mesh.corners[fronts].copy()
    quadlike = corners_b[:, 3] >= 0
    # reverse the winding: (c0, c1, c2, c3) -> (c0, c3, c2, c1); triangles (c0, c1, c2) -> (c0, c2, c1)
    corners_b[quadlike] = corners_b[quadlike][:, [0, 3, 2, 1]]
    tri = ~quadlike
    corners_b[tri, 1], corners_b[tri, 2] = mesh.corners[fronts][tri, 2], mesh.corners[fronts][tri, 1]
    starts, tris = mesh.elem_tri_start, mesh.elem_tris
    cnt = np.diff(starts)
    back_lists = (
        np.concatenate([tris[starts[f] : starts[f + 1]] for f in fronts]) if M else np.zeros(0, np.int32)
    )
    elem_tri_start = np.r_[starts, starts[-1] + np.cumsum(cnt[fronts])].astype(np.int32)
    elem_tris = np.r_[tris, back_lists].astype(np.int32)
    back_element = np.full(N + M, -1, np.int32)
    back_element[fronts] = backs
    front_element = np.full(N + M, -1, np.int32)
    front_element[backs] = fronts
    tri_element_back = back_element[mesh.tri_element].astype(np.int32)

    def cat(a, b):
        return np.concatenate([a, b]).astype(a.dtype)

    return dataclasses.replace(
        mesh,
        area=cat(mesh.area, mesh.area[fronts]),
        normal=cat(mesh.normal, -mesh.normal[fronts]),
        centroid=cat(mesh.centroid, mesh.centroid[fronts]),
        shape=cat(mesh.shape, mesh.shape[fronts]),
        bsdf=cat(mesh.bsdf, mesh.bsdf[fronts]),
        rho=cat(mesh.rho, mesh.rho[fronts]),
        emission=cat(mesh.emission, np.zeros((M, 3), mesh.emission.dtype)),
        corners=cat(mesh.corners, corners_b),
        kind=cat(mesh.kind, mesh.kind[fronts]),
        elem_tri_start=elem_tri_start,
        elem_tris=elem_tris,
        tri_element_back=tri_element_back,
        back_element=back_element,
        front_element=front_element,
    )


def _inscribed_outlines(verts, triangles, tri_element, elems):
    """Corners (M, 4) for the planar pieces *elems* (made of the triangles whose
    ``tri_element`` names them): a piece's convex hull when that has at most 4 corners, else
    the 4 hull corners spanning the largest area; rows of -1 for degenerate pieces. The corners
    lie in the piece's convex hull, so the polygon formulas and the points sampled on it
    (Reichert's gather) stay on the piece's side of the contact line it was cut along; a proxy
    rectangle around the centroid would reach across it."""
    out = np.full((len(elems), 4), -1, np.int32)
    if len(elems) == 0:
        return out
    loc = np.full(int(tri_element.max()) + 1, -1, np.int64)
    loc[elems] = np.arange(len(elems))
    sel = np.flatnonzero(loc[tri_element] >= 0)
    el = loc[tri_element[sel]]
    V = np.asarray(verts, np.float64)
    tri = np.asarray(triangles, np.int64)[sel]
    t = V[tri]
    a, b = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    cr = np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        1,
    )
    M = len(elems)
    n = np.stack([np.bincount(el, cr[:, k], M) for k in range(3)], 1)
    nl = np.linalg.norm(n, axis=1)
    good = nl > 0
    n = n / np.where(good, nl, 1.0)[:, None]
    helper = np.where((np.abs(n[:, 0]) < 0.9)[:, None], [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(n, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    v = np.cross(n, u)
    # each piece's distinct vertices, in increasing index (pairs (piece, vertex) sorted)
    key = unique_ints(np.repeat(el, 3) * len(V) + tri.ravel())
    pe, pv = key // len(V), key % len(V)
    start = np.searchsorted(pe, np.arange(M + 1))
    p = V[pv] - V[pv[start[np.minimum(pe, M - 1)]]]
    X = np.einsum("ij,ij->i", p, u[pe]).tolist()
    Y = np.einsum("ij,ij->i", p, v[pe]).tolist()
    pv = pv.tolist()
    for i in np.flatnonzero(good).tolist():
        s0, s1 = int(start[i]), int(start[i + 1])
        hull = _hull_ccw(X[s0:s1], Y[s0:s1])
        if len(hull) < 3:
            continue
        if len(hull) > 12:  # enough for a near-largest quad, C(12, 4) = 495 tries
            hull = hull[np.linspace(0, len(hull), 12, endpoint=False).astype(np.int64)]
        if len(hull) > 4:
            combos = _combos4(len(hull))  # (C, 4), each in hull order: a convex quad
            x = np.asarray(X[s0:s1])[hull][combos]
            y = np.asarray(Y[s0:s1])[hull][combos]
            area2 = np.abs((x * np.roll(y, -1, 1) - y * np.roll(x, -1, 1)).sum(1))
            hull = hull[combos[int(np.argmax(area2))]]
        out[i, : len(hull)] = [pv[s0 + k] for k in hull.tolist()]
    return out


@functools.lru_cache(maxsize=16)
def _combos4(n):
    return np.array(list(itertools.combinations(range(n), 4)), np.int64)


def _hull_ccw(X, Y):
    """Indices of the convex hull of 2-D points (lists X, Y), counter-clockwise, collinear
    points dropped (Andrew's monotone chain)."""
    o = sorted(range(len(X)), key=lambda i: (X[i], Y[i]))
    scale = max(max(map(abs, X)), max(map(abs, Y)), 1e-300)
    eps = 1e-12 * scale * scale

    def turn(a, b, c):
        return (X[b] - X[a]) * (Y[c] - Y[a]) - (Y[b] - Y[a]) * (X[c] - X[a])

    lower, upper = [], []
    for i in o:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], i) <= eps:
            lower.pop()
        lower.append(i)
    for i in o[::-1]:
        while len(upper) >= 2 and turn(upper[-2], upper[-1], i) <= eps:
            upper.pop()
        upper.append(i)
    return np.array(lower[:-1] + upper[:-1], np.int64)

"""Reichert's per-pixel gather: indirect irradiance at receiver points from every radiosity element.

Why: the ``reichert`` method (Reichert 1992) recomputes, at every pixel sample, the form factor to
every element instead of interpolating the mesh, so it never misses a source and has no meshing
artefacts beyond constant elements. This module packs the elements for ``kernels/gather.cl`` and
launches it. The renderer's ``reichert`` method runs the same sum through an error-bounded cut of a
tree over the elements by default (:mod:`.lightcut`); this full gather is its ``lightcut_threshold=None``
(``--lightcut-threshold off``) and the tests' reference.

What it computes, for receiver point x with unit normal n (on the side light arrives from)::

    H(x) = sum over non-emitter elements j of (B_j - E_j) * F(x -> j) * V(x, j)      [irradiance]

- F is the point-to-element form factor: cos*cos*A_j/(pi r^2) to the centroid, or, where the
  element is close (centroid distance < near_factor * sqrt(A_j)), Lambert's polygon formula with
  the polygon clipped to the receiver's upper half-space. Elements are one-sided: a receiver
  behind (or in the plane of) element j gets nothing from it. ``near_factor=None`` (the default)
  means Lambert's formula for every pair when visibility rays are cast and 2 when not (see
  :data:`NEAR_FACTOR_UNOCCLUDED`).
- V is the visible fraction of the element by Monte Carlo shadow rays to stratified points on
  it (Philox keyed by (seed, point index, element index, sample)), weighted by the point kernel
  at the samples; ``visibility_samples=0`` means unoccluded (no rays at all).
- The elements are the polygons of :func:`build_leaves`: a cluster element (many triangles of a fine
  mesh) is its triangles, each with the element's B - E, not its planar proxy rectangle.
- Emitters are left out (their direct light is the renderer's shadow-ray job; B - E removes the
  emitted part of everything else). The renderer adds ``rho / pi * H``.

API
---
``gather_indirect(ctx, solution, points, normals, seed=0, visibility_samples=1, near_factor=None)``
    host arrays in (``(P, 3)``), float32 ``(P, 3)`` out.
``prepare_gather(ctx, solution) -> GatherElements``
    packs and uploads the elements; cached in the context's
    :class:`~radiosity_cl.device.scene_cache.DeviceScene` per solution, keyed by a hash of its
    arrays (so calling ``gather_indirect`` once per render pass uploads once; a changed B re-packs).
``gather_indirect_device(ctx, solution_or_prepared, points_buf, normals_buf, n_points, out_buf,
seed=0, visibility_samples=1, near_factor=None, point_offset=0, time=0.0, queue=None,
wait_for=None) -> pyopencl.Event``
    no host round trip: ``points_buf``/``normals_buf`` hold ``n_points`` float4 (xyz used),
    ``out_buf`` receives ``n_points`` float4 (xyz = H, w = 0). ``point_offset`` is the global
    index of ``points_buf[0]`` so that chunked launches draw the same random numbers as one big
    launch (same seed -> bit-identical result however the points are chunked). With visibility
    it reads back the per-point ray counts (4 bytes a point) to record the rays cast in the
    launch's profile record, i.e. it waits for the launch. ``time`` is the shutter time of the
    shadow rays (motion-blurred scenes): one value for the launch, or ``None`` to read each
    point's time from ``points_buf[i].w``. The caller chunks: one launch
    covers all ``n_points`` (keep P x M x S to about a second of work).

The ``solution`` contract (see radiosity_cl/radiosity/solution.py): ``solution.mesh`` with
``n_elements``, ``area (N,)``, ``normal (N,3)``, ``centroid (N,3)``, ``emission (N,3)``,
``corners (N,4)`` int32 into ``solution.mesh.scene.vertices`` (counter-clockwise, -1 as the 4th
for triangles); ``solution.B``, ``solution.E`` (N,3). Visibility rays use the BVH of
``solution.mesh.source_scene`` (the scene's own: the refined triangles only subdivide its
surfaces), or of ``solution.mesh.scene`` where the mesh has no source scene (:func:`traced_scene`).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pyopencl as cl

from ..errors import RadiosityError, SolutionError
from ..geometry import raycast

#: elements per local-memory tile (a multiple of WIDTH; 256 measured best of 64/256/1024)
TILE = 256
#: fields per element in a tile (CX CY CZ NX NY NZ AREA WR WG WB), field-major
FIELDS = 10
#: elements evaluated at once per work-item (the kernel's vector width, 8 or 16). This PoCL compiles
#: for znver3 (AVX2, 16 ymm registers): 8 is never slower than 16 there (benchmarks/gather.py)
WIDTH = 8
#: work-group size (receiver points sharing one tile; 64 measured best of 16/64/256)
LOCAL = 64
#: flops of one far-field pair in the vector loop, counted by hand from kernels/gather.cl, arithmetic
#: only (compares and masks not counted): d (3), d2 (5), cos_r (5), cos_e (6), near2*area (1), the
#: in-front tolerance cos_e^2 > 2e-10 (A + d2) (3), cos*cos*area (2), d2*d2 (1), divide (1), 3 channel
#: multiply-adds (6)
FLOPS_PER_PAIR = 33
#: near_factor of the unoccluded gather (visibility_samples=0) when none is given. With visibility
#: rays the default is Lambert's formula for every pair (near_factor = inf): the centroid rule is
#: biased high beyond 2 sqrt(A_j) too (sum_j F over a closed box, 4 / 16 / 361 elements a face:
#: +1.1% / +0.66% / +0.16% at near_factor 2, +0.25% at 4 with 16 a face; second order in
#: sqrt(A_j)/r, so every scene with large elements in view is too bright), while a pair that casts
#: shadow rays costs ~7 polygon formulas a ray (benchmarks/gather.py): exact F for +17% of a
#: Reichert render on the Cornell box (1051 elements)
NEAR_FACTOR_UNOCCLUDED = 2.0


@dataclasses.dataclass
class GatherElements:
    """The packed, uploaded element set of one solution (see :func:`prepare_gather`)."""

    n_elements: int  # polygons packed (the leaves of build_leaves: kept elements, clusters split)
    n_tiles: int
    element_ids: np.ndarray  # int32 (n,), the solution's element each packed polygon belongs to
    soa: cl.Buffer  # float32 tiles, field-major (kernels/gather.cl)
    poly: cl.Buffer  # float4 x 4 per packed polygon
    ids: cl.Buffer  # int32 Philox key of each polygon's rays (Leaves.key)
    scene: object  # the scene whose BVH answers the visibility rays


def _array(obj, name, shape, dtype=np.float32):
    a = getattr(obj, name, None)
    if a is None:
        raise SolutionError(f"gather: solution lacks {name!r}")
    a = np.asarray(a)
    if a.shape != shape:
        raise SolutionError(f"gather: solution {name} has shape {a.shape}, expected {shape}")
    return a.astype(dtype, copy=False)


#: a cluster element (many triangles of a fine mesh, radiosity_cl/geometry/elements.py) whose triangles
#: tilt from its mean normal by more than this (1 - cos) or lie further than FLAT_HEIGHT * sqrt(A) from
#: its proxy's plane is gathered from as its triangles; flatter ones keep the proxy rectangle, which is
#: not their triangles' footprint: on the office (874 of 1012 elements clusters) reichert's lightcut
#: image mean at 64x48 is 1.8% below `path` with 0.02 / 0.05 and 0.7% above with every cluster split
#: (negative values), and a clustered closed box gathers 4.5-9.7% low. Split everywhere, the bathroom
#: makes fireflies: its cuts reach LC_MAX_CUT at 99% of the points, and clusters of tiny triangles left
#: unrefined beside a point are sampled at a representative a millimetre away (64x64, 16 spp, 256
#: elements: relMSE 1133, a pixel at 475 against 0.2; with the rectangles 0.49)
FLAT_TILT = 0.02
FLAT_HEIGHT = 0.05
#: id space of the leaves of cluster elements' triangles (their visibility rays' Philox key)
CLUSTER_KEY_BASE = 0x40000000


@dataclasses.dataclass
class Leaves:
    """Emitting polygons of a solution: corners (M, 4, 3) CCW from the front (a triangle repeats its
    third), normal (M, 3), area (M,), W = B - E (M, 3) float64, key (M,) uint32, element (M,),
    centroid (M, 3) float32."""

    corners: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    W: np.ndarray
    key: np.ndarray
    element: np.ndarray
    centroid: np.ndarray


def _kept_elements(solution):
    """The solution's arrays, checked (one clear error each), and the ids of the elements the gather
    sums: non-emitters with B - E != 0 and a positive area. Returns (mesh arrays dict, ids int32,
    poly float32 (len(ids), 4, 4): each kept element's corners)."""
    mesh = getattr(solution, "mesh", None)
    if mesh is None:
        raise SolutionError("gather: solution has no mesh")
    n = int(getattr(mesh, "n_elements", len(np.asarray(mesh.area))))
    area = _array(mesh, "area", (n,))
    normal = _array(mesh, "normal", (n, 3))
    centroid = _array(mesh, "centroid", (n, 3))
    emission = _array(mesh, "emission", (n, 3))
    corners = _array(mesh, "corners", (n, 4), np.int64)
    B = _array(solution, "B", (n, 3))
    E = _array(solution, "E", (n, 3))
    verts = np.asarray(mesh.scene.vertices, np.float32)
    for name, a in (("area", area), ("normal", normal), ("centroid", centroid), ("B", B), ("E", E)):
        bad = np.flatnonzero(~np.isfinite(a).reshape(n, -1).all(axis=1)) if n else []
        if len(bad):
            raise SolutionError(f"gather: element {int(bad[0])} has a non-finite {name}")
    if n and (corners[:, :3].min() < 0 or corners.max() >= len(verts)):
        raise SolutionError(f"gather: element corners index outside the scene's {len(verts)} vertices")

    W = B.astype(np.float64) - E
    keep = ~(emission > 0).any(axis=1) & (W != 0).any(axis=1) & (area > 0)
    ids = np.flatnonzero(keep).astype(np.int32)
    c = corners[ids].copy()
    tri = c[:, 3] < 0
    c[tri, 3] = c[tri, 2]
    poly = np.zeros((max(len(ids), 1), 4, 4), np.float32)
    poly[: len(ids), :, :3] = verts[c]
    return dict(n=n, area=area, normal=normal, centroid=centroid, W=W), ids, poly


def build_leaves(solution) -> Leaves:
    """The gather's emitters, for the full gather and the lightcut alike: the kept elements, cluster
    elements split into their triangles (:data:`FLAT_TILT`), all with their element's B - E. A
    cluster's planar proxy rectangle is not where its light leaves from (the bathroom's blinds:
    tilted slats whose proxy stands across the window-lit side, so receivers in its near field
    gathered light that the slats hide, and the rays to the proxy's points missed the slats; the
    office's flat clusters: 2-4% of the image dark). Keys: the element id for a whole element,
    CLUSTER_KEY_BASE + i for the i-th triangle leaf, so the two gathers cast the same rays."""
    return _leaves(solution, *_kept_elements(solution))


def _leaves(solution, arr, ids, poly) -> Leaves:
    mesh = solution.mesh
    n = arr["n"]
    W = np.asarray(solution.B, np.float64).reshape(n, 3) - np.asarray(solution.E, np.float64).reshape(n, 3)
    kind = getattr(mesh, "kind", None)
    cluster = np.zeros(n, bool) if kind is None else np.asarray(kind) == 2  # elements.KIND_CLUSTER
    if cluster[ids].any() and getattr(mesh, "elem_tris", None) is None:
        raise SolutionError("gather: cluster elements without elem_tris")
    cl_ids = ids[cluster[ids]]
    split = np.zeros(n, bool)
    if len(cl_ids):
        start = np.asarray(mesh.elem_tri_start, np.int64)
        tris_of = np.asarray(mesh.elem_tris, np.int64)
        counts = start[cl_ids + 1] - start[cl_ids]
        cl_ids, counts = cl_ids[counts > 0], counts[counts > 0]
        e_of = np.repeat(cl_ids, counts)
        pos = np.repeat(start[cl_ids] - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        V = np.asarray(mesh.scene.vertices, np.float64)
        tri = np.asarray(mesh.scene.triangles, np.int64)[tris_of[pos]]
        front = np.asarray(getattr(mesh, "front_element", np.full(n, -1)))
        back = front[e_of] >= 0  # a back element: the same triangles seen from the other side
        tri[back] = tri[back][:, ::-1]
        p = V[tri]  # (T, 3, 3)
        cr = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        a = 0.5 * np.linalg.norm(cr, axis=1)
        tn = cr / np.maximum(2 * a[:, None], 1e-300)
        # how far the cluster's triangles are from its proxy's plane: normals and heights
        ne = np.asarray(mesh.normal, np.float64)[e_of]
        tilt = 1 - np.einsum("ij,ij->i", tn, ne)
        h = np.abs(np.einsum("tij,tj->ti", p - np.asarray(mesh.centroid, np.float64)[e_of][:, None], ne)).max(
            1
        )
        seg = np.concatenate([[0], np.cumsum(counts)[:-1]])
        tilt_max = np.maximum.reduceat(np.where(a > 0, tilt, 0.0), seg)
        h_max = np.maximum.reduceat(h, seg) / np.sqrt(np.asarray(mesh.area, np.float64)[cl_ids])
        bent = (tilt_max > FLAT_TILT) | (h_max > FLAT_HEIGHT)
        split[cl_ids[bent]] = True
        keep = split[e_of] & (a > 0)
        p, tn, a, e_of = p[keep], tn[keep], a[keep], e_of[keep]
    whole = ids[~split[ids]]
    sel = ~split[ids]
    corners = [poly[: len(ids)][sel, :, :3].astype(np.float32)]
    normal = [np.asarray(mesh.normal, np.float32)[whole]]
    area = [np.asarray(mesh.area, np.float64)[whole]]
    centroid = [arr["centroid"][whole]]
    elem = [whole]
    if split.any():
        corners.append(np.concatenate([p, p[:, 2:3]], axis=1).astype(np.float32))
        normal.append(tn.astype(np.float32))
        area.append(a)
        centroid.append(p.mean(axis=1).astype(np.float32))
        elem.append(e_of)
    elem = np.concatenate(elem).astype(np.int64)
    n_whole = len(whole)
    key = np.concatenate(
        [whole.astype(np.uint32), CLUSTER_KEY_BASE + np.arange(len(elem) - n_whole, dtype=np.uint32)]
    )
    return Leaves(
        corners=np.concatenate(corners),
        normal=np.concatenate(normal),
        area=np.concatenate(area),
        W=W[elem],
        key=key,
        element=elem,
        centroid=np.concatenate(centroid),
    )


def pack_elements(solution):
    """Host side of :func:`prepare_gather`: (soa float32 (T, FIELDS, TILE), poly float32 (m, 4, 4),
    the packed :class:`Leaves` (m of them: :func:`build_leaves`)). Separate so tests can inspect the
    layout."""
    kept = _kept_elements(solution)
    arr = kept[0]
    leaves = _leaves(solution, *kept)
    m = len(leaves.key)
    n_tiles = max(1, -(-m // TILE))
    soa = np.zeros((n_tiles * TILE, FIELDS), np.float32)
    soa[:m, 0:3] = leaves.centroid
    soa[:m, 3:6] = leaves.normal
    soa[:m, 6] = leaves.area
    # B - E as the element's float32 B and E give it (the leaves' W takes them as given)
    soa[:m, 7:10] = arr["W"][leaves.element]
    soa = np.ascontiguousarray(soa.reshape(n_tiles, TILE, FIELDS).transpose(0, 2, 1))
    poly = np.zeros((max(m, 1), 4, 4), np.float32)
    poly[:m, :, :3] = leaves.corners
    return soa, poly, leaves


def _fingerprint(solution) -> str:
    """sha256 of everything the packed elements depend on (a changed B re-packs)."""
    m = solution.mesh
    h = hashlib.sha256()
    for a in (solution.B, solution.E, m.area, m.normal, m.centroid, m.emission, m.corners, m.scene.vertices):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def prepare_gather(ctx, solution) -> GatherElements:
    """Pack the elements of *solution* and upload them. Cached in *ctx* per solution object and
    keyed by a hash of its arrays, so repeated calls (one per render pass) upload once. A
    solution that cannot be weakly referenced (a ``SimpleNamespace`` stand-in) is packed anew
    on every call."""
    if isinstance(solution, GatherElements):
        return solution
    key = _fingerprint(solution)
    hit = ctx.device_scene.get("gather", solution, key)
    if hit is not None:
        return hit
    return ctx.device_scene.put("gather", solution, key, _upload(ctx, solution))


def _upload(ctx, solution) -> GatherElements:
    soa, poly, leaves = pack_elements(solution)
    keys = leaves.key.astype(np.int32)
    mf = cl.mem_flags
    ro = mf.READ_ONLY | mf.COPY_HOST_PTR
    return GatherElements(
        n_elements=len(keys),
        n_tiles=soa.shape[0],
        element_ids=leaves.element.astype(np.int32),
        soa=cl.Buffer(ctx.cl, ro, hostbuf=soa),
        poly=cl.Buffer(ctx.cl, ro, hostbuf=poly),
        ids=cl.Buffer(ctx.cl, ro, hostbuf=keys if len(keys) else np.zeros(1, np.int32)),
        scene=traced_scene(solution.mesh),
    )


def traced_scene(mesh):
    """The scene whose BVH answers the visibility rays: the mesh's source scene (its BVH the one
    the first pass and the renderer trace; the refined triangles only subdivide its surfaces), or
    the mesh's own where it has none (a stand-in mesh of plain geometry)."""
    src = getattr(mesh, "source_scene", None)
    return mesh.scene if src is None else src


def _check_args(seed, visibility_samples, near_factor):
    if int(visibility_samples) < 0:
        raise RadiosityError(f"gather: visibility_samples must be >= 0, got {visibility_samples}")
    if near_factor is not None and (np.isnan(near_factor) or near_factor < 0):
        raise RadiosityError(f"gather: near_factor must be >= 0, got {near_factor}")
    if int(seed) < 0 or int(seed) >= 2**64:
        raise RadiosityError(f"gather: seed must be in [0, 2^64), got {seed}")


def program_defines(**extra):
    """The -D defines of kernels/gather.cl as this module packs its tiles."""
    return {"GATHER_TILE": TILE, "GATHER_W": WIDTH, **extra}


def _near2(near_factor, samples):
    if near_factor is None:
        near_factor = np.inf if samples > 0 else NEAR_FACTOR_UNOCCLUDED
    return np.float32(min(float(near_factor) ** 2, 3.0e38))


def gather_indirect_device(
    ctx,
    solution,
    points_buf,
    normals_buf,
    n_points,
    out_buf,
    seed=0,
    visibility_samples=1,
    near_factor=None,
    point_offset=0,
    time=0.0,
    queue=None,
    wait_for=None,
):
    """Enqueue the gather for *n_points* float4 points/normals already on the device into
    *out_buf* (float4). *solution* may be a :class:`GatherElements` from :func:`prepare_gather`
    (recommended when called repeatedly). Returns the launch event."""
    _check_args(seed, visibility_samples, near_factor)
    el = prepare_gather(ctx, solution)
    n_points = int(n_points)
    if n_points <= 0:
        return None
    if el.n_elements == 0:  # nothing to gather from (e.g. only emitters): no build, no rays
        return cl.enqueue_fill_buffer(
            queue or ctx.queue, out_buf, np.float32(0), 0, 16 * n_points, wait_for=wait_for
        )
    gsize = -(-n_points // LOCAL) * LOCAL
    S = int(visibility_samples)
    common = (
        el.soa,
        el.poly,
        np.int32(el.n_tiles),
        np.int32(el.n_elements),
        points_buf,
        normals_buf,
        np.int32(n_points),
        _near2(near_factor, S),
    )
    if S == 0:
        prog = ctx.program("gather.cl", defines=program_defines())
        return ctx.launch(
            "gather_unoccluded",
            ctx.kernel(prog, "gather_unoccluded"),
            (gsize,),
            (LOCAL,),
            *common,
            out_buf,
            queue=queue,
            wait_for=wait_for,
        )

    bvh = raycast.device_bvh(ctx, el.scene)
    prog = ctx.program("gather.cl", scene=el.scene, defines=program_defines(RCL_GATHER_VISIBILITY=1))
    counts = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, 4 * n_points)
    seed = int(seed)
    ev = ctx.launch(
        "gather_visible",
        ctx.kernel(prog, "gather_visible"),
        (gsize,),
        (LOCAL,),
        *bvh.args,
        *common,
        el.ids,
        np.uint32(seed & 0xFFFFFFFF),
        np.uint32(seed >> 32),
        np.int32(S),
        np.uint32(point_offset),
        np.float32(-1.0 if time is None else max(float(time), 0.0)),
        counts,
        out_buf,
        queue=queue,
        wait_for=wait_for,
    )
    record = ctx.launcher.records[-1]
    host_counts = np.empty(n_points, np.int32)
    cl.enqueue_copy(queue or ctx.queue, host_counts, counts, wait_for=[ev])
    record.rays = int(host_counts.sum(dtype=np.int64))
    return ev


def _points_per_launch(n_elements, samples):
    """Keep one launch to roughly a second of work (pairs, or shadow rays when visible)."""
    cost = max(1, n_elements) * (1 if samples == 0 else 400 * samples)
    return max(LOCAL, (2**31 // cost) // LOCAL * LOCAL)


def _check_receivers(points, normals, times):
    """Receiver points (P, 3) float32, unit normals (P, 3) float64 and shutter times (P,) or None,
    checked (one clear error each) for the gathers here and in render/lightcut.py."""
    points = np.asarray(points, np.float32).reshape(-1, 3)
    normals = np.asarray(normals, np.float64).reshape(-1, 3)
    if normals.shape != points.shape:
        raise RadiosityError(f"gather: {len(points)} points but {len(normals)} normals")
    if not (np.isfinite(points).all() and np.isfinite(normals).all()):
        raise RadiosityError("gather: non-finite receiver point or normal")
    length = np.linalg.norm(normals, axis=1)
    if len(length) and length.min() <= 0:
        raise RadiosityError(f"gather: receiver {int(np.argmin(length))} has a zero normal")
    normals = normals / length[:, None]
    if times is not None:
        times = np.asarray(times, np.float32).reshape(-1)
        if times.shape != (len(points),) or not np.all((times >= 0) & (times <= 1)):
            raise RadiosityError(f"gather: times must be {len(points)} values in [0, 1]")
    return points, normals, times


def gather_indirect(
    ctx, solution, points, normals, seed=0, visibility_samples=1, near_factor=None, times=None
):
    """Indirect irradiance at host *points* (P, 3) with unit *normals* (P, 3): float32 (P, 3).
    *times* (P,) in [0, 1]: each point's shutter time for its shadow rays (motion blur); default 0."""
    _check_args(seed, visibility_samples, near_factor)
    points, normals, times = _check_receivers(points, normals, times)
    P = len(points)
    out = np.zeros((P, 3), np.float32)
    if P == 0:
        return out
    el = prepare_gather(ctx, solution)
    chunk = min(P, _points_per_launch(el.n_elements, int(visibility_samples)))
    pts4 = np.zeros((chunk, 4), np.float32)
    nrm4 = np.zeros((chunk, 4), np.float32)
    res4 = np.empty((chunk, 4), np.float32)
    mf = cl.mem_flags
    pbuf = cl.Buffer(ctx.cl, mf.READ_ONLY, pts4.nbytes)
    nbuf = cl.Buffer(ctx.cl, mf.READ_ONLY, nrm4.nbytes)
    obuf = cl.Buffer(ctx.cl, mf.WRITE_ONLY, res4.nbytes)
    for start in range(0, P, chunk):
        k = min(chunk, P - start)
        pts4[:k, :3] = points[start : start + k]
        nrm4[:k, :3] = normals[start : start + k]
        if times is not None:
            pts4[:k, 3] = times[start : start + k]
        cl.enqueue_copy(ctx.queue, pbuf, pts4)
        cl.enqueue_copy(ctx.queue, nbuf, nrm4)
        ev = gather_indirect_device(
            ctx,
            el,
            pbuf,
            nbuf,
            k,
            obuf,
            seed=seed,
            visibility_samples=visibility_samples,
            near_factor=near_factor,
            point_offset=start,
            time=None if times is not None else 0.0,
        )
        cl.enqueue_copy(ctx.queue, res4, obuf, wait_for=[ev])
        out[start : start + k] = res4[:k, :3]
    return out

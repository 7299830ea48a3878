"""Reichert's gather through an error-bounded cut of a light tree (Walter et al. 2005, "Lightcuts").

Why: the full gather (:mod:`.gather`) sums every element at every receiver point and casts a shadow
ray per pair, so its cost is P x N rays. Here the emitting polygons (the radiosity elements, lights
of Walter et al.'s kind; a hierarchy of area sources as in Paquette, Poulin and Drettakis 1998) are
leaves of a binary tree whose nodes carry a box, a cone of normals and a power; per receiver point
the traversal starts at the root and refines the node of largest error bound until every node's
bound is below ``threshold`` times the cut's total estimate (kernels/lightcut.h). Far clusters then
cost one term and one shadow ray each; near elements are leaves and get Lambert's polygon formula
and the full gather's rays, as in :mod:`.gather`.

Leaves: the full gather's polygons (:func:`.gather.build_leaves`): a quad or triangle element is
one leaf, a cluster element one leaf per triangle, all with the element's B - E, keyed as the full
gather keys its rays, so a cut refined to the leaves reproduces the full gather's rays.

Sharing (``groups``): points with the same group id, consecutive in the given order (a pixel's
samples, as the renderer writes them), share one cut, found at the group's first point with bounds
taken over all its points; each cut entry is then evaluated at one point of the group only (times
the group's size), so a pixel costs about one cut whatever its samples (kernels/gather.cl,
``lightcut_gather``). Every point's estimate keeps its expectation; a pixel's noise is that of one
cut spread over its samples.

API
---
``gather_lightcut(ctx, solution, points, normals, seed=0, visibility_samples=1, threshold=0.02,
groups=None, times=None) -> (H float32 (P, 3), stats dict)``
    stats: ``threshold``, ``cut_mean`` (entries per cut), ``cut_max``, ``capped`` (fraction of cuts
    that hit :data:`MAX_CUT`), ``group_mean`` (points per cut), ``rays``, ``cuts``.
``prepare_lightcut(ctx, solution) -> LightTree`` (cached per solution as :func:`.gather.prepare_gather`).
``build_leaves(solution)``, ``build_tree(...)``: the host side, for tests.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np
import pyopencl as cl

from ..errors import RadiosityError
from ..geometry import raycast
from . import gather as _gather
from .gather import CLUSTER_KEY_BASE, FLAT_HEIGHT, FLAT_TILT, Leaves, build_leaves  # noqa: F401

#: the relative error threshold of Walter et al. (2005): refine while a node's bound exceeds 2% of the total
DEFAULT_THRESHOLD = 0.02
#: the two-sided 99% normal quantile: ``confidence=Z99`` asks for the cut's total error below the threshold
#: at about 99% of receivers
Z99 = 2.576
#: cut entries per traversal (kernels/lightcut.h LC_MAX_CUT; Walter et al. cap cuts at 1000)
MAX_CUT = 512
#: receiver points sharing one cut at most (the kernel's LC_MAX_GROUP)
GROUP_CAPACITY = 256
#: receiver points sharing one cut by default (see :func:`pixel_groups` for how the renderer fills
#: them). Larger groups share a traversal and its rays among more points but spread one cut's noise
#: over more of the image
MAX_GROUP = 128
#: work-items per work-group
LOCAL = 8
#: cone half-angles are widened by this (radians) so that float32 normals stay inside them
CONE_MARGIN = 1e-3


def _merge_cones(a1, t1, a2, t2):
    """The smallest cone holding cones (a1, t1) and (a2, t2) (unit axes (K, 3), half-angles (K,);
    t = pi: every direction)."""
    d = np.arccos(np.clip(np.einsum("ij,ij->i", a1, a2), -1.0, 1.0))
    t = 0.5 * (t1 + t2 + d)
    axis = a1.copy()
    out_t = t.copy()
    in1 = t1 >= d + t2
    in2 = (t2 >= d + t1) & ~in1
    out_t[in1], out_t[in2] = t1[in1], t2[in2]
    axis[in2] = a2[in2]
    gen = ~in1 & ~in2
    sd = np.sin(d)
    full = gen & ((t >= np.pi) | (sd < 1e-6))
    rot = gen & ~full
    # rotate a1 towards a2 by (t - t1): slerp
    f = np.where(rot, (t - t1) / np.where(rot, d, 1.0), 0.0)
    w1 = np.sin((1 - f) * d) / np.where(rot, sd, 1.0)
    w2 = np.sin(f * d) / np.where(rot, sd, 1.0)
    ax = w1[:, None] * a1 + w2[:, None] * a2
    ax /= np.maximum(np.linalg.norm(ax, axis=1, keepdims=True), 1e-300)
    axis[rot] = ax[rot]
    out_t[full] = np.pi
    return axis, np.minimum(out_t, np.pi)


def build_tree(leaves: Leaves):
    """Binary tree over the leaves, heap layout (kernels/lightcut.h): returns (nodes (3, 2L, 4) float32
    = lo, hi, ax; slot_leaf (L,) int64, -1 for empty slots). Top-down: each node's leaves are split at
    the middle of its slot range after sorting along the widest axis of (centroid, normal * s), s an
    eighth of the scene's diagonal, so that clusters are compact in position and in orientation."""
    M = len(leaves.area)
    L = 1 << max(0, int(np.ceil(np.log2(max(M, 1)))))
    cen = leaves.corners.astype(np.float64).mean(axis=1)
    lo_l = leaves.corners.min(axis=1).astype(np.float64)
    hi_l = leaves.corners.max(axis=1).astype(np.float64)
    diag = float(np.linalg.norm(hi_l.max(0) - lo_l.min(0))) if M else 1.0
    feat = np.concatenate([cen, leaves.normal.astype(np.float64) * (diag / 8.0)], axis=1)  # (M, 6)
    order = np.full(L, -1, np.int64)
    order[:M] = np.arange(M)
    h = L.bit_length() - 1
    for level in range(h):
        size = L >> level
        seg = np.arange(L) // size
        real = order >= 0
        f = np.where(real[:, None], feat[np.maximum(order, 0)], np.nan)
        fr = f.reshape(-1, size, 6)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ext = np.nanmax(fr, axis=1) - np.nanmin(fr, axis=1)  # (segments, 6); all-NaN: empty segment
        ext = np.nan_to_num(ext, nan=0.0)
        axis = np.argmax(ext, axis=1)
        key = np.where(real, f[np.arange(L), axis[seg]], np.inf)
        key = np.nan_to_num(key, nan=np.inf)
        perm = np.lexsort((key, seg))
        order = order[perm]
    nodes = np.zeros((3, 2 * L, 4), np.float64)
    lo = np.full((2 * L, 3), np.inf)
    hi = np.full((2 * L, 3), -np.inf)
    phi = np.zeros(2 * L)
    ax = np.zeros((2 * L, 3))
    ax[:, 2] = 1.0
    th = np.zeros(2 * L)
    real = order >= 0
    slots = L + np.flatnonzero(real)
    li = order[real]
    lo[slots], hi[slots] = lo_l[li], hi_l[li]
    phi[slots] = np.abs(leaves.W[li]).mean(axis=1) * leaves.area[li]
    ax[slots] = leaves.normal[li]
    ax[slots] /= np.linalg.norm(ax[slots], axis=1, keepdims=True)
    empty = phi <= 0
    for level in range(h - 1, -1, -1):
        k = np.arange(1 << level, 2 << level)
        c1, c2 = 2 * k, 2 * k + 1
        lo[k] = np.minimum(lo[c1], lo[c2])
        hi[k] = np.maximum(hi[c1], hi[c2])
        phi[k] = phi[c1] + phi[c2]
        a, t = _merge_cones(ax[c1], th[c1], ax[c2], th[c2])
        e1, e2 = empty[c1], empty[c2]
        a[e1], t[e1] = ax[c2][e1], th[c2][e1]
        a[e2], t[e2] = ax[c1][e2], th[c1][e2]
        ax[k], th[k] = a, t
        empty[k] = e1 & e2
    lo[empty], hi[empty] = 0.0, 0.0
    nodes[0, :, :3], nodes[0, :, 3] = lo, phi
    nodes[1, :, :3], nodes[1, :, 3] = hi, np.cos(np.minimum(th + CONE_MARGIN, np.pi))
    nodes[1, empty | (th + CONE_MARGIN >= np.pi), 3] = -1.0
    nodes[2, :, :3] = ax
    nodes[1, L:, 3] = 1.0  # leaves: their own normal (their bound is never used)
    return nodes.astype(np.float32), order


@dataclasses.dataclass
class LightTree:
    """The uploaded tree of one solution (see :func:`prepare_lightcut`)."""

    n_leaves: int
    L: int
    depth: int
    bufs: tuple  # nodes_lo, nodes_hi, nodes_ax, leaf_poly, leaf_wp, leaf_key
    scene: object
    build_s: float
    nodes: np.ndarray  # host copy: (3, 2L, 4) float32 lo, hi, ax (see build_tree)
    order: np.ndarray  # (L,) leaf index per slot, -1 empty
    leaves: Leaves


def _upload(ctx, solution) -> LightTree:
    t0 = time.perf_counter()
    leaves = build_leaves(solution)
    nodes, order = build_tree(leaves)
    L = len(order)
    real = order >= 0
    li = order[real]
    poly = np.zeros((L, 4, 4), np.float32)
    poly[real, :, :3] = leaves.corners[li]
    wp = np.zeros((L, 4), np.float32)
    wp[:, 3] = 1.0
    m = np.abs(leaves.W[li]).mean(axis=1)
    wp[real, :3] = leaves.W[li] / m[:, None]
    wp[real, 3] = leaves.area[li]
    key = np.zeros(L, np.uint32)
    key[real] = leaves.key[li]
    mf = cl.mem_flags
    ro = mf.READ_ONLY | mf.COPY_HOST_PTR
    bufs = tuple(
        cl.Buffer(ctx.cl, ro, hostbuf=np.ascontiguousarray(a))
        for a in (nodes[0], nodes[1], nodes[2], poly.reshape(-1, 4), wp, key)
    )
    return LightTree(
        len(li),
        L,
        L.bit_length() - 1,
        bufs,
        _gather.traced_scene(solution.mesh),  # its BVH answers the visibility rays
        time.perf_counter() - t0,
        nodes,
        order,
        leaves,
    )


def prepare_lightcut(ctx, solution) -> LightTree:
    """Build and upload the light tree of *solution*; cached in *ctx* per solution and keyed by a
    hash of its arrays (as :func:`.gather.prepare_gather`)."""
    key = _gather._fingerprint(solution)
    hit = ctx.device_scene.get("lightcut", solution, key)
    if hit is not None:
        return hit
    return ctx.device_scene.put("lightcut", solution, key, _upload(ctx, solution))


#: pixels per side of the blocks whose samples share a cut in the renderer (:func:`render_groups`), at
#: least and at most
BLOCK = 2
BLOCK_MAX = 16


def samples_per_pixel(pixel):
    """The most points any pixel id in *pixel* has (others lose the samples that found no surface to
    gather at)."""
    pixel = np.asarray(pixel, np.int64).reshape(-1)
    if len(pixel) == 0:
        return 0
    if len(pixel) < 2 or bool(np.all(pixel[1:] >= pixel[:-1])):
        return int(np.diff(np.flatnonzero(np.diff(pixel, prepend=-1, append=pixel[-1] + 1))).max())
    return int(np.unique(pixel, return_counts=True)[1].max())


def render_groups(pixel, width):
    """The renderer's sharing for points of the given pixels: (group ids of :func:`pixel_groups`,
    the points a cut serves at most, for :func:`gather_lightcut`'s *max_group*). With s samples
    per pixel the block is the largest power of two in [BLOCK, BLOCK_MAX] whose block holds at most
    2 MAX_GROUP samples, and a cut serves MAX_GROUP points, or MAX_GROUP / 2 where s >= MAX_GROUP / 2.
    A cut's traversal and rays then serve many points at low spp (Cornell box 64 x 64, 16 spp:
    2 x 2 blocks and 64 points a cut take 1.7x the CPU time at the same relMSE), while at high spp
    a cut covers about a pixel, so that a pixel's share of a cut's noise keeps falling with spp and
    no cut's error spreads over several pixels (the gathered furnace's image mean at 64 spp:
    standard error 0.074% with 64 points a cut, 0.126% with 128).

    A shared cut's stop test bounds the error of the group's total, not each point's: on the
    Cornell box (40 x 40, 1 and 4 spp, against the full gather with the same rays) 47-73% of the
    points are within the threshold, with ``confidence`` 0 or Z99 alike, against 90-99% (0) and
    100% (Z99) with a cut per point."""
    s = samples_per_pixel(pixel)
    block = BLOCK
    while 2 * block <= BLOCK_MAX and (2 * block) ** 2 * s <= 2 * MAX_GROUP:
        block *= 2
    cap = MAX_GROUP if s < MAX_GROUP / 2 else max(MAX_GROUP // 2, 1)
    return pixel_groups(pixel, width, block), cap


def pixel_groups(pixel, width, block=BLOCK):
    """Group ids for points of the given pixels (row-major index, image *width*): blocks of
    *block* x *block* neighbouring pixels share a cut (Walter et al.'s reconstruction cuts
    reuse a cut across nearby pixels where its bounds hold: here the bounds are taken over all
    the block's points, so they hold by construction)."""
    pixel = np.asarray(pixel, np.int64).reshape(-1)
    block = int(block)
    px, py = pixel % int(width), pixel // int(width)
    return (py // block) * (-(-int(width) // block)) + px // block


#: a group is split where its points fall into different cells of a grid this many cells across the
#: scene, or face different major axes: a pixel block across a depth edge or a corner would give one
#: box of receivers spanning both sides, inside which every node's bound is infinite (cuts capped at
#: MAX_CUT, near clusters estimated by points: heavy-tailed)
COHERENCE_CELLS = 8


def coherent_groups(tree, groups, points, normals):
    """*groups* split by position cell and normal major axis (:data:`COHERENCE_CELLS`)."""
    lo, hi = tree.nodes[0, 1, :3].astype(np.float64), tree.nodes[1, 1, :3].astype(np.float64)
    cell = max(float(np.linalg.norm(hi - lo)), 1e-30) / COHERENCE_CELLS
    c = np.floor(np.clip((np.asarray(points, np.float64) - lo) / cell, -1, COHERENCE_CELLS + 1)).astype(
        np.int64
    )
    n = np.asarray(normals)
    ax = np.argmax(np.abs(n), axis=1)
    side = 2 * ax + (n[np.arange(len(n)), ax] > 0)
    # one int64 key per point ordered as the rows (group, side, cell x, y, z) are, lexicographically:
    # cells take 4 bits each (-1 .. COHERENCE_CELLS + 1, offset by 1), sides 3; np.unique over it is a
    # 1-d sort, where over the rows it sorts a structured view (10x slower at 64 spp)
    bits = max(int(COHERENCE_CELLS + 2).bit_length(), 1)
    g = np.asarray(groups, np.int64).reshape(-1)
    if len(g) and (g.min() < 0 or int(g.max()) >= 1 << (62 - 3 - 3 * bits)):
        keys = np.stack([g, side, c[:, 0], c[:, 1], c[:, 2]], 1)
        return np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1)
    key = g
    for part in (side, c[:, 0] + 1, c[:, 1] + 1, c[:, 2] + 1):
        key = (key << (3 if part is side else bits)) | part
    return np.unique(key, return_inverse=True)[1].reshape(-1)


def group_starts(groups, P, max_group=MAX_GROUP):
    """Start indices (+ P at the end) of runs of equal consecutive ids, each cut to *max_group*."""
    if groups is None:
        return np.arange(P + 1, dtype=np.int32)
    groups = np.asarray(groups).reshape(-1)
    if len(groups) != P:
        raise RadiosityError(f"gather: {P} points but {len(groups)} group ids")
    if P == 0:
        return np.zeros(1, np.int32)
    brk = np.flatnonzero(np.diff(groups) != 0) + 1
    run_start = np.concatenate([[0], brk])
    run_len = np.diff(np.concatenate([run_start, [P]]))
    per = -(-run_len // max_group)  # pieces per run
    first = np.repeat(run_start, per)
    piece = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
    starts = first + piece * max_group
    return np.concatenate([starts, [P]]).astype(np.int32)


#: build the index-checking kernels (kernels/lightcut.h LC_CHECK) and guard the launch's output
#: buffers with canaries: a test switch; a violation raises :class:`LightcutCheckError`
CHECK = False
#: float4 / int4 canary entries after each output buffer in the checking build
CANARY = 64
_CANARY_WORD = np.uint32(0x7FC0DEAD)  # a NaN payload no kernel computes
_CHECK_BITS = ("node", "leaf slot", "point", "cut heap", "group slot", "group index")


class LightcutCheckError(RadiosityError):
    """An index out of range or a canary overwritten in the checking build (:data:`CHECK`)."""


#: every point of a shared cut sums the cut's terms as a one-point cut does (its own representatives
#: and rays, kernels/gather.cl LC_POINT_TERMS): the cut's error bound then holds at each point, not
#: only for the group's first (measured in benchmarks/README.md, Lightcut)
POINT_TERMS = False


def program_defines(check=None):
    check = CHECK if check is None else check
    return _gather.program_defines(
        RCL_GATHER_VISIBILITY=1,
        RCL_LIGHTCUT=1,
        LC_MAX_CUT=MAX_CUT,
        LC_MAX_GROUP=GROUP_CAPACITY,
        **({"LC_CHECK": 1} if check else {}),
        **({"LC_POINT_TERMS": 1} if POINT_TERMS else {}),
    )


def _check_report(err, canaries, what):
    bits = [name for i, name in enumerate(_CHECK_BITS) if int(err) >> i & 1]
    bad = [name for name, ok in canaries if not ok]
    if bits or bad:
        raise LightcutCheckError(
            f"{what}: index out of range ({', '.join(bits) or 'none'}); "
            f"canaries overwritten ({', '.join(bad) or 'none'})"
        )


def gather_lightcut(
    ctx,
    solution,
    points,
    normals,
    seed=0,
    visibility_samples=1,
    threshold=DEFAULT_THRESHOLD,
    groups=None,
    times=None,
    max_group=None,
    confidence=0.0,
):
    """Indirect irradiance at host *points* (P, 3) with unit *normals* through a lightcut: float32
    (P, 3) and a stats dict (module docstring). *threshold* >= 0 (0: refine to the leaves, up to
    MAX_CUT entries). *groups* (P,): points with equal ids share a cut. *confidence* z > 0 adds a test of
    the cut's total error to Walter et al.'s per-node one (kernels/gather.cl): refine until the total is
    within *threshold* with probability about P(|N(0,1)| < z) (:data:`Z99` for 99%)."""
    _gather._check_args(seed, visibility_samples, None)
    if not (np.isfinite(threshold) and threshold >= 0):
        raise RadiosityError(f"gather: lightcut threshold must be >= 0, got {threshold}")
    if not (np.isfinite(confidence) and confidence >= 0):
        raise RadiosityError(f"gather: lightcut confidence must be >= 0, got {confidence}")
    max_group = MAX_GROUP if max_group is None else max_group
    if not (1 <= int(max_group) <= GROUP_CAPACITY):
        raise RadiosityError(f"gather: max_group must be in [1, {GROUP_CAPACITY}], got {max_group}")
    points, normals, times = _gather._check_receivers(points, normals, times)
    P = len(points)
    perm = None
    tree = prepare_lightcut(ctx, solution) if P else None
    if groups is not None:  # a group's points must be consecutive: sort them so (stably)
        groups = np.asarray(groups).reshape(-1)
        if len(groups) != P:
            raise RadiosityError(f"gather: {P} points but {len(groups)} group ids")
        if P > 1 and COHERENCE_CELLS and tree.n_leaves:
            groups = coherent_groups(tree, groups, points, normals)
        if P > 1 and np.any(np.diff(groups) < 0):
            perm = np.argsort(groups, kind="stable")
            groups = groups[perm]
            points, normals = points[perm], normals[perm]
            times = None if times is None else times[perm]
    starts = group_starts(groups, P, int(max_group))
    stats = {
        "threshold": float(threshold),
        "confidence": float(confidence),
        "cuts": 0,
        "cut_mean": 0.0,
        "cut_max": 0,
        "capped": 0.0,
    }
    stats.update(group_mean=0.0, rays=0)
    out = np.zeros((P, 3), np.float32)
    if P == 0:
        return out, stats
    if tree.n_leaves == 0:
        return out, stats
    pts4 = np.zeros((P, 4), np.float32)
    nrm4 = np.zeros((P, 4), np.float32)
    pts4[:, :3] = points
    nrm4[:, :3] = normals
    if times is not None:
        pts4[:, 3] = times
    bvh = raycast.device_bvh(ctx, tree.scene)
    check = bool(CHECK)
    prog = ctx.program("gather.cl", scene=tree.scene, defines=program_defines(check))
    kern = ctx.kernel(prog, "lightcut_gather")
    mf = cl.mem_flags
    n_groups = len(starts) - 1
    per_launch = 16384  # groups per launch: a launch stays around a second or less
    res = np.empty((P, 4), np.float32)
    st = np.empty((n_groups, 4), np.int32)
    seed = int(seed)
    for g0 in range(0, n_groups, per_launch):
        g1 = min(n_groups, g0 + per_launch)
        a, b = int(starts[g0]), int(starts[g1])
        gs = (starts[g0 : g1 + 1] - a).astype(np.int32)
        pbuf = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pts4[a:b])
        nbuf = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=nrm4[a:b])
        gbuf = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=gs)
        ng = g1 - g0
        if check:  # every output entry and CANARY more after it preset to the canary word
            fill_o = np.full((b - a + CANARY, 4), _CANARY_WORD, np.uint32)
            fill_s = np.full((ng + CANARY, 4), _CANARY_WORD, np.uint32)
            obuf = cl.Buffer(ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=fill_o)
            sbuf = cl.Buffer(ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=fill_s)
            ebuf = cl.Buffer(ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.zeros(1, np.int32))
            extra = (np.int32(b - a), ebuf)
        else:
            obuf = cl.Buffer(ctx.cl, mf.WRITE_ONLY, 16 * (b - a))
            sbuf = cl.Buffer(ctx.cl, mf.WRITE_ONLY, 16 * (g1 - g0))
            extra = ()
        ev = ctx.launch(
            "lightcut gather",
            kern,
            (-(-ng // LOCAL) * LOCAL,),
            (LOCAL,),
            *bvh.args,
            *tree.bufs[:3],
            np.int32(tree.L),
            *tree.bufs[3:],
            *extra,
            pbuf,
            nbuf,
            gbuf,
            np.int32(ng),
            np.float32(threshold),
            np.float32(confidence),
            np.uint32(seed & 0xFFFFFFFF),
            np.uint32(seed >> 32),
            np.int32(visibility_samples),
            np.uint32(a),
            np.float32(-1.0 if times is not None else 0.0),
            obuf,
            sbuf,
        )
        record = ctx.launcher.records[-1]
        if check:
            cl.enqueue_copy(ctx.queue, fill_o, obuf, wait_for=[ev])
            cl.enqueue_copy(ctx.queue, fill_s, sbuf, wait_for=[ev])
            err = np.zeros(1, np.int32)
            cl.enqueue_copy(ctx.queue, err, ebuf, wait_for=[ev])
            ctx.queue.finish()
            tail_ok = lambda f: bool(np.all(f[-CANARY:] == _CANARY_WORD))  # noqa: E731
            _check_report(
                err[0],
                [
                    ("after the output", tail_ok(fill_o)),
                    ("after the stats", tail_ok(fill_s)),
                    ("unwritten output", not np.any(fill_o[:-CANARY] == _CANARY_WORD)),
                    ("unwritten stats", not np.any(fill_s[:-CANARY] == _CANARY_WORD)),
                ],
                "lightcut_gather",
            )
            res[a:b] = fill_o[:-CANARY].view(np.float32)
            st[g0:g1] = fill_s[:-CANARY].view(np.int32)
        else:
            cl.enqueue_copy(ctx.queue, res[a:b], obuf, wait_for=[ev])
            cl.enqueue_copy(ctx.queue, st[g0:g1], sbuf, wait_for=[ev])
            ctx.queue.finish()
        record.rays = int(st[g0:g1, 1].sum(dtype=np.int64))
    if perm is None:
        out[:] = res[:, :3]
    else:
        out[perm] = res[:, :3]
    stats.update(
        cuts=int(n_groups),
        cut_mean=float(st[:, 0].mean()),
        cut_max=int(st[:, 0].max()),
        capped=float(st[:, 2].mean()),
        leaf_mean=float(st[:, 3].mean()),
        group_mean=float(P / n_groups),
        rays=int(st[:, 1].sum(dtype=np.int64)),
    )
    return out, stats


def accumulate(total, st):
    """Add one :func:`gather_lightcut` stats dict into *total* (a dict, updated in place)."""
    if total is None:
        return
    n = st["cuts"]
    for k in ("cuts", "rays"):
        total[k] = total.get(k, 0) + st[k]
    total["points"] = total.get("points", 0) + round(st["group_mean"] * n)
    for k in ("cut_mean", "capped", "leaf_mean"):
        total["_" + k] = total.get("_" + k, 0.0) + st.get(k, 0.0) * n
    total["cut_max"] = max(total.get("cut_max", 0), st["cut_max"])


def summarize(total, threshold):
    """The render's gather stats from :func:`accumulate`'s sums."""
    total = total or {}
    n = max(total.get("cuts", 0), 1)
    if threshold is None:
        return {"method": "full gather"}
    return {
        "method": "lightcut",
        "threshold": float(threshold),
        "cuts": int(total.get("cuts", 0)),
        "points": int(total.get("points", 0)),
        "cut_mean": total.get("_cut_mean", 0.0) / n,
        "cut_max": int(total.get("cut_max", 0)),
        "leaf_mean": total.get("_leaf_mean", 0.0) / n,
        "capped": total.get("_capped", 0.0) / n,
        "rays": int(total.get("rays", 0)),
    }


def bound_probe(ctx, solution, points, normals, node_ids, box_lo=None, box_hi=None, cone_cos=None):
    """The kernel's node bounds (kernels/lightcut.h) for tests: (lc_bound at each point, lc_bound_box for
    each box with the cone (normal, cone_cos)), float32 (n,) each."""
    tree = prepare_lightcut(ctx, solution)
    n = len(node_ids)
    p4 = np.zeros((n, 4), np.float32)
    n4 = np.zeros((n, 4), np.float32)
    p4[:, :3], n4[:, :3] = points, normals
    lo4 = np.zeros((n, 4), np.float32)
    hi4 = np.zeros((n, 4), np.float32)
    lo4[:, :3] = points if box_lo is None else box_lo
    hi4[:, :3] = points if box_hi is None else box_hi
    lo4[:, 3] = 1.0 if cone_cos is None else cone_cos
    check = bool(CHECK)
    prog = ctx.program("gather.cl", scene=tree.scene, defines=program_defines(check))
    mf = cl.mem_flags
    ro = mf.READ_ONLY | mf.COPY_HOST_PTR
    ebuf = cl.Buffer(ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.zeros(1, np.int32))
    extra = (np.int32(n), ebuf) if check else ()
    bufs = [cl.Buffer(ctx.cl, ro, hostbuf=a) for a in (p4, n4, lo4, hi4, np.asarray(node_ids, np.int32))]
    out = np.empty(n, np.float32)
    out_box = np.empty(n, np.float32)
    ob = cl.Buffer(ctx.cl, mf.WRITE_ONLY, out.nbytes)
    obb = cl.Buffer(ctx.cl, mf.WRITE_ONLY, out.nbytes)
    ctx.launch(
        "lightcut bound probe",
        ctx.kernel(prog, "lightcut_bound_probe"),
        (n,),
        None,
        *tree.bufs[:3],
        np.int32(tree.L),
        *tree.bufs[3:],
        *extra,
        *bufs,
        np.int32(n),
        ob,
        obb,
    )
    cl.enqueue_copy(ctx.queue, out, ob)
    cl.enqueue_copy(ctx.queue, out_box, obb)
    if check:
        err = np.zeros(1, np.int32)
        cl.enqueue_copy(ctx.queue, err, ebuf)
        ctx.queue.finish()
        _check_report(err[0], [], "lightcut_bound_probe")
    ctx.queue.finish()
    return out, out_box

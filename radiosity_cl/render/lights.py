"""Device tables of the emitters: non-area light records, the envmap's sampling tables, the power CDF
over all emitters and the light tree (kernels/lights.h, kernels/light_tree.h).

Why here: the render kernels (render/buffers.py) and the first pass's deposit
(radiosity/light_deposit.py) read the same records; the tree's build and a numpy reference of its
importance (tests check the kernel's choice against it) sit beside the packing they describe.

Units. The power CDF (no tree) uses each emitter's power: pi A L for an area triangle, 4 pi I for a
point light, 2 pi (1 - (cos beam + cos cutoff) / 2) I for a spot, pi R^2 E for a directional light
and 4 pi^2 R^2 L for constant and envmap lights (L their mean radiance; R the radius of the scene's
bounding sphere), as pbrt-v4's PowerLightSampler. The tree's phi is the factor of an irradiance
bound instead: A L for a triangle, I for point and spot lights (importance ~ phi cos / d^2).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..color import luminance
from ..device.interface import CONSTANTS, LIGHT_TYPES

STRIDE = dict((n, v) for n, v, _ in CONSTANTS)["LIGHT_STRIDE"]
NODE_STRIDE = dict((n, v) for n, v, _ in CONSTANTS)["LIGHT_NODE_STRIDE"]
#: buckets per axis of the tree build's split search (pbrt-v4's BVHLightSampler uses 12)
BUCKETS = 12
MAX_DEPTH = 64  # bits of light_bits
#: nodes of at most this many emitters are split at the median of their longest axis, with no
#: bucket search (a third of the build's time on 20k emitters, for nodes whose split hardly matters)
SEARCH_MIN = 4


def scene_radius(scene) -> tuple[np.ndarray, float]:
    """Centre and radius of the bounding sphere of the scene's box (recentred frame)."""
    lo, hi = scene.bounds()
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    return (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)


def ordered_lights(scene) -> list:
    """The non-area lights in device order: the infinite ones first."""
    return [lt for lt in scene.lights if lt.is_infinite] + [lt for lt in scene.lights if not lt.is_infinite]


# {{{ envmap


def envmap_tables(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(marginal CDF (H,), conditional CDFs (H - 1, W + 1), mean luminance over the sphere) of
    the piecewise-constant distribution over the cells of Mitsuba's grid (see kernels/lights.h)."""
    img = np.asarray(image, np.float64)
    H, W = img.shape[:2]
    lum = luminance(img.reshape(-1, 3)).reshape(H, W)
    lum = np.maximum(lum, 0)
    ext = np.concatenate([lum, lum[:, :1]], axis=1)  # the periodic column at u = 1
    cell = 0.25 * (ext[:-1, :-1] + ext[:-1, 1:] + ext[1:, :-1] + ext[1:, 1:])  # (H - 1, W)
    sin_t = np.sin(np.pi * (np.arange(H - 1) + 0.5) / (H - 1))
    w = cell * sin_t[:, None]
    rows = w.sum(1)
    cond = np.zeros((H - 1, W + 1))
    for j in range(H - 1):
        c = np.cumsum(w[j]) / rows[j] if rows[j] > 0 else np.arange(1, W + 1) / W
        cond[j, 1:] = c
        cond[j, -1] = 1.0
    total = rows.sum()
    marg = np.zeros(H)
    marg[1:] = np.cumsum(rows) / total if total > 0 else np.arange(1, H) / (H - 1)
    marg[-1] = 1.0
    mean = float(total / (W * sin_t.sum())) if total > 0 else 0.0
    return marg, cond, mean


def envmap_pdf_uv(marg, cond, u, v):
    """numpy reference of lights.h env_pdf_sv (grid coordinates s = u - 0.5 / W mod 1, v)."""
    H, W = len(marg), cond.shape[1] - 1
    col = np.minimum((np.asarray(u) * W).astype(int), W - 1)
    row = np.minimum((np.asarray(v) * (H - 1)).astype(int), H - 2)
    return W * (H - 1) * (marg[row + 1] - marg[row]) * (cond[row, col + 1] - cond[row, col])


# }}}


def _f4(a):
    a = np.asarray(a, np.float64).reshape(-1)
    out = np.zeros(4)
    out[: len(a)] = a
    return out


def light_records(scene, lights=None):
    """(records float32 (n * STRIDE, 4), env_data float32 (M, 4), env_cdf float32 (K,), powers
    float64 (n,)) of the non-area lights in device order."""
    lights = ordered_lights(scene) if lights is None else lights
    _, R = scene_radius(scene)
    recs = np.zeros((max(len(lights), 1) * STRIDE, 4), np.float32)
    ints = recs.view(np.int32)
    env_data, env_cdf = [np.zeros((1, 4), np.float32)], [np.zeros(1, np.float32)]
    n_data, n_cdf = 1, 1
    powers = np.zeros(len(lights))
    for i, lt in enumerate(lights):
        r = np.zeros((STRIDE, 4))
        col = np.asarray(lt.color, np.float64)
        lum = float(luminance(col))
        r[0] = _f4(lt.position)
        r[1] = _f4(lt.direction)
        r[2] = _f4(col)
        r[3:6, :3] = np.asarray(lt.to_local, np.float64)
        r[5, 3] = R
        if lt.type == "spot":
            cut, beam = math.radians(lt.cutoff_angle), math.radians(lt.beam_width)
            r[1, 3], r[2, 3] = math.cos(cut), math.cos(beam)
            r[3, 3] = cut
            r[4, 3] = 1.0 / (cut - beam) if cut > beam else 0.0
            powers[i] = 2 * np.pi * (1 - 0.5 * (math.cos(beam) + math.cos(cut))) * lum
        elif lt.type == "point":
            powers[i] = 4 * np.pi * lum
        elif lt.type == "directional":
            powers[i] = np.pi * R * R * lum
        elif lt.type == "constant":
            powers[i] = 4 * np.pi * np.pi * R * R * lum
        base = i * STRIDE
        recs[base : base + STRIDE] = r.astype(np.float32)
        info = [LIGHT_TYPES.values[lt.type], 0, 0, 0]
        if lt.type == "envmap":
            img = np.asarray(lt.image, np.float32)
            H, W = img.shape[:2]
            marg, cond, mean = envmap_tables(img)
            powers[i] = 4 * np.pi * np.pi * R * R * mean * lum
            info = [LIGHT_TYPES.values["envmap"], W, H, n_data]
            tex = np.zeros((H * W, 4), np.float32)
            tex[:, :3] = img.reshape(-1, 3)
            env_data.append(tex)
            n_data += len(tex)
            ints[base, 3] = n_cdf
            cdf = np.concatenate([marg, cond.reshape(-1)]).astype(np.float32)
            env_cdf.append(cdf)
            n_cdf += len(cdf)
        ints[base + 6] = info
    return recs, np.concatenate(env_data), np.concatenate(env_cdf), powers


# {{{ the light tree


@dataclasses.dataclass
class Bounds:
    """pbrt-v4's LightBounds for a set of emitters (arrays over them, or one)."""

    lo: np.ndarray  # (n, 3)
    hi: np.ndarray
    phi: np.ndarray  # (n,)
    w: np.ndarray  # (n, 3) unit cone axis
    cos_o: np.ndarray  # (n,)
    cos_e: np.ndarray
    two_sided: np.ndarray  # (n,) bool


def emitter_bounds(scene, light_tris, lights) -> Bounds:
    """The bounds of the finite emitters in emitter order: triangles light_tris, then the point and
    spot lights of *lights* (device order)."""
    v = scene.vertices.astype(np.float64)
    t = scene.triangles[light_tris]
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    nrm = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(nrm, axis=1)
    w = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    L = luminance(scene.tri_emission()[light_tris].astype(np.float64))
    lo = [np.minimum(np.minimum(a, b), c)]
    hi = [np.maximum(np.maximum(a, b), c)]
    phi = [area * L]
    ws = [w]
    cos_o = [np.ones(len(t))]
    cos_e = [np.zeros(len(t))]
    for lt in lights:
        if lt.is_infinite:
            continue
        p = np.asarray(lt.position, np.float64)[None]
        lo.append(p)
        hi.append(p)
        phi.append(np.array([float(luminance(np.asarray(lt.color, np.float64)))]))
        if lt.type == "spot":
            cs, ce = math.radians(lt.beam_width), math.radians(lt.cutoff_angle)
            ws.append(np.asarray(lt.direction, np.float64)[None])
            cos_o.append(np.array([math.cos(cs)]))
            cos_e.append(np.array([math.cos(ce - cs)]))
        else:
            ws.append(np.array([[0.0, 0.0, 1.0]]))
            cos_o.append(np.array([-1.0]))
            cos_e.append(np.array([0.0]))
    n = sum(len(x) for x in phi)
    return Bounds(
        np.concatenate(lo),
        np.concatenate(hi),
        np.concatenate(phi),
        np.concatenate(ws),
        np.concatenate(cos_o),
        np.concatenate(cos_e),
        np.zeros(n, bool),
    )


def _seg_bounds(B: Bounds, E, starts, theta_o, theta_e):
    """Bounds of the segments of E (emitter indices, segments contiguous from *starts*) as arrays:
    (lo, hi, phi, w, cos_o, cos_e, two_sided), each first axis over the segments. The cone sits
    about the power-weighted mean axis and holds every member's cone (not always the smallest,
    which pbrt-v4 builds pairwise; any bounding cone keeps the importance a bound)."""
    lo = np.minimum.reduceat(B.lo[E], starts)
    hi = np.maximum.reduceat(B.hi[E], starts)
    phi = np.add.reduceat(B.phi[E], starts)
    w, cos_o = _mean_cone(B.w[E], theta_o[E], B.phi[E], starts)
    t_e = np.maximum.reduceat(theta_e[E], starts)
    two = np.logical_or.reduceat(B.two_sided[E], starts)
    return lo, hi, phi, w, cos_o, np.cos(t_e), two


def _mean_cone(ws, theta, phi, starts):
    """(axis (S, 3), cos theta_o (S,)) of a cone holding the cones (ws, theta) of each segment."""
    seg = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(ws))))
    s = np.add.reduceat(ws * np.maximum(phi, 1e-30)[:, None], starts)
    nw = np.linalg.norm(s, axis=1)
    ok = nw >= 1e-9
    w = np.where(ok[:, None], s / np.where(ok, nw, 1)[:, None], [0.0, 0.0, 1.0])
    ang = np.arccos(np.clip((ws * w[seg]).sum(1), -1, 1)) + theta
    t = np.maximum.reduceat(ang, starts)
    cos_o = np.where(ok & (t < np.pi), np.cos(np.minimum(t, np.pi)), -1.0)
    return w, cos_o


def _cost(phi, cos_o, cos_e, lo, hi, kr):
    """pbrt-v4's EvaluateCost (arrays): phi times the cone's solid-angle measure M_omega, times
    the box's surface area, times how elongated it is along the split axis (Kr)."""
    theta_o = np.arccos(np.clip(cos_o, -1, 1))
    theta_e = np.arccos(np.clip(cos_e, -1, 1))
    theta_w = np.minimum(theta_o + theta_e, np.pi)
    sin_o = np.sqrt(np.maximum(0.0, 1 - cos_o * cos_o))
    m_omega = 2 * np.pi * (1 - cos_o) + np.pi / 2 * (
        2 * theta_w * sin_o - np.cos(theta_o - 2 * theta_w) - 2 * theta_o * sin_o + cos_o
    )
    d = hi - lo
    area = 2 * (d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0])
    return phi * m_omega * kr * area


def _cross(a, b):
    """np.cross over the last axis, without its per-call set-up."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _cone_union(wa, ta, wb, tb):
    """pbrt-v4's DirectionCone Union, elementwise: (axis, angle) of a cone bounding the cones
    (wa, ta) and (wb, tb); an angle < 0 is an empty cone, >= pi the whole sphere."""
    d = np.arccos(np.clip((wa * wb).sum(-1), -1, 1))
    a_empty, b_empty = ta < 0, tb < 0
    a_holds = np.minimum(d + tb, np.pi) <= ta
    b_holds = np.minimum(d + ta, np.pi) <= tb
    t = 0.5 * (ta + d + tb)
    axis = _cross(wa, wb)
    na = np.linalg.norm(axis, axis=-1)
    k = axis / np.where(na > 0, na, 1)[..., None]
    r = (t - ta)[..., None]
    # Rodrigues' rotation of wa about k by t - ta (k is perpendicular to wa)
    w = wa * np.cos(r) + _cross(k, wa) * np.sin(r)
    whole = (t >= np.pi) | (na <= 0)
    t = np.where(whole, np.pi, t)
    w = np.where(whole[..., None], wa, w)
    pick_a = (a_holds | b_empty) & ~a_empty
    pick_b = (b_holds | a_empty) & ~pick_a
    w = np.where(pick_a[..., None], wa, np.where(pick_b[..., None], wb, w))
    t = np.where(pick_a, ta, np.where(pick_b, tb, t))
    return w, t


def _best_splits(B: Bounds, E, seg, starts, lo, hi, centroid, theta_o, theta_e):
    """For each segment (all with >= 2 emitters): (axis, bucket boundary s, cost) of its cheapest
    bucket split under EvaluateCost (left: buckets < s), cost inf where no axis has a spread of
    centroids. The buckets of all segments and axes are reduced at once (reduceat over the
    key (segment, axis, bucket)); prefix and suffix unions give every boundary's two sides."""
    S, K = len(starts), BUCKETS
    c = centroid[E]
    cb_lo = np.minimum.reduceat(c, starts)
    cb_hi = np.maximum.reduceat(c, starts)
    span = cb_hi - cb_lo  # (S, 3)
    rel = (c - cb_lo[seg]) / np.where(span > 0, span, 1)[seg]
    b = np.minimum((rel * K).astype(np.int64), K - 1)  # (n, 3)
    # one row per (segment, axis, bucket): key = (seg * 3 + axis) * K + bucket, reduced over the
    # emitters sorted by key
    key = ((seg[:, None] * 3 + np.arange(3)) * K + b).reshape(-1)
    R = S * 3 * K
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    rows = ks[first]
    em = np.repeat(E, 3)[order]
    cnt = np.zeros(R, np.int64)
    cnt[rows] = np.diff(np.r_[first, len(ks)])
    blo = np.full((R, 3), np.inf)
    bhi = np.full((R, 3), -np.inf)
    blo[rows] = np.minimum.reduceat(B.lo[em], first)
    bhi[rows] = np.maximum.reduceat(B.hi[em], first)
    bphi = np.zeros(R)
    bphi[rows] = np.add.reduceat(B.phi[em], first)
    bth_e = np.zeros(R)
    bth_e[rows] = np.maximum.reduceat(theta_e[em], first)
    # each bucket's own cone about its power-weighted mean axis
    bw_r, bco = _mean_cone(B.w[em], theta_o[em], B.phi[em], first)
    bw = np.tile([0.0, 0.0, 1.0], (R, 1))
    bw[rows] = bw_r
    bth_o = np.zeros(R)
    bth_o[rows] = np.arccos(np.clip(bco, -1, 1))
    shp = (S, 3, K)
    cnt, bphi, bth_e, bth_o = (a.reshape(shp) for a in (cnt, bphi, bth_e, bth_o))
    blo, bhi, bw = (a.reshape(shp + (3,)) for a in (blo, bhi, bw))
    filled = cnt > 0
    ext = hi - lo
    kr = np.where(ext > 0, ext.max(1, keepdims=True) / np.where(ext > 0, ext, 1), 1.0)  # (S, 3)

    th_o_all = np.where(filled, bth_o, -1.0)  # -1: an empty bucket (no cone)

    def side(order):
        """Costs and counts of the unions over the first j + 1 buckets in *order*, j = 0 .. K - 1;
        the cones unioned pairwise along the way (pbrt-v4's DirectionCone Union)."""
        lo_ = np.minimum.accumulate(blo[:, :, order], axis=2)
        hi_ = np.maximum.accumulate(bhi[:, :, order], axis=2)
        phi_ = np.cumsum(bphi[:, :, order], axis=2)
        n_ = np.cumsum(cnt[:, :, order], axis=2)
        th_e = np.maximum.accumulate(bth_e[:, :, order], axis=2)
        cos_o = np.empty((S, 3, K))
        w, th = bw[:, :, order[0]], th_o_all[:, :, order[0]]
        cos_o[:, :, 0] = np.cos(th)
        for j in range(1, K):
            w, th = _cone_union(w, th, bw[:, :, order[j]], th_o_all[:, :, order[j]])
            cos_o[:, :, j] = np.cos(np.clip(th, 0, np.pi))
        with np.errstate(invalid="ignore"):
            cost = _cost(phi_, cos_o, np.cos(th_e), lo_, hi_, kr[:, :, None])
        return np.where(n_ > 0, cost, np.inf), n_

    left, nl = side(np.arange(K))
    right, nr = side(np.arange(K)[::-1])
    # boundary s (1 .. K - 1): left = buckets < s (index s - 1), right = buckets >= s
    cost = left[:, :, :-1] + right[:, :, ::-1][:, :, 1:]
    valid = (nl[:, :, :-1] > 0) & (nr[:, :, ::-1][:, :, 1:] > 0) & (span > 0)[:, :, None]
    cost = np.where(valid, cost, np.inf).reshape(S, -1)
    best = np.argmin(cost, axis=1)
    return best // (K - 1), best % (K - 1) + 1, cost[np.arange(S), best], b


def _f32(x, direction):
    """x rounded to float32 towards -inf (direction -1) or +inf (+1)."""
    r = np.asarray(x, np.float64).astype(np.float32)
    off = (r.astype(np.float64) - x) * direction < 0
    return np.where(off, np.nextafter(r, np.float32(direction * np.inf)), r)


def build_tree(B: Bounds):
    """(nodes float32 (n_nodes * NODE_STRIDE, 4), bits uint64 (n,)): pbrt-v4's BVHLightSampler
    build (bucket splits under EvaluateCost, one emitter per leaf), laid out depth first.

    Built a level at a time on arrays: each level's nodes are contiguous ranges of a permutation
    of the emitters, all split at once (_best_splits) and partitioned by one stable sort. A node
    over emitters [start, start + m) with m_left of them in its first child has that child at its
    own index + 1 and the second at + 2 m_left (a subtree of m leaves has 2 m - 1 nodes)."""
    n = len(B.phi)
    centroid = 0.5 * (B.lo + B.hi)
    theta_o = np.arccos(np.clip(B.cos_o, -1, 1))
    theta_e = np.arccos(np.clip(B.cos_e, -1, 1))
    perm = np.arange(n)
    bits = np.zeros(n, np.uint64)
    n_nodes = 2 * n - 1
    out = np.zeros((n_nodes * NODE_STRIDE, 4), np.float32)
    ints = out.view(np.int32).reshape(n_nodes, NODE_STRIDE, 4)
    view = out.reshape(n_nodes, NODE_STRIDE, 4)
    # the current level's nodes: start in perm, count, index in the depth-first layout
    starts, counts, index = np.array([0]), np.array([n]), np.array([0])
    depth = 0
    while len(starts):
        seg = np.repeat(np.arange(len(starts)), counts)
        pos = (
            np.arange(counts.sum())
            - np.repeat(np.cumsum(counts) - counts, counts)
            + np.repeat(starts, counts)
        )
        E = perm[pos]
        cstart = np.cumsum(counts) - counts  # segment starts in the compact arrays
        lo, hi, phi, w, cos_o, cos_e, two = _seg_bounds(B, E, cstart, theta_o, theta_e)
        # rounded outwards to float32: boxes and cones that still hold their emitters (a cosine
        # near 1 rounded to nearest could narrow a cone by up to 3.5e-4 rad)
        view[index, 0, :3], view[index, 0, 3] = _f32(lo, -1), phi
        view[index, 1, :3], view[index, 1, 3] = _f32(hi, 1), _f32(cos_o, -1)
        view[index, 2, :3], view[index, 2, 3] = w, _f32(cos_e, -1)
        ints[index, 3, 2] = two
        leaf = counts == 1
        ints[index[leaf], 3, 0] = E[cstart[leaf]]
        ints[index[leaf], 3, 1] = 1
        inner = ~leaf
        if not inner.any():
            break
        # the inner nodes' splits
        sel = np.flatnonzero(inner)
        m_in = np.isin(seg, sel)
        remap = np.cumsum(inner) - 1
        Ei, segi = E[m_in], remap[seg[m_in]]
        ci = np.cumsum(counts[sel]) - counts[sel]
        # by default the median along the node box's longest axis: for small nodes (where the
        # search would change little and cost most), for nodes whose centroids all coincide, and
        # where the 64-bit trail could otherwise run out
        ax_m = np.argmax(hi[sel] - lo[sel], axis=1)
        by_axis = np.lexsort((centroid[Ei, ax_m[segi]], segi))
        go_right = np.empty(len(Ei), bool)
        go_right[by_axis] = np.arange(len(Ei)) - ci[segi] >= counts[sel][segi] // 2
        forced = (counts[sel] <= SEARCH_MIN) | (depth + np.ceil(np.log2(counts[sel])) >= MAX_DEPTH - 1)
        search = np.flatnonzero(~forced)
        if len(search):
            m_s = ~forced[segi]
            re_s = np.cumsum(~forced) - 1
            seg_s = re_s[segi[m_s]]
            c_s = np.cumsum(counts[sel][search]) - counts[sel][search]
            axis, s, cost, b = _best_splits(
                B, Ei[m_s], seg_s, c_s, lo[sel][search], hi[sel][search], centroid, theta_o, theta_e
            )
            right = b[np.arange(len(seg_s)), axis[seg_s]] >= s[seg_s]
            go_right[m_s] = np.where(np.isfinite(cost)[seg_s], right, go_right[m_s])
        order = np.lexsort((go_right, segi))
        pos_in = pos[m_in]
        perm[pos_in] = Ei[order]
        bits[Ei[go_right]] |= np.uint64(1) << np.uint64(depth)
        n_left = np.bincount(segi, ~go_right, minlength=len(sel)).astype(np.int64)
        st, idx = starts[sel], index[sel]
        ints[idx, 3, 0] = idx + 2 * n_left
        starts = np.stack([st, st + n_left], 1).reshape(-1)
        counts = np.stack([n_left, counts[sel] - n_left], 1).reshape(-1)
        index = np.stack([idx + 1, idx + 2 * n_left], 1).reshape(-1)
        depth += 1
    return out, bits


def importance(node: np.ndarray, p, n=None) -> float:
    """numpy reference of light_tree.h light_node_importance for one node (NODE_STRIDE, 4)."""
    a, b, c = (np.asarray(node[i], np.float64) for i in range(3))
    two = bool(np.asarray(node[3:4], np.float32).view(np.int32)[0, 2])
    pc = 0.5 * (a[:3] + b[:3])
    dp = np.asarray(p, np.float64) - pc
    dd = float(dp @ dp)
    half = 0.5 * float(np.linalg.norm(b[:3] - a[:3]))
    d2 = max(dd, half)
    wi = dp / math.sqrt(dd) if dd > 0 else np.array([0.0, 0.0, 1.0])
    cos_w = float(c[:3] @ wi)
    if two:
        cos_w = abs(cos_w)
    sin_w = math.sqrt(max(0.0, 1 - cos_w * cos_w))
    cos_b = -1.0 if dd < half * half else math.sqrt(max(0.0, 1 - half * half / dd))
    sin_b = math.sqrt(max(0.0, 1 - cos_b * cos_b))
    cos_o = float(b[3])
    sin_o = math.sqrt(max(0.0, 1 - cos_o * cos_o))

    def csub(sa, ca, sb, cb):
        return 1.0 if ca > cb else ca * cb + sa * sb

    def ssub(sa, ca, sb, cb):
        return 0.0 if ca > cb else sa * cb - ca * sb

    cos_x, sin_x = csub(sin_w, cos_w, sin_o, cos_o), ssub(sin_w, cos_w, sin_o, cos_o)
    cos_p = csub(sin_x, cos_x, sin_b, cos_b)
    if cos_p <= float(c[3]):
        return 0.0
    imp = float(a[3]) * cos_p / d2
    if n is not None and np.any(np.asarray(n) != 0):
        ci = abs(float(wi @ np.asarray(n, np.float64)))
        imp *= csub(math.sqrt(max(0.0, 1 - ci * ci)), ci, sin_b, cos_b)
    return max(imp, 0.0)


# }}}


def tables(scene, use_tree: bool) -> dict:
    """The SCENE_PARAMS entries of the emitters (numpy arrays and counts): tri_emit, light_tris,
    light_cdf, n_lights, lights, env_data, env_cdf, n_analytic, n_infinite, light_nodes,
    light_bits, tri_light."""
    em = scene.tri_emission().astype(np.float64)
    area = scene.tri_areas()
    lum = luminance(em)
    tri_power = np.where(area > 0, area * np.maximum(lum, 0), 0)
    light_tris = np.flatnonzero(tri_power > 0).astype(np.int32)
    lights = ordered_lights(scene)
    recs, env_data, env_cdf, lpow = light_records(scene, lights)
    n_inf = sum(lt.is_infinite for lt in lights)
    tri_emit = np.zeros((len(scene.triangles), 4), np.float32)
    tri_emit[:, :3] = em
    power = np.concatenate([np.pi * tri_power[light_tris], lpow])
    total = power.sum()
    if total > 0:
        p = power / total
        cdf = np.cumsum(p)
        cdf[-1] = 1.0
        tri_emit[light_tris, 3] = p[: len(light_tris)] / area[light_tris]
    else:
        cdf = np.zeros(0)
    out = dict(
        tri_emit=tri_emit,
        light_tris=light_tris,
        light_cdf=cdf.astype(np.float32),
        n_lights=len(light_tris),
        lights=recs,
        env_data=env_data,
        env_cdf=env_cdf,
        n_analytic=len(lights),
        n_infinite=int(n_inf),
        light_nodes=np.zeros((NODE_STRIDE, 4), np.float32),
        light_bits=np.zeros(1, np.uint64),
        tri_light=np.zeros(1, np.int32),
    )
    if use_tree:
        B = emitter_bounds(scene, light_tris, lights)
        if len(B.phi):
            nodes, bits = build_tree(B)
            # bounds index -> emitter index (the infinite lights sit between triangles and the rest)
            nt = len(light_tris)
            ints = nodes.view(np.int32).reshape(-1, NODE_STRIDE, 4)
            leaf = ints[:, 3, 1] == 1
            ints[leaf, 3, 0] = np.where(ints[leaf, 3, 0] < nt, ints[leaf, 3, 0], ints[leaf, 3, 0] + n_inf)
            ebits = np.zeros(nt + len(lights), np.uint64)
            ebits[:nt] = bits[:nt]
            ebits[nt + n_inf :] = bits[nt:]
            out["light_nodes"], out["light_bits"] = nodes, ebits
        tri_light = np.full(len(scene.triangles), -1, np.int32)
        tri_light[light_tris] = np.arange(len(light_tris), dtype=np.int32)
        out["tri_light"] = tri_light
        # a triangle's pick probability depends on the shading point there; tri_emit.w > 0 still
        # marks the emitters
        tri_emit[light_tris, 3] = np.maximum(tri_emit[light_tris, 3], np.float32(1e-30))
    return out

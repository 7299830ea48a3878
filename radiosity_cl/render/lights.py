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
#: SAH buckets per axis of the tree build (pbrt-v4's BVHLightSampler uses 12)
BUCKETS = 12
MAX_DEPTH = 64  # bits of light_bits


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


def _merge(B: Bounds, idx) -> tuple:
    """(lo, hi, phi, w, cos_o, cos_e, two_sided) bounding the emitters idx: a cone about the
    power-weighted mean axis that holds every member's cone (not always the smallest, which pbrt
    builds pairwise; any bounding cone keeps the importance a bound)."""
    lo = B.lo[idx].min(0)
    hi = B.hi[idx].max(0)
    phi = float(B.phi[idx].sum())
    w = (B.w[idx] * np.maximum(B.phi[idx], 1e-30)[:, None]).sum(0)
    nw = np.linalg.norm(w)
    theta_o = np.arccos(np.clip(B.cos_o[idx], -1, 1))
    if nw < 1e-9:
        w, cos_o = np.array([0.0, 0.0, 1.0]), -1.0
    else:
        w = w / nw
        ang = np.arccos(np.clip(B.w[idx] @ w, -1, 1)) + theta_o
        t = float(ang.max())
        cos_o = -1.0 if t >= np.pi else math.cos(t)
    theta_e = float(np.arccos(np.clip(B.cos_e[idx], -1, 1)).max())
    return lo, hi, phi, w, cos_o, math.cos(theta_e), bool(B.two_sided[idx].any())


def _cost(m, dim_extent_ratio) -> float:
    """pbrt-v4's EvaluateCost: phi times the cone's solid-angle measure M_omega, times the box's
    surface area, times how elongated it is along the split axis (Kr)."""
    lo, hi, phi, _, cos_o, cos_e, _ = m
    theta_o, theta_e = math.acos(max(-1.0, min(1.0, cos_o))), math.acos(max(-1.0, min(1.0, cos_e)))
    theta_w = min(theta_o + theta_e, math.pi)
    sin_o = math.sqrt(max(0.0, 1 - cos_o * cos_o))
    m_omega = 2 * math.pi * (1 - cos_o) + math.pi / 2 * (
        2 * theta_w * sin_o - math.cos(theta_o - 2 * theta_w) - 2 * theta_o * sin_o + cos_o
    )
    d = hi - lo
    area = 2 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
    return phi * m_omega * dim_extent_ratio * area


def build_tree(B: Bounds):
    """(nodes float32 (n_nodes * NODE_STRIDE, 4), bits uint64 (n,)): pbrt-v4's BVHLightSampler
    build (SAH-like buckets under EvaluateCost, one emitter per leaf), depth first."""
    n = len(B.phi)
    nodes: list = []
    bits = np.zeros(n, np.uint64)
    centroid = 0.5 * (B.lo + B.hi)

    def new_node(m, leaf, child_or_light):
        nodes.append((m, leaf, child_or_light))
        return len(nodes) - 1

    # an explicit stack: (emitter indices, bit trail, depth, parent to patch as second child)
    stack = [(np.arange(n), 0, 0, -1)]
    while stack:
        idx, trail, depth, parent = stack.pop()
        m = _merge(B, idx)
        if parent >= 0:
            pm, pleaf, _ = nodes[parent]
            nodes[parent] = (pm, pleaf, len(nodes))
        if len(idx) == 1:
            new_node(m, True, int(idx[0]))
            bits[idx[0]] = trail
            continue
        split = _split(B, idx, centroid, m)
        if split is None or depth >= MAX_DEPTH - 1:
            order = np.argsort(centroid[idx, int(np.argmax(m[1] - m[0]))], kind="stable")
            half = len(idx) // 2
            left, right = idx[order[:half]], idx[order[half:]]
        else:
            left, right = split
        k = new_node(m, False, -1)
        # depth first: the first child is pushed last so that it is built next, right after k
        stack.append((right, trail | (1 << depth), depth + 1, k))
        stack.append((left, trail, depth + 1, -1))
    out = np.zeros((len(nodes) * NODE_STRIDE, 4), np.float32)
    ints = out.view(np.int32)
    for k, (m, leaf, child) in enumerate(nodes):
        lo, hi, phi, w, cos_o, cos_e, two = m
        out[k * NODE_STRIDE + 0] = [*lo, phi]
        out[k * NODE_STRIDE + 1] = [*hi, cos_o]
        out[k * NODE_STRIDE + 2] = [*w, cos_e]
        ints[k * NODE_STRIDE + 3] = [child, int(leaf), int(two), 0]
    return out, bits


def _union(ms) -> tuple:
    """Bounds of several merged groups (as _merge, from the groups' own bounds and cones)."""
    lo = np.min([m[0] for m in ms], axis=0)
    hi = np.max([m[1] for m in ms], axis=0)
    phis = np.array([m[2] for m in ms])
    ws = np.array([m[3] for m in ms])
    theta = np.arccos(np.clip([m[4] for m in ms], -1, 1))
    w = (ws * np.maximum(phis, 1e-30)[:, None]).sum(0)
    nw = np.linalg.norm(w)
    if nw < 1e-9:
        w, cos_o = np.array([0.0, 0.0, 1.0]), -1.0
    else:
        w = w / nw
        t = float((np.arccos(np.clip(ws @ w, -1, 1)) + theta).max())
        cos_o = -1.0 if t >= np.pi else math.cos(t)
    cos_e = float(min(m[5] for m in ms))
    return lo, hi, float(phis.sum()), w, cos_o, cos_e, any(m[6] for m in ms)


#: nodes with at most this many emitters are split at the median of the longest axis (no cost search)
SAH_MIN = 64


def _split(B, idx, centroid, m):
    """The cheapest of the bucket splits of idx over the three axes under EvaluateCost (bucket
    bounds merged per bucket, then unioned per side), or None."""
    if len(idx) <= SAH_MIN:
        return None
    cb_lo, cb_hi = centroid[idx].min(0), centroid[idx].max(0)
    ext = m[1] - m[0]
    best, best_cost = None, math.inf
    for dim in range(3):
        if cb_hi[dim] <= cb_lo[dim]:
            continue
        b = ((centroid[idx, dim] - cb_lo[dim]) / (cb_hi[dim] - cb_lo[dim]) * BUCKETS).astype(int)
        b = np.minimum(b, BUCKETS - 1)
        kr = float(ext.max() / ext[dim]) if ext[dim] > 0 else 1.0
        filled = [k for k in range(BUCKETS) if np.any(b == k)]
        merged = {k: _merge(B, idx[b == k]) for k in filled}
        for s in filled[1:]:
            left = [merged[k] for k in filled if k < s]
            right = [merged[k] for k in filled if k >= s]
            cost = _cost(_union(left), kr) + _cost(_union(right), kr)
            if cost < best_cost:
                best_cost, best = cost, (idx[b < s], idx[b >= s])
    return best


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

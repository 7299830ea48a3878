/* gather.cl — Reichert's per-pixel gather: the irradiance that every radiosity element sends
 * to a receiver point, E(x) = sum_j (B_j - E_j) F(x -> j) V(x, j).
 *
 * Why this shape:
 * - Pixels x elements is a dense product (65k pixels x 10k elements = 6.5e8 pairs), so the
 *   elements stream through local memory tile by tile (GATHER_TILE elements, structure of
 *   arrays) and each work-item (one receiver point) accumulates over the tile.
 * - PoCL does not vectorise a loop inside a work-item across work-items, so the SIMD comes from
 *   explicit vectors: the far-field point kernel cos*cos*A/(pi r^2) is evaluated for GATHER_W (16
 *   by default, or 8) elements at once.
 *   Written as a*b+c, never fma()/mad() (an out-of-line call on PoCL, ~10x slower).
 * - Near an element the point kernel is badly wrong (x0.05 / x1.67 beside a shared edge,
 *   shared/notes/numerics.md), so elements closer than near_factor*sqrt(A_j) use Lambert's
 *   polygon formula, clipped to the receiver's upper half-space (scalar, per lane). Beyond it
 *   the centroid rule is still biased high (second order in sqrt(A_j)/r), so with visibility
 *   rays the host passes near2 = inf (radiosity_cl/render/gather.py, NEAR_FACTOR_UNOCCLUDED).
 * - Sums over 2^18 elements in float32 lose ~2.4e-5 relative: each lane sums one tile (GATHER_TILE /
 *   GATHER_W terms) plainly, the lanes are summed pairwise, and the tile sums are added with Kahan compensation (no multiplies in the
 *   compensation, so FP contraction cannot fuse it away; gather_kahan_probe checks the built
 *   code keeps it). Never build this with -cl-fast-relaxed-math.
 * - Visibility (RCL_GATHER_VISIBILITY=1): S shadow rays per (point, element) pair with F > 0,
 *   to stratified uniform points on the element, Philox keyed by (seed, point, element,
 *   sample). V is the kernel-weighted visible fraction sum w_s v_s / sum w_s, w_s =
 *   cos*cos/r^2 at the sample (exact when V is constant over the element; consistent).
 *   A cluster element (many triangles of a fine mesh, radiosity_cl/geometry/elements.py) arrives
 *   as its triangles, each an element here with the cluster's W (render/gather.py build_leaves):
 *   its planar proxy rectangle is not where its light leaves from.
 *
 * With RCL_LIGHTCUT it also holds lightcut_gather: the same sum through an error-bounded cut of a
 * tree over the elements (kernels/lightcut.h, radiosity_cl/render/lightcut.py), what the renderer's
 * reichert method runs by default; its leaves use this file's Lambert formula and visible_fraction.
 *
 * Element tile layout (host: radiosity_cl/render/gather.py): tile t holds GATHER_FIELDS arrays
 * of GATHER_TILE floats, field-major (CX, CY, CZ, NX, NY, NZ, AREA, WR, WG, WB), W = B - E.
 * Padding elements have AREA = 0 and W = 0. elem_poly holds 4 float4 corners per element
 * (counter-clockwise seen from the front; a triangle repeats its 3rd corner).
 */

#if RCL_GATHER_VISIBILITY
#include "bvh.h"
#include <pyopencl-random123/philox.cl>
#endif

#ifndef GATHER_TILE
#define GATHER_TILE 256
#endif
#ifndef GATHER_W
#define GATHER_W 16                 /* elements evaluated at once (vector width): 8 or 16 */
#endif
#if GATHER_W == 16
#define floatW float16
#define intW int16
#elif GATHER_W == 8
#define floatW float8
#define intW int8
#else
#error "GATHER_W must be 8 or 16"
#endif
#define GATHER_FIELDS 10
#define GATHER_GROUPS (GATHER_TILE / GATHER_W)
#define FLD_CX 0
#define FLD_CY 1
#define FLD_CZ 2
#define FLD_NX 3
#define FLD_NY 4
#define FLD_NZ 5
#define FLD_AREA 6
#define FLD_WR 7
#define FLD_WG 8
#define FLD_WB 9

/* Kahan step: (sum, comp) += x, with comp the excess already added (true sum = sum - comp). */
#define KAHAN_ADD(sum, comp, x, T)      \
    do {                                \
        T y_ = (x) - (comp);            \
        T t_ = (sum) + y_;              \
        (comp) = (t_ - (sum)) - y_;     \
        (sum) = t_;                     \
    } while (0)

inline float hsum8(float8 v)
{
    float4 b = v.lo + v.hi;
    float2 c = b.lo + b.hi;
    return c.x + c.y;
}

inline float hsum16(float16 v) { return hsum8(v.lo + v.hi); }

#if GATHER_W == 16
#define hsumW hsum16
#else
#define hsumW hsum8
#endif

inline int any_lane(intW m)
{
#if GATHER_W == 16
    int8 a = m.lo | m.hi;
#else
    int8 a = m;
#endif
    int4 b = a.lo | a.hi;
    int2 c = b.lo | b.hi;
    return (c.x | c.y) != 0;
}

/* atan2(y, x) for y >= 0 (an angle in [0, pi]), Cephes atanf's reduction and polynomial (~2 ulp):
 * PoCL's atan2 is an out-of-line libm call that made the near field ~250x a far-field pair. */
inline float rcl_atan2_pos(float y, float x)
{
    float ax = fabs(x);
    bool swap = y > ax;
    float num = swap ? ax : y, den = swap ? y : ax;
    if (!(den > 0.0f))
        return 0.0f;
    float a = num / den;                /* in [0, 1] */
    float base = 0.0f;
    if (a > 0.41421356237309503f) {     /* tan(pi/8) */
        base = 0.78539816339744831f;
        a = (a - 1.0f) / (a + 1.0f);
    }
    float z = a * a;
    float r = base + ((((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z
                       - 3.33329491539e-1f) * z * a + a);
    if (swap)
        r = 1.57079632679489662f - r;
    if (x < 0.0f)
        r = 3.14159265358979324f - r;
    return r;
}

/* One edge (p -> q, relative to the receiver) of Lambert's sum: Theta (n . Gamma), Gamma the unit
 * normal of the plane through the receiver and the edge, positive for a front-facing
 * counter-clockwise polygon. Degenerate edges (repeated corner, clip duplicates) give 0. */
inline float lambert_edge(float3 p, float3 q, float3 n)
{
    float3 cr = cross(q, p);
    float len = sqrt(dot(cr, cr));
    return len > 0.0f ? rcl_atan2_pos(len, dot(p, q)) * (dot(n, cr) / len) : 0.0f;
}

/* pi * F(x -> polygon): Lambert's formula (1/2) sum_i Theta_i (n . Gamma_i) for the polygon
 * v0..v3 clipped to the half-space n.(p - x) >= 0. Zero when x is not in front of the
 * polygon's plane (one-sided elements; also the singular coplanar case, where the formula
 * would give +-1 for a receiver inside its own element). */
float lambert_polygon_pi(float3 x, float3 n, float3 v0, float3 v1, float3 v2, float3 v3,
                         float3 nj, float area)
{
    float3 a[4] = {v0 - x, v1 - x, v2 - x, v3 - x};
    /* front test against the plane, with a tolerance for a point lying on it (float32
     * hit points carry ~1e-7 relative error) */
    float s = -dot(nj, a[0]);
    float tol = 1e-5f * (sqrt(area) + sqrt(dot(a[0], a[0])));
    if (!(s > tol))
        return 0.0f;
    float h[4];
    for (int i = 0; i < 4; ++i)
        h[i] = dot(n, a[i]);
    if (h[0] < 0.0f && h[1] < 0.0f && h[2] < 0.0f && h[3] < 0.0f)
        return 0.0f;                         /* wholly below the horizon */
    if (h[0] >= 0.0f && h[1] >= 0.0f && h[2] >= 0.0f && h[3] >= 0.0f)   /* nothing to clip */
        return fmax(0.5f * (lambert_edge(a[0], a[1], n) + lambert_edge(a[1], a[2], n)
                            + lambert_edge(a[2], a[3], n) + lambert_edge(a[3], a[0], n)), 0.0f);
    /* Sutherland–Hodgman against h >= 0: a quad gives at most 5 vertices */
    float3 c[5];
    int m = 0;
    for (int i = 0; i < 4; ++i) {
        int j = (i + 1) & 3;
        bool in_i = h[i] >= 0.0f, in_j = h[j] >= 0.0f;
        if (in_i)
            c[m++] = a[i];
        if (in_i != in_j) {
            float t = h[i] / (h[i] - h[j]);
            c[m++] = a[i] + t * (a[j] - a[i]);
        }
    }
    float sum = 0.0f;
    for (int i = 0; i < m; ++i)
        sum += lambert_edge(c[i], c[(i + 1 == m) ? 0 : i + 1], n);
    return fmax(0.5f * sum, 0.0f);
}

#if RCL_GATHER_VISIBILITY
inline float philox_unit(uint r) { return (float)(r >> 8) * (1.0f / 16777216.0f); }

/* A uniform point on polygon v0..v3 from (u, v) uniform in [0, 1)^2: u picks the triangle (0,1,2)
 * or (0,2,3) by area (split: the first's share of the polygon's area), then is reused inside it.
 * The full gather's ray targets and the lightcut's representative points (lightcut.h lc_point_on). */
inline float3 polygon_point(float3 v0, float3 v1, float3 v2, float3 v3, float split, float u, float v)
{
    float3 p1, p2;
    if (u < split) {
        u = u / split;
        p1 = v1; p2 = v2;
    } else {
        u = (u - split) / (1.0f - split);
        p1 = v2; p2 = v3;
    }
    u = fmin(u, 1.0f);
    float su = sqrt(u);
    return (1.0f - su) * v0 + (su * (1.0f - v)) * p1 + (su * v) * p2;
}

/* Kernel-weighted visible fraction of element (v0..v3, nj) from x, by S shadow rays to
 * stratified uniform points on the element. */
float visible_fraction(BVH_PARAMS, float3 x, float3 n, float3 v0, float3 v1, float3 v2, float3 v3,
                       float3 nj, uint seed_lo, uint seed_hi, uint point, uint elem, int samples,
                       float time, int *rays)
{
    float a1 = length(cross(v1 - v0, v2 - v0));
    float a2 = length(cross(v2 - v0, v3 - v0));
    float split = a1 / (a1 + a2);
    float3 org = offset_ray(x, n);
    int m = (int)sqrt((float)samples);
    bool grid = m * m == samples;
    float wsum = 0.0f, vsum = 0.0f;
    for (int s = 0; s < samples; ++s) {
        philox4x32_ctr_t ctr = {{point, elem, (uint)s, 0x52434c47u}};
        philox4x32_key_t key = {{seed_lo, seed_hi}};
        philox4x32_ctr_t r = philox4x32(ctr, key);
        float u1 = philox_unit(r.v[0]), u2 = philox_unit(r.v[1]);
        float u, v;
        if (grid) {
            u = ((float)(s % m) + u1) / (float)m;
            v = ((float)(s / m) + u2) / (float)m;
        } else {
            u = ((float)s + u1) / (float)samples;
            v = u2;
        }
        float3 y = polygon_point(v0, v1, v2, v3, split, u, v);
        float3 d = y - x;
        float d2 = dot(d, d);
        float w = dot(n, d) * -dot(nj, d);
        if (!(dot(n, d) > 0.0f) || !(-dot(nj, d) > 0.0f) || !(d2 > 0.0f))
            continue;
        w = w / (d2 * d2);
        float3 tgt = offset_ray(y, nj);
        float3 dir = tgt - org;
        float dist = length(dir);
        dir = dir / dist;
        *rays += 1;
        bool occ = bvh_occluded(BVH_ARGS, org, dir, dist, time);
        wsum += w;
        if (!occ)
            vsum += w;
    }
    return wsum > 0.0f ? vsum / wsum : 1.0f;
}
#endif

#if RCL_LIGHTCUT
#include "lightcut.h"


/* A leaf's unoccluded term at (x, n) divided by Phi_leaf * W / mean|W|: F / A, F by Lambert's formula. */
inline float lc_leaf_g(LC_NODE_PARAMS, float3 x, float3 n, int r)
{
    return lambert_polygon_pi(x, n, leaf_poly[LC_C(r, 0)].xyz, leaf_poly[LC_C(r, 1)].xyz,
                              leaf_poly[LC_C(r, 2)].xyz, leaf_poly[LC_C(r, 3)].xyz, nodes_ax[LC_N(L + r)].xyz,
                              leaf_wp[LC_S(r)].w)
           * M_1_PI_F / leaf_wp[LC_S(r)].w;
}

/* A leaf's visible fraction from (x, n) by S rays keyed as the full gather keys them (so a cut down
 * to the leaves casts its rays); 1 without rays. */
inline float lc_leaf_v(BVH_PARAMS, LC_NODE_PARAMS, float3 x, float3 n, int r, uint seed_lo, uint seed_hi,
                       uint point, int samples, float time, int *rays)
{
    if (samples <= 0)
        return 1.0f;
    return visible_fraction(BVH_ARGS, x, n, leaf_poly[LC_C(r, 0)].xyz, leaf_poly[LC_C(r, 1)].xyz,
                            leaf_poly[LC_C(r, 2)].xyz, leaf_poly[LC_C(r, 3)].xyz, nodes_ax[LC_N(L + r)].xyz,
                            seed_lo, seed_hi, point, leaf_key[LC_S(r)], samples, time, rays);
}

/* The representative leaf of node k for Philox point key *point*: drawn by power (lc_sample_leaf),
 * and a uniform point *y on it. */
inline int lc_rep_point(LC_NODE_PARAMS, int k, uint seed_lo, uint seed_hi, uint point, float3 *y)
{
    philox4x32_key_t key = {{seed_lo, seed_hi}};
    philox4x32_ctr_t ctr = {{point, (uint)k, 1u, 0u}};
    int r = lc_sample_leaf(LC_NODE_ARGS, k, ctr, key);
    ctr.v[3] = 0xffffffffu;
    philox4x32_ctr_t u = philox4x32(ctr, key);
    *y = lc_point_on(leaf_poly[LC_C(r, 0)].xyz, leaf_poly[LC_C(r, 1)].xyz, leaf_poly[LC_C(r, 2)].xyz,
                     leaf_poly[LC_C(r, 3)].xyz, philox_unit(u.v[0]), philox_unit(u.v[1]));
    return r;
}

/* cos cos / (pi r^2) between (x, n) and point y of leaf r; 0 where either side faces away. */
inline float lc_point_g(LC_NODE_PARAMS, float3 x, float3 n, int r, float3 y)
{
    float3 nj = nodes_ax[LC_N(L + r)].xyz;
    float3 d = y - x;
    float d2 = dot(d, d);
    float cr = dot(n, d), ce = -dot(nj, d);
    if (!(cr > 0.0f) || !(ce > 0.0f) || !(d2 > 0.0f))
        return 0.0f;
    return cr * ce / (d2 * d2) * M_1_PI_F;
}

/* 1 if y on leaf r is visible from (x, n), by one shadow ray (1 without rays). */
inline float lc_point_v(BVH_PARAMS, LC_NODE_PARAMS, float3 x, float3 n, int r, float3 y, int samples,
                        float time, int *rays)
{
    if (samples <= 0)
        return 1.0f;
    float3 org = offset_ray(x, n);
    float3 dir = offset_ray(y, nodes_ax[LC_N(L + r)].xyz) - org;
    float dist = length(dir);
    *rays += 1;
    return bvh_occluded(BVH_ARGS, org, dir / dist, dist, time) ? 0.0f : 1.0f;
}

/* The cut entry of node c (src: the node whose representative it draws) at the group's first point. */
inline LcEntry lc_entry(BVH_PARAMS, LC_NODE_PARAMS, float3 x, float3 n, int c, int src, uint seed_lo,
                        uint seed_hi, uint point, int samples, float time, int *rays)
{
    LcEntry e;
    e.node = c;
    e.src = src;
    e.bound = 0.0f;
    e.gv = 0.0f;
    e.vis = 0.0f;
    e.g = 0.0f;
    if (c >= L) {
        e.rep = c - L;
        float g = lc_leaf_g(LC_NODE_ARGS, x, n, e.rep);
        e.g = fmax(g, 0.0f);
        if (g > 0.0f) {
            e.vis = lc_leaf_v(BVH_ARGS, LC_NODE_ARGS, x, n, e.rep, seed_lo, seed_hi, point, samples, time, rays);
            e.gv = g * e.vis;
        }
    } else {
        float3 y;
        e.rep = lc_rep_point(LC_NODE_ARGS, src, seed_lo, seed_hi, point, &y);
        float g = lc_point_g(LC_NODE_ARGS, x, n, e.rep, y);
        e.g = g;
        if (g > 0.0f) {
            e.vis = lc_point_v(BVH_ARGS, LC_NODE_ARGS, x, n, e.rep, y, samples, time, rays);
            e.gv = g * e.vis;
        }
    }
    return e;
}

/* Cut entry e's term at (x, n) as a one-point cut sums it. A cluster: a representative leaf r drawn by
 * power with a key of its own (the terms that chose the cut would carry its stopping rule's bias: a
 * high draw stops the refinement early), and r's term as the full gather computes it, Lambert's
 * formula times the visible fraction by r's own rays (Philox key: this point, r's key), scaled by
 * Phi_k / Phi_r. Unbiased (P(r) = Phi_r / Phi_k), in [0, bound] (F_r / A_r is a mean of the kernel
 * over r), and with the full gather's visibility samples: the cut's error against it is the
 * clusters' sampling error alone, which the stopping rule bounds. A leaf: the full gather's term,
 * taken from the entry where it was computed at this point (at_entry), else computed. Returns the
 * term's mean channel (the caller multiplies by leaf_wp[e->rep]: one a * b + c, as FP contraction
 * fuses it), *u its unoccluded part. */
inline float lc_own_term(BVH_PARAMS, LC_NODE_PARAMS, LcEntry *e, bool at_entry, float3 x, float3 n,
                         uint seed_lo, uint seed_hi, uint point, int samples, float time, int *rays, float *u)
{
    if (e->node < L) {
        philox4x32_key_t key = {{seed_lo, seed_hi}};
        philox4x32_ctr_t ctr = {{point ^ 0x80000000u, (uint)e->node, 1u, 0u}};
        e->rep = lc_sample_leaf(LC_NODE_ARGS, e->node, ctr, key);
    }
    if (e->node < L || !at_entry) {
        const float g = lc_leaf_g(LC_NODE_ARGS, x, n, e->rep);
        e->g = fmax(g, 0.0f);
        e->gv = g > 0.0f ? g * lc_leaf_v(BVH_ARGS, LC_NODE_ARGS, x, n, e->rep, seed_lo, seed_hi, point, samples,
                                         time, rays)
                         : 0.0f;
    }
    const float phi = nodes_lo[LC_N(e->node)].w;
    *u = phi * e->g;
    return phi * e->gv;
}

/* Node k's bound over the group: the largest of its points' bounds for a small group, else the bound
 * over the group's box and normal cone (gb). */
typedef struct {
    float3 lo, hi, ax;
    float ct;
} LcGroupBox;

inline float lc_group_bound(LC_NODE_PARAMS, const __global float4 *points, const __global float4 *normals,
                            int p0, int G, const LcGroupBox *gb, int k)
{
    float4 lo = nodes_lo[LC_N(k)], hi = nodes_hi[LC_N(k)], ax = nodes_ax[LC_N(k)];
    if (G > LC_POINTWISE)
        return lc_bound_box(gb->lo, gb->hi, gb->ax, gb->ct, lo, hi, ax);
    float b = 0.0f;
    for (int s = 0; s < G; ++s)
        b = fmax(b, lc_bound(points[LC_P(p0 + s)].xyz, normals[LC_P(p0 + s)].xyz, lo, hi, ax));
    return b;
}

/* Test access to the bounds (tests/render/test_reichert_lightcut.py): out[i] = lc_bound of node
 * node_ids[i] at points[i], normals[i]; out_box[i] = lc_bound_box of the same node for the box
 * (box_lo[i], box_hi[i]) and cone (normals[i], cos box_lo[i].w). */
__kernel void lightcut_bound_probe(LC_NODE_PARAMS, const __global float4 *points, const __global float4 *normals,
                                   const __global float4 *box_lo, const __global float4 *box_hi,
                                   const __global int *node_ids, const int n, __global float *out,
                                   __global float *out_box)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const int k = LC_N(node_ids[i]);
    out[i] = lc_bound(points[i].xyz, normals[i].xyz, nodes_lo[k], nodes_hi[k], nodes_ax[k]);
    out_box[i] = lc_bound_box(box_lo[i].xyz, box_hi[i].xyz, normals[i].xyz, box_lo[i].w, nodes_lo[k], nodes_hi[k],
                              nodes_ax[k]);
}

/* One work-item per group of receiver points (group_start[g] .. group_start[g + 1] - 1, at most
 * LC_MAX_GROUP; the samples of a block of pixels): one cut per group, found at its first point with
 * bounds that hold at all of its points (lightcut.h). Every point of the group then evaluates every
 * entry's unoccluded term itself (Lambert's formula for a leaf, the representative point of the
 * entry for a cluster: arithmetic, no rays) and shares its visibility where the group agrees, as
 * Walter et al.'s reconstruction cuts share it: an entry's visibility is tested at the first point
 * (during the traversal) and at a second point of the group ((i + rot) mod (G - 1) + 1, rot random
 * per group); where the two agree every other point takes it, where they differ every point casts
 * its own rays. So the rays of a pixel fall with its samples (two per entry per group instead of one
 * per entry per point) while each point keeps its own geometry. The errors of these shared terms
 * are not what the cut's bounds count, so the cut's error bound holds at the first point only; with
 * LC_POINT_TERMS every point sums the cut as a one-point cut does (its own rays) and a point that
 * fails the stop rule with its own bounds gets a cut of its own (a later pass), so it holds at
 * every point, at about a one-point cut's rays (benchmarks/README.md, Lightcut).
 * out[p].xyz = the gather at point p (as gather_visible's); stats[g] = (the group's cut size, shadow
 * rays, 1 if a cut hit LC_MAX_CUT, the group's cut's entries that are leaves). */
__kernel void lightcut_gather(BVH_PARAMS, LC_NODE_PARAMS,
                              const __global float4 *points,
                              const __global float4 *normals,
                              const __global int *group_start,
                              const int n_groups,
                              const float eps,             /* relative error threshold */
                              const float z,               /* 0, or the total error test's quantile */
                              const uint seed_lo, const uint seed_hi,
                              const int samples,           /* rays per leaf; 0: unoccluded */
                              const uint point_offset,     /* global index of points[0] (Philox key) */
                              const float time,            /* < 0: points[i].w */
                              __global float4 *out,
                              __global int4 *stats)
{
    const int g = get_global_id(0);
    if (g >= n_groups)
        return;
    const int q0 = group_start[LC_IX(g, n_groups, LC_ERR_LAUNCH)];
    const int GQ = min(group_start[LC_IX(g + 1, n_groups + 1, LC_ERR_LAUNCH)] - q0, LC_MAX_GROUP);
    LcHeap h;
#if LC_CHECK
    h.lc_err = lc_err;
#endif
    int rays = 0, capped = 0, cut_size = 0, n_leaf = 0;
    bool redo[LC_MAX_GROUP];                    /* LC_POINT_TERMS: the points that need a cut of their own */
    const int passes = LC_POINT_TERMS && GQ > 1 ? GQ : 0;
    /* pass -1: the group's cut; pass s >= 0 (LC_POINT_TERMS): point s's own cut, where it needs one */
    for (int pass = -1; pass < passes; ++pass) {
        if (pass >= 0 && !redo[LC_G(pass)])
            continue;
        const int p0 = pass < 0 ? q0 : q0 + pass;
        const int G = pass < 0 ? GQ : 1;
        const float3 x0 = points[LC_P(p0)].xyz, n0 = normals[LC_P(p0)].xyz;
        const float t0 = time >= 0.0f ? time : points[LC_P(p0)].w;
        const uint key0 = point_offset + (uint)p0;
        LcGroupBox gb;
        if (G > LC_POINTWISE) {                     /* the group's box and normal cone */
            float3 sn = (float3)(0.0f);
            gb.lo = gb.hi = x0;
            for (int s = 0; s < G; ++s) {
                float3 p = points[LC_P(p0 + s)].xyz;
                gb.lo = fmin(gb.lo, p);
                gb.hi = fmax(gb.hi, p);
                sn += normals[LC_P(p0 + s)].xyz;
            }
            float len = length(sn);
            gb.ax = len > 0.0f ? sn / len : n0;
            gb.ct = len > 0.0f ? 1.0f : -1.0f;
            for (int s = 0; s < G; ++s)
                gb.ct = fmin(gb.ct, dot(normals[LC_P(p0 + s)].xyz, gb.ax));
            /* widen by ~1e-3 rad for float32 rounding; a cone past 90 degrees bounds nothing usefully */
            gb.ct = gb.ct > 0.0f ? gb.ct * 0.9999995f - 1e-3f * sqrt(fmax(1.0f - gb.ct * gb.ct, 0.0f))
                                 : -1.0f;
        }
        h.size = 0;
        float total = 0.0f;
        if (nodes_lo[1].w > 0.0f) {                  /* the root: a cluster, or the only leaf (L = 1) */
            LcEntry e = lc_entry(BVH_ARGS, LC_NODE_ARGS, x0, n0, 1, 1, seed_lo, seed_hi, key0, samples, t0,
                                 &rays);
            if (L > 1)
                e.bound = lc_group_bound(LC_NODE_ARGS, points, normals, p0, G, &gb, 1);
            lc_push(&h, e);
            total += nodes_lo[LC_N(1)].w * e.gv;
        }
        /* Stop when every bound is below eps * total (Walter et al.) and, with z > 0, the cut's total error
         * is below it with probability ~P(|N(0,1)| < z): a term in [0, b] with mean mu has variance
         * <= mu b, mu estimated by the unoccluded term U, the terms independent:
         * z^2 sum b U <= (eps total)^2.
         * Only entries of positive bound are refined: a leaf's bound is 0 and it has no children. The
         * running total is a sum of terms >= 0 kept by adding and subtracting them, so its rounding can
         * leave it just below 0 where every remaining term is 0 (occluded): it is clamped, else
         * "0 > eps * total" would pop a leaf and read nodes 2k, 2k + 1 past the end of the tree. */
        float var = 0.0f;
        bool fresh = false;
        for (;;) {
            const float lim = eps * fmax(total, 0.0f);
            if (!(h.size > 0 && h.e[0].bound > 0.0f && (h.e[0].bound > lim || z * z * var > lim * lim))) {
                if (fresh)
                    break;
                /* the running sums keep what cancellation left of the early, far larger terms (a near
                 * cluster's bound and estimate are orders of magnitude above the final ones): the stop
                 * is decided on sums taken afresh over the cut */
                total = 0.0f;
                var = 0.0f;
                for (int i = 0; i < h.size; ++i) {
                    const LcEntry e = h.e[LC_H(i)];
                    const float phi = nodes_lo[LC_N(e.node)].w;
                    total += phi * e.gv;
                    var += e.bound < INFINITY ? e.bound * phi * e.g : 0.0f;
                }
                fresh = true;
                continue;
            }
            fresh = false;
            if (h.size + 1 > LC_MAX_CUT) {
                capped = 1;
                break;
            }
            const LcEntry top = h.e[0];
            total -= nodes_lo[LC_N(top.node)].w * top.gv;
            var -= top.bound < INFINITY ? top.bound * nodes_lo[LC_N(top.node)].w * top.g : 0.0f;
            h.size -= 1;
            if (h.size > 0) {
                h.e[0] = h.e[LC_H(h.size)];
                lc_sift_down(&h, 0);
            }
            for (int c = 2 * top.node; c <= 2 * top.node + 1; ++c) {
                const float phi = nodes_lo[LC_N(c)].w;
                if (!(phi > 0.0f))
                    continue;
                LcEntry e;
                if (c < L && lc_holds(c, L + top.rep)) {    /* keeps its parent's representative and ray */
                    e = top;
                    e.node = c;
                } else {
                    e = lc_entry(BVH_ARGS, LC_NODE_ARGS, x0, n0, c, c, seed_lo, seed_hi, key0, samples, t0,
                                 &rays);
                }
                e.bound = c < L ? lc_group_bound(LC_NODE_ARGS, points, normals, p0, G, &gb, c) : 0.0f;
                lc_push(&h, e);
                total += phi * e.gv;
                var += e.bound < INFINITY ? e.bound * phi * e.g : 0.0f;
            }
            var = fmax(var, 0.0f);
        }
        if (G == 1) {
            /* the clusters' terms afresh, the leaves' as computed (lc_own_term) */
            float3 sum = (float3)(0.0f);
            float u;
            for (int i = 0; i < h.size; ++i) {
                LcEntry e = h.e[LC_H(i)];
                sum += lc_own_term(BVH_ARGS, LC_NODE_ARGS, &e, true, x0, n0, seed_lo, seed_hi, key0, samples,
                                   t0, &rays, &u)
                       * leaf_wp[LC_S(e.rep)].xyz;
            }
            out[LC_P(p0)] = (float4)(sum, 0.0f);
        } else if (LC_POINT_TERMS) {
            /* every point of the group sums the shared cut's entries as a one-point cut does (its own
             * representatives and rays): the cut's error at each point is then its clusters' sampling
             * alone. The cut was chosen at the first point with the group's bounds; a point where the stop
             * rule fails with its own bounds, total and variance (the first point's total can be far above
             * its own: one lit, one in shadow) gets a cut of its own in a later pass */
            for (int s = 0; s < G; ++s) {
                const int p = p0 + s;
                const float3 x = points[LC_P(p)].xyz, n = normals[LC_P(p)].xyz;
                const float ts = time >= 0.0f ? time : points[LC_P(p)].w;
                const uint kp = point_offset + (uint)p;
                float3 sum = (float3)(0.0f);
                float tot = 0.0f, var_s = 0.0f, bmax = 0.0f;
                for (int i = 0; i < h.size; ++i) {
                    LcEntry e = h.e[LC_H(i)];
                    float u;
                    const float t = lc_own_term(BVH_ARGS, LC_NODE_ARGS, &e, s == 0, x, n, seed_lo, seed_hi,
                                                kp, samples, ts, &rays, &u);
                    sum += t * leaf_wp[LC_S(e.rep)].xyz;
                    tot += t;
                    if (e.node < L) {
                        const int k = LC_N(e.node);
                        const float b = lc_bound(x, n, nodes_lo[k], nodes_hi[k], nodes_ax[k]);
                        bmax = fmax(bmax, b);
                        var_s += b < INFINITY ? b * u : 0.0f;
                    }
                }
                const float lim = eps * fmax(tot, 0.0f);
                redo[LC_G(s)] = bmax > lim || z * z * var_s > lim * lim;
                out[LC_P(p)] = (float4)(sum, 0.0f);
            }
        } else {
            philox4x32_key_t key = {{seed_lo, seed_hi}};
            philox4x32_ctr_t ctr = {{key0, 0u, 3u, 0xfffffffeu}};
            const int rot = (int)(philox4x32(ctr, key).v[0] % (uint)(G - 1));
            /* an entry's unoccluded term at (x, n): Lambert's formula for a leaf nearer than LC_NEAR_FACTOR
             * sqrt(A) (its centroid cj), else cos cos / (pi r^2) to the entry's uniform random point y,
             * unbiased at any distance and a tenth of the cost */
    #define LC_TERM(x, n) (leaf && dot((x) - cj, (x) - cj) < far2 ? lc_leaf_g(LC_NODE_ARGS, x, n, e.rep) \
                                                                : lc_point_g(LC_NODE_ARGS, x, n, e.rep, y))
            float3 sum[LC_MAX_GROUP];
            for (int s = 0; s < G; ++s)
                sum[LC_G(s)] = (float3)(0.0f);
            for (int i = 0; i < h.size; ++i) {
                const LcEntry e = h.e[LC_H(i)];
                const bool leaf = e.node >= L;
                const float3 wv = nodes_lo[LC_N(e.node)].w * leaf_wp[LC_S(e.rep)].xyz;
                float3 y = (float3)(0.0f);
                /* a leaf: a uniform point on it */
                lc_rep_point(LC_NODE_ARGS, e.src, seed_lo, seed_hi, key0, &y);
                const float far2 = LC_NEAR_FACTOR * LC_NEAR_FACTOR * leaf_wp[LC_S(e.rep)].w;
                const float3 cj = leaf ? 0.5f * (nodes_lo[LC_N(e.node)].xyz + nodes_hi[LC_N(e.node)].xyz)
                                       : (float3)(0.0f);
                sum[LC_G(0)] += e.gv * wv;
                /* the second visibility test */
                const int sa = 1 + (i + rot) % (G - 1);
                const int pa = p0 + sa;
                const float3 xa = points[LC_P(pa)].xyz, na = normals[LC_P(pa)].xyz;
                const float ta = time >= 0.0f ? time : points[LC_P(pa)].w;
                const uint ka = point_offset + (uint)pa;
                float ga = LC_TERM(xa, na);
                float va = 1.0f;
                bool shared = false;
                if (ga > 0.0f) {
                    va = leaf ? lc_leaf_v(BVH_ARGS, LC_NODE_ARGS, xa, na, e.rep, seed_lo, seed_hi, ka,
                                          samples, ta, &rays)
                              : lc_point_v(BVH_ARGS, LC_NODE_ARGS, xa, na, e.rep, y, samples, ta, &rays);
                    sum[LC_G(sa)] += (ga * va) * wv;   /* its own test (before any sharing below) */
                    /* the first point's test counts only where its term was positive */
                    float g0 = e.gv > 0.0f ? 1.0f : LC_TERM(x0, n0);
                    shared = g0 > 0.0f && (e.vis == va) && (va == 0.0f || va == 1.0f);
                    /* a cluster whose whole contribution is within the cut's error threshold takes the two
                     * tests' mean where they differ: an error below half its bound */
                    if (!shared && !leaf && g0 > 0.0f && e.bound <= eps * total) {
                        shared = true;
                        va = 0.5f * (va + e.vis);
                    }
                }
                for (int s = 1; s < G; ++s) {
                    if (s == sa)
                        continue;
                    const int p = p0 + s;
                    const float3 x = points[LC_P(p)].xyz, n = normals[LC_P(p)].xyz;
                    float gs = LC_TERM(x, n);
                    if (!(gs > 0.0f))
                        continue;
                    float vs = va;
                    if (!shared) {
                        const float ts = time >= 0.0f ? time : points[LC_P(p)].w;
                        const uint kp = point_offset + (uint)p;
                        vs = leaf ? lc_leaf_v(BVH_ARGS, LC_NODE_ARGS, x, n, e.rep, seed_lo, seed_hi, kp,
                                              samples, ts, &rays)
                                  : lc_point_v(BVH_ARGS, LC_NODE_ARGS, x, n, e.rep, y, samples, ts, &rays);
                    }
                    sum[LC_G(s)] += (gs * vs) * wv;
                }
            }
            for (int s = 0; s < G; ++s)
                out[LC_P(p0 + s)] = (float4)(sum[LC_G(s)], 0.0f);
    #undef LC_TERM
        }
        if (pass < 0) {
            cut_size = h.size;
            for (int i = 0; i < h.size; ++i)
                n_leaf += h.e[LC_H(i)].node >= L;
        }
    }
    stats[LC_IX(g, n_groups, LC_ERR_LAUNCH)] = (int4)(cut_size, rays, capped, n_leaf);
}
#endif

/* One work-item per receiver point; work-groups share element tiles through local memory.
 * out[i].xyz = sum_j W_j F(x_i -> j) [V(x_i, j)]; .w = 0. */
__kernel void
#if RCL_GATHER_VISIBILITY
gather_visible(BVH_PARAMS,
#else
gather_unoccluded(
#endif
               const __global floatW *elem_soa,   /* n_tiles * GATHER_FIELDS * GATHER_GROUPS */
               const __global float4 *elem_poly,   /* 4 per element */
               const int n_tiles,
               const int n_elements,
               const __global float4 *points,
               const __global float4 *normals,
               const int n_points,
               const float near2,                  /* near_factor^2 */
#if RCL_GATHER_VISIBILITY
               const __global int *elem_ids,       /* element index in the solution (Philox key) */
               const uint seed_lo, const uint seed_hi,
               const int samples,
               const uint point_offset,            /* global index of points[0] (Philox key) */
               const float time,                   /* shutter time of the rays; < 0: points[i].w */
               __global int *ray_counts,           /* per point: shadow rays cast */
#endif
               __global float4 *out)
{
    __local floatW tile[GATHER_FIELDS * GATHER_GROUPS];
    __local const float *tile_f = (__local const float *)tile;

    const int gid = get_global_id(0);
    const bool live = gid < n_points;
    const float3 x = live ? points[gid].xyz : (float3)(0.0f);
    const float3 n = live ? normals[gid].xyz : (float3)(0.0f);
#if RCL_GATHER_VISIBILITY
    const float ray_time = time >= 0.0f ? time : (live ? points[gid].w : 0.0f);
#endif
    /* scalar Kahan sums over tiles: keeps only 3 vectors live in the inner loop (AVX2 has 16
     * registers; 9 float16 accumulators spilled and cost 1.4x) */
    float sum_r = 0.0f, sum_g = 0.0f, sum_b = 0.0f;
    float comp_r = 0.0f, comp_g = 0.0f, comp_b = 0.0f;
#if RCL_GATHER_VISIBILITY
    int rays = 0;
#endif

    for (int t = 0; t < n_tiles; ++t) {
        barrier(CLK_LOCAL_MEM_FENCE);
        event_t ev = async_work_group_copy(tile, elem_soa + (size_t)t * (GATHER_FIELDS * GATHER_GROUPS),
                                           GATHER_FIELDS * GATHER_GROUPS, 0);
        wait_group_events(1, &ev);
        floatW part_r = 0.0f, part_g = 0.0f, part_b = 0.0f;
        for (int g = 0; g < GATHER_GROUPS; ++g) {
            floatW dx = tile[FLD_CX * GATHER_GROUPS + g] - x.x;
            floatW dy = tile[FLD_CY * GATHER_GROUPS + g] - x.y;
            floatW dz = tile[FLD_CZ * GATHER_GROUPS + g] - x.z;
            floatW area = tile[FLD_AREA * GATHER_GROUPS + g];
            floatW d2 = dx * dx + dy * dy + dz * dz;
            floatW cos_r = n.x * dx + n.y * dy + n.z * dz;
            floatW cos_e = -(tile[FLD_NX * GATHER_GROUPS + g] * dx + tile[FLD_NY * GATHER_GROUPS + g] * dy
                              + tile[FLD_NZ * GATHER_GROUPS + g] * dz);
            /* near lanes that can contribute: receiver in front of the element by more than the
             * scalar path's tolerance (tol^2 <= 2e-10 (A + d2)), so coplanar neighbours (most
             * near elements) and elements behind the receiver never reach the scalar path */
            intW near = (d2 < near2 * area) & (cos_e > 0.0f) & (cos_e * cos_e > 2e-10f * (area + d2));
            intW far = d2 >= near2 * area;
            intW far_ok = (cos_r > 0.0f) & (cos_e > 0.0f) & far;
            /* vector ?: rather than select()/fmax()/any(): on this PoCL (znver3 target) 16-wide
             * builtin calls crash or hang the LLVM backend */
            floatW f = far_ok ? cos_r * cos_e * area / (d2 * d2) : (floatW)(0.0f);
#if RCL_GATHER_VISIBILITY
            const bool lanes = true;
#else
            const bool lanes = any_lane(near);
#endif
            if (lanes) {
                union { floatW v; float a[GATHER_W]; } fu;
                union { intW v; int a[GATHER_W]; } nu;
                fu.v = f;
                nu.v = near;
                float *fl = fu.a;
                const int *nl = nu.a;
                const int base = t * GATHER_TILE + g * GATHER_W;
                for (int k = 0; k < GATHER_W && base + k < n_elements; ++k) {
                    float fk = fl[k];
#if RCL_GATHER_VISIBILITY
                    if (!nl[k] && !(fk > 0.0f))   /* far lanes with F > 0 need their rays */
                        continue;
#else
                    if (!nl[k])
                        continue;
#endif
                    const int e = base + k;
                    const int li = g * GATHER_W + k;
                    float3 nj = (float3)(tile_f[FLD_NX * GATHER_TILE + li], tile_f[FLD_NY * GATHER_TILE + li],
                                         tile_f[FLD_NZ * GATHER_TILE + li]);
                    float3 v0 = elem_poly[4 * e].xyz, v1 = elem_poly[4 * e + 1].xyz;
                    float3 v2 = elem_poly[4 * e + 2].xyz, v3 = elem_poly[4 * e + 3].xyz;
                    if (nl[k])
                        fk = lambert_polygon_pi(x, n, v0, v1, v2, v3, nj, tile_f[FLD_AREA * GATHER_TILE + li]);
#if RCL_GATHER_VISIBILITY
                    if (fk > 0.0f && live && samples > 0)
                        fk *= visible_fraction(BVH_ARGS, x, n, v0, v1, v2, v3, nj, seed_lo, seed_hi,
                                               point_offset + (uint)gid, (uint)elem_ids[e], samples, ray_time,
                                               &rays);
#endif
                    fl[k] = fk;
                }
                f = fu.v;
            }
            part_r += f * tile[FLD_WR * GATHER_GROUPS + g];
            part_g += f * tile[FLD_WG * GATHER_GROUPS + g];
            part_b += f * tile[FLD_WB * GATHER_GROUPS + g];
        }
        KAHAN_ADD(sum_r, comp_r, hsumW(part_r), float);
        KAHAN_ADD(sum_g, comp_g, hsumW(part_g), float);
        KAHAN_ADD(sum_b, comp_b, hsumW(part_b), float);
    }
    if (live) {
        out[gid] = (float4)(sum_r - comp_r, sum_g - comp_g, sum_b - comp_b, 0.0f) * M_1_PI_F;
#if RCL_GATHER_VISIBILITY
        ray_counts[gid] = rays;
#endif
    }
}

#if !RCL_GATHER_VISIBILITY
/* Check that the compiler kept the Kahan compensation (built with the gather's options):
 * out[0] = 1 + n*tiny summed with KAHAN_ADD, out[1] the same summed naively (vectors);
 * out[2], out[3] the same in scalars. With tiny below
 * half an ulp of 1 the naive sum stays exactly 1. */
__kernel void gather_kahan_probe(const int n, const float tiny, __global float *out)
{
    floatW s = 1.0f, c = 0.0f, naive = 1.0f;       /* the vector form */
    float s1 = 1.0f, c1 = 0.0f, naive1 = 1.0f;     /* the scalar form the tile sums use */
    for (int i = 0; i < n; ++i) {
        KAHAN_ADD(s, c, (floatW)(tiny), floatW);
        naive += tiny;
        KAHAN_ADD(s1, c1, tiny, float);
        naive1 += tiny;
    }
    out[0] = (s - c).s0;
    out[1] = naive.s0;
    out[2] = s1 - c1;
    out[3] = naive1;
}
#endif

#if !RCL_GATHER_VISIBILITY
/* FMA peak probe for benchmarks/gather.py: GATHER_PEAK_CHAINS independent float16 chains of a*b+c
 * per work-item (the instruction shape of the gather's inner loop): 2 * 16 * chains * n flops a
 * work-item. The best chain count depends on the register file (AVX2: 4, AVX-512: 8). */
#ifndef GATHER_PEAK_CHAINS
#define GATHER_PEAK_CHAINS 4            /* 4 or 8 */
#endif
__kernel void gather_fma_peak(const int n, const float b, const float c, __global float *out)
{
    const float16 a = (float)get_global_id(0) * 1e-9f;
    float16 a0 = a, a1 = a + 0.1f, a2 = a + 0.2f, a3 = a + 0.3f;
#if GATHER_PEAK_CHAINS == 8
    float16 a4 = a + 0.4f, a5 = a + 0.5f, a6 = a + 0.6f, a7 = a + 0.7f;
#endif
    for (int i = 0; i < n; ++i) {
        a0 = a0 * b + c; a1 = a1 * b + c; a2 = a2 * b + c; a3 = a3 * b + c;
#if GATHER_PEAK_CHAINS == 8
        a4 = a4 * b + c; a5 = a5 * b + c; a6 = a6 * b + c; a7 = a7 * b + c;
#endif
    }
    float16 s = (a0 + a1) + (a2 + a3);
#if GATHER_PEAK_CHAINS == 8
    s += (a4 + a5) + (a6 + a7);
#endif
    out[get_global_id(0)] = hsum16(s);
}
#endif

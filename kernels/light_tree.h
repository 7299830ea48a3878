/* light_tree.h — choosing the emitter for a shadow ray: by power, or by a light tree that weighs each
 * emitter's contribution at the shading point (pbrt-v4's BVHLightSampler: Pharr, Jakob & Humphreys
 * 2023, sec. 12.6.3; Conty Estevez & Kulla 2018), over every emitter: area-light triangles, point
 * and spot lights; the infinite lights (directional, constant, envmap) are chosen beside the tree.
 *
 * Why: with many lights, some small and close to walls (the office), choosing by power sends most
 * shadow rays to lights that hardly reach the point; the tree's importance (power over a clamped
 * squared distance, times bounds on the emission cone's and the receiver's cosines) follows the
 * light that actually arrives. Only compiled where the scene needs it (RCL_LIGHT_TREE for many
 * finite emitters, RCL_HAS_LIGHTS for non-area lights); elsewhere render.cl's power CDF over
 * emitter triangles is used as it is.
 *
 * Included by render.cl after its emitters section (it uses tri_vertices, sample_light_tri,
 * light_pdf_tri). Emitter index e: e < n_lights the area triangle light_tris[e], else the non-area
 * light e - n_lights of `lights` (lights.h; the n_infinite infinite ones first).
 * Without the tree, light_cdf holds the power CDF over all n_lights + n_analytic emitters and
 * tri_emit.w the triangles' pick probability per area. With it:
 *   light_nodes: LIGHT_NODE_STRIDE float4 per node, depth first (a node's first child follows it):
 *     n0 bounds min, w: power phi; n1 bounds max, w: cos(theta_o); n2 cone axis w, w: cos(theta_e);
 *     n3 as_int: (second child or emitter index at a leaf, is_leaf, two_sided, 0)
 *   light_bits[e]: the path from the root to e's leaf, bit k = 1 for the second child at depth k
 *   tri_light[t]: the emitter index of triangle t (-1 if it does not emit)
 * (packed by radiosity_cl/render/lights.py, which also holds the numpy reference of importance).
 */
#ifndef RCL_LIGHT_TREE_H
#define RCL_LIGHT_TREE_H

#include "lights.h"

#if defined(RCL_HAS_LIGHTS) || defined(RCL_LIGHT_TREE)
#define RCL_UNIFIED_LIGHTS 1
#endif

#ifdef RCL_UNIFIED_LIGHTS

#ifdef RCL_LIGHT_TREE

#define LNODE(k, j) light_nodes[(size_t)(k) * LIGHT_NODE_STRIDE + (j)]

inline float cos_sub_clamped(float sin_a, float cos_a, float sin_b, float cos_b)
{
    if (cos_a > cos_b) return 1.0f;
    return cos_a * cos_b + sin_a * sin_b;
}

inline float sin_sub_clamped(float sin_a, float cos_a, float sin_b, float cos_b)
{
    if (cos_a > cos_b) return 0.0f;
    return sin_a * cos_b - cos_a * sin_b;
}

/* pbrt-v4's LightBounds::Importance of node k at point p with normal n (n = 0: no receiver term) */
inline float light_node_importance(global const float4* light_nodes, int k, float3 p, float3 n)
{
    float4 a = LNODE(k, 0), b = LNODE(k, 1), c = LNODE(k, 2);
    int two_sided = as_int(LNODE(k, 3).z);
    float3 pc = 0.5f * (a.xyz + b.xyz);
    float3 dp = p - pc;
    float d2 = dot(dp, dp);
    float half_diag = 0.5f * length(b.xyz - a.xyz);
    d2 = fmax(d2, half_diag);
    float3 wi = d2 > 0.0f && dot(dp, dp) > 0.0f ? normalize(dp) : (float3)(0.0f, 0.0f, 1.0f);
    float cos_w = dot(c.xyz, wi);
    if (two_sided) cos_w = fabs(cos_w);
    float sin_w = sqrt(fmax(0.0f, 1.0f - cos_w * cos_w));
    /* the cone of directions the bounds subtend from p (their bounding sphere) */
    float r2 = half_diag * half_diag;
    float dd = dot(dp, dp);
    float cos_b = dd < r2 ? -1.0f : sqrt(fmax(0.0f, 1.0f - r2 / dd));
    float sin_b = sqrt(fmax(0.0f, 1.0f - cos_b * cos_b));
    float cos_o = b.w;
    float sin_o = sqrt(fmax(0.0f, 1.0f - cos_o * cos_o));
    float cos_x = cos_sub_clamped(sin_w, cos_w, sin_o, cos_o);
    float sin_x = sin_sub_clamped(sin_w, cos_w, sin_o, cos_o);
    float cos_p = cos_sub_clamped(sin_x, cos_x, sin_b, cos_b);
    if (cos_p <= c.w) return 0.0f;
    float imp = a.w * cos_p / d2;
    if (n.x != 0.0f || n.y != 0.0f || n.z != 0.0f) {
        float cos_i = fabs(dot(wi, n));
        float sin_i = sqrt(fmax(0.0f, 1.0f - cos_i * cos_i));
        imp *= cos_sub_clamped(sin_i, cos_i, sin_b, cos_b);
    }
    return fmax(imp, 0.0f);
}

/* The one descent of the tree that both choosing an emitter and its probability go through, so
 * that the probability MIS weighs a BSDF-sampled hit with is the one its shadow rays were chosen
 * with (the same importance calls on the same (p, n), the same products). At each inner node the
 * second child is taken with probability c1 / (c0 + c1) of the children's importance at (p, n):
 * where u >= c0 / (c0 + c1) when choosing (u rescaled into the chosen interval), where the next
 * bit of `bits` (light_bits[e]) is set when evaluating e's probability. Returns the leaf's emitter
 * index and *pmf its probability; -1 and 0 where no emitter has importance there. */
inline int tree_descend(global const float4* light_nodes, float3 p, float3 n, bool choose, float u,
                        ulong bits, float* pmf)
{
    int k = 0;
    float q = 1.0f;
    *pmf = 0.0f;
    for (int depth = 0; depth < 64; ++depth) {
        int4 info = as_int4(LNODE(k, 3));
        if (info.y) {
            if (k > 0 || light_node_importance(light_nodes, k, p, n) > 0.0f) {
                *pmf = q;
                return info.x;
            }
            return -1;
        }
        float c0 = light_node_importance(light_nodes, k + 1, p, n);
        float c1 = light_node_importance(light_nodes, info.x, p, n);
        float sum = c0 + c1;
        if (!(sum > 0.0f)) return -1;
        float p0 = c0 / sum;
        bool second;
        if (choose) {
            second = !(u < p0);
            u = second ? (u - p0) / (1.0f - p0) : u / p0;
            u = fmin(u, 0x1.fffffep-1f);
        } else {
            second = (bits & 1UL) != 0;
            bits >>= 1;
        }
        q *= second ? c1 / sum : c0 / sum;
        k = second ? info.x : k + 1;
    }
    return -1;
}

/* A finite emitter by descending the tree with u; *pmf its probability (tree part only); -1 none. */
inline int tree_pick(global const float4* light_nodes, float3 p, float3 n, float u, float* pmf)
{
    return tree_descend(light_nodes, p, n, true, u, 0UL, pmf);
}

/* The probability with which tree_pick chooses emitter e at (p, n) (tree part only). */
inline float tree_pmf(global const float4* light_nodes, global const ulong* light_bits, int e, float3 p,
                      float3 n)
{
    float q;
    int leaf = tree_descend(light_nodes, p, n, false, 0.0f, light_bits[e], &q);
    return leaf == e ? q : 0.0f;
}

#endif

/* the rest needs render.cl's scene (SCENE_PARAMS, tri_vertices, sample_light_tri, ...); the tree
 * alone is compiled by kernels/light_tree_probe.cl for the tests */
#ifndef RCL_LIGHT_TREE_ALONE

/* probability of choosing the infinite lights as a group */
inline float infinite_share(int n_finite, int n_infinite)
{
    return (float)n_infinite / (float)(n_infinite + (n_finite > 0 ? 1 : 0));
}

/* Choose an emitter for a shadow ray from (p, n) with u; *pmf its probability; -1: none. */
inline int emitter_pick(SCENE_PARAMS, float3 p, float3 n, float u, float* pmf)
{
    *pmf = 0.0f;
#ifdef RCL_LIGHT_TREE
    int n_finite = n_lights + n_analytic - n_infinite;
    float p_inf = infinite_share(n_finite, n_infinite);
    if (u < p_inf) {
        int i = min((int)(u / p_inf * (float)n_infinite), n_infinite - 1);
        *pmf = p_inf / (float)n_infinite;
        return n_lights + i;
    }
    if (n_finite <= 0) return -1;
    float q;
    int e = tree_pick(light_nodes, p, n, fmin((u - p_inf) / (1.0f - p_inf), 0x1.fffffep-1f), &q);
    *pmf = (1.0f - p_inf) * q;
    return e;
#else
    int count = n_lights + n_analytic;
    if (count <= 0) return -1;
    int lo = 0, hi = count - 1;
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (light_cdf[mid] > u) hi = mid; else lo = mid + 1;
    }
    *pmf = light_cdf[lo] - (lo > 0 ? light_cdf[lo - 1] : 0.0f);
    return lo;
#endif
}

/* The probability that emitter_pick chooses emitter e from (p, n). */
inline float emitter_pmf(SCENE_PARAMS, int e, float3 p, float3 n)
{
#ifdef RCL_LIGHT_TREE
    int n_finite = n_lights + n_analytic - n_infinite;
    float p_inf = infinite_share(n_finite, n_infinite);
    if (e >= n_lights && e < n_lights + n_infinite) return p_inf / (float)n_infinite;
    return (1.0f - p_inf) * tree_pmf(light_nodes, light_bits, e, p, n);
#else
    return light_cdf[e] - (e > 0 ? light_cdf[e - 1] : 0.0f);
#endif
}

/* Emitter sampling for the direct-light stage: an emitter by emitter_pick, then a point or
 * direction on it. Returns what arrives (see sample_light_tri and sample_analytic); *pdf the
 * solid-angle pdf times the pick probability (for delta lights the pick probability alone, and
 * *delta set); *light_tri the area triangle or -1. */
inline float3 sample_emitter(SCENE_PARAMS, float3 x, float3 n, float u0, float2 u, float time, float3* wo,
                             float* dist, float* pdf, float3* lp, float3* ln, int* light_tri, bool* delta)
{
    *pdf = 0.0f;
    *light_tri = -1;
    *delta = false;
    float pmf;
    int e = emitter_pick(SCENE_ARGS, x, n, u0, &pmf);
    if (e < 0 || !(pmf > 0.0f)) return (float3)(0.0f);
    if (e < n_lights) {
        int tri = light_tris[e];
        float3 a, b, c;
        tri_vertices(SCENE_ARGS, tri, time, &a, &b, &c);
        float area = 0.5f * length(cross(b - a, c - a));
#ifdef RCL_LIGHT_TREE
        float pick_per_area = pmf / area;
#else
        float pick_per_area = tri_emit[tri].w;
#endif
        return sample_light_tri(SCENE_ARGS, tri, pick_per_area, x, u, time, wo, dist, pdf, lp, ln, light_tri);
    }
    int i = e - n_lights;
    float lpdf;
    float3 le = sample_analytic(LIGHT_ARGS, i, x, u, wo, &lpdf, lp, ln);
    if (!(lpdf > 0.0f)) return (float3)(0.0f);
    *delta = light_is_delta(light_type(LIGHT_ARGS, i));
    *pdf = pmf * lpdf;
    *dist = length(*lp - x);
    return le;
}

/* Solid-angle pdf with which sample_emitter would have produced the point s of an emitter
 * triangle from x (normal n there). */
inline float emitter_pdf(SCENE_PARAMS, const Surf* s, float3 x, float3 n, float time)
{
#ifdef RCL_LIGHT_TREE
    int e = tri_light[s->prim];
    if (e < 0) return 0.0f;
    float3 a, b, c;
    tri_vertices(SCENE_ARGS, s->prim, time, &a, &b, &c);
    float area = 0.5f * length(cross(b - a, c - a));
    return light_pdf_tri(SCENE_ARGS, s, x, time, emitter_pmf(SCENE_ARGS, e, x, n) / area);
#else
    return light_pdf_tri(SCENE_ARGS, s, x, time, tri_emit[s->prim].w);
#endif
}

/* Light of the infinite lights along a ray leaving the scene in direction d, each MIS-weighted
 * (power heuristic) against the shadow rays (nl of them, from (x, n)) unless w_bsdf_pdf <= 0 (the
 * ray left a delta lobe or the camera: weight 1). */
inline float3 escaped_light(SCENE_PARAMS, float3 d, float3 x, float3 n, float bsdf_pdf_, int nl)
{
    float3 L = (float3)(0.0f);
    for (int i = 0; i < n_infinite; ++i) {
        float pdf;
        float3 le = light_escaped(LIGHT_ARGS, i, d, &pdf);
        if (!(le.x > 0.0f || le.y > 0.0f || le.z > 0.0f)) continue;
        float w = 1.0f;
        if (bsdf_pdf_ > 0.0f)
            w = mis_power(bsdf_pdf_, (float)nl * emitter_pmf(SCENE_ARGS, n_lights + i, x, n) * pdf);
        L += le * w;
    }
    return L;
}

#endif /* RCL_LIGHT_TREE_ALONE */

#else

/* power sampling of emitter triangles (render.cl's sample_light, light_pdf) */
inline float3 sample_emitter(SCENE_PARAMS, float3 x, float3 n, float u0, float2 u, float time, float3* wo,
                             float* dist, float* pdf, float3* lp, float3* ln, int* light_tri, bool* delta)
{
    *delta = false;
    return sample_light(SCENE_ARGS, x, u0, u, time, wo, dist, pdf, lp, ln, light_tri);
}

inline float emitter_pdf(SCENE_PARAMS, const Surf* s, float3 x, float3 n, float time)
{
    return light_pdf(SCENE_ARGS, s, x, time);
}

#endif

#endif

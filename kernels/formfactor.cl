/* formfactor.cl — Monte Carlo form-factor rays: one work-item per (element, ray).
 *
 * Why: F_ij is estimated as (rays from i that deposit on j) / K with K rays per element, from
 * stratified origins over the WHOLE element (not its centroid: adjacent elements would be badly
 * wrong) in cosine-distributed directions. Randomness is Philox keyed by (seed, element) with
 * the ray index as counter, so a ray does not depend on the launch size or device split.
 * Each work-item writes the ids of the elements its ray deposits on (or a code) into its own
 * slots: integer outputs, no atomics, so the host's count assembly is deterministic; where no
 * material has a non-diffuse lobe (one slot), row sums are exactly K.
 *
 * Launched over a 2-D range (rays padded to a fixed work-group size x elements), which spares
 * two integer divisions per ray; the fixed work-group size matters because PoCL compiles a
 * work-group function per local size (letting it pick one per launch size recompiles, ~0.5 s).
 *
 * Ray origins: stratified points strictly inside the element, moved off it along its normal only
 * (ff_spawn; not offset_ray, whose per-coordinate ulp steps slide origins sideways on rotated
 * surfaces, see issue 7).
 *
 * Where a ray lands (element_hit.h, shared with stochastic.cl): traced against the scene's own BVH,
 * the element found from the source triangle and barycentrics, and continued through non-diffuse
 * surfaces (extended form factors). Output codes: see formfactor_trace. Back elements
 * (ff_enormal[e].w < 0) shoot from the flipped normal.
 *
 * Element kinds: quad (corners.w >= 0 in the kernel's copy of the corners, which the host sets to
 * -1 for every non-quad element; parallelogram c0 + s (c1 - c0) + t (c3 - c0)), triangle
 * (one refined triangle; square-to-triangle warp keeps the strata), cluster (several triangles:
 * 1-D strata over the cumulative area, the remainder reused for the point in the triangle).
 */
#include "element_hit.h"

#define FF_PARAMS \
    global const float4* ff_verts, global const int4* ff_corners, global const float4* ff_enormal, \
    global const int* ff_elem_tri_start, global const int* ff_elem_tris, global const float* ff_tri_cdf, \
    global const int4* ff_tris, global const float4* ff_tri_normal
#define FF_ARGS ff_verts, ff_corners, ff_enormal, ff_elem_tri_start, ff_elem_tris, ff_tri_cdf, ff_tris, ff_tri_normal

inline float ff_u01(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }
/* in (0, 1): the cell centre of a 2^-24 grid, so a stratified sample never lies on the element's edge */
inline float ff_u01_open(uint x) { return ((float)(x >> 8) + 0.5f) * (1.0f / 16777216.0f); }

/* Spawn point of a form-factor ray: p moved off its surface ALONG THE NORMAL n ONLY.
 * offset_ray (Waechter-Binder, intersect.h) steps each coordinate by ulps of that coordinate, so
 * on a rotated surface it also slides the origin along the surface by up to ~1.5e-5 |p|, which
 * pushes origins of thin elements off their element (under a neighbour). Here the step is
 * d = max(2^-16, 256 ulp(max_i |p_i|)) along n: at least the Waechter-Binder magnitude (so
 * self-hits stay impossible: d exceeds the rounding of p and of the plane test by >100x) and
 * exactly perpendicular to the element up to the rounding of p + d n (an ulp of p). */
inline float3 ff_spawn(float3 p, float3 n)
{
    const float m = fmax(fmax(fabs(p.x), fabs(p.y)), fabs(p.z));
    const float d = fmax(1.0f / 65536.0f, m * (256.0f / 8388608.0f));
    return p + d * n;
}

/* (cos 2 pi u, sin 2 pi u) for u in [0, 1) without libm: quadrant reduction, degree-9/10 Taylor
 * polynomials on [-pi/4, pi/4] (abs. error ~1.4e-7), then a rotation by (q + 1/2) pi/2. PoCL's
 * sin/cos are out-of-line calls, measured ~5x slower than this (and they dominated ray setup). */
inline float2 ff_cos_sin_2pi(float u)
{
    const float x = u * 4.0f;
    const float qf = floor(x);
    const int q = (int)qf;
    const float a = (x - qf - 0.5f) * 1.5707963267948966f;
    const float a2 = a * a;
    const float s = a * (1.0f + a2 * (-1.6666666667e-1f + a2 * (8.3333333333e-3f + a2 * (-1.9841269841e-4f
                                                                                    + a2 * 2.7557319224e-6f))));
    const float c = 1.0f + a2 * (-0.5f + a2 * (4.1666666667e-2f + a2 * (-1.3888888889e-3f + a2 * 2.4801587302e-5f)));
    float2 r = (float2)(c - s, s + c) * 0.70710678118654752f;    /* angle pi/4 + a */
    if (q & 1) r = (float2)(-r.y, r.x);                           /* + pi/2 */
    if (q & 2) r = -r;                                            /* + pi */
    return r;
}

/* The ray r of element e: origin on the element (already offset off the surface), direction,
 * and the geometric normal of the point's triangle. */
inline void ff_make_ray(FF_PARAMS, int e, int r, int K, int strata, uint seed,
                        float3* org, float3* dir)
{
    philox4x32_key_t key = {{seed, (uint)e}};
    philox4x32_ctr_t ctr = {{(uint)r, 0x46464652u, 0u, 0u}};
    philox4x32_ctr_t x = philox4x32(ctr, key);
    float u0 = ff_u01_open(x.v[0]), u1 = ff_u01_open(x.v[1]), u2 = ff_u01(x.v[2]), u3 = ff_u01(x.v[3]);
    float sx, sy;
    if (r < strata * strata) {
        /* r / strata without an integer division: r + 0.5 is >= 0.5 away from a multiple of
         * strata, far more than the rounding of the product (r < 2^24) */
        const float inv = 1.0f / (float)strata;
        const int iy = (int)(((float)r + 0.5f) * inv);
        const int ix = r - iy * strata;
        sx = ((float)ix + u0) * inv;
        sy = ((float)iy + u1) * inv;
    } else {
        sx = u0; sy = u1;
    }
    const int4 c = ff_corners[e];
    float3 p, n;
    if (c.w >= 0) {
        const float3 p0 = ff_verts[c.x].xyz, p1 = ff_verts[c.y].xyz, p3 = ff_verts[c.w].xyz;
        p = p0 + sx * (p1 - p0) + sy * (p3 - p0);
        n = ff_enormal[e].xyz;
    } else {
        const int s = ff_elem_tri_start[e], end = ff_elem_tri_start[e + 1];
        int t = s;
        if (end - s > 1) {
            /* cluster: 1-D strata over cumulative triangle area */
            const float u = ((float)r + u0) / (float)K;
            int lo = s, hi = end - 1;                 /* first k with cdf[k] > u */
            while (lo < hi) {
                const int mid = (lo + hi) >> 1;
                if (ff_tri_cdf[mid] > u) hi = mid; else lo = mid + 1;
            }
            t = lo;
            const float prev = t > s ? ff_tri_cdf[t - 1] : 0.0f;
            const float w = ff_tri_cdf[t] - prev;
            sx = w > 0.0f ? clamp((u - prev) / w, 0.0f, 0x1.fffffep-1f) : u0;
            sy = u1;
        }
        const int tri = ff_elem_tris[t];
        const int4 v = ff_tris[tri];
        const float3 a = ff_verts[v.x].xyz, b = ff_verts[v.y].xyz, cc = ff_verts[v.z].xyz;
        const float su = sqrt(sx);
        p = a * (1.0f - su) + b * (su * (1.0f - sy)) + cc * (su * sy);
        n = ff_tri_normal[tri].xyz;
        if (ff_enormal[e].w < 0.0f) n = -n;       /* the back element of a two-sided surface */
    }
    /* cosine-distributed direction about n (Duff et al. 2017 orthonormal basis) */
    const float sgn = n.z >= 0.0f ? 1.0f : -1.0f;
    const float ia = -1.0f / (sgn + n.z);
    const float bb = n.x * n.y * ia;
    const float3 tx = (float3)(1.0f + sgn * n.x * n.x * ia, sgn * bb, -sgn * n.x);
    const float3 ty = (float3)(bb, sgn + n.y * n.y * ia, -n.y);
    const float rr = sqrt(u2);
    const float2 cs = ff_cos_sin_2pi(u3);
    const float cz = sqrt(fmax(0.0f, 1.0f - u2));
    *dir = normalize(tx * (rr * cs.x) + ty * (rr * cs.y) + n * cz);
    *org = ff_spawn(p, n);
}

/* The work-item's ray (both kernels below): a 2-D range, dimension 0 = ray (padded to the
 * work-group size), dimension 1 = element; gid = its slot in the output. Returns from the kernel
 * for the padding work-items. */
#define FF_RAY_OF_WORK_ITEM(org, dir, gid)                                                          \
    const int r = get_global_id(0);                                                             \
    const int le = get_global_id(1);                                                            \
    if (r >= rays_per_element || le >= n_elements) return;                                      \
    const int gid = le * rays_per_element + r;                                                  \
    float3 org, dir;                                                                            \
    ff_make_ray(FF_ARGS, first_element + le, r, rays_per_element, strata, seed, &org, &dir)

/* Deposits recorded per ray, at most (the host's formfactors.SLOTS; `slots` is 1 for scenes
 * without non-diffuse materials): the first, and those its chain through
 * non-diffuse surfaces makes at later surfaces with a diffuse lobe (element_hit.h); a chain with
 * more deposits than this is cut (each later one needs a glossy-plastic bounce that Russian
 * roulette keeps with its Fresnel weight, a few percent). */
#define FF_SLOTS 3
/* flag of a deposit reached by way of a non-diffuse scattering (element_hit.h, st->ext_d) */
#define FF_EXT 0x40000000

/* Trace the rays of elements [first_element, first_element + n_elements); target[(le * K + r) *
 * slots + s] gets the s-th deposit of ray r of element first_element + le: slot 0 the hit code
 * (j, -1 escaped, <= -2 absorbed), later slots j or -1 (none); deposits after a non-diffuse
 * scattering carry FF_EXT. The chain's numbers are the ray's Philox stream (key (seed, element),
 * counter (r, 'FFFR', 0, 16 + scattering)): grey mode, every deposit counts 1. */
kernel void formfactor_trace(BVH_PARAMS, FF_PARAMS, EH_PARAMS, global const int* ff_tri_element,
                             global const int* ff_tri_element_back,
                             const int first_element, const int rays_per_element, const int strata,
                             const uint seed, const int n_elements, const int slots, global int* target)
{
    FF_RAY_OF_WORK_ITEM(org, dir, gid);
    philox4x32_key_t key = {{seed, (uint)(first_element + le)}};
    philox4x32_ctr_t ctr = {{(uint)r, 0x46464652u, 0u, 0u}};
    EhRay st = eh_start(org, dir, key, ctr);
    global int* out = target + (size_t)gid * slots;
    int code = eh_next(BVH_ARGS, EH_ARGS, ff_tri_element, ff_tri_element_back, ff_tri_normal, &st, 1);
    out[0] = code >= 0 && st.ext_d ? (code | FF_EXT) : code;
    for (int s = 1; s < slots; ++s) {
        code = st.alive ? eh_next(BVH_ARGS, EH_ARGS, ff_tri_element, ff_tri_element_back, ff_tri_normal, &st, 1)
                        : -1;
        out[s] = code >= 0 ? (code | FF_EXT) : -1;
    }
}

/* The refined triangle of each (source triangle, u, v) (tests of the lookup). */
kernel void element_hit_locate(EH_PARAMS, global const int* prim, global const float2* uv, const int n,
                               global int* out)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    out[i] = eh_refined_tri(EH_ARGS, prim[i], uv[i].x, uv[i].y);
}

/* The same rays, written out (benchmarks against other tracers, tests of the distribution). */
kernel void formfactor_rays(FF_PARAMS, const int first_element, const int rays_per_element, const int strata,
                            const uint seed, const int n_elements, global float4* org_out, global float4* dir_out)
{
    FF_RAY_OF_WORK_ITEM(org, dir, gid);
    org_out[gid] = (float4)(org, 0.0f);
    dir_out[gid] = (float4)(dir, 0.0f);
}

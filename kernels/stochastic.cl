/* stochastic.cl — one stochastic Jacobi shot: rays from elements chosen by their power to shoot.
 *
 * Why: stochastic Jacobi radiosity (Neumann et al. 1994; Bekaert 1999; Dutre, Bekaert, Bala 2006,
 * ch. 6.3) needs no form factor: each iteration shoots a fixed number of rays whose origins are
 * elements chosen with probability proportional to the power they shoot, and each ray carries
 * (power of its element) / (rays x selection probability) to the element it hits first. The
 * host (radiosity/stochastic.py) builds the selection table and the per-ray power; this kernel
 * traces and deposits.
 *
 * One work-item per ray. Ray `first_ray + gid` of iteration `iteration` draws its numbers from
 * Philox keyed by (seed, iteration) with counter (ray, stream): a ray does not depend on the launch
 * size, the batching or the device split.
 *
 * Source selection: an integer CDF. Source s (element src_elem[s]) owns the 32-bit interval
 * [src_start[s], src_start[s+1]) of a table whose counts sum to exactly 2^32, so a uniform 32-bit
 * word picks s with the probability (count_s / 2^32) that the host used for the ray's weight,
 * without float rounding of the CDF.
 *
 * Deposits: each ray adds its source's fixed-point power (uint per channel, src_power) to the hit
 * element's 64-bit accumulators. Integer addition commutes, so the sums (and the solve) are
 * bit-identical whatever the order in which work-items run. With cl_khr_int64_base_atomics
 * (RCL_INT64_ATOMICS) one 64-bit atom_add; without it the 64-bit word is a little-endian (lo, hi)
 * pair of uints and a carry out of lo (detected from atomic_add's old value) increments hi.
 *
 * Where a ray deposits: element_hit.h, as formfactor.cl (the scene's BVH and the element lookup; a
 * back-face hit on a two-sided surface lands on its back element; the back of a one-sided surface
 * or of an emitter absorbs the ray; an escaped ray deposits nothing), with the chain through
 * non-diffuse surfaces in RGB: each deposit is the source's power times the chain's throughput.
 */
#include "formfactor.cl"

#ifdef RCL_INT64_ATOMICS
#pragma OPENCL EXTENSION cl_khr_int64_base_atomics : enable
#endif

/* A uniform point of element e (corner-parallelogram for quads; else a triangle of the element by
 * area, then uniform in it) and its normal (flipped for back elements). */
inline void st_point(FF_PARAMS, int e, float u0, float u1, float ut, float3* p_out, float3* n_out)
{
    const int4 c = ff_corners[e];
    if (c.w >= 0) {
        const float3 p0 = ff_verts[c.x].xyz, p1 = ff_verts[c.y].xyz, p3 = ff_verts[c.w].xyz;
        *p_out = p0 + u0 * (p1 - p0) + u1 * (p3 - p0);
        *n_out = ff_enormal[e].xyz;
        return;
    }
    const int s = ff_elem_tri_start[e], end = ff_elem_tri_start[e + 1];
    int lo = s, hi = end - 1;                     /* first k with cdf[k] > ut */
    while (lo < hi) {
        const int mid = (lo + hi) >> 1;
        if (ff_tri_cdf[mid] > ut) hi = mid; else lo = mid + 1;
    }
    const int tri = ff_elem_tris[lo];
    const int4 v = ff_tris[tri];
    const float3 a = ff_verts[v.x].xyz, b = ff_verts[v.y].xyz, cc = ff_verts[v.z].xyz;
    const float su = sqrt(u0);
    *p_out = a * (1.0f - su) + b * (su * (1.0f - u1)) + cc * (su * u1);
    float3 n = ff_tri_normal[tri].xyz;
    if (ff_enormal[e].w < 0.0f) n = -n;
    *n_out = n;
}

inline void st_deposit(volatile global uint* acc, int idx, uint v)
{
    if (v == 0u) return;
#ifdef RCL_INT64_ATOMICS
    atom_add((volatile global ulong*)acc + idx, (ulong)v);
#else
    const uint old = atomic_add(acc + 2 * idx, v);
    if (old + v < old) atomic_inc(acc + 2 * idx + 1);
#endif
}

/* A fixed-point power scaled by a chain's throughput: exact (pw, < 2^24 + 1, is a float) where w = 1. */
inline uint st_scaled(uint pw, float w)
{
    return w == 1.0f ? pw : convert_uint_sat_rte((float)pw * w);
}

kernel void stochastic_shoot(BVH_PARAMS, FF_PARAMS, EH_PARAMS, global const int* ff_tri_element,
                             global const int* ff_tri_element_back,
                             global const uint* src_start, global const int* src_elem,
                             global const uint4* src_power, const int n_src,
                             const uint seed, const uint iteration, const uint stream,
                             const uint first_ray, const int n_rays, volatile global uint* acc)
{
    const int gid = get_global_id(0);
    if (gid >= n_rays) return;
    const uint ray = first_ray + (uint)gid;
    philox4x32_key_t key = {{seed, iteration}};
    philox4x32_ctr_t c0 = {{ray, stream, 0x534A4331u, 0u}};
    philox4x32_ctr_t c1 = {{ray, stream, 0x534A4331u, 1u}};
    const philox4x32_ctr_t x = philox4x32(c0, key);
    const philox4x32_ctr_t y = philox4x32(c1, key);
    /* last s with src_start[s] <= x (src_start[0] == 0) */
    int lo = 0, hi = n_src - 1;
    const uint w = x.v[0];
    while (lo < hi) {
        const int mid = (lo + hi + 1) >> 1;
        if (src_start[mid] <= w) lo = mid; else hi = mid - 1;
    }
    const int e = src_elem[lo];
    float3 p, n;
    st_point(FF_ARGS, e, ff_u01_open(x.v[1]), ff_u01_open(x.v[2]), ff_u01(x.v[3]), &p, &n);
    const float u2 = ff_u01(y.v[0]), u3 = ff_u01(y.v[1]);
    /* cosine-distributed direction about n (Duff et al. 2017 orthonormal basis), as formfactor.cl */
    const float sgn = n.z >= 0.0f ? 1.0f : -1.0f;
    const float ia = -1.0f / (sgn + n.z);
    const float bb = n.x * n.y * ia;
    const float3 tx = (float3)(1.0f + sgn * n.x * n.x * ia, sgn * bb, -sgn * n.x);
    const float3 ty = (float3)(bb, sgn + n.y * n.y * ia, -n.y);
    const float rr = sqrt(u2);
    const float2 cs = ff_cos_sin_2pi(u3);
    const float cz = sqrt(fmax(0.0f, 1.0f - u2));
    const float3 dir = normalize(tx * (rr * cs.x) + ty * (rr * cs.y) + n * cz);
    const float3 org = ff_spawn(p, n);
    /* where the ray deposits: element_hit.h (the scene's BVH, the element lookup, the chain through
     * non-diffuse surfaces with its RGB throughput), as the stored-F pass */
    EhRay st = eh_start(org, dir, key, c0);
    const uint4 pw = src_power[lo];
    while (st.alive) {
        const int j = eh_next(BVH_ARGS, EH_ARGS, ff_tri_element, ff_tri_element_back, ff_tri_normal, &st, 0);
        if (j < 0) break;
        st_deposit(acc, 3 * j + 0, st_scaled(pw.x, st.Td.x));
        st_deposit(acc, 3 * j + 1, st_scaled(pw.y, st.Td.y));
        st_deposit(acc, 3 * j + 2, st_scaled(pw.z, st.Td.z));
    }
}

/* stochastic.cl — one stochastic Jacobi shot: rays from elements chosen by their power to shoot.
 *
 * Why: stochastic Jacobi radiosity (Neumann et al. 1994; Bekaert 1999; Dutre, Bekaert, Bala 2006,
 * ch. 6.3) needs no form factor: each iteration shoots a fixed number of rays whose origins are
 * elements chosen with probability proportional to the power they shoot, and each ray carries
 * (power of its element) / (rays x selection probability) to the element it hits first. The
 * host (radiosity/stochastic.py) builds the selection table and each element's radiosity to
 * shoot; this kernel traces and deposits.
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
 * Deposits: each ray adds a fixed-point power (uint per channel, rounded from float32 arithmetic
 * that is the same for the ray whatever runs beside it) to the hit element's 64-bit accumulators. Integer addition commutes, so the sums (and the solve) are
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

/* Adds the signed fixed-point v to the 64-bit two's complement accumulator idx (mod 2^64: the sum of
 * all deposits is exact whatever their order). The (lo, hi) pair path adds v's sign extension and
 * the carry out of lo to hi. */
inline void st_deposit(volatile global uint* acc, int idx, int v)
{
    if (v == 0) return;
#ifdef RCL_INT64_ATOMICS
    atom_add((volatile global ulong*)acc + idx, (ulong)(long)v);
#else
    const uint u = (uint)v;
    const uint old = atomic_add(acc + 2 * idx, u);
    const uint hi = (v < 0 ? 0xFFFFFFFFu : 0u) + (old + u < old ? 1u : 0u);
    if (hi != 0u) atomic_add(acc + 2 * idx + 1, hi);
#endif
}

/* Fixed-point deposit of one channel, rounded to nearest: |v| is at most ~2^24 by the host's scale. */
inline int st_fixed(float v) { return v >= 0.0f ? (int)(v + 0.5f) : -(int)(0.5f - v); }

/* Ray `first_ray + gid` of a shot. Element e's record shot_b[e] = (B_r, B_g, B_b, q): the radiosity
 * it shoots (power per area) and q_e = count_e / A_e (its share of the 2^32 selection table per
 * area; 0 for elements that do not shoot). A ray from i (picked with probability count_i / 2^32)
 * that lands on j carries g B_i / q_i to j (g = 2^32 / R x the fixed-point scale): power A_i B_i
 * over R times the selection probability. With `bidirectional` the same line also carries j's
 * radiosity back to i, and both ends share the line (Bekaert 1999, ch. 6; the balance heuristic
 * over the two ends that can generate it): the line between i and j is drawn with probability
 * proportional to F_ij (count_i + count_j A_i / A_j), so j gets g B_i / (q_i + q_j) and i gets
 * g B_j / (q_i + q_j), both unbiased. The environment (escaped rays, and the absorbing backs of
 * one-sided surfaces) has the radiosity env_b and never shoots (q = 0): a ray from i that reaches it
 * gives i g env_b / q_i. That is zero without a control variate; with one (Bekaert, Neumann, Sbert),
 * every radiosity is shot less a constant beta (B_i - beta, env_b = -beta, both signed): sum_j F_ij
 * over the elements and the environment is 1, so H_i = beta + what i receives.
 * Where the ray lands: element_hit.h (the scene's BVH, the element lookup, and the chain on through
 * mirror, glossy and dielectric lobes with its RGB throughput Td, as the stored-F pass). Only the
 * straight line to the first deposit (ext_d == 0) is carried both ways; a deposit reached by way of
 * a non-diffuse scattering carries the source's radiosity one way (its reverse is j's own chain).
 * stream's bits from ST_STREAM_BITS up select which deposits a launch keeps (ST_KEEP_*; the counter
 * takes the low bits only, so the selections of one shot trace the same rays): the host shoots the
 * emitted power twice where the scene has non-diffuse lobes, once keeping the direct-like deposits
 * (the renderer's shadow rays recompute those) and once those reached by way of a non-diffuse
 * scattering (L S+ D: the host books them as indirect light), without a second accumulator. */
#define ST_STREAM_BITS 16
#define ST_KEEP_ALL 0u
#define ST_KEEP_DIRECT 1u
#define ST_KEEP_EXT 2u
kernel void stochastic_shoot(BVH_PARAMS, FF_PARAMS, EH_PARAMS, global const int* ff_tri_element,
                             global const int* ff_tri_element_back,
                             global const uint* src_start, global const int* src_elem,
                             global const float4* shot_b, const float4 env_b, const float g,
                             const int bidirectional,
                             const int n_src, const uint seed, const uint iteration, const uint stream,
                             const uint first_ray, const int n_rays, volatile global uint* acc)
{
    const int gid = get_global_id(0);
    if (gid >= n_rays) return;
    const uint ray = first_ray + (uint)gid;
    philox4x32_key_t key = {{seed, iteration}};
    const uint keep = stream >> ST_STREAM_BITS;
    const uint sc = stream & ((1u << ST_STREAM_BITS) - 1u);
    philox4x32_ctr_t c0 = {{ray, sc, 0x534A4331u, 0u}};
    philox4x32_ctr_t c1 = {{ray, sc, 0x534A4331u, 1u}};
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
    EhRay st = eh_start(ff_spawn(p, n), dir, key, c0);
    const float4 bi = shot_b[e];
    bool first = true;
    while (st.alive) {
        const int j = eh_next(BVH_ARGS, EH_ARGS, ff_tri_element, ff_tri_element_back, ff_tri_normal, &st, 0);
        if (j < 0) {
            if (first && j != EH_ENDED && keep != ST_KEEP_EXT) {  /* escaped or absorbed on the straight
                                                                      * line: the environment */
                const float f = g / bi.w;
                st_deposit(acc, 3 * e + 0, st_fixed(env_b.x * f));
                st_deposit(acc, 3 * e + 1, st_fixed(env_b.y * f));
                st_deposit(acc, 3 * e + 2, st_fixed(env_b.z * f));
            }
            break;
        }
        const float3 T = st.Td;
        first = false;
        if ((keep == ST_KEEP_DIRECT && st.ext_d) || (keep == ST_KEEP_EXT && !st.ext_d)) continue;
        if (bidirectional && !st.ext_d) {
            const float4 bj = shot_b[j];
            const float f = g / (bi.w + bj.w);
            st_deposit(acc, 3 * j + 0, st_fixed(bi.x * f * T.x));
            st_deposit(acc, 3 * j + 1, st_fixed(bi.y * f * T.y));
            st_deposit(acc, 3 * j + 2, st_fixed(bi.z * f * T.z));
            st_deposit(acc, 3 * e + 0, st_fixed(bj.x * f * T.x));
            st_deposit(acc, 3 * e + 1, st_fixed(bj.y * f * T.y));
            st_deposit(acc, 3 * e + 2, st_fixed(bj.z * f * T.z));
        } else {
            const float f = g / bi.w;
            st_deposit(acc, 3 * j + 0, st_fixed(bi.x * f * T.x));
            st_deposit(acc, 3 * j + 1, st_fixed(bi.y * f * T.y));
            st_deposit(acc, 3 * j + 2, st_fixed(bi.z * f * T.z));
        }
    }
}

/* View importance's direct term (Smits, Arvo, Salesin 1992; Bekaert 1999, ch. 6): camera ray gid
 * lands where a first-pass ray would (element_hit.h: the scene's BVH, the element lookup, the chain
 * through mirror, glossy and dielectric lobes in RGB) and adds g x the mean of its throughput at each
 * deposit, fixed point, to channel 0 of the element's accumulator: how much of the image each
 * element's diffuse radiosity fills. Counter-based as stochastic_shoot: ray gid of (seed, iteration). */
kernel void stochastic_view(BVH_PARAMS, FF_PARAMS, EH_PARAMS, global const int* ff_tri_element,
                            global const int* ff_tri_element_back, global const float4* ray_org,
                            global const float4* ray_dir, const float g, const uint seed,
                            const uint iteration, const int n_rays, volatile global uint* acc)
{
    const int gid = get_global_id(0);
    if (gid >= n_rays) return;
    philox4x32_key_t key = {{seed, iteration}};
    philox4x32_ctr_t c0 = {{(uint)gid, 0x56494557u, 0x534A4331u, 0u}};
    EhRay st = eh_start(ray_org[gid].xyz, ray_dir[gid].xyz, key, c0);
    while (st.alive) {
        const int j = eh_next(BVH_ARGS, EH_ARGS, ff_tri_element, ff_tri_element_back, ff_tri_normal, &st, 0);
        if (j < 0) break;
        const float3 T = st.Td;
        st_deposit(acc, 3 * j, st_fixed(g * ((T.x + T.y + T.z) * (1.0f / 3.0f))));
    }
}

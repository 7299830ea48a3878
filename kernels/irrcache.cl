/* irrcache.cl — the irradiance cache of the `irradiance-cache` method: records and lookups.
 *
 * Why: a final gather (many rays per point reading the radiosity solution where they land:
 * Rushmeier 1988's estimator one bounce after the pixel, which hides the mesh) is too costly
 * at every pixel sample, and indirect irradiance varies slowly. So, as in Ward, Rubinstein and
 * Clear (1988) and Radiance's ambient cache, it is computed at sparse records and interpolated
 * with Ward and Heckbert's (1992) rotation and translation gradients; Jensen's photon-map final
 * gather uses the same cache. The host (radiosity_cl/render/irrcache.py) decides where records
 * go and keeps them in a uniform grid; this file computes them and reads them.
 *
 * irrcache_records  one work-item per new record: an M x N stratified cosine gather (strata
 *                   equal in cos^2 theta and in phi, one jittered ray each), giving
 *                   E = pi/(MN) sum L, Ward's harmonic mean distance R = MN / sum 1/r (misses:
 *                   1/r = 0), the rotation gradient and the translation gradient (Ward and
 *                   Heckbert 1992, in the form of Krivanek et al. 2008's course notes).
 * irrcache_lookup   for listed gather points: the interpolated E and the weight sum (0: no
 *                   record is valid there; the host then places new records).
 * irrcache_apply    adds w * E at every gather point of a render launch to its sample (and AOV),
 *                   w = T * albedo / pi as kernels/render.cl's Reichert branch records it.
 *
 * What the gather rays read where they land: (B - E)/pi interpolated per vertex on the side
 * they arrive from (the back of a one-sided surface is black), nothing on emitters: the camera
 * kernel (RCL_METHOD_REICHERT's branch) takes direct light and the emitters' reflected part by
 * shadow rays, so no light is counted twice. Records are computed at shutter open.
 *
 * Record layout (IRC_STRIDE float4 each): p.xyz + R (clamped by the host), n.xyz + harmonic
 * mean before clamping, E.rgb + 0, rotation gradient of r, g, b (xyz), translation gradient of
 * r, g, b (xyz); gradients in world coordinates.
 */
#include "types.h"
#include "bvh.h"
#include "sampling.h"
#include "camera.h"
#include "materials.h"
#include "interface.h"
/* VTX_ROW, vertex_values_at: the radiosity mesh's values at a hit */
#include "element_lookup.h"

#define IRC_STRIDE 9
/* most phi strata of a record (private rows of the previous theta ring); the host checks */
#define IRC_MAX_N 96

/* (B - E)/pi seen along d at hit h (see the header). */
inline float3 irc_landed(SCENE_PARAMS, const Hit* h, float3 d)
{
    if (tri_emit[h->prim].w > 0.0f) return (float3)(0.0f);
    int4 t = tris[h->prim];
    float3 a = verts[t.x].xyz, b = verts[t.y].xyz, c = verts[t.z].xyz;
    float3 ng = cross(b - a, c - a);
    int back = dot(ng, d) > 0.0f ? 1 : 0;
    if (back && !((flags & FLAG_VTX_BACK) && mats[t.w].info.y)) return (float3)(0.0f);
    return vertex_values_at(SCENE_ARGS, h->prim, h->u, h->v, back) * RCL_INV_PI;
}

/* New records i < n_new at the points q = pick[i] (points[stride q].xyz; points[stride q + 1].xyz
 * the unit normal of the side the light comes from: the gather buffer has stride 3) into records[i]; their random numbers are keyed by (seed, record0 + i), record0
 * the cache's count of records before this batch. */
kernel void irrcache_records(BVH_PARAMS, SCENE_PARAMS, global const float4* points, const int stride,
                             global const int* pick, const int n_new,
                             const int M, const int N, const uint seed, const int record0,
                             global float4* records)
{
    int i = get_global_id(0);
    if (i >= n_new) return;
    int q = pick[i];
    float3 p = points[(size_t)stride * q].xyz;
    float3 n = normalize(points[(size_t)stride * q + 1].xyz);
    float3 fs, ft;
    make_frame(n, &fs, &ft);
    float3 o = offset_ray(p, n);
    Rng rng = rng_make(seed, (uint)(record0 + i), 0u, 5u);

    float3 Lprev[IRC_MAX_N];    /* ring j-1, by phi stratum */
    float rprev[IRC_MAX_N];
    float3 E = (float3)(0.0f);
    float inv_r = 0.0f;
    float3 rot_r = (float3)(0.0f), rot_g = (float3)(0.0f), rot_b = (float3)(0.0f);
    float3 tr_r = (float3)(0.0f), tr_g = (float3)(0.0f), tr_b = (float3)(0.0f);
    const float inv_M = 1.0f / (float)M;
    const float dphi = 2.0f * RCL_PI / (float)N;
    for (int j = 0; j < M; ++j) {
        /* ring j spans cos^2 theta in [1 - (j+1)/M, 1 - j/M]: sin theta_j- and sin theta_j+ */
        float sin_m = sqrt((float)j * inv_M), sin_p = sqrt((float)(j + 1) * inv_M);
        float cos2_m = 1.0f - (float)j * inv_M;
        float3 L0 = (float3)(0.0f), Lleft = (float3)(0.0f);
        float r0 = INFINITY, rleft = INFINITY;
        for (int k = 0; k < N; ++k) {
            float2 u = rng_2d(&rng);
            float s2 = ((float)j + u.x) * inv_M;
            float st = sqrt(s2), ct = sqrt(fmax(1.0f - s2, 0.0f));
            float phi = dphi * ((float)k + u.y);
            float cp = cos(phi), sp = sin(phi);
            float3 d = to_world_frame((float3)(st * cp, st * sp, ct), fs, ft, n);
            Hit h;
            float3 L = (float3)(0.0f);
            float r = INFINITY;
            if (bvh_intersect(BVH_ARGS, o, d, INFINITY, 0.0f, &h)) {
                L = irc_landed(SCENE_ARGS, &h, d);
                r = h.t;
                inv_r += 1.0f / fmax(r, 1e-20f);
            }
            E += L;
            /* rotation by the small vector w changes n.d by w.(n x d) = sin theta w.v, v = (-sin phi,
             * cos phi, 0): over the cosine pdf, tan theta L v per sample */
            float tn = ct > 1e-6f ? st / ct : st * 1e6f;
            float3 v = (-sp) * fs + cp * ft;
            rot_r += (tn * L.x) * v; rot_g += (tn * L.y) * v; rot_b += (tn * L.z) * v;
            /* translation across the ring boundary theta_j- (between ring j-1 and j) */
            if (j > 0) {
                float phc = dphi * ((float)k + 0.5f);
                float3 uc = cos(phc) * fs + sin(phc) * ft;
                float rm = fmin(r, rprev[k]);
                if (rm < INFINITY) {
                    float c = dphi * sin_m * cos2_m / rm;
                    float3 dl = L - Lprev[k];
                    tr_r += (c * dl.x) * uc; tr_g += (c * dl.y) * uc; tr_b += (c * dl.z) * uc;
                }
            }
            /* translation across the phi boundary 2 pi k / N (between strata k-1 and k) */
            if (k > 0) {
                float phm = dphi * (float)k;
                float3 vm = (-sin(phm)) * fs + cos(phm) * ft;
                float rm = fmin(r, rleft);
                if (rm < INFINITY) {
                    float c = (sin_p - sin_m) / rm;
                    float3 dl = L - Lleft;
                    tr_r += (c * dl.x) * vm; tr_g += (c * dl.y) * vm; tr_b += (c * dl.z) * vm;
                }
            } else {
                L0 = L;
                r0 = r;
            }
            Lprev[k] = L;
            rprev[k] = r;
            Lleft = L;
            rleft = r;
        }
        /* the boundary at phi = 0 between stratum N-1 and 0 */
        float rm = fmin(r0, rleft);
        if (rm < INFINITY) {
            float c = (sin_p - sin_m) / rm;
            float3 dl = L0 - Lleft;
            tr_r += (c * dl.x) * ft; tr_g += (c * dl.y) * ft; tr_b += (c * dl.z) * ft;
        }
    }
    float scale = RCL_PI / (float)(M * N);
    float R = inv_r > 0.0f ? (float)(M * N) / inv_r : INFINITY;
    global float4* rec = records + (size_t)i * IRC_STRIDE;
    rec[0] = (float4)(p, R);
    rec[1] = (float4)(n, R);
    rec[2] = (float4)(E * scale, 0.0f);
    rec[3] = (float4)(rot_r * scale, 0.0f);
    rec[4] = (float4)(rot_g * scale, 0.0f);
    rec[5] = (float4)(rot_b * scale, 0.0f);
    rec[6] = (float4)(tr_r, 0.0f);
    rec[7] = (float4)(tr_g, 0.0f);
    rec[8] = (float4)(tr_b, 0.0f);
}

/* The grid of the host (render/irrcache.py Grid): cell (x, y, z) holds the records whose reach
 * overlaps it, in record order (so sums run in one order: bit-identical results). */
#define GRID_PARAMS global const float4* records, global const int* cell_start, \
    global const int* cell_items, const float4 grid_lo, const float inv_cell, const int4 dims, \
    const float accuracy, const int use_gradients
#define GRID_ARGS records, cell_start, cell_items, grid_lo, inv_cell, dims, accuracy, use_gradients

/* Interpolated irradiance at (p, n): xyz E, w the weight sum (0 where no record is valid).
 * Ward's error epsilon_i = |p - p_i| / R_i + sqrt(1 - n.n_i); record i is valid where
 * epsilon_i < a and it is not in front of p ((p - p_i).(n + n_i)/2 >= -tolerance); its weight
 * 1/epsilon_i - 1/a goes to zero at the edge of its reach (no seams where it ends). */
inline float4 irc_interp(GRID_PARAMS, float3 p, float3 n)
{
    if (dims.x <= 0) return (float4)(0.0f);
    float3 g = (p - grid_lo.xyz) * inv_cell;
    int gx = clamp((int)floor(g.x), 0, dims.x - 1);
    int gy = clamp((int)floor(g.y), 0, dims.y - 1);
    int gz = clamp((int)floor(g.z), 0, dims.z - 1);
    int cell = (gz * dims.y + gy) * dims.x + gx;
    float3 sum = (float3)(0.0f);
    float wsum = 0.0f;
    const float inv_a = 1.0f / accuracy;
    for (int e = cell_start[cell]; e < cell_start[cell + 1]; ++e) {
        global const float4* rec = records + (size_t)cell_items[e] * IRC_STRIDE;
        float4 pr = rec[0];
        float3 nr = rec[1].xyz;
        float3 dp = p - pr.xyz;
        float cn = dot(n, nr);
        if (cn <= 0.0f) continue;
        float eps = length(dp) / pr.w + sqrt(fmax(1.0f - cn, 0.0f));
        if (!(eps < accuracy)) continue;
        if (dot(dp, n + nr) < -0.1f * accuracy * pr.w) continue;   /* record in front of p */
        float w = 1.0f / fmax(eps, 1e-4f * accuracy) - inv_a;
        float3 E = rec[2].xyz;
        if (use_gradients) {
            float3 nx = cross(nr, n);
            E += (float3)(dot(nx, rec[3].xyz), dot(nx, rec[4].xyz), dot(nx, rec[5].xyz));
            E += (float3)(dot(dp, rec[6].xyz), dot(dp, rec[7].xyz), dot(dp, rec[8].xyz));
            E = fmax(E, (float3)(0.0f));
        }
        sum += w * E;
        wsum += w;
    }
    return wsum > 0.0f ? (float4)(sum / wsum, wsum) : (float4)(0.0f);
}

/* out[i] = irc_interp at gather point idx[i] (gather: 3 float4 per point, p (w = 1: a point),
 * n, weight; kernels/render.cl). */
kernel void irrcache_lookup(GRID_PARAMS, global const float4* gather, global const int* idx,
                            const int n_idx, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n_idx) return;
    size_t q = (size_t)idx[i];
    out[i] = irc_interp(GRID_ARGS, gather[3 * q].xyz, gather[3 * q + 1].xyz);
}

/* samples[q] += w_q * E(q) at every gather point q < n_items, into the image channel and, with
 * nch > 1, into AOV_INDIRECT or (gather weight's w = 1: behind a specular first bounce)
 * AOV_SPECULAR. */
kernel void irrcache_apply(GRID_PARAMS, global const float4* gather, const int n_items, const int nch,
                           global float4* samples)
{
    int q = get_global_id(0);
    if (q >= n_items) return;
    float4 gp = gather[3 * (size_t)q];
    if (gp.w == 0.0f) return;
    float4 gw = gather[3 * (size_t)q + 2];
    float4 E = irc_interp(GRID_ARGS, gp.xyz, gather[3 * (size_t)q + 1].xyz);
    float3 add = gw.xyz * E.xyz;
    if (!(isfinite(add.x) && isfinite(add.y) && isfinite(add.z))) return;
    size_t base = (size_t)q * nch;
    samples[base] += (float4)(add, 0.0f);
    if (nch > 1) {
        int c = gw.w > 0.5f ? AOV_SPECULAR : AOV_INDIRECT;
        samples[base + c] += (float4)(add, 0.0f);
    }
}

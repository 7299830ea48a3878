/* element_hit.h — where a first-pass ray lands: element lookup on the scene's own BVH and the
 * continuation through non-diffuse surfaces (extended form factors).
 *
 * Why one header: the stored-F pass (formfactor.cl) and the stochastic shot (stochastic.cl) must
 * agree exactly on what a ray deposits where, so both call eh_next.
 *
 * Element lookup (eh_refined_tri): rays are traced against the SCENE's BVH (built once per scene,
 * shared with the renderer and everything else that traces the scene); elements are pieces of the
 * scene's triangles, so the hit's source triangle and barycentrics (u, v) name the refined
 * triangle through a per-source-triangle grid over the barycentric square (host:
 * radiosity_cl/geometry/element_lookup.py; kernels/element_lookup.h, shared with the renderer).
 *
 * Continuation (Wallace, Cohen, Greenberg 1987; Sillion, Puech 1989): a ray arriving at a surface
 * whose material has a diffuse lobe deposits there (the irradiance that the element's diffuse
 * albedo rho reflects: the solver applies rho); where the material also has delta or glossy lobes
 * (plastics, rough plastics) or has only those (conductors, dielectrics), the ray goes on along a
 * direction sampled from those lobes alone by materials.h's bsdf_sample (the renderer's code),
 * weighted by f cos / pdf, until the next surface with a diffuse lobe. So F_ij carries every path
 * i <- S* <- j (S: a non-diffuse scattering), and the diffuse part keeps its own albedo. Frames use
 * the refined triangle's geometric normal (no shading normals in the first pass).
 *
 * Two weighting modes: grey (the stored-F pass, whose F is one scalar per pair of elements: the
 * chain carries the mean of its RGB weight, and every deposit counts 1, so that F stays a matrix
 * of integer counts; a coloured chain is transported grey) and RGB (the stochastic shot: the
 * deposit is scaled by the chain's RGB throughput). Both play Russian roulette on the throughput
 * once it is below EH_RR_BELOW; grey mode plays it again AT EACH DEPOSIT, where a throughput t < 1
 * deposits (weight 1) with probability t and goes on with throughput 1. Why at the deposit and not
 * at each scattering: a single step's weight can exceed 1 where the product along the chain does
 * not. Refraction scales radiance by (eta_i / eta_t)^2 (materials.h bsdf_sample): 1/2.25 into glass
 * of index 1.5 and 2.25 out of it, 1 through the slab; a roulette per scattering survives the
 * entry with probability 0.44 and cannot pay out the exit's 2.25 with a weight-1 deposit, so the
 * light through glass arrived at 0.44 of its value (the office: its glass railing; H_indirect on
 * its walls 7.6% low against the RGB pass). A throughput above 1 at a deposit (not a chain between
 * surfaces in the same medium) counts 1: the excess is lost.
 *
 * Direct-like chains: a deposit reached with no scattering, or only by straight transmission
 * through thin dielectric panes, is one the renderer's shadow rays recompute (they cross panes,
 * render.cl transmittance); any other chain is flagged (st->ext) so that the host can keep
 * emitter light that came by way of a non-diffuse surface (L S+ D) out of H_direct and in the
 * light the render methods take from the solution (kernels/README.md, path classes).
 *
 * Codes returned by eh_next: j >= 0 deposit on element j (a back-face hit on a two-sided surface is
 * its back element); EH_ESCAPED; -(j + 2) the back of the one-sided element j absorbed the ray
 * (the hit rules of the stored-F pass); EH_ENDED the chain stopped (Russian roulette, a black lobe,
 * EH_MAX_VERTICES), counted as absorbed like -(j + 2). A deposit's weight and flag are st->Td and
 * st->ext_d (st->T and st->ext already belong to the chain going on from there).
 */
#ifndef RCL_ELEMENT_HIT_H
#define RCL_ELEMENT_HIT_H

#include "bvh.h"
#include "materials.h"
#include "element_lookup.h"

#define EH_PARAMS \
    global const int2* eh_tri_info, global const int* eh_cell_start, global const int* eh_cand, \
    global const float4* eh_child, global const int* eh_src_mat, global const Material* eh_mats, \
    global const float* eh_rough
#define EH_ARGS eh_tri_info, eh_cell_start, eh_cand, eh_child, eh_src_mat, eh_mats, eh_rough

#define EH_ESCAPED (-1)
#define EH_ENDED (-2)
/* non-diffuse scatterings along one chain (two facing mirrors end here) */
#define EH_MAX_VERTICES 16
/* RGB mode: Russian roulette once the throughput's mean is below this */
#define EH_RR_BELOW 0.25f
/* eh_src_mat: material index in the low bits, EH_SRC_EMITTER where the triangle emits */
#define EH_SRC_EMITTER 0x40000000
#define EH_SRC_MAT_MASK 0x3fffffff

/* The refined triangle containing barycentrics (u, v) of source triangle prim; -1 where prim has
 * none (a degenerate triangle). The lookup is element_lookup.h's, the renderer's too. */
inline int eh_refined_tri(EH_PARAMS, int prim, float u, float v)
{
    return el_pair_tri(eh_child, el_lookup(eh_tri_info, eh_cell_start, eh_cand, eh_child, prim, u, v));
}

/* A first-pass ray and its chain through non-diffuse surfaces. */
typedef struct {
    float3 org, dir;
    float3 T;           /* throughput (grey mode: its mean in every channel) */
    float3 Td;          /* the last deposit's weight and flag */
    int ext_d;
    int vertices;       /* non-diffuse scatterings so far */
    int ext;            /* 1 once the chain scattered other than straight through a thin pane */
    int alive;
    philox4x32_key_t key;
    philox4x32_ctr_t ctr;   /* the ray's counter; v[3] = 16 + scattering index for the chain */
} EhRay;

inline EhRay eh_start(float3 org, float3 dir, philox4x32_key_t key, philox4x32_ctr_t ctr)
{
    EhRay st;
    st.org = org; st.dir = dir; st.T = (float3)(1.0f); st.vertices = 0; st.ext = 0; st.alive = 1;
    st.Td = st.T; st.ext_d = 0;
    st.key = key; st.ctr = ctr;
    return st;
}

/* Continue st from the point p (normal ng facing the side the ray arrived from: ng_side) through
 * the non-diffuse lobes of m; false when the chain ends. */
inline bool eh_scatter(const Material* m, global const float* tab, EhRay* st, float3 p, float3 ng, int grey)
{
    if (st->vertices >= EH_MAX_VERTICES) return false;
    philox4x32_ctr_t c = st->ctr;
    c.v[3] = 16u + (uint)st->vertices;
    const philox4x32_ctr_t x = philox4x32(c, st->key);
    st->vertices += 1;
    const int type = m->info.x;
    /* the frame: one-sided opaque materials are black from behind (the caller stops those);
     * two-sided ones and thin panes flip it; a dielectric's local frame handles the inside */
    float3 n = ng;
    if (dot(n, st->dir) > 0.0f && type != MAT_DIELECTRIC) n = -n;
    float3 fs, ft;
    make_frame(n, &fs, &ft);
    const float3 wi = to_local_frame(-st->dir, fs, ft, n);
    float3 wo;
    float pdf, eta;
    int sampled;
    float3 w = bsdf_sample(m, tab, (float3)(0.0f), wi, rcl_u01(x.v[0]),
                           (float2)(rcl_u01(x.v[1]), rcl_u01(x.v[2])), LOBE_DELTA | LOBE_GLOSSY,
                           &wo, &pdf, &sampled, &eta);
    if (!(pdf > 0.0f) || !(w.x > 0.0f || w.y > 0.0f || w.z > 0.0f)) return false;
    const float3 d = normalize(to_world_frame(wo, fs, ft, n));
    const bool straight = type == MAT_THINDIELECTRIC && dot(d, st->dir) > 0.0f;
    if (!straight) st->ext = 1;
    const float ur = rcl_u01(x.v[3]);
    if (grey) st->T *= (w.x + w.y + w.z) * (1.0f / 3.0f);
    else st->T *= w;
    const float q = (st->T.x + st->T.y + st->T.z) * (1.0f / 3.0f);
    if (q < EH_RR_BELOW) {
        const float pk = q / EH_RR_BELOW;
        if (!(ur < pk)) return false;
        st->T /= pk;
    }
    /* off the surface to the side the new direction leaves through (along the normal only, as the
     * rays' origins: ff_spawn's step) */
    const float3 side = dot(d, ng) > 0.0f ? ng : -ng;
    const float mm = fmax(fmax(fabs(p.x), fabs(p.y)), fabs(p.z));
    const float step = fmax(1.0f / 65536.0f, mm * (256.0f / 8388608.0f));
    st->org = p + step * side;
    st->dir = d;
    return true;
}

/* The next deposit of st (see the header for the codes); tri_element/_back and tri_normal are the
 * refined triangles' elements and geometric normals. */
inline int eh_next(BVH_PARAMS, EH_PARAMS, global const int* tri_element, global const int* tri_element_back,
                   global const float4* tri_normal, EhRay* st, int grey)
{
    while (st->alive) {
        Hit hit;
        if (!bvh_intersect(BVH_ARGS, st->org, st->dir, INFINITY, 0.0f, &hit) || hit.prim < 0) {
            st->alive = 0;
            return EH_ESCAPED;
        }
        const int rt = eh_refined_tri(EH_ARGS, hit.prim, hit.u, hit.v);
        if (rt < 0) { st->alive = 0; return EH_ESCAPED; }
        const int sm = eh_src_mat[hit.prim];
        const Material m = eh_mats[sm & EH_SRC_MAT_MASK];
        const int type = m.info.x;
        const int lobes = mat_lobes(type);
        const float3 ng = tri_normal[rt].xyz;
        const bool front = dot(st->dir, ng) < 0.0f;
        const int j = front ? tri_element[rt] : tri_element_back[rt];
        const bool deposits = (lobes & LOBE_DIFFUSE) || (sm & EH_SRC_EMITTER);
        const bool transmissive = type == MAT_DIELECTRIC || type == MAT_THINDIELECTRIC;
        if (!front && j < 0 && !transmissive) {   /* the back of a one-sided surface: absorbed */
            st->alive = 0;
            return -(tri_element[rt] + 2);
        }
        const float3 p = st->org + hit.t * st->dir;
        if (deposits && grey && st->T.x < 1.0f) {
            /* grey mode's roulette at the deposit (header): its own number, after the chain's */
            philox4x32_ctr_t c = st->ctr;
            c.v[3] = 48u + (uint)st->vertices;
            if (!(rcl_u01(philox4x32(c, st->key).v[0]) < st->T.x)) {
                st->alive = 0;
                return EH_ENDED;
            }
            st->T = (float3)(1.0f);
        }
        st->Td = st->T;
        st->ext_d = st->ext;
        global const float* tab = eh_rough + (size_t)(sm & EH_SRC_MAT_MASK) * RCL_ROUGH_TABLE;
        if (lobes & (LOBE_DELTA | LOBE_GLOSSY)) {
            if (!eh_scatter(&m, tab, st, p, ng, grey)) st->alive = 0;
        } else {
            st->alive = 0;
        }
        if (deposits) return j;
    }
    return EH_ENDED;
}

#endif

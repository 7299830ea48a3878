/* light_deposit.cl — irradiance that the non-area lights (lights.h) put on points of radiosity
 * elements: the first pass's direct light from point, spot, directional, constant and envmap
 * emitters (radiosity/light_deposit.py averages it per element into the source term).
 *
 * Why a kernel of its own: form factors only carry light between elements; these lights are not
 * elements, so their light on each element is gathered here by shadow rays from sample points on
 * the element, as the render kernels' direct-light stage does at a shading point (same records,
 * same sampling). Delta lights (point, spot, directional): one shadow ray each. Constant and
 * envmap: n_dir directions per point, drawn half the time cosine-weighted about the normal and
 * half the time from the light (its importance sampling), weighted by the mixture's pdf
 * (one-sample MIS, balance heuristic; Veach 1997): neither technique alone is good for both a
 * dim uniform sky and a small sun. Thin dielectric panes on the way (windows) pass light with
 * their transmittance, as the render's shadow rays (render.cl transmittance).
 */
#include "bvh.h"
#include "sampling.h"
#include "materials.h"
#include "lights.h"

/* pane[t]: transmittance rgb and eta of a thin dielectric triangle t; w = 0: opaque */
inline float3 deposit_visibility(BVH_PARAMS, global const float4* pane, global const float4* tri_n, float3 x,
                                 float3 n, float3 y, float3 ny)
{
    float3 dxy = y - x;
    float3 o = offset_ray(x, dot(n, dxy) > 0.0f ? n : -n);
    float3 e = offset_ray(y, dot(ny, dxy) < 0.0f ? ny : -ny);
    float3 T = (float3)(1.0f);
    for (int i = 0; i < 16; ++i) {
        float3 d = e - o;
        Hit h;
        if (!bvh_intersect(BVH_ARGS, o, d, 1.0f, 0.0f, &h)) return T;
        float4 pn = pane[h.prim];
        if (!(pn.w > 0.0f)) return (float3)(0.0f);
        float3 ng = tri_n[h.prim].xyz;
        float3 dn = normalize(d);
        float r = fresnel_r(fabs(dot(dn, ng)), pn.w);
        float tt = 1.0f - r;
        if (r < 1.0f) r += tt * tt * r / (1.0f - r * r);
        T *= pn.xyz * (1.0f - r);
        float3 p = o + h.t * d;
        o = offset_ray(p, dot(ng, d) > 0.0f ? ng : -ng);
    }
    return (float3)(0.0f);
}

/* out[k] = irradiance at point k (pts[k].xyz, normal nrm[k].xyz) from the n_analytic lights */
kernel void light_deposit(BVH_PARAMS, LIGHT_PARAMS, const int n_analytic, global const float4* pane,
                          global const float4* tri_n, global const float4* pts, global const float4* nrm,
                          const int n_points, const int n_dir, const uint seed, global float4* out)
{
    int k = get_global_id(0);
    if (k >= n_points) return;
    float3 x = pts[k].xyz, n = nrm[k].xyz;
    float3 fs, ft;
    make_frame(n, &fs, &ft);
    Rng rng = rng_make(seed, (uint)k, 0u, 3u);
    float3 E = (float3)(0.0f);
    for (int i = 0; i < n_analytic; ++i) {
        int type = light_type(LIGHT_ARGS, i);
        if (light_is_delta(type)) {
            float3 wo, lp, ln;
            float pdf;
            float3 le = sample_analytic(LIGHT_ARGS, i, x, (float2)(0.5f, 0.5f), &wo, &pdf, &lp, &ln);
            float c = dot(n, wo);
            if (!(pdf > 0.0f) || !(c > 0.0f)) continue;
            E += le * c * deposit_visibility(BVH_ARGS, pane, tri_n, x, n, lp, ln);
            continue;
        }
        float3 Ei = (float3)(0.0f);
        for (int j = 0; j < n_dir; ++j) {
            float pick = rng_1d(&rng);
            float2 u = rng_2d(&rng);
            float3 wo, lp, ln;
            float p_light;
            float3 le;
            if (pick < 0.5f) {
                float3 l = square_to_cosine_hemisphere(u);
                wo = to_world_frame(l, fs, ft, n);
                le = light_escaped(LIGHT_ARGS, i, wo, &p_light);
                lp = x + (2.0f * LREC(i, 5).w) * wo;
                ln = -wo;
            } else {
                float pdf;
                le = sample_analytic(LIGHT_ARGS, i, x, u, &wo, &pdf, &lp, &ln);
                light_escaped(LIGHT_ARGS, i, wo, &p_light);
            }
            float c = dot(n, wo);
            if (!(c > 0.0f)) continue;
            float p_mix = 0.5f * (c * RCL_INV_PI) + 0.5f * p_light;
            if (!(p_mix > 0.0f) || !(le.x > 0.0f || le.y > 0.0f || le.z > 0.0f)) continue;
            Ei += le * (c / p_mix) * deposit_visibility(BVH_ARGS, pane, tri_n, x, n, lp, ln);
        }
        E += Ei / (float)n_dir;
    }
    out[k] = (float4)(E, 0.0f);
}

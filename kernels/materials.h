/* materials.h — BSDFs in the local shading frame (z = normal), after Mitsuba 3's plugins.
 *
 * Why: every render method shades with the full material (the radiosity pass only used its
 * diffuse albedo). Conventions follow Mitsuba so `path` can be checked against it:
 * eval() returns f * |cos(theta_o)|, sample() returns that divided by the pdf, wi/wo point
 * away from the surface, one-sided opaque BSDFs are black from behind (the caller flips the
 * frame for twosided ones), radiance transport scales refraction by 1/eta^2.
 * A lobe mask selects parts: the two-pass family samples only the non-diffuse lobes and
 * gets diffuse indirect light from the radiosity solution instead.
 * Host mirror of Material: radiosity_cl.render.buffers.MATERIAL; the MAT_* types and LOBE_* bits
 * come from the generated interface.h (tables in radiosity_cl/device/interface.py).
 */
#ifndef RCL_MATERIALS_H
#define RCL_MATERIALS_H

#include "sampling.h"
/* MAT_* types, LOBE_* bits, RCL_ROUGH_TABLE */
#include "interface.h"

typedef struct {
    float4 diffuse;    /* diffuse reflectance rgb; w: specular sampling weight (plastics) */
    float4 specular;   /* specular reflectance rgb; w: microfacet alpha */
    float4 transmit;   /* specular transmittance rgb; w: eta = int_ior / ext_ior */
    float4 eta;        /* conductor eta rgb; w: fdr_int (plastics) */
    float4 k;          /* conductor k rgb; w: 1 = nonlinear plastic */
    int4 info;         /* type, twosided, distribution (0 beckmann, 1 ggx), texture index (-1 none) */
} Material;

/* Which lobes a material has (LOBE_* bits). */
inline int mat_lobes(int type)
{
    switch (type) {
    case MAT_DIFFUSE: return LOBE_DIFFUSE;
    case MAT_PLASTIC: return LOBE_DIFFUSE | LOBE_DELTA;
    case MAT_ROUGHPLASTIC: return LOBE_DIFFUSE | LOBE_GLOSSY;
    case MAT_ROUGHCONDUCTOR: return LOBE_GLOSSY;
    default: return LOBE_DELTA;
    }
}

/* {{{ Fresnel */

/* Dielectric Fresnel reflectance for cos_i (signed: < 0 means from inside) and relative eta;
 * returns R and the signed cosine of the transmitted direction (Mitsuba's fresnel()). */
inline float fresnel_dielectric(float cos_i, float eta, float* cos_t_out, float* eta_ti_out)
{
    bool outside = cos_i >= 0.0f;
    float rcp_eta = 1.0f / eta;
    float eta_it = outside ? eta : rcp_eta;
    float eta_ti = outside ? rcp_eta : eta;
    float cos_t_sqr = 1.0f - eta_ti * eta_ti * (1.0f - cos_i * cos_i);
    float ci = fabs(cos_i);
    float ct = sqrt(fmax(cos_t_sqr, 0.0f));
    float a_s = (ci - eta_it * ct) / (ci + eta_it * ct);
    float a_p = (eta_it * ci - ct) / (eta_it * ci + ct);
    float r = 0.5f * (a_s * a_s + a_p * a_p);
    if (eta == 1.0f) r = 0.0f;
    else if (ci == 0.0f) r = 1.0f;
    if (cos_t_sqr <= 0.0f) r = 1.0f;
    if (cos_t_out) *cos_t_out = outside ? -ct : ct;
    if (eta_ti_out) *eta_ti_out = eta_ti;
    return r;
}

inline float fresnel_r(float cos_i, float eta) { return fresnel_dielectric(cos_i, eta, 0, 0); }

/* Conductor Fresnel with complex index eta + i k (per channel); eta = 0, k = 1 gives 1. */
inline float3 fresnel_conductor(float c, float3 eta, float3 k)
{
    float c2 = c * c, s2 = 1.0f - c2;
    float3 eta2 = eta * eta, k2 = k * k;
    float3 t0 = eta2 - k2 - s2;
    float3 a2pb2 = sqrt(fmax(t0 * t0 + 4.0f * eta2 * k2, 0.0f));
    float3 a = sqrt(fmax(0.5f * (a2pb2 + t0), 0.0f));
    float3 t1 = a2pb2 + c2, t2 = 2.0f * c * a;
    float3 rs = (t1 - t2) / (t1 + t2);
    float3 t3 = c2 * a2pb2 + s2 * s2, t4 = t2 * s2;
    float3 rp = rs * (t3 - t4) / (t3 + t4);
    return clamp(0.5f * (rs + rp), 0.0f, 1.0f);
}

/* }}} */

/* {{{ microfacet distributions (Beckmann / GGX, isotropic) */

inline float mf_D(int ggx, float alpha, float3 m)
{
    float ct = m.z;
    if (ct <= 0.0f) return 0.0f;
    float ct2 = ct * ct, a2 = alpha * alpha;
    float tan2 = (1.0f - ct2) / ct2;
    float d;
    if (ggx) {
        float t = 1.0f + tan2 / a2;
        d = 1.0f / (RCL_PI * a2 * ct2 * ct2 * t * t);
    } else {
        d = exp(-tan2 / a2) / (RCL_PI * a2 * ct2 * ct2);
    }
    return d * ct2 > 1e-20f ? d : 0.0f;
}

inline float mf_G1(int ggx, float alpha, float3 v, float3 m)
{
    if (dot(v, m) * v.z <= 0.0f) return 0.0f;
    float ct2 = v.z * v.z;
    float tan2 = fmax(0.0f, 1.0f - ct2) / ct2;
    if (tan2 == 0.0f) return 1.0f;
    if (ggx) return 2.0f / (1.0f + sqrt(1.0f + alpha * alpha * tan2));
    float a = 1.0f / (alpha * sqrt(tan2));
    return a >= 1.6f ? 1.0f : (3.535f * a + 2.181f * a * a) / (1.0f + 2.276f * a + 2.577f * a * a);
}

/* Sample a microfacet normal proportional to D(m) cos(theta_m). */
inline float3 mf_sample(int ggx, float alpha, float2 u)
{
    float tan2 = ggx ? alpha * alpha * u.x / fmax(1.0f - u.x, 1e-7f) : -alpha * alpha * log(fmax(1.0f - u.x, 1e-7f));
    float ct = 1.0f / sqrt(1.0f + tan2);
    float st = sqrt(fmax(0.0f, 1.0f - ct * ct));
    float phi = 2.0f * RCL_PI * u.y;
    return (float3)(st * cos(phi), st * sin(phi), ct);
}

/* GGX: sample a normal from the distribution of normals visible from wi (Heitz 2018, JCGT
 * 7(4)), as Mitsuba does by default (sample_visible); pdf_m = G1(wi, m) max(0, wi.m) D(m) / wi.z. */
inline float3 mf_sample_visible_ggx(float alpha, float3 wi, float2 u)
{
    float3 vh = normalize((float3)(alpha * wi.x, alpha * wi.y, wi.z));
    float lensq = vh.x * vh.x + vh.y * vh.y;
    float3 t1 = lensq > 0.0f ? (float3)(-vh.y, vh.x, 0.0f) * rsqrt(lensq) : (float3)(1.0f, 0.0f, 0.0f);
    float3 t2 = cross(vh, t1);
    float r = sqrt(u.x), phi = 2.0f * RCL_PI * u.y;
    float p1 = r * cos(phi), p2 = r * sin(phi);
    float sw = 0.5f * (1.0f + vh.z);
    p2 = (1.0f - sw) * sqrt(fmax(0.0f, 1.0f - p1 * p1)) + sw * p2;
    float3 nh = p1 * t1 + p2 * t2 + sqrt(fmax(0.0f, 1.0f - p1 * p1 - p2 * p2)) * vh;
    return normalize((float3)(alpha * nh.x, alpha * nh.y, fmax(1e-6f, nh.z)));
}

/* Glossy reflection lobe: pdf of wo when sampled via mf_sample (Beckmann: D cos; GGX: visible
 * normals). */
inline float mf_reflect_pdf(int ggx, float alpha, float3 wi, float3 wo)
{
    float3 m = normalize(wi + wo);
    float dm = dot(wo, m);
    if (dm <= 0.0f || wo.z <= 0.0f) return 0.0f;
    if (ggx) {
        float di = dot(wi, m);
        if (di <= 0.0f || wi.z <= 0.0f) return 0.0f;
        return mf_G1(1, alpha, wi, m) * di * mf_D(1, alpha, m) / wi.z / (4.0f * dm);
    }
    return mf_D(ggx, alpha, m) * m.z / (4.0f * dm);
}

/* }}} */

inline float3 reflect_local(float3 w) { return (float3)(-w.x, -w.y, w.z); }

/* Rough plastics: Mitsuba's tabulated external transmittance 1 - R(cos) of the rough
 * dielectric interface (RCL_ROUGH_TABLE entries at cos = i / (n - 1), linear interpolation;
 * computed on the host, radiosity_cl/render/buffers.py pack_rough_tables). */
inline float rough_transmittance(global const float* tab, float c)
{
    float x = c * (float)(RCL_ROUGH_TABLE - 1);
    int i = min((int)x, RCL_ROUGH_TABLE - 2);
    float w1 = x - (float)i;
    return (1.0f - w1) * tab[i] + w1 * tab[i + 1];
}

/* Fresnel-like weight of a plastic's specular lobe seen from cos_i: smooth Fresnel for plastic,
 * 1 - tabulated transmittance for roughplastic. */
inline float plastic_spec_weight(const Material* m, global const float* tab, float cos_i)
{
    if (m->info.x == MAT_ROUGHPLASTIC) return 1.0f - rough_transmittance(tab, cos_i);
    return fresnel_r(cos_i, m->transmit.w);
}

/* Probability of sampling the specular/glossy lobe of a plastic from wi. */
inline float plastic_prob_specular(const Material* m, global const float* tab, float cos_i, int lobes)
{
    int spec_lobe = m->info.x == MAT_PLASTIC ? LOBE_DELTA : LOBE_GLOSSY;
    int has_spec = (lobes & spec_lobe) != 0, has_diff = (lobes & LOBE_DIFFUSE) != 0;
    if (has_spec != has_diff) return has_spec ? 1.0f : 0.0f;
    float f_i = plastic_spec_weight(m, tab, cos_i);
    float ssw = m->diffuse.w;
    float ps = f_i * ssw, pd = (1.0f - f_i) * (1.0f - ssw);
    return ps / (ps + pd);
}

inline float3 plastic_diffuse_eval(const Material* m, global const float* tab, float3 rho, float3 wi, float3 wo)
{
    float eta = m->transmit.w;
    float f_i = plastic_spec_weight(m, tab, wi.z), f_o = plastic_spec_weight(m, tab, wo.z);
    float3 diff = rho / (1.0f - (m->k.w > 0.5f ? rho * m->eta.w : (float3)(m->eta.w)));
    return diff * (wo.z * RCL_INV_PI) * (1.0f / (eta * eta)) * (1.0f - f_i) * (1.0f - f_o);
}

/* Albedo of the diffuse lobe seen from wi: int f_diffuse cos dw_o. What a diffuse vertex
 * reflects of uniformly incident irradiance H is albedo * H / pi (two-pass ambient, Reichert).
 * Plastics: rho_eff (1 - F_i) E_o / eta^2 with E_o = int (1 - F(mu)) 2 mu dmu (host: k.x). */
inline float3 diffuse_albedo(const Material* m, global const float* tab, float3 rho, float3 wi)
{
    int type = m->info.x;
    if (type == MAT_DIFFUSE) return rho;
    if (type != MAT_PLASTIC && type != MAT_ROUGHPLASTIC) return (float3)(0.0f);
    if (wi.z <= 0.0f) return (float3)(0.0f);
    float eta = m->transmit.w;
    float3 diff = rho / (1.0f - (m->k.w > 0.5f ? rho * m->eta.w : (float3)(m->eta.w)));
    return diff * ((1.0f - plastic_spec_weight(m, tab, wi.z)) * m->k.x / (eta * eta));
}

/* f * cos(theta_o) for the non-delta lobes in *lobes*. wi.z > 0 expected for opaque types. */
inline float3 bsdf_eval(const Material* m, global const float* tab, float3 rho, float3 wi, float3 wo, int lobes)
{
    int type = m->info.x;
    float3 zero = (float3)(0.0f);
    if (type == MAT_DIELECTRIC || type == MAT_THINDIELECTRIC || type == MAT_CONDUCTOR) return zero;
    if (wi.z <= 0.0f || wo.z <= 0.0f) return zero;
    float3 v = zero;
    if (type == MAT_DIFFUSE) {
        if (lobes & LOBE_DIFFUSE) v = rho * (wo.z * RCL_INV_PI);
        return v;
    }
    if (type == MAT_PLASTIC || type == MAT_ROUGHPLASTIC) {
        if (lobes & LOBE_DIFFUSE) v += plastic_diffuse_eval(m, tab, rho, wi, wo);
    }
    if ((type == MAT_ROUGHPLASTIC || type == MAT_ROUGHCONDUCTOR) && (lobes & LOBE_GLOSSY)) {
        int ggx = m->info.z;
        float alpha = m->specular.w;
        float3 h = normalize(wi + wo);
        float D = mf_D(ggx, alpha, h);
        float G = mf_G1(ggx, alpha, wi, h) * mf_G1(ggx, alpha, wo, h);
        float3 F = type == MAT_ROUGHCONDUCTOR ? fresnel_conductor(dot(wi, h), m->eta.xyz, m->k.xyz)
                                              : (float3)(fresnel_r(dot(wi, h), m->transmit.w));
        v += m->specular.xyz * F * (D * G / (4.0f * wi.z));
    }
    return v;
}

/* Solid-angle pdf of bsdf_sample(..., lobes) producing wo (0 for delta lobes). */
inline float bsdf_pdf(const Material* m, global const float* tab, float3 wi, float3 wo, int lobes)
{
    int type = m->info.x;
    if (wi.z <= 0.0f || wo.z <= 0.0f) return 0.0f;
    if (type == MAT_DIFFUSE) return (lobes & LOBE_DIFFUSE) ? wo.z * RCL_INV_PI : 0.0f;
    if (type == MAT_PLASTIC) {
        float ps = plastic_prob_specular(m, tab, wi.z, lobes);
        return (lobes & LOBE_DIFFUSE) ? (1.0f - ps) * wo.z * RCL_INV_PI : 0.0f;
    }
    if (type == MAT_ROUGHPLASTIC) {
        float ps = plastic_prob_specular(m, tab, wi.z, lobes);
        float p = 0.0f;
        if (lobes & LOBE_DIFFUSE) p += (1.0f - ps) * wo.z * RCL_INV_PI;
        if (lobes & LOBE_GLOSSY) p += ps * mf_reflect_pdf(m->info.z, m->specular.w, wi, wo);
        return p;
    }
    if (type == MAT_ROUGHCONDUCTOR) return (lobes & LOBE_GLOSSY) ? mf_reflect_pdf(m->info.z, m->specular.w, wi, wo) : 0.0f;
    return 0.0f;
}

/* Sample wo for the lobes in *lobes*. Returns the weight f cos / pdf (0: absorbed).
 * *pdf is the solid-angle pdf (for delta lobes: the discrete probability), *sampled the lobe
 * bit, *eta the relative index crossed (1 when reflecting). */
inline float3 bsdf_sample(const Material* m, global const float* tab, float3 rho, float3 wi, float u1, float2 u2, int lobes,
                          float3* wo, float* pdf, int* sampled, float* eta_out)
{
    int type = m->info.x;
    float3 zero = (float3)(0.0f);
    *eta_out = 1.0f;
    *pdf = 0.0f;
    *sampled = 0;
    if (type == MAT_DIELECTRIC) {
        if (!(lobes & LOBE_DELTA)) return zero;
        float cos_t, eta_ti;
        float eta = m->transmit.w;
        float r = fresnel_dielectric(wi.z, eta, &cos_t, &eta_ti);
        *sampled = LOBE_DELTA;
        if (u1 <= r) {
            *wo = reflect_local(wi);
            *pdf = r;
            return m->specular.xyz;
        }
        *wo = (float3)(-eta_ti * wi.x, -eta_ti * wi.y, cos_t);
        *pdf = 1.0f - r;
        *eta_out = wi.z >= 0.0f ? eta : 1.0f / eta;
        return m->transmit.xyz * (eta_ti * eta_ti);
    }
    if (type == MAT_THINDIELECTRIC) {
        if (!(lobes & LOBE_DELTA)) return zero;
        float r = fresnel_r(fabs(wi.z), m->transmit.w);
        float t = 1.0f - r;
        if (r < 1.0f) r += t * t * r / (1.0f - r * r);
        *sampled = LOBE_DELTA;
        if (u1 < r) { *wo = reflect_local(wi); *pdf = r; return m->specular.xyz; }
        *wo = -wi;
        *pdf = 1.0f - r;
        return m->transmit.xyz;
    }
    if (wi.z <= 0.0f) return zero;
    if (type == MAT_CONDUCTOR) {
        if (!(lobes & LOBE_DELTA)) return zero;
        *wo = reflect_local(wi);
        *pdf = 1.0f;
        *sampled = LOBE_DELTA;
        return m->specular.xyz * fresnel_conductor(wi.z, m->eta.xyz, m->k.xyz);
    }
    if (type == MAT_DIFFUSE) {
        if (!(lobes & LOBE_DIFFUSE)) return zero;
        *wo = square_to_cosine_hemisphere(u2);
        *pdf = wo->z * RCL_INV_PI;
        *sampled = LOBE_DIFFUSE;
        return wo->z > 0.0f ? rho : zero;
    }
    if (type == MAT_PLASTIC) {
        float ps = plastic_prob_specular(m, tab, wi.z, lobes);
        if (u1 < ps) {
            *wo = reflect_local(wi);
            *pdf = ps;
            *sampled = LOBE_DELTA;
            return m->specular.xyz * (fresnel_r(wi.z, m->transmit.w) / ps);
        }
        if (!(lobes & LOBE_DIFFUSE)) return zero;
        *wo = square_to_cosine_hemisphere(u2);
        *sampled = LOBE_DIFFUSE;
        *pdf = (1.0f - ps) * wo->z * RCL_INV_PI;
        if (*pdf <= 0.0f) return zero;
        return plastic_diffuse_eval(m, tab, rho, wi, *wo) / *pdf;
    }
    /* rough plastic / rough conductor: pick a lobe, then evaluate the mixture pdf */
    int mask = lobes & mat_lobes(type);
    if (!mask) return zero;
    float ps = type == MAT_ROUGHPLASTIC ? plastic_prob_specular(m, tab, wi.z, mask) : 1.0f;
    if (u1 < ps) {
        float3 h = m->info.z ? mf_sample_visible_ggx(m->specular.w, wi, u2) : mf_sample(0, m->specular.w, u2);
        *wo = 2.0f * dot(wi, h) * h - wi;
        *sampled = LOBE_GLOSSY;
    } else {
        *wo = square_to_cosine_hemisphere(u2);
        *sampled = LOBE_DIFFUSE;
    }
    if (wo->z <= 0.0f) return zero;
    *pdf = bsdf_pdf(m, tab, wi, *wo, mask);
    if (!(*pdf > 0.0f)) return zero;
    return bsdf_eval(m, tab, rho, wi, *wo, mask) / *pdf;
}

#endif

/* lights.h — emitters that are not shapes: point, spot, directional, constant, envmap (Mitsuba 3's
 * plugins and conventions), shared by the render kernels and the first pass's deposit.
 *
 * Why a header of its own: the render methods (render.cl's direct-light stage, emission on escape)
 * and the radiosity pass (light_deposit.cl: the irradiance these lights put on elements) must
 * evaluate and sample the same lights in the same way; only compiled where a scene has such
 * lights (RCL_HAS_LIGHTS, RCL_HAS_ENVMAP from Scene.features()).
 *
 * A light record is LIGHT_STRIDE float4 (packed by radiosity_cl/render/lights.py):
 *   r0 position.xyz (point, spot; recentred), w: as_int = offset of the envmap's CDFs in env_cdf
 *   r1 direction the light travels (spot axis, directional), w: cos(cutoff)
 *   r2 colour: intensity (point, spot), irradiance (directional), radiance (constant), scale
 *      (envmap); w: cos(beam_width)
 *   r3..r5 rows of the envmap's world -> local rotation; w: cutoff (radians), 1 / (cutoff -
 *      beam_width) (0 when equal), R the radius of the scene's bounding sphere
 *   r6 as_int: type (LIGHT_*), envmap width W, height H, offset of its texels in env_data
 * The envmap follows Mitsuba's envmap.cpp: direction d (local, +y up) -> (u, v) = (atan2(d.x, -d.z)
 * / 2 pi, acos(d.y) / pi); texel (i, j) sits at (u, v) = ((i + 0.5) / W, j / (H - 1)) (pixel
 * centres across, the first and last rows on the poles), bilinear in between, periodic in u. In
 * the shifted s = u - 0.5 / W (mod 1) texel i is at s = i / W. Sampling is by a piecewise-constant
 * 2D distribution over (s, v) on the W x (H - 1) cells of that grid, weight = the cell's mean luminance times sin(theta) at its
 * centre (Pharr, Jakob & Humphreys 2023, sec. 12.5.2; Mitsuba uses a bilinear one; any pdf that
 * covers the map gives the same expected image): a marginal CDF over rows (H entries from 0 to
 * 1) and per row a conditional CDF over columns (W + 1 entries), so pdf(u, v) = W (H - 1) p_row
 * p_col and the solid-angle pdf is pdf(u, v) / (2 pi^2 sin theta).
 */
#ifndef RCL_LIGHTS_H
#define RCL_LIGHTS_H

#include "sampling.h"
/* LIGHT_* types, LIGHT_STRIDE */
#include "interface.h"

#define LIGHT_PARAMS global const float4 *lights, global const float4 *env_data, global const float *env_cdf
#define LIGHT_ARGS lights, env_data, env_cdf

#define LREC(i, k) lights[(size_t)(i) * LIGHT_STRIDE + (k)]

inline int light_type(LIGHT_PARAMS, int i) { return as_int(LREC(i, 6).x); }

inline bool light_is_delta(int type) { return type <= LIGHT_DIRECTIONAL; }

/* {{{ envmap */

inline float3 env_to_local(LIGHT_PARAMS, int i, float3 d)
{
    return (float3)(dot(LREC(i, 3).xyz, d), dot(LREC(i, 4).xyz, d), dot(LREC(i, 5).xyz, d));
}

inline float3 env_to_world(LIGHT_PARAMS, int i, float3 d)
{
    /* the rotation's transpose (the loader accepts rotations only) */
    return normalize(d.x * LREC(i, 3).xyz + d.y * LREC(i, 4).xyz + d.z * LREC(i, 5).xyz);
}

/* (u, v) in [0, 1)^2 of a local direction (Mitsuba's envmap eval) */
inline float2 env_uv(float3 dl)
{
    float u = atan2(dl.x, -dl.z) * RCL_INV_2PI;
    float v = acos(clamp(dl.y, -1.0f, 1.0f)) * RCL_INV_PI;
    u -= floor(u);
    return (float2)(u, v);
}

/* (s, v) of (u, v): the texel grid's own coordinates (see the header) */
inline float2 env_shift(float2 uv, int W)
{
    float s = uv.x - 0.5f / (float)W;
    return (float2)(s - floor(s), uv.y);
}

/* the map's bilinear value at grid coordinates (s, v), times its scale */
inline float3 env_lookup(LIGHT_PARAMS, int i, float2 sv)
{
    int4 info = as_int4(LREC(i, 6));
    int W = info.y, H = info.z;
    global const float4* tex = env_data + info.w;
    float px = sv.x * (float)W, py = sv.y * (float)(H - 1);
    int x0 = min((int)px, W - 1), y0 = min((int)py, H - 2);
    float wx = px - (float)x0, wy = py - (float)y0;
    int x1 = x0 + 1 >= W ? 0 : x0 + 1;
    float3 c00 = tex[y0 * W + x0].xyz, c10 = tex[y0 * W + x1].xyz;
    float3 c01 = tex[(y0 + 1) * W + x0].xyz, c11 = tex[(y0 + 1) * W + x1].xyz;
    float3 c = (1.0f - wy) * ((1.0f - wx) * c00 + wx * c10) + wy * ((1.0f - wx) * c01 + wx * c11);
    return c * LREC(i, 2).xyz;
}

/* the largest k in [0, n - 1) with cdf[k] <= x (cdf[0] = 0, cdf[n - 1] = 1) */
inline int cdf_find(global const float* cdf, int n, float x)
{
    int lo = 0, hi = n - 2;
    while (lo < hi) {
        int mid = (lo + hi + 1) >> 1;
        if (cdf[mid] <= x) lo = mid; else hi = mid - 1;
    }
    return lo;
}

/* pdf over (s, v) (= over (u, v)) of env_sample_sv */
inline float env_pdf_sv(LIGHT_PARAMS, int i, float2 uv)
{
    int4 info = as_int4(LREC(i, 6));
    int W = info.y, H = info.z;
    global const float* marg = env_cdf + as_int(LREC(i, 0).w);
    int col = min((int)(uv.x * (float)W), W - 1), row = min((int)(uv.y * (float)(H - 1)), H - 2);
    global const float* cond = marg + H + row * (W + 1);
    return (float)W * (float)(H - 1) * (marg[row + 1] - marg[row]) * (cond[col + 1] - cond[col]);
}

/* grid coordinates (s, v) from the distribution, *pdf their density */
inline float2 env_sample_sv(LIGHT_PARAMS, int i, float2 u, float* pdf)
{
    int4 info = as_int4(LREC(i, 6));
    int W = info.y, H = info.z;
    global const float* marg = env_cdf + as_int(LREC(i, 0).w);
    int row = cdf_find(marg, H, u.y);
    float pr = marg[row + 1] - marg[row];
    global const float* cond = marg + H + row * (W + 1);
    int col = cdf_find(cond, W + 1, u.x);
    float pc = cond[col + 1] - cond[col];
    float tv = pr > 0.0f ? clamp((u.y - marg[row]) / pr, 0.0f, 1.0f) : 0.5f;
    float tu = pc > 0.0f ? clamp((u.x - cond[col]) / pc, 0.0f, 1.0f) : 0.5f;
    *pdf = (float)W * (float)(H - 1) * pr * pc;
    /* keep (u, v) inside the sampled cell: float rounding at its edge would look the pdf up in the
     * neighbour */
    float uu = min(((float)col + tu) / (float)W, ((float)col + 0.99999f) / (float)W);
    float vv = min(((float)row + tv) / (float)(H - 1), ((float)row + 0.99999f) / (float)(H - 1));
    return (float2)(uu, vv);
}

/* }}} */

/* Radiance of infinite light i (constant or envmap) along a ray leaving the scene in direction d,
 * and *pdf the solid-angle pdf with which sample_analytic would pick d (the light's pick
 * probability not included). 0 for the delta lights. */
inline float3 light_escaped(LIGHT_PARAMS, int i, float3 d, float* pdf)
{
    int type = light_type(LIGHT_ARGS, i);
    *pdf = 0.0f;
    if (type == LIGHT_CONSTANT) {
        *pdf = 0.25f * RCL_INV_PI;
        return LREC(i, 2).xyz;
    }
#ifdef RCL_HAS_ENVMAP
    if (type == LIGHT_ENVMAP) {
        float3 dl = env_to_local(LIGHT_ARGS, i, d);
        float2 sv = env_shift(env_uv(dl), as_int(LREC(i, 6).y));
        float sin_t = sqrt(fmax(0.0f, 1.0f - dl.y * dl.y));
        float p = env_pdf_sv(LIGHT_ARGS, i, sv);
        *pdf = sin_t > 0.0f ? p / (2.0f * RCL_PI * RCL_PI * sin_t) : 0.0f;
        return env_lookup(LIGHT_ARGS, i, sv);
    }
#endif
    return (float3)(0.0f);
}

/* Mitsuba's spot falloff: 1 inside beam_width, linear in the angle to 0 at cutoff_angle. */
inline float spot_falloff(LIGHT_PARAMS, int i, float cos_t)
{
    if (!(cos_t > LREC(i, 1).w)) return 0.0f;
    if (cos_t >= LREC(i, 2).w) return 1.0f;
    return (LREC(i, 3).w - acos(clamp(cos_t, -1.0f, 1.0f))) * LREC(i, 4).w;
}

/* Sample light i from point x with the numbers u: returns what arrives at x per unit of the
 * estimator (radiance for constant/envmap, I * falloff / r^2 for point and spot, the irradiance
 * for directional), *wo the unit direction to the light, *pdf the solid-angle pdf (1 for the delta
 * lights, which are evaluated, not sampled), *lp, *ln the shadow ray's end and a normal there
 * (facing x; far outside the scene for the infinite lights). */
inline float3 sample_analytic(LIGHT_PARAMS, int i, float3 x, float2 u, float3* wo, float* pdf, float3* lp,
                              float3* ln)
{
    int type = light_type(LIGHT_ARGS, i);
    *pdf = 0.0f;
    if (type == LIGHT_POINT || type == LIGHT_SPOT) {
        float3 d = LREC(i, 0).xyz - x;
        float d2 = dot(d, d);
        if (!(d2 > 0.0f)) return (float3)(0.0f);
        float3 w = d * rsqrt(d2);
        float fall = type == LIGHT_SPOT ? spot_falloff(LIGHT_ARGS, i, -dot(w, LREC(i, 1).xyz)) : 1.0f;
        if (!(fall > 0.0f)) return (float3)(0.0f);
        *wo = w; *pdf = 1.0f; *lp = LREC(i, 0).xyz; *ln = -w;
        return LREC(i, 2).xyz * (fall / d2);
    }
    float R = LREC(i, 5).w;
    float3 w;
    float3 le;
    if (type == LIGHT_DIRECTIONAL) {
        w = -LREC(i, 1).xyz;
        *pdf = 1.0f;
        le = LREC(i, 2).xyz;
    } else if (type == LIGHT_CONSTANT) {
        float z = 1.0f - 2.0f * u.x, r = sqrt(fmax(0.0f, 1.0f - z * z)), phi = 2.0f * RCL_PI * u.y;
        w = (float3)(r * cos(phi), r * sin(phi), z);
        *pdf = 0.25f * RCL_INV_PI;
        le = LREC(i, 2).xyz;
    }
#ifdef RCL_HAS_ENVMAP
    else if (type == LIGHT_ENVMAP) {
        float puv;
        float2 sv = env_sample_sv(LIGHT_ARGS, i, u, &puv);
        float theta = sv.y * RCL_PI, phi = (sv.x + 0.5f / (float)as_int(LREC(i, 6).y)) * 2.0f * RCL_PI;
        float st = sin(theta);
        if (!(puv > 0.0f) || !(st > 0.0f)) return (float3)(0.0f);
        float3 dl = (float3)(st * sin(phi), cos(theta), -st * cos(phi));
        w = env_to_world(LIGHT_ARGS, i, dl);
        *pdf = puv / (2.0f * RCL_PI * RCL_PI * st);
        le = env_lookup(LIGHT_ARGS, i, sv);
    }
#endif
    else return (float3)(0.0f);
    *wo = w; *lp = x + (2.0f * R) * w; *ln = -w;
    return le;
}

#endif

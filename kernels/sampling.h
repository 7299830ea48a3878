/* sampling.h — counter-based random numbers and the warps every render method uses.
 *
 * Why: every random number is Philox4x32-10 keyed by (seed, pixel) with the counter
 * (sample, dimension, stream): the same seed gives the same image whatever the launch
 * split or device, and a test can recompute any sample's numbers on the host.
 * The warps follow Mitsuba 3's conventions (square_to_cosine_hemisphere, concentric disk,
 * uniform triangle) so images can be compared with it sample for sample in distribution.
 */
#ifndef RCL_SAMPLING_H
#define RCL_SAMPLING_H

#include <pyopencl-random123/philox.cl>

#define RCL_PI      3.14159265358979323846f
#define RCL_INV_PI  0.31830988618379067154f
#define RCL_INV_2PI 0.15915494309189533577f

/* A stream of uniform numbers: one Philox block (4 numbers) per dimension counter step. */
typedef struct {
    uint key0, key1;   /* seed, pixel */
    uint sample;       /* sample index within the pixel */
    uint dim;          /* next counter block */
    uint stream;       /* separate streams (e.g. pixel film position vs. path) */
    uint used;         /* numbers consumed from buf */
    float buf[4];
} Rng;

/* 24 high bits -> [0, 1) exactly representable in float32 (never returns 1). */
inline float rcl_u01(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }

inline void rng_block(Rng* r)
{
    philox4x32_key_t k = {{r->key0, r->key1}};
    philox4x32_ctr_t c = {{r->sample, r->dim, r->stream, 0x52434c21u}};
    philox4x32_ctr_t o = philox4x32(c, k);
    r->buf[0] = rcl_u01(o.v[0]);
    r->buf[1] = rcl_u01(o.v[1]);
    r->buf[2] = rcl_u01(o.v[2]);
    r->buf[3] = rcl_u01(o.v[3]);
    r->dim += 1;
    r->used = 0;
}

inline Rng rng_make(uint seed, uint pixel, uint sample, uint stream)
{
    Rng r;
    r.key0 = seed; r.key1 = pixel; r.sample = sample; r.dim = 0; r.stream = stream; r.used = 4;
    r.buf[0] = r.buf[1] = r.buf[2] = r.buf[3] = 0.0f;
    return r;
}

inline float rng_1d(Rng* r)
{
    if (r->used >= 4) rng_block(r);
    return r->buf[r->used++];
}

inline float2 rng_2d(Rng* r)
{
    float a = rng_1d(r);
    float b = rng_1d(r);
    return (float2)(a, b);
}

/* {{{ warps */

/* Shirley-Chiu concentric map of the unit square to the unit disk (Mitsuba's
 * square_to_uniform_disk_concentric). */
inline float2 square_to_disk_concentric(float2 u)
{
    float x = 2.0f * u.x - 1.0f, y = 2.0f * u.y - 1.0f;
    if (x == 0.0f && y == 0.0f) return (float2)(0.0f, 0.0f);
    float r, phi;
    if (fabs(x) > fabs(y)) { r = x; phi = (RCL_PI / 4.0f) * (y / x); }
    else { r = y; phi = (RCL_PI / 2.0f) - (RCL_PI / 4.0f) * (x / y); }
    return (float2)(r * cos(phi), r * sin(phi));
}

/* Cosine-weighted hemisphere around +z; pdf = cos(theta) / pi. */
inline float3 square_to_cosine_hemisphere(float2 u)
{
    float2 d = square_to_disk_concentric(u);
    float z = sqrt(fmax(0.0f, 1.0f - d.x * d.x - d.y * d.y));
    return (float3)(d.x, d.y, z);
}

/* Uniform point on a triangle as barycentrics (b1, b2) of vertices 1 and 2. */
inline float2 square_to_triangle(float2 u)
{
    float s = sqrt(u.x);
    return (float2)(u.y * s, 1.0f - s) ;
}

/* Power heuristic (beta = 2), Mitsuba's mis_weight. */
inline float mis_power(float a, float b)
{
    a *= a; b *= b;
    float w = a / (a + b);
    return (a + b) > 0.0f && isfinite(w) ? w : 0.0f;
}

/* An orthonormal frame around unit n (Duff et al. 2017, as Mitsuba's coordinate_system). */
inline void make_frame(float3 n, float3* s, float3* t)
{
    float sign = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (sign + n.z);
    float b = n.x * n.y * a;
    *s = (float3)(1.0f + sign * n.x * n.x * a, sign * b, -sign * n.x);
    *t = (float3)(b, sign + n.y * n.y * a, -n.y);
}

inline float3 to_world_frame(float3 v, float3 s, float3 t, float3 n) { return v.x * s + v.y * t + v.z * n; }
inline float3 to_local_frame(float3 v, float3 s, float3 t, float3 n) { return (float3)(dot(v, s), dot(v, t), dot(v, n)); }

inline float rcl_luminance(float3 c) { return 0.212671f * c.x + 0.715160f * c.y + 0.072169f * c.z; }

/* Solid angle of triangle (a, b, c) seen from x (Van Oosterom & Strackee 1983). */
inline float solid_angle(float3 x, float3 a, float3 b, float3 c, float3* ua, float3* ub, float3* uc)
{
    *ua = normalize(a - x); *ub = normalize(b - x); *uc = normalize(c - x);
    float det = fabs(dot(*ua, cross(*ub, *uc)));
    float den = 1.0f + dot(*ua, *ub) + dot(*ub, *uc) + dot(*uc, *ua);
    return 2.0f * atan2(det, den);
}

/* Spherical triangles smaller than this (steradians) are sampled by area: there the 1/r^2
 * factor varies little over the triangle, so area sampling is nearly as good, and Arvo's warp
 * (about as costly as the shadow ray itself on PoCL: acos, sin, cos, atan2) would halve the
 * shadow-ray rate; it also loses float32 precision on tiny triangles. */
#define SPHERICAL_MIN_SOLID_ANGLE 0.1f

/* Arvo (1995), "Stratified sampling of spherical triangles": a unit direction uniform in the
 * solid angle of the spherical triangle (A, B, C) of area `area`. */
inline float3 sample_spherical_triangle(float3 A, float3 B, float3 C, float area, float2 u)
{
    float3 nab = normalize(cross(A, B)), nac = normalize(cross(A, C));
    float cos_alpha = clamp(dot(nab, nac), -1.0f, 1.0f);
    float sin_alpha = sqrt(fmax(0.0f, 1.0f - cos_alpha * cos_alpha));
    float cos_c = dot(A, B);
    float ah = u.x * area;
    float alpha = acos(cos_alpha);
    float s = sin(ah - alpha), t = cos(ah - alpha);
    float uu = t - cos_alpha;
    float vv = s + sin_alpha * cos_c;
    float q = ((vv * t - uu * s) * cos_alpha - vv) / ((vv * s + uu * t) * sin_alpha);
    q = clamp(q, -1.0f, 1.0f);
    float3 ca = C - dot(C, A) * A;
    float l = length(ca);
    float3 Ch = q * A + sqrt(fmax(0.0f, 1.0f - q * q)) * (l > 0.0f ? ca / l : ca);
    float z = 1.0f - u.y * (1.0f - dot(Ch, B));
    float3 cb = Ch - dot(Ch, B) * B;
    float lb = length(cb);
    return z * B + sqrt(fmax(0.0f, 1.0f - z * z)) * (lb > 0.0f ? cb / lb : cb);
}

/* }}} */

#endif

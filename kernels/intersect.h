/* intersect.h — watertight ray/triangle test and robust ray spawning.
 *
 * Why: Moller-Trumbore leaks rays through shared edges (~10% of edge-aimed rays here); the
 * Woop-Benthin-Wald (JCGT 2013) test shears the triangle into ray space so that the edge
 * functions of a shared edge are computed from identical operands in both triangles, and
 * falls back to double when an edge function is exactly 0. It is only watertight if the
 * compiler does not fuse a*b-c*d into an FMA: PoCL contracts by default, so every function
 * here opens its body with `#pragma OPENCL FP_CONTRACT OFF` (block scope: kernels that
 * include this header keep contraction everywhere else). Do not build with
 * -cl-fast-relaxed-math / -cl-mad-enable.
 *
 * Two-sided: a back-face hit is a hit. offset_ray is Waechter & Binder, "A Fast and Robust
 * Method for Avoiding Self-Intersection", Ray Tracing Gems (2019), ch. 6.
 */
#ifndef RCL_INTERSECT_H
#define RCL_INTERSECT_H

#include "types.h"

#if defined(cl_khr_fp64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#define RCL_WT_DOUBLE 1
#endif

/* PoCL compiles most vector builtins (fmin/fmax/any/select/vstoreN/fabs/copysign) as out-of-line
 * calls, and does not inline big functions: in the hot paths we use operators and bit tricks
 * instead, and force inlining. */
#define RCL_INLINE inline __attribute__((always_inline))
#define RCL_MIN(a, b) ((a) < (b) ? (a) : (b))
#define RCL_MAX(a, b) ((a) > (b) ? (a) : (b))
RCL_INLINE bool rcl_any4(int4 m) { int2 a = m.lo | m.hi; return (a.x | a.y) < 0; }
RCL_INLINE bool rcl_any8(int8 m) { int4 a = m.lo | m.hi; int2 b = a.lo | a.hi; return (b.x | b.y) < 0; }
RCL_INLINE float rcl_fabs(float x) { return as_float(as_int(x) & 0x7fffffff); }
RCL_INLINE float rcl_copysign(float m, float s) { return as_float((as_int(m) & 0x7fffffff) | (as_int(s) & (int)0x80000000)); }

/* Per-ray constants of the watertight test. */
typedef struct {
    int kx, ky, kz;        /* axis permutation: kz = dominant direction axis */
    float Sx, Sy, Sz;      /* shear constants */
    float ox, oy, oz;      /* origin, permuted (kx, ky, kz) */
} WatertightRay;

RCL_INLINE float rcl_comp(float3 v, int k) { return k == 0 ? v.x : (k == 1 ? v.y : v.z); }

RCL_INLINE WatertightRay watertight_setup(float3 org, float3 dir)
{
    #pragma OPENCL FP_CONTRACT OFF
    WatertightRay r;
    float3 ad = (float3)(rcl_fabs(dir.x), rcl_fabs(dir.y), rcl_fabs(dir.z));
    int kz = (ad.x >= ad.y) ? ((ad.x >= ad.z) ? 0 : 2) : ((ad.y >= ad.z) ? 1 : 2);
    int kx = kz == 2 ? 0 : kz + 1;
    int ky = kx == 2 ? 0 : kx + 1;
    float dz = rcl_comp(dir, kz);
    if (dz < 0.0f) { int t = kx; kx = ky; ky = t; }   /* keep winding */
    r.kx = kx; r.ky = ky; r.kz = kz;
    r.Sx = rcl_comp(dir, kx) / dz;
    r.Sy = rcl_comp(dir, ky) / dz;
    r.Sz = 1.0f / dz;
    r.ox = rcl_comp(org, kx); r.oy = rcl_comp(org, ky); r.oz = rcl_comp(org, kz);
    return r;
}

/* Watertight test of one triangle given its permuted vertex coordinates (a[kx], a[ky], a[kz], ...).
 * On a hit with 0 < t < *t_best: updates *t_best, *u, *v (weights of vertices 1 and 2), returns true. */
RCL_INLINE bool watertight_permuted(const WatertightRay* r,
                                float a_x, float a_y, float a_z, float b_x, float b_y, float b_z,
                                float c_x, float c_y, float c_z, float* t_best, float* u, float* v)
{
    #pragma OPENCL FP_CONTRACT OFF
    float Az = a_z - r->oz, Bz = b_z - r->oz, Cz = c_z - r->oz;
    float Ax = (a_x - r->ox) - r->Sx * Az, Ay = (a_y - r->oy) - r->Sy * Az;
    float Bx = (b_x - r->ox) - r->Sx * Bz, By = (b_y - r->oy) - r->Sy * Bz;
    float Cx = (c_x - r->ox) - r->Sx * Cz, Cy = (c_y - r->oy) - r->Sy * Cz;
    float U = Cx * By - Cy * Bx;
    float V = Ax * Cy - Ay * Cx;
    float W = Bx * Ay - By * Ax;
#ifdef RCL_WT_DOUBLE
    if (U == 0.0f || V == 0.0f || W == 0.0f) {
        U = (float)((double)Cx * (double)By - (double)Cy * (double)Bx);
        V = (float)((double)Ax * (double)Cy - (double)Ay * (double)Cx);
        W = (float)((double)Bx * (double)Ay - (double)By * (double)Ax);
    }
#endif
    if ((U < 0.0f || V < 0.0f || W < 0.0f) && (U > 0.0f || V > 0.0f || W > 0.0f)) return false;
    float det = U + V + W;
    if (det == 0.0f) return false;
    float T = U * (r->Sz * Az) + V * (r->Sz * Bz) + W * (r->Sz * Cz);
    float t = T / det;
    if (!(t > 0.0f && t < *t_best)) return false;
    *t_best = t;
    *u = V / det;
    *v = W / det;
    return true;
}

/* Four triangles at once (a leaf packet). p points at the packet: p[0..2] = v0.xyz, p[3..5] = v1.xyz,
 * p[6..8] = v2.xyz (each float4 over the 4 lanes), p[9] = prim ids (int bits, -1 = empty lane).
 * Returns the lane of the closest hit with 0 < t < *t_best (updating *t_best, *u, *v), or -1. */
RCL_INLINE int watertight4_core(const WatertightRay* r, float4 a_x, float4 a_y, float4 a_z,
                            float4 b_x, float4 b_y, float4 b_z, float4 c_x, float4 c_y, float4 c_z,
                            int4 prim, float* t_best, float* u, float* v)
{
    #pragma OPENCL FP_CONTRACT OFF
    float4 Az = a_z - r->oz, Bz = b_z - r->oz, Cz = c_z - r->oz;
    float4 Ax = (a_x - r->ox) - r->Sx * Az, Ay = (a_y - r->oy) - r->Sy * Az;
    float4 Bx = (b_x - r->ox) - r->Sx * Bz, By = (b_y - r->oy) - r->Sy * Bz;
    float4 Cx = (c_x - r->ox) - r->Sx * Cz, Cy = (c_y - r->oy) - r->Sy * Cz;
    float4 U = Cx * By - Cy * Bx;
    float4 V = Ax * Cy - Ay * Cx;
    float4 W = Bx * Ay - By * Ax;
    int4 valid = prim >= 0;
#ifdef RCL_WT_DOUBLE
    int4 zero = valid & ((U == 0.0f) | (V == 0.0f) | (W == 0.0f));
    if (rcl_any4(zero)) {
        double4 dAx = convert_double4(Ax), dAy = convert_double4(Ay), dBx = convert_double4(Bx);
        double4 dBy = convert_double4(By), dCx = convert_double4(Cx), dCy = convert_double4(Cy);
        U = zero ? convert_float4(dCx * dBy - dCy * dBx) : U;
        V = zero ? convert_float4(dAx * dCy - dAy * dCx) : V;
        W = zero ? convert_float4(dBx * dAy - dBy * dAx) : W;
    }
#endif
    valid &= ~(((U < 0.0f) | (V < 0.0f) | (W < 0.0f)) & ((U > 0.0f) | (V > 0.0f) | (W > 0.0f)));
    float4 det = U + V + W;
    valid &= det != 0.0f;
    if (!rcl_any4(valid)) return -1;
    float4 T = U * (r->Sz * Az) + V * (r->Sz * Bz) + W * (r->Sz * Cz);
    float4 t = T / det;
    valid &= (t > 0.0f) & (t < *t_best);
    if (!rcl_any4(valid)) return -1;
    t = valid ? t : (float4)(INFINITY);
    float tb = RCL_MIN(RCL_MIN(t.s0, t.s1), RCL_MIN(t.s2, t.s3));
    int lane = (t.s0 == tb) ? 0 : (t.s1 == tb) ? 1 : (t.s2 == tb) ? 2 : 3;
    float4 uu = V / det, vv = W / det;
    const float* ua = (const float*)&uu;
    const float* va = (const float*)&vv;
    *t_best = tb;
    *u = ua[lane];
    *v = va[lane];
    return lane;
}

RCL_INLINE int watertight4(const WatertightRay* r, global const float4* p, float* t_best, float* u, float* v)
{
    return watertight4_core(r, p[r->kx], p[r->ky], p[r->kz], p[3 + r->kx], p[3 + r->ky], p[3 + r->kz],
                            p[6 + r->kx], p[6 + r->ky], p[6 + r->kz], as_int4(p[9]), t_best, u, v);
}

RCL_INLINE int watertight4_private(const WatertightRay* r, const float4* p, float* t_best, float* u, float* v)
{
    return watertight4_core(r, p[r->kx], p[r->ky], p[r->kz], p[3 + r->kx], p[3 + r->ky], p[3 + r->kz],
                            p[6 + r->kx], p[6 + r->ky], p[6 + r->kz], as_int4(p[9]), t_best, u, v);
}

/* Waechter & Binder: move p off the surface along the geometric normal ng (pointing to the side the
 * new ray leaves towards) by a few ulps of p (integer steps), or a tiny absolute step near 0. */
inline float3 offset_ray(float3 p, float3 ng)
{
    const float origin = 1.0f / 32.0f;
    const float float_scale = 1.0f / 65536.0f;
    const float int_scale = 256.0f;
    int3 of_i = convert_int3(int_scale * ng);
    float3 p_i = as_float3(as_int3(p) + select(of_i, -of_i, p < 0.0f));
    return select(p_i, p + float_scale * ng, fabs(p) < origin);
}

#endif

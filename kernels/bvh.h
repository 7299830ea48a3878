/* bvh.h — closest-hit and any-hit traversal of the 8-wide BVH built by radiosity_cl/geometry/bvh.py.
 *
 * Why this shape: PoCL runs one work-item's loop as scalar code (traversal loops are not
 * vectorised across work-items), so the SIMD comes from inside the work-item: the 8 children of a
 * node are slab-tested with float8 ops, and leaf triangles are tested 4 at a time (float4 packets,
 * watertight, intersect.h). Children are visited nearest-first (a short insertion sort onto the
 * stack) and skipped when their entry distance is beyond the closest hit so far.
 *
 * Slab test: near/far planes are picked per axis from the sign of the (safe) inverse direction
 * (no min/max swap); the child boxes are decoded from 8-bit planes rounded outwards on the host
 * (the decoded float box always contains the triangles), and the exit distance is scaled by
 * 1 + 2*gamma(3) (Ize 2013, pbrt-v3), so rounding never culls a box a ray really crosses.
 *
 * API (a contract other kernels code against):
 *   BVH_PARAMS / BVH_ARGS: kernel parameters / argument names of the BVH buffers
 *     (host: radiosity_cl.geometry.raycast.device_bvh(ctx, scene).args, same order);
 *   bool bvh_intersect(BVH_PARAMS, float3 org, float3 dir, float tmax, float time, Hit* hit):
 *     closest hit with 0 < t < tmax; hit->prim = index into scene.triangles, hit->u/v = weights of
 *     vertices 1 and 2. Back faces are hits. On a miss returns false with hit->t = INFINITY, prim = -1.
 *   bool bvh_occluded(BVH_PARAMS, float3 org, float3 dir, float tmax, float time): any hit with t < tmax.
 *   time in [0, 1] is the shutter time; used only when compiled with -DRCL_HAS_MOTION.
 * dir need not be normalised (t is in units of |dir|).
 *
 * Using it from another kernel: build the program with ctx.program(name, scene=scene) (so that
 * -DRCL_HAS_MOTION matches the packet layout device_bvh uploaded for that scene), pass
 * device_bvh(ctx, scene).args first, and launch with a small work-group (device/launch.py: LOCAL_SIZE = 64):
 * PoCL keeps every work-item's private traversal stack (1 KiB) in one block per work-group, and its
 * default work-groups of thousands of items stream MiBs of stack through the cache.
 */
#ifndef RCL_BVH_H
#define RCL_BVH_H

#include "types.h"
#include "intersect.h"

/* One wide node (128 bytes = 2 cache lines). Lane i: box origin + q * scale per axis (8-bit q,
 * power-of-two scale, rounded outwards on the host); count == 0 -> internal child node `child`;
 * count > 0 -> leaf of `count` 4-triangle packets starting at packet `child`; empty lanes have
 * q_lo = 255 > q_hi = 0 and child = -1 (never hit). */
typedef struct {
    float4 origin;
    float4 scale;
    int8 child;
    uchar8 qlo_x, qhi_x, qlo_y, qhi_y, qlo_z, qhi_z;
    uchar8 count;
    uchar8 pad;
} BVHNode8;

#define BVH_STACK_SIZE 128          /* = bvh.STACK_SIZE on the host, which checks the tree fits */
#ifdef RCL_HAS_MOTION
#define BVH_PACKET_FLOAT4 19        /* v0,v1,v2 xyz at open, prim ids, v0,v1,v2 xyz at close */
#else
#define BVH_PACKET_FLOAT4 10        /* v0,v1,v2 xyz (float4 = 4 lanes each), prim ids */
#endif
#define BVH_TFAR_SCALE 1.0000003576278687f   /* 1 + 2 gamma(3), gamma(n) = n eps / (1 - n eps) */

#ifndef BVH_SORT_ANY
#define BVH_SORT_ANY 0              /* occlusion rays: visit children nearest-first too (measured slower) */
#endif

#ifndef BVH_PREFETCH
#define BVH_PREFETCH 0              /* prefetch hit children: measured slower on PoCL CPU (benchmarks/rays.py) */
#endif

#define BVH_PARAMS global const BVHNode8* bvh_nodes, global const float4* bvh_tris
#define BVH_ARGS bvh_nodes, bvh_tris

/* Closest hit in one packet; updates t/u/v/prim on a hit closer than *t. */
RCL_INLINE bool bvh_packet(const WatertightRay* wr, global const float4* pk, float time,
                       float* t, float* u, float* v, int* prim)
{
#ifdef RCL_HAS_MOTION
    float4 q[10];
    float t0 = 1.0f - time;
    for (int i = 0; i < 9; ++i) q[i] = t0 * pk[i] + time * pk[10 + i];
    q[9] = pk[9];
    int lane = watertight4_private(wr, q, t, u, v);
#else
    int lane = watertight4(wr, pk, t, u, v);
#endif
    if (lane < 0) return false;
    *prim = ((global const int*)(pk + 9))[lane];
    return true;
}

RCL_INLINE bool bvh_traverse(BVH_PARAMS, float3 org, float3 dir, float tmax, float time, Hit* hit, const bool any_hit)
{
    WatertightRay wr = watertight_setup(org, dir);
    float3 inv;
    inv.x = rcl_fabs(dir.x) > 1e-30f ? 1.0f / dir.x : rcl_copysign(1e30f, dir.x);
    inv.y = rcl_fabs(dir.y) > 1e-30f ? 1.0f / dir.y : rcl_copysign(1e30f, dir.y);
    inv.z = rcl_fabs(dir.z) > 1e-30f ? 1.0f / dir.z : rcl_copysign(1e30f, dir.z);
    const int sx = inv.x < 0.0f, sy = inv.y < 0.0f, sz = inv.z < 0.0f;

    float t_best = tmax, hu = 0.0f, hv = 0.0f;
    int hprim = -1;
    int stack_node[BVH_STACK_SIZE];
    float stack_t[BVH_STACK_SIZE];
    int sp = 0;
    int node = 0;
#ifdef BVH_STATS   /* tuning only: counts node visits and packet tests, returned in hit->u / hit->v */
    int st_nodes = 0, st_packets = 0;
#define BVH_COUNT(x) (++(x))
#else
#define BVH_COUNT(x)
#endif
    for (;;) {
        BVH_COUNT(st_nodes);
        global const BVHNode8* nd = bvh_nodes + node;
        global const uchar8* q = &nd->qlo_x;
        const float4 o4 = nd->origin, s4 = nd->scale;
        /* decoded plane (exact product + one rounding, as on the host), then the slab distance */
        float8 tnx = ((o4.x + convert_float8(q[sx]) * s4.x) - org.x) * inv.x;
        float8 tfx = ((o4.x + convert_float8(q[1 - sx]) * s4.x) - org.x) * inv.x;
        float8 tny = ((o4.y + convert_float8(q[2 + sy]) * s4.y) - org.y) * inv.y;
        float8 tfy = ((o4.y + convert_float8(q[3 - sy]) * s4.y) - org.y) * inv.y;
        float8 tnz = ((o4.z + convert_float8(q[4 + sz]) * s4.z) - org.z) * inv.z;
        float8 tfz = ((o4.z + convert_float8(q[5 - sz]) * s4.z) - org.z) * inv.z;
        float8 tn = RCL_MAX(RCL_MAX(tnx, tny), RCL_MAX(tnz, (float8)(0.0f)));
        float8 tf = RCL_MIN(RCL_MIN(tfx, tfy), tfz) * BVH_TFAR_SCALE;
        const int8 ch = nd->child;
        int8 m = (tn <= tf) & (tn <= t_best) & (ch >= 0);   /* empty lanes: child -1 */
        if (rcl_any8(m)) {
            const int8 cnt = convert_int8(nd->count);
            const int* ma = (const int*)&m;
            const float* ta = (const float*)&tn;
            const int* ca = (const int*)&ch;
            const int* na = (const int*)&cnt;
            const int base = sp;
#if BVH_PREFETCH
            /* start every hit child's cache misses at once (memory-level parallelism: incoherent rays
             * are bound by these misses, one after another otherwise). PoCL's prefetch() is a no-op. */
            for (int i = 0; i < 8; ++i) {
                if (!ma[i]) continue;
                global const char* c = na[i] > 0 ? (global const char*)(bvh_tris + (size_t)ca[i] * BVH_PACKET_FLOAT4)
                                                 : (global const char*)(bvh_nodes + ca[i]);
                __builtin_prefetch(c);
                __builtin_prefetch(c + 64);
                if (na[i] > 0) __builtin_prefetch(c + 128);
            }
#endif
            for (int i = 0; i < 8; ++i) {   /* (a bit-scan loop over hit lanes measured 15% slower) */
                if (!ma[i]) continue;
                if (na[i] > 0) {
                    for (int k = 0; k < na[i]; ++k) {
                        global const float4* pk = bvh_tris + (size_t)(ca[i] + k) * BVH_PACKET_FLOAT4;
                        BVH_COUNT(st_packets);
                        if (bvh_packet(&wr, pk, time, &t_best, &hu, &hv, &hprim) && any_hit) {
#ifdef BVH_STATS
                            hu = (float)st_nodes; hv = (float)st_packets;
#endif
                            hit->t = t_best; hit->prim = hprim; hit->u = hu; hit->v = hv;
                            return true;
                        }
                    }
                } else if (any_hit && !BVH_SORT_ANY) {
                    stack_t[sp] = ta[i];
                    stack_node[sp++] = ca[i];
                } else {   /* keep [base, sp) sorted by decreasing entry distance: nearest on top */
                    int j = sp++;
                    while (j > base && stack_t[j - 1] < ta[i]) {
                        stack_t[j] = stack_t[j - 1];
                        stack_node[j] = stack_node[j - 1];
                        --j;
                    }
                    stack_t[j] = ta[i];
                    stack_node[j] = ca[i];
                }
            }
        }
        for (;;) {
            if (sp == 0) goto done;
            --sp;
            if (stack_t[sp] <= t_best) break;
        }
        node = stack_node[sp];
    }
done:
#ifdef BVH_STATS
    hit->t = t_best; hit->prim = hprim; hit->u = (float)st_nodes; hit->v = (float)st_packets;
    return hprim >= 0;
#endif
    if (hprim < 0) {
        hit->t = INFINITY; hit->prim = -1; hit->u = 0.0f; hit->v = 0.0f;
        return false;
    }
    hit->t = t_best; hit->prim = hprim; hit->u = hu; hit->v = hv;
    return true;
}

RCL_INLINE bool bvh_intersect(BVH_PARAMS, float3 org, float3 dir, float tmax, float time, Hit* hit)
{
    return bvh_traverse(BVH_ARGS, org, dir, tmax, time, hit, false);
}

RCL_INLINE bool bvh_occluded(BVH_PARAMS, float3 org, float3 dir, float tmax, float time)
{
    Hit h;
    return bvh_traverse(BVH_ARGS, org, dir, tmax, time, &h, true);
}

#endif

/* raycast.cl — batch ray casting for the host API (radiosity_cl.geometry.raycast).
 *
 * Why: tests, benchmarks and host-side tools (Context.intersect / Context.occluded) need closest
 * and any hits for arrays of rays; the engine's own kernels call bvh_intersect / bvh_occluded
 * directly instead. One work-item per ray; rays are packed as float4: origin.xyz + tmax in w,
 * direction.xyz + shutter time in w.
 */
#include "bvh.h"

kernel void intersect_rays(BVH_PARAMS, global const float4* origins, global const float4* directions,
                           global Hit* hits, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    float4 o = origins[i], d = directions[i];
    Hit h;
    bvh_intersect(BVH_ARGS, o.xyz, d.xyz, o.w, d.w, &h);
    hits[i] = h;
}

kernel void occluded_rays(BVH_PARAMS, global const float4* origins, global const float4* directions,
                          global uchar* occluded, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    float4 o = origins[i], d = directions[i];
    occluded[i] = bvh_occluded(BVH_ARGS, o.xyz, d.xyz, o.w, d.w) ? 1 : 0;
}

/* Spawn points for tests and host tools: offset_ray(p, ng). */
kernel void offset_points(global const float4* points, global const float4* normals, global float4* out, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    out[i] = (float4)(offset_ray(points[i].xyz, normals[i].xyz), 0.0f);
}

#ifdef BVH_STATS
/* Tuning only: node visits (u) and packet tests (v) of occlusion rays. */
kernel void occluded_stats(BVH_PARAMS, global const float4* origins, global const float4* directions,
                           global Hit* hits, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    float4 o = origins[i], d = directions[i];
    Hit h;
    bvh_traverse(BVH_ARGS, o.xyz, d.xyz, o.w, d.w, &h, true);
    hits[i] = h;
}
#endif

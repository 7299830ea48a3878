/* element_lookup.h — which refined triangle of the radiosity mesh a hit on a SOURCE triangle lands
 * on, and the hit's barycentrics within it.
 *
 * Why one header: elements are pieces of the scene's own triangles (radiosity_cl/geometry/
 * elements.py), so every kernel traces the scene's BVH (built once per scene) and finds the
 * refined triangle from the hit's source triangle and barycentrics (u, v): the first pass
 * (element_hit.h eh_refined_tri: which element a ray deposits on) and the renderer (render.cl,
 * irrcache.cl: the radiosity solution's per-vertex values interpolated at a hit, the element AOV)
 * must find the same triangle for the same hit, so both call el_lookup.
 *
 * The table (host: radiosity_cl/geometry/element_lookup.py): per source triangle a grid of G x G
 * cells over its barycentric square (tri_info: first cell, G; G = 0: no children, a degenerate
 * triangle); the cell of (u, v) lists the (child, parent) pairs whose child may contain it
 * (cell_start, cand); child[2 pair], child[2 pair + 1] hold the child's corners in the parent's
 * barycentrics, counter-clockwise: (x0 y0 x1 y1) (x2 y2 tri flip), tri = the refined triangle's id
 * and flip = 1 where the corners are its vertices 0, 2, 1 (its winding is clockwise there), as
 * int bits. A point inside no listed child (on a shared edge, or rounded just outside all of them)
 * takes the child it is nearest to being inside of.
 */
#ifndef RCL_ELEMENT_LOOKUP_H
#define RCL_ELEMENT_LOOKUP_H

/* Signed distance-like measure of q inside the CCW triangle (p0, p1, p2): the least of the three
 * edge functions over the edge lengths (>= 0 inside). */
inline float eh_inside(float2 q, float2 p0, float2 p1, float2 p2)
{
    const float2 e0 = p1 - p0, e1 = p2 - p1, e2 = p0 - p2;
    const float f0 = (e0.x * (q.y - p0.y) - e0.y * (q.x - p0.x)) * rsqrt(dot(e0, e0));
    const float f1 = (e1.x * (q.y - p1.y) - e1.y * (q.x - p1.x)) * rsqrt(dot(e1, e1));
    const float f2 = (e2.x * (q.y - p2.y) - e2.y * (q.x - p2.x)) * rsqrt(dot(e2, e2));
    return min(f0, min(f1, f2));
}

/* The (child, parent) pair of the refined triangle containing barycentrics (u, v) of source
 * triangle prim; -1 where prim has none (a degenerate triangle). */
inline int el_lookup(global const int2* tri_info, global const int* cell_start, global const int* cand,
                     global const float4* child, int prim, float u, float v)
{
    const int2 info = tri_info[prim];
    const int G = info.y;
    if (G <= 0) return -1;
    const int cx = clamp((int)(u * (float)G), 0, G - 1);
    const int cy = clamp((int)(v * (float)G), 0, G - 1);
    const int cell = info.x + cy * G + cx;
    const float2 q = (float2)(u, v);
    int best = -1;
    float best_d = -INFINITY;
    for (int k = cell_start[cell], end = cell_start[cell + 1]; k < end; ++k) {
        const int pair = cand[k];
        const float4 a = child[2 * pair], b = child[2 * pair + 1];
        const float d = eh_inside(q, a.xy, a.zw, b.xy);
        if (d >= 0.0f) return pair;
        if (d > best_d) { best_d = d; best = pair; }
    }
    return best;
}

/* The refined triangle's id of a pair from el_lookup (-1 for -1). */
inline int el_pair_tri(global const float4* child, int pair)
{
    return pair < 0 ? -1 : as_int(child[2 * pair + 1].z);
}

/* Barycentrics (of its vertices 1 and 2) within the pair's refined triangle of the point (u, v) of
 * its source triangle, clamped into the triangle (a point the lookup took as nearest lies just
 * outside): the child's corners are in the source triangle's barycentric plane, an affine image of
 * both triangles, so barycentrics there are barycentrics in the refined triangle. */
inline float2 el_child_bary(global const float4* child, int pair, float u, float v)
{
    const float4 a = child[2 * pair], b = child[2 * pair + 1];
    const float2 e1 = a.zw - a.xy, e2 = b.xy - a.xy, d = (float2)(u, v) - a.xy;
    const float det = e1.x * e2.y - e1.y * e2.x;
    if (!(det > 0.0f)) return (float2)(0.0f);
    float l1 = clamp((d.x * e2.y - d.y * e2.x) / det, 0.0f, 1.0f);
    float l2 = clamp((e1.x * d.y - e1.y * d.x) / det, 0.0f, 1.0f);
    const float s = l1 + l2;
    if (s > 1.0f) { l1 /= s; l2 /= s; }
    return as_int(b.w) ? (float2)(l2, l1) : (float2)(l1, l2);
}

#endif

/* The render kernels' side (render.cl, irrcache.cl: after interface.h, whose SCENE_PARAMS carry the
 * table as el_tri_info, el_cell_start, el_cand, el_child, the refined triangles as el_tris and
 * their per-vertex values as vtx_rad). Without FLAG_LOOKUP the values belong to the scene's own
 * triangles (el_tris = tris) and a hit is its own refined triangle. */
#if defined(SCENE_PARAMS) && !defined(RCL_ELEMENT_LOOKUP_SCENE_H)
#define RCL_ELEMENT_LOOKUP_SCENE_H

/* Row of vertex i's radiosity value in vtx_rad, on the front (back = 0) or back (1) side. */
#define VTX_ROW(i, back) ((flags & FLAG_VTX_BACK) ? 2 * (i) + (back) : (i))

/* The refined triangle at barycentrics (u, v) of the scene's triangle prim, *b the point's
 * barycentrics within it; -1 where there is none (a degenerate source triangle). */
inline int scene_refined_tri(SCENE_PARAMS, int prim, float u, float v, float2* b)
{
    if (!(flags & FLAG_LOOKUP)) { *b = (float2)(u, v); return prim; }
    const int pair = el_lookup(el_tri_info, el_cell_start, el_cand, el_child, prim, u, v);
    if (pair < 0) { *b = (float2)(0.0f); return -1; }
    *b = el_child_bary(el_child, pair, u, v);
    return el_pair_tri(el_child, pair);
}

/* The per-vertex radiosity values (vtx_rad) interpolated at barycentrics (u, v) of the scene's
 * triangle prim, on the front (back = 0) or back (1) side; 0 where no refined triangle is there. */
inline float3 vertex_values_at(SCENE_PARAMS, int prim, float u, float v, int back)
{
    float2 b;
    const int rt = scene_refined_tri(SCENE_ARGS, prim, u, v, &b);
    if (rt < 0) return (float3)(0.0f);
    const int4 t = el_tris[rt];
    const float b0 = 1.0f - b.x - b.y;
    return b0 * vtx_rad[VTX_ROW(t.x, back)].xyz + b.x * vtx_rad[VTX_ROW(t.y, back)].xyz
         + b.y * vtx_rad[VTX_ROW(t.z, back)].xyz;
}

#endif

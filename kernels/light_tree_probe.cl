/* light_tree_probe.cl — test probes of the light tree (light_tree.h), batch in / batch out.
 *
 * Why: the tests check the exact descent the render kernels inline (tree_descend through
 * tree_pick and tree_pmf) against a numpy brute force over every emitter
 * (tests/render/test_light_tree.py); the tree alone, without render.cl's scene.
 */
#define RCL_LIGHT_TREE 1
#define RCL_LIGHT_TREE_ALONE 1
#include "light_tree.h"

/* per query i (point p[i].xyz, normal n[i].xyz, u = p[i].w): the emitter tree_pick chooses, its
 * pmf as tree_pick returns it and as tree_pmf recomputes it for that emitter at the same (p, n) */
kernel void probe_tree_pick(global const float4* light_nodes, global const ulong* light_bits,
                            global const float4* p, global const float4* n, const int count,
                            global int* out_e, global float2* out_pmf)
{
    int i = get_global_id(0);
    if (i >= count) return;
    float q;
    int e = tree_pick(light_nodes, p[i].xyz, n[i].xyz, p[i].w, &q);
    out_e[i] = e;
    out_pmf[i] = (float2)(q, e >= 0 ? tree_pmf(light_nodes, light_bits, e, p[i].xyz, n[i].xyz) : 0.0f);
}

/* tree_pmf of every emitter e < n_emit at one (p, n): out[e] */
kernel void probe_tree_pmf(global const float4* light_nodes, global const ulong* light_bits, const float4 p,
                           const float4 n, const int n_emit, global float* out)
{
    int e = get_global_id(0);
    if (e >= n_emit) return;
    out[e] = tree_pmf(light_nodes, light_bits, e, p.xyz, n.xyz);
}

/* types.h — structs shared by the host and every kernel, declared once.
 *
 * Why: host numpy dtypes (radiosity_cl/device/layout.py) mirror these exactly, and
 * tests/kernels/test_layout.py proves sizes and offsets on each device. Buffers use
 * float4, never float3 (OpenCL float3 is 16 bytes but numpy has no such padding rule).
 */
#ifndef RCL_TYPES_H
#define RCL_TYPES_H

/* Closest-hit record: distance, primitive (triangle) id, barycentrics (u, v) of
 * vertices 1 and 2.  prim = -1 means miss. */
typedef struct {
    float t;
    int prim;
    float u;
    float v;
} Hit;

#endif

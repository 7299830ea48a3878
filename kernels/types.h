/* types.h — the closest-hit record Hit, shared by the host and the ray-casting kernels.
 *
 * Why: where the host and the kernels share data, each side's copy is checked on the device.
 * Structs are declared beside the code that uses them: Hit here, BVHNode8 in bvh.h, CameraData
 * in camera.h, Material in materials.h; their numpy mirrors are registered with
 * radiosity_cl/device/layout.py (by geometry/raycast.py, render/buffers.py) and
 * tests/kernels/test_layout.py proves sizes and offsets. Integer codes, flags, AOV channels and
 * kernel parameter lists come from the generated interface.h (radiosity_cl/device/interface.py,
 * proved by tests/kernels/test_interface.py). Buffers use float4, never float3 (OpenCL float3 is
 * 16 bytes but numpy has no such padding rule).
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

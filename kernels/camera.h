/* camera.h — the sensor: pixel sample -> world ray (perspective and thin lens), Mitsuba's convention.
 *
 * Why: one function turns a film position and an aperture sample into a ray, so every
 * method gets antialiasing, depth of field and shutter time the same way. Camera space is
 * Mitsuba's: +z forward, +y up, +x to the left; film (0,0) is the top-left corner; the
 * ray starts on the near-clip plane. Host mirror: radiosity_cl.render.buffers.CAMERA.
 */
#ifndef RCL_CAMERA_H
#define RCL_CAMERA_H

#include "sampling.h"

typedef struct {
    float4 to_world0;  /* rows of the 3x4 camera-to-world matrix (recentred world) */
    float4 to_world1;
    float4 to_world2;
    float4 lens;       /* tan(fov_x/2), tan(fov_y/2), aperture radius, focus distance */
    float4 clip;       /* near clip, far clip, off-axis shift x, y (crop window; 0 without one) */
    int4 size;         /* film width, height, 0, 0 */
} CameraData;

inline float3 cam_xform_vector(const CameraData* c, float3 v)
{
    return (float3)(dot(c->to_world0.xyz, v), dot(c->to_world1.xyz, v), dot(c->to_world2.xyz, v));
}

inline float3 cam_xform_point(const CameraData* c, float3 p)
{
    return cam_xform_vector(c, p) + (float3)(c->to_world0.w, c->to_world1.w, c->to_world2.w);
}

/* film: position in [0,1]^2 of the film (x right, y down); aperture: [0,1)^2 sample.
 * Returns the unit direction; *org is on the near plane, *tmax the distance to the far plane. */
inline float3 camera_ray(const CameraData* c, float2 film, float2 aperture, float3* org, float* tmax)
{
    float3 near_p = (float3)((1.0f - 2.0f * film.x) * c->lens.x + c->clip.z,
                             (1.0f - 2.0f * film.y) * c->lens.y + c->clip.w, 1.0f);
    float3 o_cam = (float3)(0.0f, 0.0f, 0.0f);
    float3 d;
#ifdef RCL_HAS_THINLENS
    if (c->lens.z > 0.0f) {
        float2 a = c->lens.z * square_to_disk_concentric(aperture);
        o_cam = (float3)(a.x, a.y, 0.0f);
        float3 focus_p = near_p * c->lens.w;
        d = normalize(focus_p - o_cam);
    } else
#endif
    {
        d = normalize(near_p);
    }
    float inv_z = 1.0f / d.z;
    float near_t = c->clip.x * inv_z, far_t = c->clip.y * inv_z;
    float3 dw = normalize(cam_xform_vector(c, d));
    *org = cam_xform_point(c, o_cam) + dw * near_t;
    *tmax = far_t - near_t;
    return dw;
}

/* Film position of sample `s` of pixel `pixel` in [0,1)^2 of the pixel (shared by the render
 * and film kernels, so the film never needs a position buffer). Stratified: a jittered
 * sqrt(spp) x sqrt(spp) grid for the first n*n samples. */
inline float2 film_offset(uint seed, uint pixel, uint s, int strata)
{
    Rng r = rng_make(seed, pixel, s, 0u);
    float2 u = rng_2d(&r);
    if (strata > 1 && s < (uint)(strata * strata)) {
        /* sample s jitters inside cell (s mod n, s div n) */
        u = ((float2)((float)(s % (uint)strata), (float)(s / (uint)strata)) + u) / (float)strata;
    }
    return u;
}

#endif

/* render_probe.cl — test probes: the sampling warps and BSDFs of the render pass, batch in / batch out.
 *
 * Why: the warps (sampling.h) and materials (materials.h) are tested on the device itself against
 * numpy and Mitsuba 3 (tests/kernels/test_sampling.py, test_materials.py), so what is tested is
 * exactly the code the render kernels inline.
 */
#include "sampling.h"
#include "materials.h"
#include "camera.h"
#include "interface.h"

/* which: a PROBE_WARP_* code (interface.h); in: u (xy); out xyz (the triangle's: barycentrics) */
kernel void probe_warp(const int which, global const float4* u, const int n, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    float2 s = u[i].xy;
    float3 r = (float3)(0.0f);
    if (which == PROBE_WARP_COSINE_HEMISPHERE) r = square_to_cosine_hemisphere(s);
    else if (which == PROBE_WARP_DISK_CONCENTRIC) r = (float3)(square_to_disk_concentric(s), 0.0f);
    else if (which == PROBE_WARP_TRIANGLE) r = (float3)(square_to_triangle(s), 0.0f);
    out[i] = (float4)(r, 0.0f);
}

/* Arvo's spherical triangle sampling of triangle abc seen from x: out = direction, w = 1/solid angle */
kernel void probe_spherical_triangle(const float4 x, const float4 a, const float4 b, const float4 c,
                                     global const float4* u, const int n, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    float3 ua, ub, uc;
    float omega = solid_angle(x.xyz, a.xyz, b.xyz, c.xyz, &ua, &ub, &uc);
    float3 d = sample_spherical_triangle(ua, ub, uc, omega, u[i].xy);
    out[i] = (float4)(d, 1.0f / omega);
}

/* Philox stream: the first 8 numbers of (seed, pixel, sample, stream) */
kernel void probe_rng(const uint seed, const uint pixel, const uint sample, const uint stream, global float* out)
{
    Rng r = rng_make(seed, pixel, sample, stream);
    for (int k = 0; k < 8; ++k) out[k] = rng_1d(&r);
}

/* eval and pdf: out[i] = (f cos rgb, pdf) */
kernel void probe_bsdf_eval(global const Material* mat, global const float* tab, const float4 rho, global const float4* wi,
                            global const float4* wo, const int lobes, const int n, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = *mat;
    float3 v = bsdf_eval(&m, tab, rho.xyz, wi[i].xyz, wo[i].xyz, lobes);
    out[i] = (float4)(v, bsdf_pdf(&m, tab, wi[i].xyz, wo[i].xyz, lobes));
}

/* sample: u = (u1, u2.x, u2.y); out[2i] = (wo, pdf), out[2i+1] = (weight rgb, sampled lobe + 8 * (eta != 1)) */
kernel void probe_bsdf_sample(global const Material* mat, global const float* tab, const float4 rho, global const float4* wi,
                              global const float4* u, const int lobes, const int n, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = *mat;
    float3 wo = (float3)(0.0f);
    float pdf, eta;
    int sampled;
    float3 w = bsdf_sample(&m, tab, rho.xyz, wi[i].xyz, u[i].x, u[i].yz, lobes, &wo, &pdf, &sampled, &eta);
    out[2 * i] = (float4)(wo, pdf);
    out[2 * i + 1] = (float4)(w, (float)sampled + (eta != 1.0f ? 8.0f : 0.0f));
}

/* film offsets of samples [0, spp) of pixels [0, n_pixels): out[pixel * spp + s] = (x, y) */
kernel void probe_film_offsets(const uint seed, const int spp, const int strata, const int n_pixels,
                               global float2* out)
{
    int i = get_global_id(0);
    if (i >= n_pixels * spp) return;
    out[i] = film_offset(seed, (uint)(i / spp), (uint)(i % spp), strata);
}

kernel void probe_diffuse_albedo(global const Material* mat, global const float* tab, const float4 rho,
                                 global const float4* wi, const int n, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = *mat;
    out[i] = (float4)(diffuse_albedo(&m, tab, rho.xyz, wi[i].xyz), 0.0f);
}

/* render.cl — the render pass: one work-item per (pixel, sample); film gather; normals debug.
 *
 * Why one file with a method define: the methods share camera, light sampling, materials and
 * the specular chain; they differ only in how indirect diffuse light enters:
 *   RCL_METHOD_NORMALS   debug: shading normal (0.5 n + 0.5) of the first hit
 *   RCL_METHOD_DIRECT    emitted + shadow-ray direct light + specular/glossy chains
 *   RCL_METHOD_TWOPASS   direct + a/pi * H_indirect interpolated from the radiosity mesh (a: the
 *                        diffuse lobe's albedo from wi, = rho for Lambertian; materials.h)
 *   RCL_METHOD_RUSHMEIER direct + one cos*BRDF secondary ray returning (B - E)/pi where it lands
 *                        (and the emission of an emitter it lands on, MIS-weighted against the shadow
 *                        rays) (Rushmeier 1988)
 *   RCL_METHOD_REICHERT  direct; writes the first diffuse hit so the host can add a/pi * gather
 *                        (Reichert 1992), and one cosine secondary ray at each diffuse vertex for the
 *                        light that reaches it by way of a non-diffuse surface (rushmeier's chain)
 *   RCL_METHOD_PATH      unbiased path tracer: NEE + BSDF sampling (power-heuristic MIS), RR
 * Direct light is never taken from the mesh; non-path methods trace only the non-diffuse lobes
 * onwards, so indirect diffuse light is counted exactly once.
 * trace_path runs the stages of pbrt-v4's PathIntegrator::Li (Pharr, Jakob & Humphreys 2023) at
 * each vertex: add_emission, direct_light (next-event estimation, their SampleLd), indirect_light,
 * bsdf_bounce. A method is its hooks, each one function chosen by one #if: debug_colour, nee_bsdf,
 * nee_reflected, indirect_light, russian_roulette (as Cycles' shade_surface.h keeps its features).
 * Film: samples land in a buffer; film_gather sums, for each pixel, the filter-weighted samples
 * of its neighbours (splat-free, deterministic; equal to Mitsuba's splatting).
 */
#include "types.h"
#include "bvh.h"
#include "sampling.h"
#include "camera.h"
#include "materials.h"

/* From the generated interface.h (tables in radiosity_cl/device/interface.py): AOV_* channels and
 * NCH (channels per sample), FLAG_* bits of flags, FILTER_* codes, SCENE_PARAMS/SCENE_ARGS,
 * RENDER_SAMPLES_PARAMS, FILM_GATHER_PARAMS. */
#include "interface.h"
/* the radiosity solution at a hit: the refined triangle by the element lookup, VTX_ROW,
 * vertex_values_at */
#include "element_lookup.h"

/* irradiance-cache: Reichert's camera kernel (first diffuse hit recorded, the emitters' reflected
 * part by shadow rays); its host pass (radiosity_cl/render/irrcache.py, kernels/irrcache.cl) adds
 * the cached final gather */
#if defined(RCL_METHOD_IRRCACHE) && !defined(RCL_METHOD_REICHERT)
#define RCL_METHOD_REICHERT 1
#endif

/* A surface point: everything shading needs. */
typedef struct {
    float3 p, ng, ns;   /* position, geometric normal (winding), shading normal */
    float2 uv;
    float b1, b2;       /* barycentrics of vertices 1, 2 */
    int prim, mat;
} Surf;

inline Surf surf_at(SCENE_PARAMS, const Hit* h, float time)
{
    Surf s;
    int4 t = tris[h->prim];
    float3 a = verts[t.x].xyz, b = verts[t.y].xyz, c = verts[t.z].xyz;
#ifdef RCL_HAS_MOTION
    a = (1.0f - time) * a + time * verts_close[t.x].xyz;
    b = (1.0f - time) * b + time * verts_close[t.y].xyz;
    c = (1.0f - time) * c + time * verts_close[t.z].xyz;
#endif
    float b0 = 1.0f - h->u - h->v;
    s.b1 = h->u; s.b2 = h->v;
    s.p = b0 * a + h->u * b + h->v * c;
    s.ng = normalize(cross(b - a, c - a));
    s.ns = s.ng;
    if (flags & FLAG_NORMALS) {
        float3 n = b0 * vnormals[t.x].xyz + h->u * vnormals[t.y].xyz + h->v * vnormals[t.z].xyz;
        float l = length(n);
        if (l > 0.0f) s.ns = n / l;
    }
    s.uv = (float2)(0.0f, 0.0f);
    if (flags & FLAG_UVS) s.uv = b0 * uvs[t.x] + h->u * uvs[t.y] + h->v * uvs[t.z];
    s.prim = h->prim;
    s.mat = t.w;
    return s;
}

/* Per-vertex radiosity quantity (H_indirect or B - E) interpolated at the hit, on the side the
 * ray *dir* arrives from (a two-sided surface has separate back elements: radiosity never leaks
 * through a thin two-sided wall): the values of the radiosity mesh's refined triangle there
 * (element_lookup.h; the rays trace the scene's own triangles). */
inline float3 vertex_interp(SCENE_PARAMS, const Surf* s, float3 dir)
{
    int back = dot(s->ng, dir) > 0.0f ? 1 : 0;
    return vertex_values_at(SCENE_ARGS, s->prim, s->b1, s->b2, back);
}

/* Diffuse reflectance at the point (bitmap texture, bilinear, repeat; Mitsuba's uv convention). */
inline float3 mat_rho(SCENE_PARAMS, const Material* m, const Surf* s)
{
#ifdef RCL_HAS_TEXTURES
    if (m->info.w >= 0) {
        int4 ti = tex_info[m->info.w];   /* offset, width, height, 0 */
        float x = (s->uv.x - floor(s->uv.x)) * ti.y - 0.5f;
        float y = (s->uv.y - floor(s->uv.y)) * ti.z - 0.5f;
        float fx = floor(x), fy = floor(y);
        float ax = x - fx, ay = y - fy;
        int x0 = (int)fx, y0 = (int)fy;
        int x1 = x0 + 1, y1 = y0 + 1;
        x0 = (x0 % ti.y + ti.y) % ti.y; x1 = (x1 % ti.y + ti.y) % ti.y;
        y0 = (y0 % ti.z + ti.z) % ti.z; y1 = (y1 % ti.z + ti.z) % ti.z;
        global const float4* im = tex_data + ti.x;
        float3 c00 = im[y0 * ti.y + x0].xyz, c10 = im[y0 * ti.y + x1].xyz;
        float3 c01 = im[y1 * ti.y + x0].xyz, c11 = im[y1 * ti.y + x1].xyz;
        return (1.0f - ay) * ((1.0f - ax) * c00 + ax * c10) + ay * ((1.0f - ax) * c01 + ax * c11);
    }
#endif
    return m->diffuse.xyz;
}

/* {{{ emitters */

/* Radiance leaving emitter triangle `prim` towards -dir (front side only, as Mitsuba's area). */
inline float3 emitted(SCENE_PARAMS, const Surf* s, float3 dir)
{
    float4 e = tri_emit[s->prim];
    if (dot(s->ng, dir) >= 0.0f) return (float3)(0.0f);
    return e.xyz;
}

/* Vertices of triangle `tri` at shutter time `time`. */
inline void tri_vertices(SCENE_PARAMS, int tri, float time, float3* a, float3* b, float3* c)
{
    int4 t = tris[tri];
    *a = verts[t.x].xyz; *b = verts[t.y].xyz; *c = verts[t.z].xyz;
#ifdef RCL_HAS_MOTION
    *a = (1.0f - time) * *a + time * verts_close[t.x].xyz;
    *b = (1.0f - time) * *b + time * verts_close[t.y].xyz;
    *c = (1.0f - time) * *c + time * verts_close[t.z].xyz;
#endif
}

/* Whether triangle (a, b, c) of area `area`, seen from x at distance h > 0 from its plane, surely
 * subtends less than half of SPHERICAL_MIN_SOLID_ANGLE: then the light is sampled by area without
 * computing the solid angle (three normalisations and PoCL's out-of-line atan2: a tenth of the
 * two-pass kernel's time in the Cornell box), and the branch is the one the computed solid angle
 * would choose, so images do not change.
 * omega = int_T h / r^3 dA <= area h / r_min^3, r_min >= max(h, |x - m| - R) for the centroid m and
 * its largest distance R to a vertex; the factor 2 covers the rounding of the computed omega. */
inline bool solid_angle_small(float3 x, float3 a, float3 b, float3 c, float area, float h)
{
    float3 m = (a + b + c) * (1.0f / 3.0f);
    float3 da = a - m, db = b - m, dc = c - m, dx = x - m;
    float R2 = RCL_MAX(dot(da, da), RCL_MAX(dot(db, db), dot(dc, dc)));
    float r = RCL_MAX(h, sqrt(dot(dx, dx)) - sqrt(R2));
    return h > 0.0f && area * h < (0.5f * SPHERICAL_MIN_SOLID_ANGLE) * (r * r * r);
}

/* Solid-angle pdf with which sample_light_tri would have produced the point s seen from x, the
 * triangle chosen with probability pick_per_area times its area. */
inline float light_pdf_tri(SCENE_PARAMS, const Surf* s, float3 x, float time, float pick_per_area)
{
    float3 a, b, c, ua, ub, uc;
    tri_vertices(SCENE_ARGS, s->prim, time, &a, &b, &c);
    float3 nc = cross(b - a, c - a);
    float area = 0.5f * length(nc);
    float pick = pick_per_area * area;
    if (!solid_angle_small(x, a, b, c, area, rcl_fabs(dot(nc, x - a)) / length(nc))) {
        float omega = solid_angle(x, a, b, c, &ua, &ub, &uc);
        if (omega > SPHERICAL_MIN_SOLID_ANGLE) return pick / omega;
    }
    float3 d = s->p - x;
    float d2 = dot(d, d);
    float cos_l = fabs(dot(s->ng, d)) * rsqrt(d2);
    return cos_l > 0.0f ? pick_per_area * d2 / cos_l : 0.0f;
}

/* ... with the power CDF's choice (sample_light) */
inline float light_pdf(SCENE_PARAMS, const Surf* s, float3 x, float time)
{
    return light_pdf_tri(SCENE_ARGS, s, x, time, tri_emit[s->prim].w);
}

inline float3 sample_light_tri(SCENE_PARAMS, int tri, float pick_per_area, float3 x, float2 u, float time,
                               float3* wo, float* dist, float* pdf, float3* lp, float3* ln, int* light_tri);

/* Emitter sampling: triangle by the power CDF, then (sample_light_tri) uniform in its solid angle
 * (Arvo) or, for small solid angles, uniform on its area. Returns the radiance; *wo the unit
 * direction, *dist the distance, *pdf the solid-angle pdf, *lp / *ln the light point and normal. */
inline float3 sample_light(SCENE_PARAMS, float3 x, float u0, float2 u, float time,
                           float3* wo, float* dist, float* pdf, float3* lp, float3* ln, int* light_tri)
{
    *pdf = 0.0f;
    *light_tri = -1;
    if (n_lights <= 0) return (float3)(0.0f);
    int lo = 0, hi = n_lights - 1;
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (light_cdf[mid] > u0) hi = mid; else lo = mid + 1;
    }
    int tri = light_tris[lo];
    return sample_light_tri(SCENE_ARGS, tri, tri_emit[tri].w, x, u, time, wo, dist, pdf, lp, ln, light_tri);
}

/* A point on emitter triangle tri, chosen with probability pick_per_area times its area. */
inline float3 sample_light_tri(SCENE_PARAMS, int tri, float pick_per_area, float3 x, float2 u, float time,
                               float3* wo, float* dist, float* pdf, float3* lp, float3* ln, int* light_tri)
{
    *pdf = 0.0f;
    *light_tri = -1;
    float3 a, b, c, ua, ub, uc;
    tri_vertices(SCENE_ARGS, tri, time, &a, &b, &c);
    float3 nc = cross(b - a, c - a);
    float3 n = normalize(nc);
    float4 e = tri_emit[tri];
    float h = dot(n, x - a);
    if (h <= 0.0f) return (float3)(0.0f);      /* behind the (one-sided) emitter */
    float omega = 0.0f;
    if (!solid_angle_small(x, a, b, c, 0.5f * length(nc), h)) omega = solid_angle(x, a, b, c, &ua, &ub, &uc);
    float3 p, w;
    float l;
    if (omega > SPHERICAL_MIN_SOLID_ANGLE) {
        w = sample_spherical_triangle(ua, ub, uc, omega, u);
        float denom = dot(n, w);
        if (!(denom < 0.0f)) return (float3)(0.0f);
        l = dot(n, a - x) / denom;
        if (!(l > 0.0f)) return (float3)(0.0f);
        p = x + l * w;
        *pdf = pick_per_area * (0.5f * length(nc)) / omega;
    } else {
        float2 bc = square_to_triangle(u);
        p = (1.0f - bc.x - bc.y) * a + bc.x * b + bc.y * c;
        float3 d = p - x;
        float d2 = dot(d, d);
        l = sqrt(d2);
        w = d / l;
        float cos_l = -dot(n, w);
        if (!(cos_l > 0.0f) || !(d2 > 0.0f)) return (float3)(0.0f);
        *pdf = pick_per_area * d2 / cos_l;
    }
    *wo = w; *dist = l; *lp = p; *ln = n; *light_tri = tri;
    return e.xyz;
}

/* Non-area lights and the choice of emitter (power CDF or light tree) where a scene needs them:
 * sample_emitter, emitter_pdf, escaped_light (kernels/light_tree.h, kernels/lights.h). */
#include "light_tree.h"

/* (B - E)/pi of the radiosity solution at point p of triangle tri (per-vertex, interpolated). */
inline float3 light_reflected(SCENE_PARAMS, float3 p, int tri, float time)
{
    float3 a, b, c;
    tri_vertices(SCENE_ARGS, tri, time, &a, &b, &c);
    float3 v0 = b - a, v1 = c - a, v2 = p - a;
    float d00 = dot(v0, v0), d01 = dot(v0, v1), d11 = dot(v1, v1), d20 = dot(v2, v0), d21 = dot(v2, v1);
    float den = d00 * d11 - d01 * d01;
    if (!(den > 0.0f)) return (float3)(0.0f);
    float b1 = clamp((d11 * d20 - d01 * d21) / den, 0.0f, 1.0f);
    float b2 = clamp((d00 * d21 - d01 * d20) / den, 0.0f, 1.0f);
    return vertex_values_at(SCENE_ARGS, tri, b1, b2, 0) * RCL_INV_PI;
}

/* Visibility of the segment x -> y: 1 (clear), 0 (blocked) or, with thin dielectrics in the
 * scene, the product of their transmittances along the way (windows let shadow rays through). */
inline float3 transmittance(BVH_PARAMS, SCENE_PARAMS, float3 x, float3 ngx, float3 y, float3 ngy, float time, int* rays,
                           int* panes)
{
    *panes = 0;     /* thin dielectric panes crossed on the way */
    float3 dxy = y - x;
    float3 o = offset_ray(x, dot(ngx, dxy) > 0.0f ? ngx : -ngx);
    float3 e = offset_ray(y, dot(ngy, dxy) < 0.0f ? ngy : -ngy);
#ifdef RCL_HAS_SPECULAR
    float3 T = (float3)(1.0f);
    for (int i = 0; i < 16; ++i) {
        float3 d = e - o;
        Hit h;
        *rays += 1;
        if (!bvh_intersect(BVH_ARGS, o, d, 1.0f, time, &h)) return T;
        int4 t = tris[h.prim];
        Material m = mats[t.w];
        if (m.info.x != MAT_THINDIELECTRIC) return (float3)(0.0f);
        Surf s = surf_at(SCENE_ARGS, &h, time);
        float3 dn = normalize(d);
        float r = fresnel_r(fabs(dot(dn, s.ng)), m.transmit.w);
        float tt = 1.0f - r;
        if (r < 1.0f) r += tt * tt * r / (1.0f - r * r);
        T *= m.transmit.xyz * (1.0f - r);
        *panes += 1;
        o = offset_ray(s.p, dot(s.ng, d) > 0.0f ? s.ng : -s.ng);
    }
    return (float3)(0.0f);
#else
    *rays += 1;
    return bvh_occluded(BVH_ARGS, o, e - o, 1.0f, time) ? (float3)(0.0f) : (float3)(1.0f);
#endif
}

/* }}} */

typedef struct {
    float3 L;
    float3 aov_direct, aov_indirect, aov_specular, albedo, normal;
    float element, depth;
    float4 gather_p, gather_n, gather_w;
    int rays;
} PathResult;

/* AOVs of light reaching the camera from vertex `depth` of a path. Light there that the radiosity
 * solution reflected (the methods' indirect terms) is indirect at the first vertex; beyond it, as
 * any light, indirect or specular by the lobe the path left the first vertex through. */
inline bool aov_is_indirect(int depth, int first_lobe)
{
    return depth == 0 || first_lobe == LOBE_DIFFUSE;
}

inline void aov_add_reflected(PathResult* res, float3 c, int depth, int first_lobe)
{
    if (aov_is_indirect(depth, first_lobe)) res->aov_indirect += c; else res->aov_specular += c;
}

/* Emitted light c (seen by the ray or a shadow ray): direct at the first vertex. */
inline void aov_add_light(PathResult* res, float3 c, int depth, int first_lobe)
{
    if (depth == 0) res->aov_direct += c;
    else aov_add_reflected(res, c, depth, first_lobe);
}

/* The shading frame for an incoming direction: flips for twosided/transmissive materials,
 * returns false where a one-sided material is seen from behind (black). */
inline bool shading_frame(const Material* m, Surf* s, float3 dir)
{
    bool back = dot(s->ns, dir) > 0.0f;
    int type = m->info.x;
    if (back) {
        if (type == MAT_DIELECTRIC) return true;   /* local frame handles the inside */
        if (m->info.y || type == MAT_THINDIELECTRIC) { s->ns = -s->ns; return true; }
        return false;
    }
    return true;
}

/* The path's stages are always inlined: LLVM's inliner in PoCL 3.0 keeps several out of line
 * otherwise, passing the path state and the vertex through memory. */
#define STAGE inline __attribute__((always_inline))

/* {{{ path state and the stages of a vertex (pbrt-v4's PathIntegrator::Li, Cycles' shade_surface.h) */

/* What a path carries from vertex to vertex. */
typedef struct {
    float3 org, dir;    /* the ray to trace next */
    float tmax;
    float3 T;           /* throughput */
    float3 L;           /* radiance gathered */
    int depth;          /* index of the vertex being shaded: 0 = the camera ray's hit */
    int first_lobe;     /* lobe sampled at the first vertex: sorts later light into AOVs */
    bool prev_delta;    /* the last scattering was through a delta lobe (or none: the camera) ... */
    float prev_pdf;     /* ... else its solid-angle pdf and point, for MIS with the shadow rays */
    float3 prev_p;
    float3 prev_n;      /* ... and shading normal (the light tree weighs emitters by it) */
    float eta_prod;     /* product of the relative IORs crossed (Russian roulette) */
    int nl;             /* shadow rays per vertex, and 1/nl */
    float inv_nl;
} PathState;

/* The first hit's AOVs: shading normal, distance, radiosity element, albedo. */
STAGE void record_first_hit(SCENE_PARAMS, const Surf* s, const Material* m, float t, PathResult* res)
{
    res->normal = s->ns;
    res->depth = t;
    float2 b;
    int rt = scene_refined_tri(SCENE_ARGS, s->prim, s->b1, s->b2, &b);    /* its radiosity element */
    res->element = rt >= 0 ? (float)tri_element[rt] : -1.0f;
    res->albedo = mat_rho(SCENE_ARGS, m, s);
}

/* Debug methods that end the path at the first hit with a colour of their own; false elsewhere. */
#if defined(RCL_METHOD_NORMALS)
STAGE bool debug_colour(PathState* ps, const Surf* s)
{
    ps->L = 0.5f * s->ns + 0.5f;
    return true;
}
#else
STAGE bool debug_colour(PathState* ps, const Surf* s) { return false; }
#endif

/* Emission seen by the ray arriving at s: MIS-weighted (Veach 1997, power heuristic) against the
 * shadow rays of the last scattering vertex, unless that was a delta lobe or the camera. */
STAGE void add_emission(SCENE_PARAMS, PathState* ps, const Surf* s, float time, PathResult* res)
{
    float4 em = tri_emit[s->prim];
    if (em.w > 0.0f) {
        float3 le = emitted(SCENE_ARGS, s, ps->dir);
        float w = 1.0f;
        if (!ps->prev_delta)
            w = mis_power(ps->prev_pdf, (float)ps->nl * emitter_pdf(SCENE_ARGS, s, ps->prev_p, ps->prev_n, time));
        float3 c = ps->T * le * w;
        ps->L += c;
        aov_add_light(res, c, ps->depth, ps->first_lobe);
    }
}

/* Light of the infinite lights (constant, envmap) met by a ray that leaves the scene: MIS-weighted as
 * add_emission's. */
#ifdef RCL_HAS_LIGHTS
STAGE void add_escaped(SCENE_PARAMS, PathState* ps, PathResult* res)
{
    float3 le = escaped_light(SCENE_ARGS, ps->dir, ps->prev_p, ps->prev_n, ps->prev_delta ? 0.0f : ps->prev_pdf,
                              ps->nl);
    float3 c = ps->T * le;
    ps->L += c;
    aov_add_light(res, c, ps->depth, ps->first_lobe);
}
#else
STAGE void add_escaped(SCENE_PARAMS, PathState* ps, PathResult* res) {}
#endif

/* A scattering vertex: the hit, its material and the local shading frame. */
typedef struct {
    Surf s;
    Material m;
    float3 fs, ft;      /* tangents of the frame around s.ns */
    float3 wi;          /* towards the previous vertex, in the local frame */
    float3 rho;         /* diffuse reflectance at the point */
    global const float* mtab;   /* the material's roughness tables */
    int type, lobes;
} Vertex;

/* The receiver that chooses the emitters of v's shadow rays (the light tree weighs emitters by
 * the point and its normal): MIS must recompute their pick probability from the same pair
 * (emitter_pdf, escaped_light), so every caller takes both from here. */
STAGE float3 light_receiver_p(const Vertex* v) { return v->s.p; }
STAGE float3 light_receiver_n(const Vertex* v) { return v->s.ns; }

/* The local frame of v (v->s and v->m set) for the ray arriving along dir; false where a one-sided
 * material is seen from behind (black). */
STAGE bool shade_setup(SCENE_PARAMS, Vertex* v, float3 dir)
{
    if (!shading_frame(&v->m, &v->s, dir)) return false;
    make_frame(v->s.ns, &v->fs, &v->ft);
    v->wi = to_local_frame(-dir, v->fs, v->ft, v->s.ns);
    v->type = v->m.info.x;
    v->lobes = mat_lobes(v->type);
    v->rho = mat_rho(SCENE_ARGS, &v->m, &v->s);
    v->mtab = rough_tables + (size_t)v->s.mat * RCL_ROUGH_TABLE;
    return true;
}

/* {{{ direct light: the methods' BSDF weight of a shadow ray (the lobes the method does not
 * reach by its other rays, MIS-weighted against those that it does) and their extra terms. nlpdf
 * is the shadow rays' pdf times their number; *w_secondary a weight applied to the shadow ray's
 * light unless it crossed a thin pane. */
#if defined(RCL_METHOD_PATH)
STAGE float3 nee_bsdf(SCENE_PARAMS, const Vertex* v, float3 wol, float nlpdf, float* w_secondary)
{
    float3 f = bsdf_eval(&v->m, v->mtab, v->rho, v->wi, wol, LOBE_ALL);
    f *= mis_power(nlpdf, bsdf_pdf(&v->m, v->mtab, v->wi, wol, LOBE_ALL));
    return f;
}
#elif defined(RCL_METHOD_RUSHMEIER)
STAGE float3 nee_bsdf(SCENE_PARAMS, const Vertex* v, float3 wol, float nlpdf, float* w_secondary)
{
    float3 f = bsdf_eval(&v->m, v->mtab, v->rho, v->wi, wol, LOBE_ALL);
    /* the secondary ray (indirect_light) also finds emitters: MIS with it (without, a glossy
     * lobe's peak met by a shadow ray gives fireflies) */
    if (flags & FLAG_VTX_RAD)
        *w_secondary = mis_power(nlpdf, bsdf_pdf(&v->m, v->mtab, v->wi, wol, LOBE_DIFFUSE | LOBE_GLOSSY));
    return f;
}
#else
/* diffuse from the shadow rays alone; glossy MIS-weighted against the path's continuation */
STAGE float3 nee_bsdf(SCENE_PARAMS, const Vertex* v, float3 wol, float nlpdf, float* w_secondary)
{
    float3 f = bsdf_eval(&v->m, v->mtab, v->rho, v->wi, wol, LOBE_DIFFUSE);
    if (v->lobes & LOBE_GLOSSY)
        f += bsdf_eval(&v->m, v->mtab, v->rho, v->wi, wol, LOBE_GLOSSY) *
             mis_power(nlpdf, bsdf_pdf(&v->m, v->mtab, v->wi, wol, LOBE_GLOSSY));
    return f;
}
#endif

/* Light a shadow ray to the emitter point lp brings beside the emission, into *Lr. */
#if defined(RCL_METHOD_REICHERT)
/* the gather leaves emitter elements out: their reflected part (B - E)/pi arrives through the
 * shadow rays instead (vtx_rad holds B - E per vertex here) */
STAGE void nee_reflected(SCENE_PARAMS, const PathState* ps, const Vertex* v, float3 f, float3 vis,
                         float pdf, float3 lp, int light_tri, float time, float3* Lr)
{
    if ((flags & FLAG_VTX_RAD) && v->lobes & LOBE_DIFFUSE) {
        float3 refl = light_reflected(SCENE_ARGS, lp, light_tri, time);
        float3 c = ps->T * f * refl * vis / pdf * ps->inv_nl;
        *Lr += c;
    }
}
#else
STAGE void nee_reflected(SCENE_PARAMS, const PathState* ps, const Vertex* v, float3 f, float3 vis,
                         float pdf, float3 lp, int light_tri, float time, float3* Lr) {}
#endif

/* Direct light at v by nl shadow rays to points sampled on the emitters (next-event estimation,
 * pbrt-v4's SampleLd), weighted by the method's nee_bsdf. */
STAGE void direct_light(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, float time, Rng* rng,
                        PathResult* res)
{
    if (!(v->lobes & (LOBE_DIFFUSE | LOBE_GLOSSY))) return;
    float3 Ld = (float3)(0.0f);
    float3 Lr = (float3)(0.0f);     /* nee_reflected's light */
    for (int k = 0; k < ps->nl; ++k) {
        float u0 = rng_1d(rng);
        float2 u = rng_2d(rng);
        float3 wo, lp, ln;
        float dist, pdf;
        int light_tri;
        bool delta;
        float3 le = sample_emitter(SCENE_ARGS, light_receiver_p(v), light_receiver_n(v), u0, u, time, &wo,
                                   &dist, &pdf, &lp, &ln, &light_tri, &delta);
        if (!(pdf > 0.0f)) continue;
        float3 wol = to_local_frame(wo, v->fs, v->ft, v->s.ns);
        if (wol.z <= 0.0f) continue;
        float w_secondary = 1.0f;
        /* no BSDF sample ever finds a delta light (point, spot, directional): no MIS there */
        float3 f = delta ? bsdf_eval(&v->m, v->mtab, v->rho, v->wi, wol, LOBE_DIFFUSE | LOBE_GLOSSY)
                         : nee_bsdf(SCENE_ARGS, v, wol, (float)ps->nl * pdf, &w_secondary);
        if (f.x <= 0.0f && f.y <= 0.0f && f.z <= 0.0f) continue;
        int panes;
        float3 vis = transmittance(BVH_ARGS, SCENE_ARGS, v->s.p, v->s.ng, lp, ln, time, &res->rays, &panes);
        /* a secondary ray stops on a thin pane: light through one is the shadow rays' alone */
        if (panes == 0) vis *= w_secondary;
        Ld += f * le * vis / pdf;
        if (light_tri >= 0) nee_reflected(SCENE_ARGS, ps, v, f, vis, pdf, lp, light_tri, time, &Lr);
    }
    float3 c = ps->T * Ld * ps->inv_nl;
    ps->L += c + Lr;
    aov_add_light(res, c, ps->depth, ps->first_lobe);
    aov_add_reflected(res, Lr, ps->depth, ps->first_lobe);
}

/* }}} */

/* {{{ indirect light: how each method takes the light that other surfaces reflect to v; returns
 * the lobes the path continues through. Methods other than path never continue through the
 * diffuse lobe, so indirect diffuse light is counted once, by their own term. */
/* reichert's secondary ray (indirect_light): where the scene has a non-diffuse surface (elsewhere it
 * would end at the first, taking nothing); the irradiance cache's camera kernel has it too (its final
 * gather, like reichert's, takes B - E only where its rays land straight) */
#if defined(RCL_METHOD_REICHERT) && (defined(RCL_HAS_GLOSSY) || defined(RCL_HAS_SPECULAR))
#define RCL_REICHERT_CHAIN 1
#endif

#if defined(RCL_METHOD_RUSHMEIER) || defined(RCL_REICHERT_CHAIN)
/* non-diffuse scatterings a secondary ray follows (two facing mirrors end here) */
#define SECONDARY_CHAIN 8
/* What a secondary ray takes at the first surface z it lands on (after a scattering it takes all
 * of z's emission and (B - E)/pi, weight 1: the shadow rays reach emitters only straight):
 * ALL: z's emission (MIS-weighted against the shadow rays), (B - E)/pi and, where it leaves the
 *      scene, the infinite lights (rushmeier);
 * REFLECTED: (B - E)/pi unless z is an emitter (reichert past its gather vertex: the shadow rays'
 *      nee_reflected has an emitter's);
 * NONE: nothing (reichert at its gather vertex: the shadow rays and the gather have it all). */
#define CHAIN_FIRST_ALL 0
#define CHAIN_FIRST_REFLECTED 1
#define CHAIN_FIRST_NONE 2

/* The secondary ray on from s2 through its delta/glossy lobes: false where it has none, the lobe
 * is black, or s2 is a thin pane (light through one is the shadow rays' alone). *w: the weight,
 * times the sampled lobe's share of s2's non-diffuse reflectance (its diffuse part is in B - E). */
STAGE bool secondary_chain_step(SCENE_PARAMS, Surf* s2, float3* o, float3* d, float3* w, Rng* rng)
{
    Material m2 = mats[s2->mat];
    int type = m2.info.x;
    if (!(mat_lobes(type) & (LOBE_DELTA | LOBE_GLOSSY)) || type == MAT_THINDIELECTRIC) return false;
    if (!shading_frame(&m2, s2, *d)) return false;
    float3 fs, ft;
    make_frame(s2->ns, &fs, &ft);
    float3 wi = to_local_frame(-*d, fs, ft, s2->ns);
    float3 wol;
    float pdf, eta;
    int sampled;
    float u1 = rng_1d(rng);
    float2 u2 = rng_2d(rng);
    float3 f = bsdf_sample(&m2, rough_tables + (size_t)s2->mat * RCL_ROUGH_TABLE, (float3)(0.0f), wi, u1, u2,
                           LOBE_DELTA | LOBE_GLOSSY, &wol, &pdf, &sampled, &eta);
    if (!(pdf > 0.0f) || !(f.x > 0.0f || f.y > 0.0f || f.z > 0.0f)) return false;
    *w *= f;
    *d = to_world_frame(wol, fs, ft, s2->ns);
    *o = offset_ray(s2->p, dot(*d, s2->ng) > 0.0f ? s2->ng : -s2->ng);
    return true;
}

/* One secondary ray from v ~ cos * BSDF over v's lobes `lobes`, and on through the delta/glossy
 * lobes of what it lands on (the first pass's chains, element_hit.h: light reaching v by way of a
 * mirror or a glossy surface, which the shadow rays, the gather and (B - E) at a non-diffuse
 * surface do not carry), SECONDARY_CHAIN surfaces at most; `first` (CHAIN_FIRST_*) says what it
 * takes at the first. */
STAGE void secondary_ray(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, int lobes, int first,
                         float time, Rng* rng, PathResult* res)
{
    float3 wol;
    float pdf, eta;
    int sampled;
    float u1 = rng_1d(rng);
    float2 u2 = rng_2d(rng);
    float3 wgt = bsdf_sample(&v->m, v->mtab, v->rho, v->wi, u1, u2, lobes, &wol, &pdf, &sampled, &eta);
    if (!(pdf > 0.0f) || !(wgt.x > 0.0f || wgt.y > 0.0f || wgt.z > 0.0f)) return;
    float3 d2 = to_world_frame(wol, v->fs, v->ft, v->s.ns);
    float3 o2 = offset_ray(v->s.p, dot(d2, v->s.ng) > 0.0f ? v->s.ng : -v->s.ng);
    Hit h2;
    for (int chain = 0; chain < SECONDARY_CHAIN; ++chain) {
        res->rays += 1;
        if (!bvh_intersect(BVH_ARGS, o2, d2, INFINITY, time, &h2)) {
#ifdef RCL_HAS_LIGHTS
            /* the infinite lights, MIS-weighted against the shadow rays as an emitter hit (on the
             * straight secondary ray only: after a chain's scattering they are not added, a known
             * gap) */
            if (chain == 0 && first == CHAIN_FIRST_ALL) {
                float3 rp = light_receiver_p(v), rn = light_receiver_n(v);
                float3 c = ps->T * wgt * escaped_light(SCENE_ARGS, d2, rp, rn, pdf, ps->nl);
                ps->L += c;
                aov_add_light(res, c, ps->depth, ps->first_lobe);
            }
#endif
            break;
        }
        Surf s2 = surf_at(SCENE_ARGS, &h2, time);
        bool emitter = tri_emit[s2.prim].w > 0.0f;
        /* an emitter's emitted part: MIS-weighted against the shadow rays (nee_bsdf), which
         * cannot reach it through a chain */
        if (emitter && (chain > 0 || first == CHAIN_FIRST_ALL)) {
            float3 le2 = emitted(SCENE_ARGS, &s2, d2);
            float w = 1.0f;
            if (chain == 0) {
                float3 rp = light_receiver_p(v), rn = light_receiver_n(v);
                w = mis_power(pdf, (float)ps->nl * emitter_pdf(SCENE_ARGS, &s2, rp, rn, time));
            }
            float3 c = ps->T * wgt * le2 * w;
            ps->L += c;
            aov_add_light(res, c, ps->depth, ps->first_lobe);
        }
        /* its reflected part B - E is indirect light like any other surface's */
        /* the back of a one-sided surface is black; a two-sided one has back elements */
        bool take = chain > 0 || first == CHAIN_FIRST_ALL || (first == CHAIN_FIRST_REFLECTED && !emitter);
        if (take && (dot(s2.ng, d2) < 0.0f || ((flags & FLAG_VTX_BACK) && mats[s2.mat].info.y))) {
            float3 c = ps->T * wgt * vertex_interp(SCENE_ARGS, &s2, d2) * RCL_INV_PI;
            ps->L += c;
            aov_add_reflected(res, c, ps->depth, ps->first_lobe);
        }
        if (!secondary_chain_step(SCENE_ARGS, &s2, &o2, &d2, &wgt, rng)) break;
    }
}
#endif

#if defined(RCL_METHOD_PATH)
/* by continuing the path through every lobe */
STAGE int indirect_light(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, float time, Rng* rng,
                         PathResult* res)
{
    return v->lobes;
}
#elif defined(RCL_METHOD_TWOPASS)
/* a/pi * H_indirect interpolated from the radiosity mesh, at every diffuse vertex */
STAGE int indirect_light(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, float time, Rng* rng,
                         PathResult* res)
{
    if ((v->lobes & LOBE_DIFFUSE) && (flags & FLAG_VTX_RAD)) {
        float3 c = ps->T * diffuse_albedo(&v->m, v->mtab, v->rho, v->wi) * RCL_INV_PI
                 * vertex_interp(SCENE_ARGS, &v->s, ps->dir);
        ps->L += c;
        aov_add_reflected(res, c, ps->depth, ps->first_lobe);
    }
    return v->lobes & ~LOBE_DIFFUSE;
}
#elif defined(RCL_METHOD_RUSHMEIER)
/* one secondary ray ~ cos * BRDF over the non-delta lobes; radiance (B - E)/pi where it lands, and
 * the emission of an emitter it lands on; the path goes on through the delta lobes only */
STAGE int indirect_light(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, float time, Rng* rng,
                         PathResult* res)
{
    if ((v->lobes & (LOBE_DIFFUSE | LOBE_GLOSSY)) && (flags & FLAG_VTX_RAD))
        secondary_ray(BVH_ARGS, SCENE_ARGS, ps, v, LOBE_DIFFUSE | LOBE_GLOSSY, CHAIN_FIRST_ALL, time, rng,
                      res);
    return v->lobes & ~(LOBE_DIFFUSE | LOBE_GLOSSY);
}
#elif defined(RCL_METHOD_REICHERT)
/* The path's first diffuse vertex is recorded for the host's gather (render/gather.py), which adds
 * a/pi * sum_j (B_j - E_j) F(x -> j) V(x, j) over the non-emitter elements j seen straight from x
 * (the emitters' B - E: nee_reflected); gather_w.w = 1 sorts that into the specular AOV. The path
 * goes on through the glossy and delta lobes.
 * Beside it (in the irradiance cache's camera kernel too: its final gather also stops at the first
 * surface) one secondary ray over the diffuse lobe carries the light that reaches x by way of a
 * non-diffuse surface, L (D|S)* S D: at the surface z it lands on it takes nothing (z's emission is
 * the shadow rays', z's B - E the gather's), goes on through z's delta/glossy lobes and takes
 * emission and (B - E)/pi after them (secondary_ray). At a later diffuse vertex y (reached through
 * x's glossy or delta lobes: one gather point a sample) the same ray takes z's (B - E)/pi too,
 * unless z is an emitter (nee_reflected has it), the gather's part at y. */
STAGE int indirect_light(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, float time, Rng* rng,
                         PathResult* res)
{
    if (!(v->lobes & LOBE_DIFFUSE)) return v->lobes;
    bool first = res->gather_p.w == 0.0f;
    if (first) {
        /* geometric normal on the side the ray came from */
        float3 ng_in = dot(v->s.ng, ps->dir) < 0.0f ? v->s.ng : -v->s.ng;
        float3 wgt = ps->T * diffuse_albedo(&v->m, v->mtab, v->rho, v->wi) * RCL_INV_PI;
        res->gather_p = (float4)(v->s.p, 1.0f);
        res->gather_n = (float4)(dot(v->s.ns, ng_in) >= 0.0f ? v->s.ns : -v->s.ns, 0.0f);
        res->gather_w = (float4)(wgt, aov_is_indirect(ps->depth, ps->first_lobe) ? 0.0f : 1.0f);
    }
#ifdef RCL_REICHERT_CHAIN
    if (flags & FLAG_VTX_RAD)
        secondary_ray(BVH_ARGS, SCENE_ARGS, ps, v, LOBE_DIFFUSE,
                      first ? CHAIN_FIRST_NONE : CHAIN_FIRST_REFLECTED, time, rng, res);
#endif
    return v->lobes & ~LOBE_DIFFUSE;
}
#else
/* none (direct); the path goes on through the glossy and delta lobes */
STAGE int indirect_light(BVH_PARAMS, SCENE_PARAMS, PathState* ps, const Vertex* v, float time, Rng* rng,
                         PathResult* res)
{
    return v->lobes & ~LOBE_DIFFUSE;
}
#endif

/* }}} */

/* {{{ the BSDF bounce */

#if defined(RCL_METHOD_PATH)
/* Russian roulette after 5 bounces (Mitsuba's rr_depth = 5), on the throughput times the squared
 * IOR product (radiance scales by it across interfaces); false where the path ends */
STAGE bool russian_roulette(PathState* ps, Rng* rng)
{
    if (ps->depth + 1 >= 5) {
        float tm = fmax(ps->T.x, fmax(ps->T.y, ps->T.z));
        float q = fmin(tm * ps->eta_prod * ps->eta_prod, 0.95f);
        if (rng_1d(rng) >= q) return false;
        ps->T /= q;
    }
    return true;
}
#else
/* none: these paths end at their last vertex with a diffuse or glossy lobe, or at max_depth */
STAGE bool russian_roulette(PathState* ps, Rng* rng) { return true; }
#endif

/* Continue the path from v by sampling its BSDF over the lobes cont: the next ray, throughput
 * and MIS state into ps; false where the path ends. */
STAGE bool bsdf_bounce(PathState* ps, const Vertex* v, int cont, Rng* rng)
{
    float3 wol;
    float pdf, eta;
    int sampled;
    float u1 = rng_1d(rng);
    float2 u2 = rng_2d(rng);
    float3 wgt = bsdf_sample(&v->m, v->mtab, v->rho, v->wi, u1, u2, cont, &wol, &pdf, &sampled, &eta);
    if (!(pdf > 0.0f) || !(wgt.x > 0.0f || wgt.y > 0.0f || wgt.z > 0.0f)) return false;
    float3 nd = to_world_frame(wol, v->fs, v->ft, v->s.ns);
    /* geometric sidedness: reflection must stay on the incoming side (shading-normal leaks) */
    bool transmit = dot(nd, v->s.ng) * dot(-ps->dir, v->s.ng) < 0.0f;
    if (transmit != (v->type == MAT_DIELECTRIC || v->type == MAT_THINDIELECTRIC) && transmit) return false;
    ps->T *= wgt;
    ps->eta_prod *= eta;
    if (ps->depth == 0) ps->first_lobe = sampled;
    bool null_step = v->type == MAT_THINDIELECTRIC && transmit;   /* straight through a window */
    if (!null_step) {
        ps->prev_delta = sampled == LOBE_DELTA;
        ps->prev_pdf = pdf;
        ps->prev_p = light_receiver_p(v);
        ps->prev_n = light_receiver_n(v);
    }
    ps->org = offset_ray(v->s.p, dot(nd, v->s.ng) > 0.0f ? v->s.ng : -v->s.ng);
    ps->dir = nd;
    ps->tmax = INFINITY;
    return russian_roulette(ps, rng);
}

/* }}} */

/* }}} */

inline void trace_path(BVH_PARAMS, SCENE_PARAMS, float3 org, float3 dir, float tmax, float time,
                       Rng* rng, int max_depth, int shadow_rays, PathResult* res)
{
    PathState ps;
    ps.org = org; ps.dir = dir; ps.tmax = tmax;
    ps.T = (float3)(1.0f);
    ps.L = (float3)(0.0f);
    ps.first_lobe = 0;
    ps.prev_delta = true;
    ps.prev_pdf = 0.0f;
    ps.prev_p = org;
    ps.prev_n = (float3)(0.0f);
    ps.eta_prod = 1.0f;
    ps.nl = shadow_rays > 0 ? shadow_rays : 1;
    ps.inv_nl = 1.0f / (float)ps.nl;
    res->rays = 0;
    if (max_depth < 0) max_depth = 1 << 20;

    for (ps.depth = 0;; ++ps.depth) {
        Hit h;
        res->rays += 1;
        if (!bvh_intersect(BVH_ARGS, ps.org, ps.dir, ps.tmax, time, &h)) {
            add_escaped(SCENE_ARGS, &ps, res);    /* infinite lights */
            break;
        }
        Vertex v;
        v.s = surf_at(SCENE_ARGS, &h, time);
        v.m = mats[v.s.mat];
        if (ps.depth == 0) record_first_hit(SCENE_ARGS, &v.s, &v.m, h.t, res);
        if (debug_colour(&ps, &v.s)) break;
        add_emission(SCENE_ARGS, &ps, &v.s, time, res);
        if (ps.depth + 1 >= max_depth) break;
        if (!shade_setup(SCENE_ARGS, &v, ps.dir)) break;    /* back of a one-sided surface: black */
        direct_light(BVH_ARGS, SCENE_ARGS, &ps, &v, time, rng, res);

        int cont = indirect_light(BVH_ARGS, SCENE_ARGS, &ps, &v, time, rng, res);  /* lobes to go on by */
        if (!cont || !bsdf_bounce(&ps, &v, cont, rng)) break;
    }
    res->L = ps.L;
}

kernel void render_samples(BVH_PARAMS, SCENE_PARAMS, RENDER_SAMPLES_PARAMS)
{
    int gid = get_global_id(0);
    if (gid >= n_items) return;
    CameraData cam = *camera;
    int pixel = pixel0 + gid / chunk;
    uint s = sample0 + (uint)(gid % chunk);
    int W = cam.size.x;
    int px = pixel % W, py = pixel / W;
    float2 off = film_offset(seed, (uint)pixel, s, strata);
    Rng lens = rng_make(seed, (uint)pixel, s, 1u);
    float2 ap = rng_2d(&lens);
    float time = rng_1d(&lens);
#if !defined(RCL_HAS_MOTION) || defined(RCL_SHUTTER_CLOSED)
    time = 0.0f;    /* no shutter interval: Mitsuba renders at shutter open */
#endif
    float2 film = (float2)(((float)px + off.x) / (float)W, ((float)py + off.y) / (float)cam.size.y);
    float3 org;
    float tmax;
    float3 dir = camera_ray(&cam, film, ap, &org, &tmax);
    Rng rng = rng_make(seed, (uint)pixel, s, 2u);
    PathResult res;
    res.aov_direct = res.aov_indirect = res.aov_specular = res.albedo = res.normal = (float3)(0.0f);
    res.element = -1.0f; res.depth = 0.0f;
    res.gather_p = res.gather_n = res.gather_w = (float4)(0.0f);   /* gather_p.w = 0: no gather point */
    trace_path(BVH_ARGS, SCENE_ARGS, org, dir, tmax, time, &rng, max_depth, shadow_rays, &res);
    /* non-finite radiance is kept (the film shows it) and flagged in bit 31 of the ray count, so
     * the host reports how many samples went wrong instead of hiding them */
    uint bad = (!isfinite(res.L.x) || !isfinite(res.L.y) || !isfinite(res.L.z)) ? 0x80000000u : 0u;
    size_t base = (size_t)gid * NCH;
    out[base] = (float4)(res.L, 1.0f);
#ifdef RCL_AOVS
    out[base + AOV_DIRECT] = (float4)(res.aov_direct, 0.0f);
    out[base + AOV_INDIRECT] = (float4)(res.aov_indirect, 0.0f);
    out[base + AOV_SPECULAR] = (float4)(res.aov_specular, 0.0f);
    out[base + AOV_ALBEDO] = (float4)(res.albedo, 0.0f);
    out[base + AOV_NORMAL] = (float4)(res.normal, 0.0f);
    out[base + AOV_ELEMENT] = (float4)(res.element, res.element, res.element, 0.0f);
    out[base + AOV_DEPTH] = (float4)(res.depth, res.depth, res.depth, 0.0f);
#endif
#ifdef RCL_METHOD_REICHERT
    gather[3 * (size_t)gid + 0] = res.gather_p;
    gather[3 * (size_t)gid + 1] = res.gather_n;
    gather[3 * (size_t)gid + 2] = res.gather_w;
#endif
    ray_count[gid] = ((uint)res.rays & 0x7fffffffu) | bad;
}

/* Camera rays for given film positions (in [0,1]^2) and aperture samples: the host tests the
 * device camera against the numpy reference Camera.generate_ray. out: org (xyz, tmax), dir. */
kernel void camera_rays(global const CameraData* camera, global const float4* samples, const int n,
                        global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    CameraData cam = *camera;
    float4 sm = samples[i];
    float3 org;
    float tmax;
    float3 dir = camera_ray(&cam, sm.xy, sm.zw, &org, &tmax);
    out[2 * i] = (float4)(org, tmax);
    out[2 * i + 1] = (float4)(dir, 0.0f);
}

/* {{{ film */

inline float filter_eval_exact(int type, float x, float radius, float stddev)
{
    x = fabs(x);
    if (type == FILTER_BOX) return x <= 0.5f ? 1.0f : 0.0f;
    if (type == FILTER_TENT) return fmax(0.0f, 1.0f - x / radius);
    float a = -1.0f / (2.0f * stddev * stddev);                      /* gaussian, Mitsuba's */
    return fmax(0.0f, exp(a * x * x) - exp(a * radius * radius));
}

/* Mitsuba's scalar variants splat with a 31-entry table of the filter (eval_discretized: the
 * value at the bin's lower end, 0 beyond the radius); we use the same table so images agree. */
#define FILTER_RESOLUTION 31
inline float filter_eval(int type, float x, float radius, float stddev)
{
    int idx = min((int)(fabs(x) * ((float)FILTER_RESOLUTION / radius)), FILTER_RESOLUTION);
    if (idx >= FILTER_RESOLUTION) return 0.0f;
    return filter_eval_exact(type, (radius * (float)idx) / (float)FILTER_RESOLUTION, radius, stddev);
}

/* accum[pixel * NCH + c].xyz += sum_w w * sample_c, accum[pixel * NCH].w += sum_w w over the
 * samples [sample0, sample0 + chunk) of pixels within the filter radius (box: own pixel). */
kernel void film_gather(FILM_GATHER_PARAMS)
{
    int gid = get_global_id(0);
    int pixel = gid;
    if (pixel >= W * H) return;
    int x = pixel % W, y = pixel / W;
    int R = filter_type == FILTER_BOX ? 0 : (int)ceil(radius - 0.5f);
    float4 sum[NCH];
    for (int c = 0; c < NCH; ++c) sum[c] = (float4)(0.0f);
    float wsum = 0.0f;
    for (int qy = max(y - R, 0); qy <= min(y + R, H - 1); ++qy)
        for (int qx = max(x - R, 0); qx <= min(x + R, W - 1); ++qx) {
            int q = qy * W + qx;
            if (q < pixel0 || q >= pixel0 + n_pixels) continue;
            for (int k = 0; k < chunk; ++k) {
                uint s = sample0 + (uint)k;
                float w = 1.0f;
                if (filter_type != FILTER_BOX) {
                    float2 off = film_offset(seed, (uint)q, s, strata);
                    w = filter_eval(filter_type, (float)(qx - x) + off.x - 0.5f, radius, stddev) *
                        filter_eval(filter_type, (float)(qy - y) + off.y - 0.5f, radius, stddev);
                    if (w <= 0.0f) continue;
                }
                size_t base = ((size_t)(q - pixel0) * chunk + k) * NCH;
                for (int c = 0; c < NCH; ++c) sum[c] += w * samples[base + c];
                wsum += w;
            }
        }
    for (int c = 0; c < NCH; ++c) accum[(size_t)pixel * NCH + c] += (float4)(sum[c].xyz, c == 0 ? wsum : 0.0f);
}

/* }}} */

/* The radiosity values (vertex_values_at) and element (tri_element of the refined triangle) at
 * points q[i] = (scene triangle as int bits, u, v, back as int bits): tests of the element lookup
 * against a ray cast over the refined triangles. out[i] = (values, element). */
kernel void element_values_probe(SCENE_PARAMS, global const float4* q, const int n, global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    float4 x = q[i];
    int prim = as_int(x.x), back = as_int(x.w);
    float2 b;
    int rt = scene_refined_tri(SCENE_ARGS, prim, x.y, x.z, &b);
    float3 v = vertex_values_at(SCENE_ARGS, prim, x.y, x.z, back);
    out[i] = (float4)(v, rt >= 0 ? (float)tri_element[rt] : -1.0f);
}

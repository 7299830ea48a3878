"""Scene, camera and material data for the render kernels, packed as the kernels declare them.

Why: the render kernels read flat buffers (``SCENE_PARAMS`` in kernels/render.cl); this module
is the one place that packs a :class:`~radiosity_cl.scene.scene.Scene` (and optionally a
radiosity solution's per-vertex values) into them, and it registers the numpy mirrors of
``CameraData`` (kernels/camera.h) and ``Material`` (kernels/materials.h).
"""
from __future__ import annotations

import dataclasses
import weakref

import numpy as np
import pyopencl as cl

from ..device import layout
from ..errors import RadiosityError

CAMERA = layout.struct("CameraData", "camera.h", [
    ("to_world0", "f4", (4,)), ("to_world1", "f4", (4,)), ("to_world2", "f4", (4,)),
    ("lens", "f4", (4,)), ("clip", "f4", (4,)), ("size", "i4", (4,))])

MATERIAL = layout.struct("Material", "materials.h", [
    ("diffuse", "f4", (4,)), ("specular", "f4", (4,)), ("transmit", "f4", (4,)),
    ("eta", "f4", (4,)), ("k", "f4", (4,)), ("info", "i4", (4,))])

#: material type codes (MAT_* in kernels/materials.h)
MAT_TYPES = {"diffuse": 0, "plastic": 1, "roughplastic": 2, "conductor": 3, "roughconductor": 4,
             "dielectric": 5, "thindielectric": 6}

#: AOV layer names in kernel channel order (AOV_* in kernels/render.cl); channel 0 is radiance
AOV_NAMES = ("direct", "indirect", "specular", "albedo", "normal", "element", "depth")

FILTERS = {"box": 0, "tent": 1, "gaussian": 2}

FLAG_NORMALS, FLAG_UVS, FLAG_VTX_RAD, FLAG_VTX_BACK = 1, 2, 4, 8


def fresnel_diffuse_reflectance(eta: float) -> float:
    """Hemispherical average of the dielectric Fresnel reflectance for relative index *eta*
    (Mitsuba's fits: Egan & Hilgeman 1973 for eta < 1, d'Eon & Irving 2011 for eta > 1)."""
    if eta < 1:
        return -1.4399 * eta * eta + 0.7099 * eta + 0.6681 + 0.0636 / eta
    ie = 1.0 / eta
    return (0.919317 - 3.4793 * ie + 6.75335 * ie ** 2 - 7.80989 * ie ** 3
            + 4.98554 * ie ** 4 - 1.36881 * ie ** 5)


ROUGH_TABLE = 64   # RCL_ROUGH_TABLE in kernels/materials.h (Mitsuba's MTS_ROUGH_TRANSMITTANCE_RES)


def _fresnel_np(c, eta):
    """Unpolarised dielectric Fresnel reflectance for cos c > 0 from outside, relative eta (TIR -> 1)."""
    s2 = np.maximum(0.0, 1 - c * c) / (eta * eta)
    tir = s2 >= 1
    ct = np.sqrt(np.maximum(0.0, 1 - s2))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (c - eta * ct) / (c + eta * ct)
        rp = (eta * c - ct) / (eta * c + ct)
        return np.where(tir, 1.0, np.nan_to_num(0.5 * (rs * rs + rp * rp), nan=1.0))


def _smith_g1_np(ggx, alpha, vz, vdm):
    t2 = np.maximum(0.0, 1 - vz * vz) / np.maximum(vz * vz, 1e-300)
    if ggx:
        g = 2 / (1 + np.sqrt(1 + alpha * alpha * t2))
    else:
        a = 1 / (alpha * np.sqrt(np.maximum(t2, 1e-300)))
        g = np.where(a >= 1.6, 1.0, (3.535 * a + 2.181 * a * a) / (1 + 2.276 * a + 2.577 * a * a))
    return np.where(vdm * vz > 0, g, 0.0)


def _microfacet_albedo(mu, eta, alpha, ggx, transmit, n_theta=384, n_phi=48):
    """Directional albedo of a rough dielectric interface seen from cos *mu*: reflection
    R(mu) = int F D G / (4 mu) dw_o, or (transmit) the refracted part, E over visible normals of
    (1 - F) G1(wo) as Mitsuba's eval_transmittance. Midpoint quadrature over normals drawn from
    D(m) cos(m) (tan^2 warp), reweighted to the visible-normal density."""
    u1 = (np.arange(n_theta) + 0.5) / n_theta
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    tan2 = -alpha * alpha * np.log(1 - u1)
    ct = 1 / np.sqrt(1 + tan2)
    st = np.sqrt(1 - ct * ct)
    bx = (st[:, None] * np.cos(phi)[None, :]).ravel()
    by = (st[:, None] * np.sin(phi)[None, :]).ravel()
    bz = np.repeat(ct, n_phi)
    out = []
    for m in np.atleast_1d(mu):
        wx, wz = np.sqrt(max(0.0, 1 - m * m)), m
        if ggx:   # GGX: visible normals directly (Heitz 2018), the tails converge slowly otherwise
            hx, hy, hz = _ggx_visible_normals(alpha, wx, wz, u1, phi)
            d = wx * hx + wz * hz
            vis = np.where(d > 0, 1.0, 0.0)
        else:
            hx, hy, hz = bx, by, bz
            d = wx * hx + wz * hz                                   # wi . h
            vis = np.where(d > 0, _smith_g1_np(ggx, alpha, wz, d) * d / (m * hz), 0.0)   # VNDF / (D cos)
        f = _fresnel_np(np.clip(d, 0, 1), eta)
        if transmit:
            eta_ti = 1.0 / eta
            c_t2 = 1 - eta_ti * eta_ti * (1 - d * d)
            c_t = -np.sqrt(np.maximum(c_t2, 0.0))
            k = d * eta_ti + c_t
            ox, oy, oz = hx * k - eta_ti * wx, hy * k, hz * k - eta_ti * wz
            odm = ox * hx + oy * hy + oz * hz
            g = _smith_g1_np(ggx, alpha, oz, odm) * (1 - f)
            ok = (oz * wz < 0) & (c_t2 > 0)
        else:
            oz = 2 * d * hz - wz
            g = _smith_g1_np(ggx, alpha, oz, d) * f
            ok = oz > 0
        out.append(np.where(ok, g * vis, 0.0).mean())
    return np.array(out)


def _ggx_visible_normals(alpha, wx, wz, u1, phi):
    """Heitz (2018) visible-normal sampling of GGX for wi = (wx, 0, wz) on a (u1, phi) grid."""
    vx, vz = alpha * wx, wz
    ln = np.hypot(vx, vz)
    vx, vz = vx / ln, vz / ln
    t1 = np.array([0.0, 1.0, 0.0]) if vx > 0 else np.array([1.0, 0.0, 0.0])   # (-vy, vx, 0)/|.|
    vh = np.array([vx, 0.0, vz])
    t2 = np.cross(vh, t1)
    r = np.sqrt(u1)[:, None]
    p1 = (r * np.cos(phi)[None, :]).ravel()
    p2 = (r * np.sin(phi)[None, :]).ravel()
    sw = 0.5 * (1 + vz)
    p2 = (1 - sw) * np.sqrt(np.maximum(0, 1 - p1 * p1)) + sw * p2
    p3 = np.sqrt(np.maximum(0, 1 - p1 * p1 - p2 * p2))
    n = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    h = np.stack([alpha * n[:, 0], alpha * n[:, 1], np.maximum(1e-6, n[:, 2])], 1)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    return h[:, 0], h[:, 1], h[:, 2]


def microfacet_reflectance(mu, eta, alpha, ggx):
    return _microfacet_albedo(mu, eta, alpha, ggx, transmit=False)


def microfacet_transmittance(mu, eta, alpha, ggx):
    return _microfacet_albedo(mu, eta, alpha, ggx, transmit=True)


def rough_plastic_tables(eta, alpha, ggx):
    """(external transmittance table (ROUGH_TABLE,), internal reflectance) as Mitsuba's
    roughplastic precomputes them: t(mu_i) = eval_transmittance(mu_i), mu_i = max(1e-6, i / 63);
    internal = 2 mean(R_{1/eta}(mu_i) mu_i)."""
    mu = np.maximum(1e-6, np.arange(ROUGH_TABLE) / (ROUGH_TABLE - 1))
    ext = microfacet_transmittance(mu, eta, alpha, ggx)
    internal = 2 * np.mean(microfacet_reflectance(mu, 1 / eta, alpha, ggx) * mu)
    return ext.astype(np.float32), float(internal)


def pack_rough_tables(scene) -> np.ndarray:
    """float32 (materials * ROUGH_TABLE): the roughplastic transmittance tables (0 elsewhere)."""
    out = np.zeros((max(1, len(scene.bsdfs)), ROUGH_TABLE), np.float32)
    for i, b in enumerate(scene.bsdfs):
        if b.type == "roughplastic":
            out[i] = _rough_cached(float(b.int_ior) / float(b.ext_ior), max(float(b.alpha), 1e-4),
                                   b.distribution == "ggx")[0]
    return out.ravel()


_ROUGH_CACHE: dict = {}


def _rough_cached(eta, alpha, ggx):
    key = (round(eta, 7), round(alpha, 7), bool(ggx))
    if key not in _ROUGH_CACHE:
        _ROUGH_CACHE[key] = rough_plastic_tables(eta, alpha, ggx)
    return _ROUGH_CACHE[key]


def plastic_exit_albedo(type, eta, alpha=0.1, ggx=False) -> float:
    """E_o = int w(mu) 2 mu dmu of a plastic's interface weight w: 1 - F (smooth) or the tabulated
    rough transmittance (interpolated as the kernel does)."""
    mu = (np.arange(4096) + 0.5) / 4096
    if type == "plastic":
        w = 1 - _fresnel_np(mu, eta)
    else:
        tab = _rough_cached(eta, alpha, ggx)[0].astype(np.float64)
        x = mu * (ROUGH_TABLE - 1)
        i = np.minimum(x.astype(int), ROUGH_TABLE - 2)
        f = x - i
        w = (1 - f) * tab[i] + f * tab[i + 1]
    return float(np.mean(w * 2 * mu))


def pack_materials(scene) -> np.ndarray:
    out = np.zeros(max(1, len(scene.bsdfs)), MATERIAL)
    for i, b in enumerate(scene.bsdfs):
        if b.type not in MAT_TYPES:
            raise RadiosityError(f"material {b.id or i!r}: type {b.type!r} is not supported by the renderer")
        eta = float(b.int_ior) / float(b.ext_ior)
        rho = np.asarray(b.reflectance, np.float32)
        if b.texture >= 0 and scene.textures:
            rho_mean = float(np.mean(scene.textures[b.texture].mean))
        else:
            rho_mean = float(np.mean(rho))
        s_mean = float(np.mean(b.specular_reflectance))
        ssw = s_mean / (rho_mean + s_mean) if rho_mean + s_mean > 0 else 0.5
        out[i]["diffuse"] = [*rho, ssw]
        out[i]["specular"] = [*np.asarray(b.specular_reflectance, np.float32), max(float(b.alpha), 1e-4)]
        out[i]["transmit"] = [*np.asarray(b.specular_transmittance, np.float32), eta]
        fdr = fresnel_diffuse_reflectance(1.0 / eta) if eta != 1 else 0.0
        if b.type == "roughplastic":      # Mitsuba's internal reflectance of the rough interface
            fdr = _rough_cached(eta, max(float(b.alpha), 1e-4), b.distribution == "ggx")[1]
        out[i]["eta"] = [*np.asarray(b.eta, np.float32), fdr]
        k = np.asarray(b.k, np.float32).copy()
        if b.type in ("plastic", "roughplastic"):   # k is free: E_o of diffuse_albedo (materials.h)
            k[0] = plastic_exit_albedo(b.type, eta, max(float(b.alpha), 1e-4), b.distribution == "ggx")
        out[i]["k"] = [*k, 1.0 if b.nonlinear else 0.0]
        out[i]["info"] = [MAT_TYPES[b.type], int(bool(b.twosided)), 1 if b.distribution == "ggx" else 0,
                          int(b.texture)]
    return out


def pack_camera(camera, width: int, height: int) -> np.ndarray:
    """The device camera for a film of *width* x *height* (fov from the scene's camera)."""
    c = np.zeros(1, CAMERA)
    m = np.asarray(camera.to_world, np.float64)
    c[0]["to_world0"], c[0]["to_world1"], c[0]["to_world2"] = m[0], m[1], m[2]
    tan_x, tan_y = camera_tangents(camera, width, height)
    aperture = float(camera.aperture_radius) if camera.kind == "thinlens" else 0.0
    c[0]["lens"] = [tan_x, tan_y, aperture, float(camera.focus_distance)]
    c[0]["clip"] = [float(camera.near_clip), float(camera.far_clip), 0, 0]
    c[0]["size"] = [width, height, 0, 0]
    return c


def camera_tangents(camera, width, height):
    """tan(fov_x/2), tan(fov_y/2) for the film size (fov_axis resolved as Mitsuba does)."""
    import copy
    cam = copy.copy(camera)
    cam.width, cam.height = width, height
    tx = float(np.tan(np.radians(cam.fov_x_degrees()) / 2))
    return tx, tx * height / width


def light_tables(scene):
    """Emitter triangles, their CDF by power (area x luminance) and per-triangle (Le, pmf/area)."""
    em = scene.tri_emission().astype(np.float64)                 # (T, 3) radiance
    area = scene.tri_areas()
    lum = em @ np.array([0.212671, 0.715160, 0.072169])
    power = np.where(area > 0, area * np.maximum(lum, 0), 0)
    lights = np.flatnonzero(power > 0).astype(np.int32)
    tri_emit = np.zeros((len(scene.triangles), 4), np.float32)
    tri_emit[:, :3] = em
    if len(lights):
        p = power[lights] / power[lights].sum()
        cdf = np.cumsum(p)
        cdf[-1] = 1.0
        tri_emit[lights, 3] = p / area[lights]
    else:
        cdf = np.zeros(0)
    return lights, cdf.astype(np.float32), tri_emit


def _f4(a, n=None):
    a = np.asarray(a, np.float32)
    out = np.zeros((len(a) if n is None else n, 4), np.float32)
    out[: len(a), : a.shape[1]] = a
    return out


@dataclasses.dataclass
class SceneBuffers:
    args: tuple          # device buffers in SCENE_PARAMS order
    nbytes: int
    n_lights: int


def _scene_key(scene):
    """What the static scene buffers depend on: the geometry arrays (by identity, as the BVH cache:
    replace an array to change it, do not edit it in place) and the small things by value (materials,
    shapes' materials and emission, textures)."""
    shapes = tuple((sh.bsdf, sh.first_tri, sh.tri_count, tuple(np.asarray(sh.emission, np.float64).tolist()))
                   for sh in scene.shapes)
    return (id(scene.vertices), id(scene.vertices_close), id(scene.normals), id(scene.uvs), id(scene.triangles),
            id(scene.tri_shape), len(scene.vertices), len(scene.triangles), repr(scene.bsdfs), shapes,
            tuple(id(t.image) for t in scene.textures))


def _upload(ctx, a):
    """A read-only device copy of array *a* (an empty array becomes 4 zeros: no zero-size buffers)."""
    a = np.ascontiguousarray(a)
    if a.size == 0:
        a = np.zeros(4, a.dtype if a.dtype != object else np.float32)
    return cl.Buffer(ctx.cl, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=a), a.nbytes


def _static_scene_buffers(ctx, scene):
    """(buffers in SCENE_PARAMS order before n_lights, n_lights, texture buffers, rough tables, flags,
    bytes): uploaded once per (context, scene) while _scene_key is unchanged (packing and uploading
    a 592k-triangle scene costs ~0.3 s, more than a small render's kernels)."""
    key = _scene_key(scene)
    per_ctx = scene.__dict__.setdefault("_rcl_scene_buffers", weakref.WeakKeyDictionary())
    hit = per_ctx.get(ctx)
    if hit is not None and hit[0] == key:
        return hit[1]
    total = 0

    def buf(a):
        nonlocal total
        b, nbytes = _upload(ctx, a)
        total += nbytes
        return b

    flags = 0
    geo = [buf(_f4(scene.vertices)),
           buf(_f4(scene.vertices_close) if scene.vertices_close is not None else np.zeros((1, 4), np.float32))]
    if scene.normals is not None:
        flags |= FLAG_NORMALS
        geo.append(buf(_f4(scene.normals)))
    else:
        geo.append(buf(np.zeros((1, 4), np.float32)))
    if scene.uvs is not None:
        flags |= FLAG_UVS
        geo.append(buf(np.asarray(scene.uvs, np.float32).reshape(-1, 2)))
    else:
        geo.append(buf(np.zeros((1, 2), np.float32)))
    tris = np.zeros((len(scene.triangles), 4), np.int32)
    tris[:, :3] = scene.triangles
    tris[:, 3] = scene.tri_bsdf()
    geo.append(buf(tris))
    geo.append(buf(pack_materials(scene)))
    lights, cdf, tri_emit = light_tables(scene)
    geo += [buf(tri_emit), buf(lights if len(lights) else np.zeros(1, np.int32)),
            buf(cdf if len(cdf) else np.zeros(1, np.float32))]
    n_lights = np.int32(len(lights))
    # textures: one atlas of float4 texels + (offset, w, h, 0) per texture
    if scene.textures:
        infos, datas, off = [], [], 0
        for t in scene.textures:
            img = np.asarray(t.image, np.float32)
            h, w = img.shape[:2]
            infos.append([off, w, h, 0])
            datas.append(_f4(img.reshape(-1, img.shape[2] if img.ndim == 3 else 1)[:, :3]))
            off += w * h
        tex_data, tex_info = np.concatenate(datas), np.array(infos, np.int32)
    else:
        tex_data, tex_info = np.zeros((1, 4), np.float32), np.zeros((1, 4), np.int32)
    tex = (buf(tex_data), buf(tex_info))
    rough = buf(pack_rough_tables(scene))
    out = (tuple(geo), n_lights, tex, rough, flags, total)
    per_ctx[ctx] = (key, out)
    return out


def scene_buffers(ctx, scene, vertex_values=None, tri_element=None, vertex_values_back=None) -> SceneBuffers:
    """Upload *scene* (and per-vertex radiosity values (V,3), per-triangle element ids).

    *vertex_values_back* (V,3): the values on the back side of two-sided surfaces (their back
    elements); when given, the two are interleaved per vertex (kernels/render.cl VTX_ROW). The
    scene's own arrays are uploaded once per (context, scene) (:func:`_static_scene_buffers`); the
    per-solution values on every call."""
    geo, n_lights, tex, rough, flags, total = _static_scene_buffers(ctx, scene)
    bufs = []

    def buf(a):
        nonlocal total
        b, nbytes = _upload(ctx, a)
        total += nbytes
        bufs.append(b)
        return b

    V = len(scene.vertices)
    if vertex_values is not None:
        vv = np.asarray(vertex_values, np.float32)
        if vv.shape != (V, 3):
            raise RadiosityError(f"per-vertex radiosity values have shape {vv.shape}, expected ({V}, 3)")
        flags |= FLAG_VTX_RAD
        if vertex_values_back is not None:
            vb = np.asarray(vertex_values_back, np.float32)
            if vb.shape != (V, 3):
                raise RadiosityError(f"back-side per-vertex values have shape {vb.shape}, expected ({V}, 3)")
            flags |= FLAG_VTX_BACK
            vv = np.stack([vv, vb], axis=1).reshape(2 * V, 3)
        buf(_f4(vv))
    else:
        buf(np.zeros((1, 4), np.float32))
    if tri_element is not None:
        buf(np.asarray(tri_element, np.int32))
    else:
        buf(np.arange(len(scene.triangles), dtype=np.int32))
    args = (*geo, n_lights, *tex, *bufs, rough, np.int32(flags))
    return SceneBuffers(args, total, int(n_lights))

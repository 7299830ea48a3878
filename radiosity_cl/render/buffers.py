"""Scene, camera and material data for the render kernels, packed as the kernels declare them.

Why: the render kernels read flat buffers (``SCENE_PARAMS`` in kernels/render.cl); this module
is the one place that packs a :class:`~radiosity_cl.scene.scene.Scene` (and optionally a
radiosity solution's per-vertex values) into them, and it registers the numpy mirrors of
``CameraData`` (kernels/camera.h) and ``Material`` (kernels/materials.h).
"""
from __future__ import annotations

import dataclasses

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

FLAG_NORMALS, FLAG_UVS, FLAG_VTX_RAD = 1, 2, 4


def fresnel_diffuse_reflectance(eta: float) -> float:
    """Hemispherical average of the dielectric Fresnel reflectance for relative index *eta*
    (Mitsuba's fits: Egan & Hilgeman 1973 for eta < 1, d'Eon & Irving 2011 for eta > 1)."""
    if eta < 1:
        return -1.4399 * eta * eta + 0.7099 * eta + 0.6681 + 0.0636 / eta
    ie = 1.0 / eta
    return (0.919317 - 3.4793 * ie + 6.75335 * ie ** 2 - 7.80989 * ie ** 3
            + 4.98554 * ie ** 4 - 1.36881 * ie ** 5)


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
        out[i]["eta"] = [*np.asarray(b.eta, np.float32), fresnel_diffuse_reflectance(1.0 / eta) if eta != 1 else 0.0]
        out[i]["k"] = [*np.asarray(b.k, np.float32), 1.0 if b.nonlinear else 0.0]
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


def scene_buffers(ctx, scene, vertex_values=None, tri_element=None) -> SceneBuffers:
    """Upload *scene* (and per-vertex radiosity values (V,3), per-triangle element ids)."""
    mf = cl.mem_flags
    bufs = []
    total = 0

    def buf(a):
        nonlocal total
        a = np.ascontiguousarray(a)
        if a.size == 0:
            a = np.zeros(4, a.dtype if a.dtype != object else np.float32)
        total += a.nbytes
        b = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)
        bufs.append(b)
        return b

    flags = 0
    V = len(scene.vertices)
    buf(_f4(scene.vertices))
    buf(_f4(scene.vertices_close) if scene.vertices_close is not None else np.zeros((1, 4), np.float32))
    if scene.normals is not None:
        flags |= FLAG_NORMALS
        buf(_f4(scene.normals))
    else:
        buf(np.zeros((1, 4), np.float32))
    if scene.uvs is not None:
        flags |= FLAG_UVS
        buf(np.asarray(scene.uvs, np.float32).reshape(-1, 2))
    else:
        buf(np.zeros((1, 2), np.float32))
    tris = np.zeros((len(scene.triangles), 4), np.int32)
    tris[:, :3] = scene.triangles
    tris[:, 3] = scene.tri_bsdf()
    buf(tris)
    buf(pack_materials(scene))
    lights, cdf, tri_emit = light_tables(scene)
    buf(tri_emit)
    buf(lights if len(lights) else np.zeros(1, np.int32))
    buf(cdf if len(cdf) else np.zeros(1, np.float32))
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
    buf(tex_data)
    buf(tex_info)
    if vertex_values is not None:
        vv = np.asarray(vertex_values, np.float32)
        if vv.shape != (V, 3):
            raise RadiosityError(f"per-vertex radiosity values have shape {vv.shape}, expected ({V}, 3)")
        flags |= FLAG_VTX_RAD
        buf(_f4(vv))
    else:
        buf(np.zeros((1, 4), np.float32))
    if tri_element is not None:
        buf(np.asarray(tri_element, np.int32))
    else:
        buf(np.arange(len(scene.triangles), dtype=np.int32))
    args = (*bufs[:9], n_lights, *bufs[9:], np.int32(flags))
    return SceneBuffers(args, total, int(n_lights))

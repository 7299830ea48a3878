"""Scene, camera and material data for the render kernels, packed as the kernels declare them.

Why: the render kernels read flat buffers (``SCENE_PARAMS``, declared with the material codes,
flags, AOV channels and filter codes in radiosity_cl/device/interface.py); this module is the one
place that packs a :class:`~radiosity_cl.scene.scene.Scene` (and optionally a radiosity solution's
per-vertex values) into them, by name (:meth:`interface.ArgList.pack`), and it registers the numpy
mirrors of ``CameraData`` (kernels/camera.h) and ``Material`` (kernels/materials.h).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pyopencl as cl

from ..color import luminance
from ..device import interface, layout
from ..device.interface import FILM_GATHER, RENDER_SAMPLES  # noqa: F401  (render/api.py's launches)
from ..device.scene_cache import IdentityWeakMap
from ..errors import RadiosityError
from ..scene.bsdf_tables import (
    ROUGH_TABLE,
    _rough_cached,  # noqa: F401
    fresnel_diffuse_reflectance,
    plastic_exit_albedo,
)
from .lights import tables as emitter_tables

CAMERA = layout.struct(
    "CameraData",
    "camera.h",
    [
        ("to_world0", "f4", (4,)),
        ("to_world1", "f4", (4,)),
        ("to_world2", "f4", (4,)),
        ("lens", "f4", (4,)),
        ("clip", "f4", (4,)),
        ("size", "i4", (4,)),
    ],
)

MATERIAL = layout.struct(
    "Material",
    "materials.h",
    [
        ("diffuse", "f4", (4,)),
        ("specular", "f4", (4,)),
        ("transmit", "f4", (4,)),
        ("eta", "f4", (4,)),
        ("k", "f4", (4,)),
        ("info", "i4", (4,)),
    ],
)

#: material type codes (MAT_* in the generated interface.h)
MAT_TYPES = interface.MATERIAL_TYPES

#: AOV layer names in kernel channel order (AOV_*); channel 0 is radiance
AOV_NAMES = interface.AOV_NAMES

#: film reconstruction filter codes (FILTER_*)
FILTERS = interface.FILTERS

FLAG_NORMALS, FLAG_UVS, FLAG_VTX_RAD, FLAG_VTX_BACK, FLAG_LOOKUP = (
    interface.SCENE_FLAGS[k] for k in ("normals", "uvs", "vtx_rad", "vtx_back", "lookup")
)


def pack_rough_tables(scene) -> np.ndarray:
    """float32 (materials * ROUGH_TABLE): the roughplastic transmittance tables (0 elsewhere)."""
    out = np.zeros((max(1, len(scene.bsdfs)), ROUGH_TABLE), np.float32)
    for i, b in enumerate(scene.bsdfs):
        if b.type == "roughplastic":
            out[i] = _rough_cached(
                float(b.int_ior) / float(b.ext_ior), max(float(b.alpha), 1e-4), b.distribution == "ggx"
            )[0]
    return out.ravel()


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
        if b.type == "roughplastic":  # Mitsuba's internal reflectance of the rough interface
            fdr = _rough_cached(eta, max(float(b.alpha), 1e-4), b.distribution == "ggx")[1]
        out[i]["eta"] = [*np.asarray(b.eta, np.float32), fdr]
        k = np.asarray(b.k, np.float32).copy()
        if b.type in ("plastic", "roughplastic"):  # k is free: E_o of diffuse_albedo (materials.h)
            k[0] = plastic_exit_albedo(b.type, eta, max(float(b.alpha), 1e-4), b.distribution == "ggx")
        out[i]["k"] = [*k, 1.0 if b.nonlinear else 0.0]
        out[i]["info"] = [
            MAT_TYPES[b.type],
            int(bool(b.twosided)),
            1 if b.distribution == "ggx" else 0,
            int(b.texture),
        ]
    return out


def pack_camera(camera, width: int, height: int) -> np.ndarray:
    """The device camera for a film of *width* x *height* (fov from the scene's camera)."""
    c = np.zeros(1, CAMERA)
    m = np.asarray(camera.to_world, np.float64)
    c[0]["to_world0"], c[0]["to_world1"], c[0]["to_world2"] = m[0], m[1], m[2]
    tan_x, tan_y = camera_tangents(camera, width, height)
    aperture = float(camera.aperture_radius) if camera.kind == "thinlens" else 0.0
    c[0]["lens"] = [tan_x, tan_y, aperture, float(camera.focus_distance)]
    # clip.zw: the off-axis shift of a crop window or principal point (Camera.for_image), 0 otherwise
    c[0]["clip"] = [
        float(camera.near_clip),
        float(camera.far_clip),
        float(camera.shift_x),
        float(camera.shift_y),
    ]
    c[0]["size"] = [width, height, 0, 0]
    return c


def camera_tangents(camera, width, height):
    """tan(fov_x/2), tan(fov_y/2) for the film size (fov_axis resolved as Mitsuba does)."""

    cam = copy.copy(camera)
    cam.width, cam.height = width, height
    tx = float(np.tan(np.radians(cam.fov_x_degrees()) / 2))
    return tx, tx * height / width


def light_tables(scene):
    """Emitter triangles, their CDF by power (area x luminance) and per-triangle (Le, pmf/area)."""
    em = scene.tri_emission().astype(np.float64)  # (T, 3) radiance
    area = scene.tri_areas()
    lum = luminance(em)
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


#: the light entries of SCENE_PARAMS where a scene has area emitters only (kernels/light_tree.h)
_NO_LIGHTS = dict(
    lights=np.zeros((1, 4), np.float32),
    env_data=np.zeros((1, 4), np.float32),
    env_cdf=np.zeros(1, np.float32),
    n_analytic=0,
    n_infinite=0,
    light_nodes=np.zeros((1, 4), np.float32),
    light_bits=np.zeros(1, np.uint64),
    tri_light=np.zeros(1, np.int32),
)


@dataclasses.dataclass
class SceneBuffers:
    args: tuple  # device buffers in SCENE_PARAMS order (interface.SCENE.pack)
    nbytes: int
    n_lights: int


def _scene_key(scene):
    """What the static scene buffers depend on: the geometry arrays (by identity, as the BVH cache:
    replace an array to change it, do not edit it in place) and the small things by value (materials,
    shapes' materials and emission, textures)."""
    shapes = tuple(
        (sh.bsdf, sh.first_tri, sh.tri_count, tuple(np.asarray(sh.emission, np.float64).tolist()))
        for sh in scene.shapes
    )
    return (
        id(scene.vertices),
        id(scene.vertices_close),
        id(scene.normals),
        id(scene.uvs),
        id(scene.triangles),
        id(scene.tri_shape),
        len(scene.vertices),
        len(scene.triangles),
        repr(scene.bsdfs),
        shapes,
        tuple(id(t.image) for t in scene.textures),
        tuple(
            (
                lt.type,
                id(lt.image),
                *np.concatenate([lt.color, lt.position, lt.direction, lt.to_local.ravel()]),
            )
            + (lt.cutoff_angle, lt.beam_width)
            for lt in getattr(scene, "lights", ())
        ),
    )


def _upload(ctx, a):
    """A read-only device copy of array *a* (an empty array becomes 4 zeros: no zero-size buffers)."""
    a = np.ascontiguousarray(a)
    if a.size == 0:
        a = np.zeros(4, a.dtype if a.dtype != object else np.float32)
    return cl.Buffer(ctx.cl, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=a), a.nbytes


def _static_scene_buffers(ctx, scene):
    """({SCENE_PARAMS name: buffer or value} for all but the per-solution vtx_rad and tri_element,
    bytes): uploaded once per (context, scene) while _scene_key is unchanged (packing and uploading
    a 592k-triangle scene costs ~0.3 s, more than a small render's kernels)."""
    key = _scene_key(scene)
    hit = ctx.device_scene.get("scene_buffers", scene, key)
    if hit is not None:
        return hit
    total = 0

    def buf(a):
        nonlocal total
        b, nbytes = _upload(ctx, a)
        total += nbytes
        return b

    flags = 0
    geo = {
        "verts": buf(_f4(scene.vertices)),
        "verts_close": buf(
            _f4(scene.vertices_close) if scene.vertices_close is not None else np.zeros((1, 4), np.float32)
        ),
    }
    if scene.normals is not None:
        flags |= FLAG_NORMALS
        geo["vnormals"] = buf(_f4(scene.normals))
    else:
        geo["vnormals"] = buf(np.zeros((1, 4), np.float32))
    if scene.uvs is not None:
        flags |= FLAG_UVS
        geo["uvs"] = buf(np.asarray(scene.uvs, np.float32).reshape(-1, 2))
    else:
        geo["uvs"] = buf(np.zeros((1, 2), np.float32))
    tris = np.zeros((len(scene.triangles), 4), np.int32)
    tris[:, :3] = scene.triangles
    tris[:, 3] = scene.tri_bsdf()
    geo["tris"] = buf(tris)
    # no radiosity mesh: the scene's own triangles carry the per-vertex values (no lookup)
    geo["el_tris"] = geo["tris"]
    geo["mats"] = buf(pack_materials(scene))
    feats = scene.features()
    if "lights" in feats or "lighttree" in feats:
        # non-area lights and the light tree (render/lights.py, kernels/light_tree.h)
        lt = emitter_tables(scene, use_tree="lighttree" in feats)
    else:
        lights, cdf, tri_emit = light_tables(scene)
        lt = dict(tri_emit=tri_emit, light_tris=lights, light_cdf=cdf, n_lights=len(lights)) | _NO_LIGHTS
    for k, a in lt.items():
        geo[k] = a if k.startswith("n_") else buf(a)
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
    geo["tex_data"], geo["tex_info"] = buf(tex_data), buf(tex_info)
    geo["rough_tables"] = buf(pack_rough_tables(scene))
    geo["flags"] = flags
    out = (geo, total)
    return ctx.device_scene.put("scene_buffers", scene, key, out)


@dataclasses.dataclass
class RenderElements:
    """What the render kernels read of a radiosity solution, as plain host arrays (they travel to a
    device pool's members as they are): the refined triangles' vertex ids (T', 3), the element of
    each refined triangle (T',), the per-vertex values (V', 3) (and their back side, or None), and
    the element lookup from a hit on the scene's triangles to the refined triangle
    (:class:`~radiosity_cl.geometry.element_lookup.ElementLookup`)."""

    triangles: np.ndarray
    tri_element: np.ndarray
    vertex_values: np.ndarray | None
    vertex_values_back: np.ndarray | None
    lookup: object
    n_vertices: int  # the refined mesh's vertices (V')


#: solution -> (key, RenderElements)
_ELEMENTS = IdentityWeakMap()


def render_elements(ctx, solution, vertex_key) -> RenderElements:
    """The :class:`RenderElements` of *solution* with the per-vertex values ``vertex_key`` (a
    :class:`~radiosity_cl.radiosity.solution.Solution` attribute, or None: no values). The lookup is
    built once per mesh (``element_lookup.cached``: the first pass's table; a loaded solution's is
    found again with *ctx*)."""
    from ..geometry import element_lookup  # noqa: PLC0415 (geometry.elements imports render code)

    mesh = solution.mesh
    vv = vb = None
    if vertex_key:
        vv = getattr(solution, vertex_key)
        if getattr(mesh, "n_back", 0):  # two-sided surfaces: their back elements
            vb = getattr(solution, vertex_key + "_back")
    lookup = element_lookup.cached(mesh, ctx)
    # one object per solution and values while they are the same arrays: a cluster sends it to its
    # workers once (tiles.PassJob.parts names it by identity)
    key = (vertex_key, id(vv), id(vb), id(mesh.tri_element), id(mesh.scene.triangles), id(lookup))
    hit = _ELEMENTS.get(solution)
    if hit is not None and hit[0] == key:
        return hit[1]
    out = RenderElements(
        triangles=np.asarray(mesh.scene.triangles, np.int32),
        tri_element=np.asarray(mesh.tri_element, np.int32),
        vertex_values=vv,
        vertex_values_back=vb,
        lookup=lookup,
        n_vertices=len(mesh.scene.vertices),
    )
    _ELEMENTS.set(solution, (key, out))
    return out


def scene_buffers(
    ctx, scene, vertex_values=None, tri_element=None, vertex_values_back=None, elements=None
) -> SceneBuffers:
    """Upload *scene* (and per-vertex radiosity values (V,3), per-triangle element ids).

    *vertex_values_back* (V,3): the values on the back side of two-sided surfaces (their back
    elements); when given, the two are interleaved per vertex (kernels/render.cl VTX_ROW). The
    scene's own arrays are uploaded once per (context, scene) (:func:`_static_scene_buffers`); the
    per-solution values on every call. *elements*: a :class:`RenderElements` (a radiosity
    solution's refined mesh, its values and element lookup) in place of the three: the kernels
    trace *scene*'s triangles and find the refined triangle of a hit by the lookup."""
    static, total = _static_scene_buffers(ctx, scene)
    flags = static["flags"]
    el_tris = static["el_tris"]
    lk = None
    V = len(scene.vertices)
    if elements is not None:
        if vertex_values is not None or tri_element is not None or vertex_values_back is not None:
            raise RadiosityError("scene_buffers: pass the values in elements or apart, not both")
        vertex_values, vertex_values_back = elements.vertex_values, elements.vertex_values_back
        tri_element, lk = elements.tri_element, elements.lookup
        if len(lk.tri_info) != len(scene.triangles):
            raise RadiosityError(
                f"element lookup of {len(lk.tri_info)} source triangles for a scene of {len(scene.triangles)}"
            )
        V = elements.n_vertices

    def buf(a):
        nonlocal total
        b, nbytes = _upload(ctx, a)
        total += nbytes
        return b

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
        vtx_rad = buf(_f4(vv))
    else:
        vtx_rad = buf(np.zeros((1, 4), np.float32))
    if tri_element is not None:
        tri_elem = buf(np.asarray(tri_element, np.int32))
    else:
        tri_elem = buf(np.arange(len(scene.triangles), dtype=np.int32))
    if lk is not None:
        flags |= FLAG_LOOKUP
        t4 = np.zeros((len(elements.triangles), 4), np.int32)
        t4[:, :3] = elements.triangles
        el = dict(
            el_tris=buf(t4),
            el_tri_info=buf(lk.tri_info),
            el_cell_start=buf(lk.cell_start),
            el_cand=buf(lk.cand),
            el_child=buf(lk.child.reshape(-1, 4)),
        )
    else:
        el = dict(
            el_tris=el_tris,
            el_tri_info=buf(np.zeros((1, 2), np.int32)),
            el_cell_start=buf(np.zeros(2, np.int32)),
            el_cand=buf(np.zeros(1, np.int32)),
            el_child=buf(np.zeros((2, 4), np.float32)),
        )
    args = interface.SCENE.pack(
        {k: v for k, v in static.items() if k != "el_tris"},
        vtx_rad=vtx_rad,
        tri_element=tri_elem,
        flags=flags,
        **el,
    )
    return SceneBuffers(args, total, int(static["n_lights"]))

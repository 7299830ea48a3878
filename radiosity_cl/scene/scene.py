"""The loaded scene: flat float32 triangle arrays plus shapes, materials, emitters and camera.

Why: every later stage (BVH, element mesh, form factors, render kernels) wants plain numpy
arrays, not a plugin tree. The loader (``loader.py``) turns XML or a dict into this object and
validates it; nothing downstream re-validates.

Conventions
- World space, recentred: ``vertices`` are stored relative to ``offset`` (the bounding-box
  centre of the input, or of its bulk when one object lies far from the rest: ``recentre.py``),
  so float32 keeps precision far from the origin; the camera is moved to match. A point's
  input-space position is ``vertices + offset``; ``Context.intersect`` takes rays in that space.
- ``triangles[i]`` indexes ``vertices``; ``tri_shape[i]`` is the index into ``shapes``.
  Triangle winding gives the geometric normal (after ``flip_normals``).
- Colours are linear RGB float32 (3,).
- ``normals`` (when not None) are per-vertex shading normals after to_world and flip_normals;
  a zero row means "no shading normal: use the geometric normal" (meshes loaded with
  ``face_normals``). ``None`` when no shape has smooth normals (e.g. only rectangles/cubes).
- ``uvs`` (when not None) follow Mitsuba: v = 0 addresses the first (top) row of
  ``Texture.image``; shapes without texture coordinates have zero rows.
- ``Shape.quads`` index ``vertices`` (scene-global indices), like ``triangles``; quad q of a
  shape is its triangles 2q, 2q+1 = (a, b, c), (a, c, d) when none were dropped.
- ``vertices_close`` (when not None) holds every vertex at shutter close, recentred with the
  same ``offset``; rows of static shapes equal ``vertices``.
- The loader (``loader.py``) documents the file format in ``scenes/FORMAT.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from ..errors import RadiosityError
from .bsdf_tables import plastic_radiosity_albedo

#: Above this many finite emitters (emitting triangles, point and spot lights) the render kernels
#: choose lights with a light tree (kernels/light_tree.h) instead of by power alone: with a few,
#: power sampling is within a small factor of the tree's choice and costs no traversal (and the
#: small test scenes keep their images). The tree is built on arrays (render/lights.py
#: build_tree), so emissive meshes of any size get one.
LIGHT_TREE_MIN_EMITTERS = 16


@dataclasses.dataclass
class Texture:
    path: str
    image: np.ndarray  # float32 H x W x 3, linear RGB
    mean: np.ndarray  # float32 (3,), mean over the image (radiosity albedo)
    filter_type: str = "bilinear"
    wrap_mode: str = "repeat"
    #: derived per-texel means (BSDF.diffuse_albedo of nonlinear plastics), keyed by their parameter;
    #: an image edited in place must clear it (a new image array is a new Texture in the loader)
    cache: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def mean_of(self, key, f, chunk: int = 1 << 20) -> np.ndarray:
        """float64 (3,) mean over the texels of f(texels) (float32 (m, 3) -> (m, 3)), in chunks
        (images go up to 2^27 texels), cached under *key*."""
        if key not in self.cache:
            px = self.image.reshape(-1, 3)
            acc = np.zeros(3)
            for a in range(0, len(px), chunk):
                acc += f(px[a : a + chunk]).sum(axis=0, dtype=np.float64)
            self.cache[key] = acc / max(len(px), 1)
        return self.cache[key]


@dataclasses.dataclass
class BSDF:
    """One material. ``type`` is the Mitsuba plugin name of the innermost BSDF."""

    type: str  # diffuse|plastic|roughplastic|conductor|roughconductor|dielectric|thindielectric
    id: str = ""
    twosided: bool = False
    reflectance: np.ndarray = dataclasses.field(
        default_factory=lambda: np.full(3, 0.5, np.float32)
    )  # diffuse reflectance
    texture: int = -1  # index into Scene.textures for the diffuse reflectance, or -1
    specular_reflectance: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3, np.float32))
    specular_transmittance: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3, np.float32))
    alpha: float = 0.0  # microfacet roughness (0 for smooth)
    distribution: str = "beckmann"  # beckmann|ggx
    int_ior: float = 1.5046
    ext_ior: float = 1.000277
    eta: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(3, np.float32)
    )  # conductor (0,0 = perfect mirror)
    k: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3, np.float32))
    nonlinear: bool = False  # plastic option

    def diffuse_albedo(self, textures: list[Texture] | None = None) -> np.ndarray:
        """Albedo the radiosity pass uses: what the diffuse lobe reflects of uniform incident
        radiance (0 for pure specular). Diffuse: the reflectance (the texture's mean where
        textured). Plastics: the hemispherical albedo of their diffuse lobe as the renderer
        evaluates it (``bsdf_tables.plastic_radiosity_albedo``; the texture's mean of it where
        textured), which is not the ``diffuse_reflectance`` parameter: the interface's Fresnel
        transmission in and out and the internal reflections change it, e.g. 0.612 -> 0.354 for a
        smooth nonlinear plastic of ior 1.5 (0.557 linear); their specular lobe is left out as a
        conductor's is."""
        if self.type in ("conductor", "roughconductor", "dielectric", "thindielectric"):
            return np.zeros(3, np.float32)
        tex = textures[self.texture] if self.texture >= 0 and textures is not None else None
        if self.type in ("plastic", "roughplastic"):
            params = (
                self.type,
                float(self.int_ior) / float(self.ext_ior),
                float(self.alpha),
                self.distribution == "ggx",
                bool(self.nonlinear),
            )

            def albedo(rho):
                return plastic_radiosity_albedo(rho, *params)

            if tex is None:
                return albedo(np.asarray(self.reflectance)[:3]).astype(np.float32)
            if not self.nonlinear:  # linear in rho: the albedo of the texture's mean is the mean albedo
                return albedo(tex.mean).astype(np.float32)
            return tex.mean_of(("plastic radiosity albedo",) + params, albedo).astype(np.float32)
        if tex is not None:
            return tex.mean.astype(np.float32)
        return np.asarray(self.reflectance, np.float32)


@dataclasses.dataclass
class Shape:
    id: str
    kind: str  # obj|ply|rectangle|cube|sphere|disk
    bsdf: int  # index into Scene.bsdfs
    first_tri: int  # triangles[first_tri : first_tri + tri_count] belong to this shape
    tri_count: int
    emission: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(3, np.float32)
    )  # area emitter radiance
    quads: np.ndarray | None = (
        None  # (Q, 4) int32 vertex indices, counter-clockwise, for rectangle/cube sources
    )
    source: str = ""  # "file:line" of the shape's element (for error messages)
    moving: bool = False  # has a to_world at shutter close (see Scene.vertices_close)
    first_vertex: int = 0  # vertices[first_vertex : first_vertex + vertex_count] belong to this shape
    vertex_count: int = 0  # (filled by the loader; from_triangles leaves 0, 0)

    @property
    def is_emitter(self) -> bool:
        return bool(np.any(self.emission > 0))


@dataclasses.dataclass
class Light:
    """One emitter that is not a shape (Mitsuba's ``point``, ``spot``, ``directional``, ``constant``,
    ``envmap``), in the recentred frame like the vertices.

    ``color`` is what the plugin calls its strength: ``intensity`` (W/sr, point and spot),
    ``irradiance`` (directional), ``radiance`` (constant), the ``scale`` as rgb (envmap).
    ``direction`` is the unit direction the light travels along (spot axis, directional).
    ``to_local`` (float64 3x3) maps world directions into the envmap's frame (the inverse of the
    linear part of its ``to_world``; Mitsuba's lat-long map has +y up, u = 0 towards -z).
    ``image`` is the envmap's float32 (H, W, 3) linear RGB, row 0 at theta = 0 (+y).
    """

    type: str  # point|spot|directional|constant|envmap
    color: np.ndarray  # float32 (3,)
    position: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # float64, recentred
    direction: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    cutoff_angle: float = 20.0  # spot, degrees
    beam_width: float = 15.0  # spot, degrees
    to_local: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    image: np.ndarray | None = None  # envmap texels
    path: str = ""  # envmap file
    source: str = ""  # "file:line" of the element

    @property
    def is_infinite(self) -> bool:
        return self.type in ("directional", "constant", "envmap")

    @property
    def is_delta(self) -> bool:
        return self.type in ("point", "spot", "directional")


@dataclasses.dataclass
class Camera:
    """Mitsuba's ``perspective`` / ``thinlens`` sensor with its film and sampler.

    ``to_world`` (float64 4x4, rigid: rotation + translation, recentred like the vertices) maps
    camera-local coordinates to world: column 3 is the eye, column 2 (local +z) the viewing
    direction, column 1 (local +y) the image's UP, and column 0 (local +x) the image's LEFT
    (Mitsuba's convention: ``lookat`` builds columns (normalize(cross(up, dir)), up', dir, eye)).
    A continuous pixel position (px, py) in [0, W) x [0, H), row 0 at the top of the image and
    pixel (i, j)'s centre at (i + 0.5, j + 0.5), looks along the local direction

        d_local = ((1 - 2 px / W) * tan(fx / 2),  (1 - 2 py / H) * tan(fx / 2) * H / W,  1)

    where fx = ``fov_x_degrees()``; the world direction is ``to_world[:3, :3] @ d_local``
    (normalised). Mitsuba starts the ray at ``eye + d * near_clip / d_local_z`` (unit d) and ends
    it at ``far_clip / d_local_z``. :meth:`generate_ray` is the reference implementation, checked
    against ``mitsuba.Sensor.sample_ray`` (scalar_rgb) in tests/host/test_scene_mitsuba.py.

    Time: a shutter interval [shutter_open, shutter_close] (``shutter_close = shutter_open +
    shutter_open_time``); motion blur interpolates ``Scene.vertices`` -> ``Scene.vertices_close``
    linearly over it. ``rfilter_radius`` is the filter's support radius in pixels for every filter
    (box 0.5, tent ``radius``, gaussian 4 * ``rfilter_stddev``, as Mitsuba). ``spp`` is Mitsuba's
    ``sample_count`` after the stratified sampler's rounding up to a square; ``spp_given`` says
    whether the file set it (then it is the default spp of a render, as in Mitsuba).

    Crop window (hdrfilm ``crop_offset_x/y``, ``crop_width/height``; ``crop_width`` None = no crop):
    only that sub-rectangle of the ``width`` x ``height`` film is rendered, as Mitsuba does.
    :meth:`for_image` turns it (and a perspective ``principal_point_offset_x/y``) into the camera
    of the output image: its film is the crop, its fov covers the crop, and ``shift_x/shift_y``
    (camera-local, on the z = 1 plane) move the frustum off-axis, so the local direction above
    gains ``(shift_x, shift_y, 0)``.
    """

    kind: str = "perspective"  # perspective|thinlens
    to_world: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))  # float64 4x4, recentred
    fov: float = 39.3077
    fov_axis: str = "x"  # x|y|diagonal|smaller|larger
    near_clip: float = 1e-2
    far_clip: float = 1e4
    aperture_radius: float = 0.0
    focus_distance: float = 0.0
    width: int = 768
    height: int = 576
    rfilter: str = "gaussian"  # box|tent|gaussian (Mitsuba's hdrfilm default is gaussian)
    rfilter_radius: float = 1.0  # tent radius; box radius is 0.5 implied
    rfilter_stddev: float = 0.5  # gaussian
    sampler: str = "independent"  # independent|stratified
    spp: int = 4
    shutter_open: float = 0.0
    shutter_close: float = 0.0
    seed: int = 0  # sampler seed
    jitter: bool = True  # stratified sampler: jitter inside strata
    spp_given: bool = False  # the file's sampler set sample_count
    crop_offset_x: int = 0  # crop window in film pixels (see the class doc)
    crop_offset_y: int = 0
    crop_width: int | None = None
    crop_height: int | None = None
    principal_point: tuple = (0.0, 0.0)  # perspective principal_point_offset_x/y (film fractions)
    shift_x: float = 0.0  # off-axis shift of the image's frustum (set by for_image)
    shift_y: float = 0.0

    def for_image(self, width: int | None = None, height: int | None = None) -> Camera:
        """The camera of the rendered image for a film of *width* x *height* (default: the
        file's): itself without a crop window or principal point offset, else a copy whose
        film is the crop (scaled with the film when the size differs from the file's) and
        whose fov and ``shift_x/shift_y`` give the sub-frustum of Mitsuba's
        ``perspective_projection`` (sample = (film - crop_offset) / crop_size)."""
        W = int(self.width if width is None else width)
        H = int(self.height if height is None else height)
        if W <= 0 or H <= 0:
            raise RadiosityError(f"image size {W}x{H} must be positive")
        ppx, ppy = (float(v) for v in self.principal_point)
        if self.crop_width is None and ppx == 0.0 and ppy == 0.0:
            if (W, H) == (self.width, self.height):
                return self
            return dataclasses.replace(self, width=W, height=H)
        if self.crop_width is None:
            ox, oy, cw, ch = 0, 0, W, H
        else:
            sx, sy = W / self.width, H / self.height
            ox, oy = int(round(self.crop_offset_x * sx)), int(round(self.crop_offset_y * sy))
            cw = max(1, min(W - ox, int(round(self.crop_width * sx))))
            ch = max(1, min(H - oy, int(round(self.crop_height * sy))))
        full = dataclasses.replace(self, width=W, height=H)
        tx = float(np.tan(np.radians(full.fov_x_degrees()) / 2))
        ty = tx * H / W
        lx = tx * cw / W
        return dataclasses.replace(
            self,
            width=cw,
            height=ch,
            fov=float(np.degrees(2 * np.arctan(lx))),
            fov_axis="x",
            crop_offset_x=0,
            crop_offset_y=0,
            crop_width=None,
            crop_height=None,
            principal_point=(0.0, 0.0),
            shift_x=self.shift_x + tx * (W - 2 * ox - 2 * ppx * W - cw) / W,
            shift_y=self.shift_y + ty * (H - 2 * oy - 2 * ppy * H - ch) / H,
        )

    def local_directions(self, px, py) -> np.ndarray:
        """Unnormalised camera-local directions (..., 3) with z = 1 for pixel positions (px, py)."""
        px = np.asarray(px, np.float64)
        py = np.asarray(py, np.float64)
        tx = np.tan(np.radians(self.fov_x_degrees()) / 2)
        ty = tx * self.height / self.width
        x = (1 - 2 * px / self.width) * tx + self.shift_x
        y = (1 - 2 * py / self.height) * ty + self.shift_y
        return np.stack(np.broadcast_arrays(x, y, np.ones_like(x)), axis=-1)

    def generate_ray(self, px, py, aperture_sample=None):
        """Reference camera rays (numpy float64): ``(origin, direction)``, each (..., 3), in the
        recentred (render) frame.

        *px*, *py*: continuous pixel coordinates in [0, W) x [0, H) (scalars or arrays; the centre
        of pixel (i, j) is (i + 0.5, j + 0.5)). Pinhole unless this is a thin lens with
        ``aperture_radius > 0`` and *aperture_sample* (..., 2) in [0, 1)^2 is given: then the origin
        lies on the lens (Mitsuba's concentric disk mapping) and the ray passes through the point at
        ``focus_distance`` along the optical axis. ``origin`` is the eye (or lens point); Mitsuba's
        own ray starts ``near_clip / d_local_z`` further along ``direction`` (see the class doc).
        """
        d = self.local_directions(px, py)
        m = np.asarray(self.to_world, np.float64)
        o_local = np.zeros_like(d)
        if aperture_sample is not None and self.kind == "thinlens" and self.aperture_radius > 0:
            a = np.asarray(aperture_sample, np.float64)
            r1, r2 = 2 * a[..., 0] - 1, 2 * a[..., 1] - 1
            q13 = np.abs(r1) < np.abs(r2)
            r = np.where(q13, r2, r1)
            rp = np.where(q13, r1, r2)
            with np.errstate(divide="ignore", invalid="ignore"):
                phi = 0.25 * np.pi * rp / r
            phi = np.where(q13, 0.5 * np.pi - phi, phi)
            phi = np.where((r1 == 0) & (r2 == 0), 0.0, phi)
            o_local = np.stack(
                np.broadcast_arrays(
                    r * np.cos(phi) * self.aperture_radius,
                    r * np.sin(phi) * self.aperture_radius,
                    np.zeros_like(r),
                ),
                axis=-1,
            )
            d = d / np.linalg.norm(d, axis=-1, keepdims=True)
            focus = d * (self.focus_distance / d[..., 2:3])
            d = focus - o_local
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        direction = d @ m[:3, :3].T
        direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
        origin = o_local @ m[:3, :3].T + m[:3, 3]
        return origin, direction

    def fov_x_degrees(self) -> float:
        """Horizontal field of view in degrees, whatever ``fov_axis`` says."""
        aspect = self.width / self.height
        t = np.tan(np.radians(self.fov) / 2)
        axis = self.fov_axis
        if axis == "smaller":
            axis = "x" if self.width <= self.height else "y"
        elif axis == "larger":
            axis = "x" if self.width >= self.height else "y"
        if axis == "x":
            tx = t
        elif axis == "y":
            tx = t * aspect
        else:  # diagonal
            tx = t * aspect / np.sqrt(1 + aspect * aspect)
        return float(np.degrees(2 * np.arctan(tx)))


@dataclasses.dataclass
class Scene:
    vertices: np.ndarray  # float32 (V, 3), recentred
    triangles: np.ndarray  # int32 (T, 3)
    tri_shape: np.ndarray  # int32 (T,)
    shapes: list[Shape]
    bsdfs: list[BSDF]
    textures: list[Texture] = dataclasses.field(default_factory=list)
    normals: np.ndarray | None = None  # float32 (V, 3) shading normals, or None (flat)
    uvs: np.ndarray | None = None  # float32 (V, 2), or None
    vertices_close: np.ndarray | None = None  # float32 (V, 3) positions at shutter close, or None (static)
    camera: Camera | None = None
    offset: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(3)
    )  # float64: input = stored + offset
    path: Path | None = None
    dropped_triangles: int = 0
    warnings: list[str] = dataclasses.field(default_factory=list)
    integrator: dict | None = (
        None  # Mitsuba <integrator> as read, e.g. {"type": "path", "max_depth": -1, ...}
    )
    lights: list[Light] = dataclasses.field(default_factory=list)  # emitters that are not shapes
    #: on a radiosity mesh: the finite emitters of the scene it refines. The mesh cuts an area light
    #: into pieces that a light tree cannot tell apart (a Cornell box's light: 2 triangles, 50 at 4k
    #: elements), so whether to build one is the source scene's question
    source_emitters: int | None = None

    # {{{ derived

    @property
    def emitter_shapes(self) -> list[int]:
        return [i for i, s in enumerate(self.shapes) if s.is_emitter]

    def tri_emission(self) -> np.ndarray:
        """float32 (T, 3) emitted radiance per triangle."""
        em = (
            np.stack([s.emission for s in self.shapes]).astype(np.float32)
            if self.shapes
            else np.zeros((0, 3), np.float32)
        )
        return em[self.tri_shape]

    def tri_bsdf(self) -> np.ndarray:
        """int32 (T,) material index per triangle."""
        b = np.array([s.bsdf for s in self.shapes], np.int32)
        return b[self.tri_shape]

    def tri_areas(self) -> np.ndarray:
        v = self.vertices.astype(np.float64)
        a, b, c = v[self.triangles[:, 0]], v[self.triangles[:, 1]], v[self.triangles[:, 2]]
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def tri_normals(self) -> np.ndarray:
        v = self.vertices.astype(np.float64)
        a, b, c = v[self.triangles[:, 0]], v[self.triangles[:, 1]], v[self.triangles[:, 2]]
        n = np.cross(b - a, c - a)
        return (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def features(self) -> frozenset[str]:
        """Kernel features this scene needs (see device.programs.FEATURES)."""
        f = set()
        types = {b.type for b in self.bsdfs}
        if any(b.texture >= 0 for b in self.bsdfs):
            f.add("textures")
        if types & {"roughplastic", "roughconductor"}:
            f.add("glossy")
        if types & {"conductor", "dielectric", "thindielectric", "plastic"}:
            f.add("specular")
        if self.vertices_close is not None:
            f.add("motion")
        if self.camera is not None and self.camera.kind == "thinlens" and self.camera.aperture_radius > 0:
            f.add("thinlens")
        if self.lights:
            f.add("lights")
        if any(lt.type == "envmap" for lt in self.lights):
            f.add("envmap")
        if self.n_finite_emitters() > LIGHT_TREE_MIN_EMITTERS:
            f.add("lighttree")
        return frozenset(f)

    def n_finite_emitters(self) -> int:
        """Emitting triangles plus point and spot lights: what a light tree would hold."""
        if self.source_emitters is not None:
            return self.source_emitters
        n = sum(s.tri_count for s in self.shapes if s.is_emitter)
        return n + sum(not lt.is_infinite for lt in self.lights)

    def content_hash(self) -> str:
        """sha256 over geometry, materials and emission (what a radiosity solution depends on)."""
        h = hashlib.sha256()
        for arr in (self.vertices, self.triangles, self.tri_shape):
            h.update(np.ascontiguousarray(arr).tobytes())
        for s in self.shapes:
            h.update(f"{s.kind}|{s.bsdf}|{s.first_tri}|{s.tri_count}".encode())
            h.update(np.asarray(s.emission, np.float32).tobytes())
        for b in self.bsdfs:
            h.update(b.type.encode())
            h.update(np.asarray(b.diffuse_albedo(self.textures), np.float32).tobytes())
        for lt in self.lights:
            h.update(lt.type.encode())
            for a in (lt.color, lt.position, lt.direction, lt.to_local):
                h.update(np.asarray(a, np.float64).tobytes())
            h.update(f"{lt.cutoff_angle}|{lt.beam_width}".encode())
            if lt.image is not None:
                h.update(np.ascontiguousarray(lt.image).tobytes())
        return h.hexdigest()

    # }}}

    @classmethod
    def from_triangles(cls, vertices, triangles, reflectance=0.5, emission=None, kind="obj", recentre=False):
        """A one-shape scene from raw arrays (tests, benchmarks). *emission* per shape (3,) or None."""
        v = np.asarray(vertices, np.float64)
        off = (v.min(0) + v.max(0)) / 2 if recentre and len(v) else np.zeros(3)
        v = (v - off).astype(np.float32)
        t = np.asarray(triangles, np.int32).reshape(-1, 3)
        bsdf = BSDF("diffuse", reflectance=np.broadcast_to(np.asarray(reflectance, np.float32), (3,)).copy())
        shape = Shape(
            "mesh",
            kind,
            0,
            0,
            len(t),
            emission=np.zeros(3, np.float32) if emission is None else np.asarray(emission, np.float32),
        )
        return cls(v, t, np.zeros(len(t), np.int32), [shape], [bsdf], offset=off)

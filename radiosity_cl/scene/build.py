"""Mitsuba-style scene dict -> :class:`Scene` (the one place that knows the plugins).

Why: ``load_dict`` and the XML reader (which produces the same dict) share this code, so the
two formats cannot drift apart. Each plugin reads its parameters through :class:`_Params`,
which makes any parameter left unread an error (as Mitsuba does), and every error names the
file, the line (when the dict came from XML) and the plugin. The supported subset is
documented parameter by parameter in ``scenes/FORMAT.md``; keep the two in step.
"""

from __future__ import annotations

import logging
import math
import warnings
from pathlib import Path

import numpy as np

from ..errors import SceneError
from . import meshes, spectra
from . import transforms as tf
from .recentre import recentring_offset
from .scene import BSDF, Camera, Light, Scene, Shape, Texture
from .textures import load_bitmap

log = logging.getLogger(__name__)


class SceneWarning(UserWarning):
    """A scene loads but something in it deserves attention (no emitter, dropped triangles, ...)."""


#: plugin type -> plugin class (Mitsuba's XML tag).
PLUGINS = {
    "shape": ("obj", "ply", "rectangle", "cube", "sphere", "disk"),
    "bsdf": (
        "diffuse",
        "twosided",
        "plastic",
        "roughplastic",
        "conductor",
        "roughconductor",
        "dielectric",
        "thindielectric",
    ),
    "texture": ("bitmap",),
    "emitter": ("area", "point", "spot", "directional", "constant", "envmap"),
    "sensor": ("perspective", "thinlens"),
    "film": ("hdrfilm",),
    "rfilter": ("box", "tent", "gaussian"),
    "sampler": ("independent", "stratified", "multijitter", "orthogonal", "ldsampler"),
    "integrator": ("path", "volpath", "direct", "moment"),
}
TYPE_CLASS = {t: c for c, ts in PLUGINS.items() for t in ts}
VALUE_TYPES = ("rgb", "spectrum")

#: Mitsuba 3's named indices of refraction (src/libcore ior.h); values checked against Mitsuba in tests.
IOR_TABLE = {
    "vacuum": 1.0,
    "helium": 1.000036,
    "hydrogen": 1.000132,
    "air": 1.000277,
    "carbon dioxide": 1.00045,
    "water": 1.3330,
    "acetone": 1.36,
    "ethanol": 1.361,
    "carbon tetrachloride": 1.461,
    "glycerol": 1.4729,
    "benzene": 1.501,
    "silicone oil": 1.52045,
    "bromine": 1.661,
    "water ice": 1.31,
    "fused quartz": 1.458,
    "pyrex": 1.470,
    "acrylic glass": 1.49,
    "polypropylene": 1.49,
    "bk7": 1.5046,
    "sodium chloride": 1.544,
    "amber": 1.55,
    "pet": 1.5750,
    "diamond": 2.419,
}
#: Conductor ``material`` -> (eta, k) in linear RGB, as Mitsuba 3.9 scalar_rgb computes them from its spectra.
CONDUCTOR_TABLE = {
    "none": ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
    "Ag": ((0.155276, 0.116728, 0.138388), (4.82835, 3.12222, 2.1469)),
    "Al": ((1.6575, 0.880405, 0.521244), (9.22381, 6.2695, 4.837)),
    "Au": ((0.143036, 0.375307, 1.44205), (3.983, 2.38556, 1.60336)),
    "Cu": ((0.201005, 0.92375, 1.10222), (3.91326, 2.45305, 2.14209)),
    "Cr": ((4.36967, 2.91651, 1.6549), (5.20655, 4.23131, 3.7547)),
}
MAX_FILM_SIDE = 1 << 15
MAX_FILM_PIXELS = 1 << 28
MAX_SPP = 1 << 20
#: A triangle is degenerate (dropped) when twice its area is at most this times its longest edge squared
#: (computed in float64 from the float32 recentred vertices): thinner than float32 can resolve.
DEGENERATE_REL = 1e-7

_MISSING = object()


def _is_object(v) -> bool:
    """A nested plugin (or reference), as opposed to a value such as {"type": "rgb", ...}."""
    return isinstance(v, dict) and "type" in v and v.get("type") not in VALUE_TYPES


class _Params:
    """The parameters of one plugin dict; reading marks them used, ``finish`` rejects the rest."""

    def __init__(self, builder: Builder, d: dict, cls: str):
        self.b, self.d, self.cls = builder, d, cls
        self.type = d.get("type")
        self.used = {"type", "id"}

    # {{{ error helpers

    def where(self, key=None):
        src = self.d.get("__source__")
        path, line = src if src else (self.b.path, None)
        if key is not None:
            line = self.d.get("__lines__", {}).get(key, line)
        return path, line

    def err(self, reason, key=None):
        path, line = self.where(key)
        return SceneError(path, reason, line=line, element=f'{self.cls} type="{self.type}"')

    # }}}

    def has(self, key):
        return key in self.d

    def raw(self, key, default=_MISSING):
        self.used.add(key)
        if key not in self.d:
            if default is _MISSING:
                raise self.err(f"missing required parameter '{key}'")
            return default
        return self.d[key]

    def float(self, key, default=_MISSING, minimum=None, positive=False):
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise self.err(f"parameter '{key}' must be a float, got {_describe(v)}", key)
        v = float(v)
        if not math.isfinite(v):
            raise self.err(f"parameter '{key}' must be finite, got {v}", key)
        if minimum is not None and v < minimum:
            raise self.err(f"parameter '{key}' must be >= {minimum}, got {v}", key)
        if positive and v <= 0:
            raise self.err(f"parameter '{key}' must be > 0, got {v}", key)
        return v

    def int(self, key, default=_MISSING, minimum=None, maximum=None):
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise self.err(f"parameter '{key}' must be an integer, got {_describe(v)}", key)
        v = int(v)
        if minimum is not None and v < minimum:
            raise self.err(f"parameter '{key}' must be >= {minimum}, got {v}", key)
        if maximum is not None and v > maximum:
            raise self.err(f"parameter '{key}' must be <= {maximum}, got {v}", key)
        return v

    def bool(self, key, default=_MISSING):
        v = self.raw(key, default)
        if not isinstance(v, (bool, np.bool_)):
            raise self.err(f"parameter '{key}' must be a boolean, got {_describe(v)}", key)
        return bool(v)

    def string(self, key, default=_MISSING, choices=None):
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.err(f"parameter '{key}' must be a string, got {_describe(v)}", key)
        if choices is not None and v not in choices:
            raise self.err(f"parameter '{key}' must be one of {', '.join(choices)}; got {v!r}", key)
        return v

    def transform(self, key, default=None):
        v = self.raw(key, default)
        if v is None:
            return None
        try:
            return tf.as_matrix(v)
        except (ValueError, TypeError) as exc:
            raise self.err(f"parameter '{key}': {exc}", key) from None

    def point(self, key, default):
        v = self.raw(key, default)
        try:
            a = np.asarray(v, np.float64).reshape(3)
        except (ValueError, TypeError):
            raise self.err(f"parameter '{key}' must be a 3D point, got {_describe(v)}", key) from None
        if not np.all(np.isfinite(a)):
            raise self.err(f"parameter '{key}' must be finite, got {a.tolist()}", key)
        return a

    def color(self, key, default, allow_texture=False):
        """(rgb float64 (3,), texture dict or None). rgb/spectrum dicts, numbers, or a bitmap texture."""
        v = self.raw(key, default)
        if isinstance(v, dict) and v.get("type") == "ref":
            v = self.b.resolve(v, self)
        if isinstance(v, dict) and v.get("type") in VALUE_TYPES:
            extra = sorted(k for k in v if k not in ("type", "value") and not k.startswith("__"))
            if extra:
                raise self.err(f"parameter '{key}': unexpected entries {extra} in {v['type']} value", key)
            val = v.get("value", _MISSING)
            if val is _MISSING:
                raise self.err(f"parameter '{key}': {v['type']} value without 'value'", key)
            if v["type"] == "spectrum" and not isinstance(val, (int, float, np.integer, np.floating)):
                val = self.b.sampled_spectrum(self, key, val)
            v = val
        if isinstance(v, dict):
            if v.get("type") == "bitmap" or v.get("__tag__") == "texture":
                if not allow_texture:
                    raise self.err(
                        f"parameter '{key}' cannot be a texture (only reflectance / diffuse_reflectance can)",
                        key,
                    )
                return None, v
            raise self.err(
                f"parameter '{key}' must be a colour (rgb, float or bitmap), got a '{v.get('type')}' object",
                key,
            )
        if isinstance(v, bool) or isinstance(v, str):
            raise self.err(f"parameter '{key}' must be a colour, got {_describe(v)}", key)
        try:
            a = np.asarray(v, np.float64)
            a = np.broadcast_to(a, (3,)).copy() if a.size in (1, 3) else None
        except (ValueError, TypeError):
            a = None
        if a is None:
            raise self.err(f"parameter '{key}' must be 1 or 3 numbers, got {_describe(v)}", key)
        if not np.all(np.isfinite(a)):
            raise self.err(f"parameter '{key}' has a non-finite value {a.tolist()}", key)
        return a, None

    def ior(self, key, default):
        v = self.raw(key, default)
        if isinstance(v, str):
            name = v.strip().lower()
            if name not in IOR_TABLE:
                raise self.err(f"unknown named IOR {v!r} for '{key}' (known: {', '.join(IOR_TABLE)})", key)
            return IOR_TABLE[name]
        self.used.discard(key)
        return self.float(key, positive=True)

    def children(self, allowed: tuple[str, ...]):
        """Nested objects (bsdf, emitter, film, ...) not yet read: [(key, class, resolved dict)]."""
        out = []
        for key, v in self.d.items():
            if key in self.used or key.startswith("__") or not _is_object(v):
                continue
            r = self.b.resolve(v, self) if v.get("type") == "ref" else v
            cls = self.b.class_of(r)
            if cls not in allowed:
                raise self.err(
                    f"a nested {cls} object ('{key}') is not allowed here"
                    f" (allowed: {', '.join(allowed) or 'none'})",
                    key,
                )
            self.used.add(key)
            out.append((key, cls, r))
        return out

    def finish(self):
        unused = [k for k in self.d if k not in self.used and not k.startswith("__")]
        if unused:
            k = unused[0]
            raise self.err(
                f"unused parameter(s) {', '.join(repr(u) for u in unused)}: not a parameter of "
                f"{self.cls} '{self.type}' in the supported subset (see scenes/FORMAT.md)",
                k,
            )


def _describe(v):
    if isinstance(v, dict):
        return f"a '{v.get('type')}' object"
    return f"{type(v).__name__} {v!r}"[:80]


class Builder:
    def __init__(self, path, base_dir: Path):
        self.path = str(path) if path is not None else "<dict>"
        self.base_dir = Path(base_dir)
        self.ids: dict[str, dict] = {}
        self.id_of: dict[int, str] = {}  # id(plugin dict) -> its id (an 'id' entry or its top-level key)
        self.bsdfs: list[BSDF] = []
        self.bsdf_of: dict[int, int] = {}
        self.textures: list[Texture] = []
        self.texture_of: dict[int, int] = {}
        self.default_bsdf = -1
        self.pieces: list[tuple] = []  # (Shape, vertices, triangles, normals, uvs, quads, close)
        self.warnings: list[str] = []
        self.camera: Camera | None = None
        self.integrator: dict | None = None
        self.search_paths: list[Path] = []  # the XML's <path> folders
        self.lights: list[Light] = []  # emitters that are not shapes

    # {{{ plumbing

    def note(self, p: _Params, key, why):
        """One log line for a parameter that is read and accepted but has no effect here."""
        path, line = p.where(key)
        what = f"parameter '{key}'" if key else "this plugin"
        log.info(
            '%s%s: %s type="%s": %s ignored (%s)', path, f":{line}" if line else "", p.cls, p.type, what, why
        )

    def warn(self, msg):
        self.warnings.append(msg)
        warnings.warn(msg, SceneWarning, stacklevel=4)

    def class_of(self, d):
        t = d.get("type")
        tag = d.get("__tag__")
        cls = TYPE_CLASS.get(t)
        src = d.get("__source__") or (self.path, None)
        if cls is None:
            where = tag or "plugin"
            raise SceneError(
                src[0],
                f"unsupported {where} plugin '{t}': outside the supported subset (see scenes/FORMAT.md)",
                line=src[1],
                element=f'{where} type="{t}"' if tag else None,
            )
        if tag is not None and tag != cls:
            raise SceneError(
                src[0], f"'{t}' is a {cls} plugin, not a {tag}", line=src[1], element=f'{tag} type="{t}"'
            )
        return cls

    def collect_ids(self, d, top=False):
        for key, v in d.items():
            if key.startswith("__") or not isinstance(v, dict):
                continue
            if v.get("type") == "ref":
                continue
            oid = v.get("id")
            if oid is None and top and not key.startswith("_"):
                oid = key
            if oid is not None:
                self.id_of[id(v)] = oid
                if not isinstance(oid, str):
                    raise SceneError(self.path, f"id {oid!r} must be a string")
                if oid in self.ids and self.ids[oid] is not v:
                    src = v.get("__source__") or (self.path, None)
                    raise SceneError(src[0], f"duplicate id {oid!r}", line=src[1])
                self.ids[oid] = v
            self.collect_ids(v)

    def sampled_spectrum(self, p: _Params, key, val) -> np.ndarray:
        """RGB of a [(wavelength, value), ...] spectrum as Mitsuba's RGB variants compute it: emission
        unbounded, everything else (reflectances) lit by D65 and clipped to [0, 1]."""

        try:
            a = np.asarray(val, np.float64).reshape(-1, 2)
        except (ValueError, TypeError):
            raise p.err(
                f"parameter '{key}': a spectrum is a number or [(wavelength, value), ...]", key
            ) from None
        if len(a) < 2 or not np.all(np.diff(a[:, 0]) > 0) or not np.isfinite(a).all():
            raise p.err(
                f"parameter '{key}': a sampled spectrum needs two or more finite (wavelength, value) "
                "pairs in increasing wavelength",
                key,
            )
        return spectra.to_srgb(a[:, 0], a[:, 1], reflectance=p.cls != "emitter")

    def resolve(self, ref, params: _Params):
        rid = ref.get("id")
        if rid not in self.ids:
            src = ref.get("__source__")
            path, line = src if src else params.where()
            raise SceneError(path, f"reference to unknown id {rid!r}", line=line, element="ref")
        return self.ids[rid]

    def file_path(self, params: _Params, key):
        """Mitsuba resolves relative names against the main scene's folder; so do we, and then
        (an extension) against the folder of the included file that holds the element."""
        name = params.string(key)
        src = params.d.get("__source__")
        here = Path(src[0]).parent if src and src[0] not in ("<string>", "<dict>") else self.base_dir
        for base in (self.base_dir, here, *self.search_paths):
            p = base / name
            if p.is_file():
                return p
        looked = list(
            dict.fromkeys(str((b / name).absolute()) for b in (self.base_dir, here, *self.search_paths))
        )
        raise params.err(f"file {name!r} not found (looked for {' and '.join(looked)})", key)

    # }}}

    def build(self, d: dict) -> Scene:
        if not isinstance(d, dict) or d.get("type") != "scene":
            raise SceneError(self.path, "the top-level dict must have 'type': 'scene'")
        for w in d.get("__warnings__", ()):
            self.warn(w)
        self.search_paths = [Path(f) for f in d.get("__paths__", ())]
        self.collect_ids(d, top=True)
        for key, v in d.items():
            if key in ("type",) or key.startswith("__"):
                continue
            if not isinstance(v, dict) or "type" not in v:
                raise SceneError(
                    self.path, f"top-level entry {key!r} is not a plugin object ({_describe(v)})"
                )
            if v.get("type") == "ref":
                continue
            cls = self.class_of(v)
            if cls == "shape":
                self.shape(v)
            elif cls == "bsdf":
                self.bsdf_index(v)
            elif cls == "texture":
                self.texture_index(v)
            elif cls == "sensor":
                if self.camera is not None:
                    raise _Params(self, v, cls).err("only one sensor is supported")
                self.camera = self.sensor(v)
            elif cls == "emitter" and v.get("type") == "area" and id(v) in self.id_of:
                continue  # declared once with an id, attached to shapes by <ref> (as Mitsuba)
            elif cls == "emitter" and v.get("type") != "area":
                self.lights.append(self.light(v))
            elif cls == "integrator":
                if self.integrator is not None:
                    raise _Params(self, v, cls).err("only one integrator may be given")
                self.integrator = self.integrator_dict(v)
            else:
                raise _Params(self, v, cls).err(
                    f"a {cls} must be nested (emitter inside a shape, film and "
                    "sampler inside a sensor, rfilter inside a film)"
                )
        return self.assemble()

    # {{{ materials

    def texture_index(self, d) -> int:
        if id(d) in self.texture_of:
            return self.texture_of[id(d)]
        self.class_of(d)
        p = _Params(self, d, "texture")
        path = self.file_path(p, "filename")
        filter_type = p.string("filter_type", "bilinear", ("bilinear", "nearest"))
        wrap_mode = p.string("wrap_mode", "repeat", ("repeat", "mirror", "clamp"))
        raw = p.bool("raw", False)
        for key in ("format", "accel"):  # how Mitsuba stores and looks up the texels
            if p.has(key):
                p.string(key) if key == "format" else p.bool(key)
                self.note(p, key, "about Mitsuba's texture storage")
        uv = p.transform("to_uv")
        if uv is not None and not np.allclose(uv, np.eye(4)):
            raise p.err(
                "a texture coordinate transform (to_uv) other than the identity is not supported", "to_uv"
            )
        p.finish()
        image = load_bitmap(path, raw=raw)
        if not np.all(np.isfinite(image)) or image.min() < 0 or image.max() > 1:
            raise p.err(
                f"texture {path.name}: texel values must be finite and within [0, 1] "
                f"(range {float(np.nanmin(image)):.4g} .. {float(np.nanmax(image)):.4g})"
            )
        mean = image.reshape(-1, 3).mean(axis=0, dtype=np.float64)
        if np.any(mean >= 1):
            raise p.err(
                f"texture {path.name}: mean reflectance {mean.round(4).tolist()} must be < 1 in every channel"
            )
        self.textures.append(Texture(str(path), image, mean.astype(np.float32), filter_type, wrap_mode))
        self.texture_of[id(d)] = len(self.textures) - 1
        return len(self.textures) - 1

    def reflectance(self, p: _Params, key, default):
        rgb, tex = p.color(key, default, allow_texture=True)
        if tex is not None:  # reflectance = the texture's mean (what the radiosity pass uses)
            i = self.texture_index(tex)
            return self.textures[i].mean.astype(np.float32).copy(), i
        if np.any(rgb < 0) or np.any(rgb >= 1):
            raise p.err(
                f"'{key}' = {rgb.tolist()}: every channel must be in [0, 1) "
                "(a reflectance of 1 or more creates energy and radiosity would not converge)",
                key,
            )
        return rgb.astype(np.float32), -1

    def unit_color(self, p: _Params, key, default):
        rgb, _ = p.color(key, default)
        if np.any(rgb < 0) or np.any(rgb > 1):
            raise p.err(f"'{key}' = {rgb.tolist()}: every channel must be in [0, 1]", key)
        return rgb.astype(np.float32)

    def make_bsdf(self, d) -> BSDF:
        p = _Params(self, d, "bsdf")
        t = p.type
        b = BSDF(t, id=self.id_of.get(id(d), ""))
        if t == "twosided":
            kids = p.children(("bsdf",))
            p.finish()
            if len(kids) != 1:
                raise p.err(
                    "twosided needs exactly one nested BSDF (different BSDFs per side are not supported)"
                    if kids
                    else "twosided needs one nested BSDF"
                )
            inner = kids[0][2]
            if inner.get("type") == "twosided":
                raise p.err("twosided cannot wrap another twosided")
            b = self.make_bsdf(inner)
            b.twosided = True
            b.id = self.id_of.get(id(d)) or b.id
            return b
        if t == "diffuse":
            b.reflectance, b.texture = self.reflectance(p, "reflectance", 0.5)
        elif t in ("plastic", "roughplastic"):
            b.reflectance, b.texture = self.reflectance(p, "diffuse_reflectance", 0.5)
            b.specular_reflectance = self.unit_color(p, "specular_reflectance", 1.0)
            b.int_ior = p.ior("int_ior", "polypropylene")
            b.ext_ior = p.ior("ext_ior", "air")
            b.nonlinear = p.bool("nonlinear", False)
            if t == "roughplastic":
                b.alpha = p.float("alpha", 0.1, positive=True)
                b.distribution = p.string("distribution", "beckmann", ("beckmann", "ggx"))
                p.bool("sample_visible", True)
        elif t in ("conductor", "roughconductor"):
            material = p.string("material", "none")
            if material != "none" and (p.has("eta") or p.has("k")):
                raise p.err("give either 'material' or 'eta'/'k', not both", "material")
            if material == "none":
                eta, _ = p.color("eta", 0.0)
                k, _ = p.color("k", 1.0)
            else:
                if material not in CONDUCTOR_TABLE:
                    raise p.err(
                        f"conductor material {material!r} is not in the table "
                        f"({', '.join(CONDUCTOR_TABLE)}); give 'eta' and 'k' as rgb",
                        "material",
                    )
                eta, k = (np.array(x) for x in CONDUCTOR_TABLE[material])
            if np.any(eta < 0) or np.any(k < 0):
                raise p.err(f"conductor eta/k must be >= 0 (eta={eta.tolist()}, k={k.tolist()})")
            b.eta, b.k = eta.astype(np.float32), k.astype(np.float32)
            b.specular_reflectance = self.unit_color(p, "specular_reflectance", 1.0)
            if t == "roughconductor":
                if p.has("alpha_u") or p.has("alpha_v"):
                    if p.has("alpha"):
                        raise p.err("give either 'alpha' or 'alpha_u'/'alpha_v', not both", "alpha")
                    au, av = p.float("alpha_u", positive=True), p.float("alpha_v", positive=True)
                    if au != av:
                        raise p.err(
                            f"anisotropic roughness (alpha_u={au} != alpha_v={av}) is not supported: "
                            "give one alpha",
                            "alpha_u",
                        )
                    b.alpha = au
                else:
                    b.alpha = p.float("alpha", 0.1, positive=True)
                b.distribution = p.string("distribution", "beckmann", ("beckmann", "ggx"))
                p.bool("sample_visible", True)
        elif t in ("dielectric", "thindielectric"):
            b.int_ior = p.ior("int_ior", "bk7")
            b.ext_ior = p.ior("ext_ior", "air")
            b.specular_reflectance = self.unit_color(p, "specular_reflectance", 1.0)
            b.specular_transmittance = self.unit_color(p, "specular_transmittance", 1.0)
        p.children(())
        p.finish()
        return b

    def bsdf_index(self, d) -> int:
        if id(d) not in self.bsdf_of:
            self.bsdfs.append(self.make_bsdf(d))
            self.bsdf_of[id(d)] = len(self.bsdfs) - 1
        return self.bsdf_of[id(d)]

    # }}}

    # {{{ shapes

    def shape(self, d):
        p = _Params(self, d, "shape")
        t = p.type
        to_world = p.transform("to_world")
        to_world = np.eye(4) if to_world is None else to_world
        close = p.transform("to_world_close")
        flip = p.bool("flip_normals", False)
        if p.has("silhouette_sampling_weight"):  # Mitsuba's differentiable rendering only
            p.float("silhouette_sampling_weight", minimum=0.0)
            self.note(p, "silhouette_sampling_weight", "used by Mitsuba's differentiable rendering only")
        src = p.where()
        source = f"{src[0]}:{src[1]}" if src[1] else src[0]
        compute_normals = False
        if t == "rectangle":
            local = meshes.rectangle()
        elif t == "cube":
            local = meshes.cube()
        elif t == "disk":
            local = meshes.disk()
        elif t == "sphere":
            center = p.point("center", (0.0, 0.0, 0.0))
            radius = p.float("radius", 1.0, positive=True)
            pre = tf.translate(center) @ tf.scale(radius)
            to_world = to_world @ pre
            close = None if close is None else close @ pre
            lin = to_world[:3, :3]
            sv = np.linalg.svd(lin, compute_uv=False)
            if sv.max() - sv.min() > 1e-6 * sv.max():
                self.warn(
                    f"{source}: sphere to_world has a non-uniform scale or shear: the tessellated "
                    "ellipsoid differs from Mitsuba, which keeps an analytic sphere"
                )
            local = meshes.sphere()
        elif t in ("obj", "ply"):
            path = self.file_path(p, "filename")
            face_normals = p.bool("face_normals", False)
            flip_tex = p.bool("flip_tex_coords", t == "obj")  # Mitsuba: obj true, ply false
            try:
                local = meshes.load_obj(path, flip_tex) if t == "obj" else meshes.load_ply(path)
            except SceneError as exc:
                raise SceneError(
                    exc.path, f'{exc.reason} (mesh of <shape type="{t}"> at {source})', line=exc.line
                ) from None
            if t == "ply" and flip_tex and local.uvs is not None:
                local.uvs = local.uvs.copy()
                local.uvs[:, 1] = 1 - local.uvs[:, 1]
            for arr, what in ((local.normals, "normals"), (local.uvs, "texture coordinates")):
                if arr is not None and not np.isfinite(arr).all():
                    raise SceneError(path, f'non-finite {what} (mesh of <shape type="{t}"> at {source})')
            if face_normals:
                local.normals, local.smooth = None, False
            compute_normals = not face_normals and local.normals is None
        bsdf = -1
        emission = np.zeros(3, np.float32)
        n_emit = 0
        for key, cls, child in p.children(("bsdf", "emitter")):
            if cls == "bsdf":
                if bsdf >= 0:
                    raise p.err("only one BSDF per shape", key)
                bsdf = self.bsdf_index(child)
            else:
                n_emit += 1
                if n_emit > 1:
                    raise p.err("only one emitter per shape", key)
                if child.get("type") != "area":
                    raise p.err(
                        f"a shape's emitter must be 'area', not '{child.get('type')}' (as Mitsuba)", key
                    )
                emission = self.area_emitter(child)
        p.finish()
        if bsdf < 0:
            if self.default_bsdf < 0:
                self.bsdfs.append(BSDF("diffuse", id="", reflectance=np.full(3, 0.5, np.float32)))
                self.default_bsdf = len(self.bsdfs) - 1
            bsdf = self.default_bsdf
        v = tf.apply_points(to_world, local.vertices)
        tri = local.triangles.copy()
        quads = None if local.quads is None else local.quads.copy()
        normals = None if local.normals is None else tf.apply_normals(to_world, local.normals)
        if t in ("obj", "ply") and compute_normals:
            # as Mitsuba: angle-weighted normals of the transformed mesh (so a mirror or a
            # non-uniform scale gives the normals of the shape as placed)
            normals = meshes.vertex_normals(v, tri)
        if np.linalg.det(to_world[:3, :3]) < 0:
            # Under a mirroring to_world, Mitsuba's normals differ by plugin: meshes, rectangle and sphere
            # follow the mirrored parameterisation (= our winding); the disk keeps the inverse-transpose
            # normal of +z. Match each (checked in test_scene_mitsuba.py).
            if t == "sphere":
                normals = -normals
            elif t == "disk":
                tri = tri[:, ::-1].copy()
        if flip:
            if quads is not None:  # keep "quad q = triangles 2q, 2q+1 = (a,b,c), (a,c,d)"
                quads = quads[:, [0, 3, 2, 1]].copy()
                tri = meshes.quads_to_triangles(quads)
            else:
                tri = tri[:, ::-1].copy()
            if normals is not None:
                normals = -normals
        vclose = None if close is None else tf.apply_points(close, local.vertices)
        for arr, what in ((v, "to_world"), (vclose, "to_world_close")):
            if arr is None:
                continue
            with np.errstate(over="ignore", invalid="ignore"):
                ok = np.isfinite(arr).all() and np.isfinite(arr.astype(np.float32)).all()
            if not ok:
                raise p.err(f"vertex positions are not finite in float32 after {what}", what)
        shape = Shape(
            self.id_of.get(id(d), ""),
            t,
            bsdf,
            0,
            0,
            emission=emission,
            source=source,
            moving=close is not None,
        )
        self.pieces.append(
            (shape, v, tri, normals, local.uvs, quads, vclose, local.smooth and normals is not None)
        )

    def area_emitter(self, d) -> np.ndarray:
        p = _Params(self, d, "emitter")
        rgb, _ = p.color("radiance", 1.0)
        p.children(())
        p.finish()
        if np.any(rgb < 0):
            raise p.err(f"radiance {rgb.tolist()} must be >= 0 in every channel", "radiance")
        if np.any(rgb > 3.0e38):
            raise p.err(f"radiance {rgb.tolist()} overflows float32", "radiance")
        return rgb.astype(np.float32)

    def light(self, d) -> Light:
        """A top-level emitter that is not an area light, with Mitsuba 3's parameters and defaults."""
        p = _Params(self, d, "emitter")
        src = p.where()
        lt = Light(p.type, np.zeros(3, np.float32), source=f"{src[0]}:{src[1]}" if src[1] else src[0])
        key = {"point": "intensity", "spot": "intensity", "directional": "irradiance"}.get(p.type, "radiance")
        if p.type == "envmap":
            key = "scale"
            rgb = np.full(3, p.float("scale", 1.0))
        else:
            rgb, _ = p.color(key, 1.0)
        if np.any(rgb < 0) or not np.all(np.isfinite(rgb)) or np.any(rgb > 3.0e38):
            raise p.err(f"'{key}' = {rgb.tolist()} must be finite and >= 0 in every channel", key)
        lt.color = rgb.astype(np.float32)
        m = p.transform("to_world")
        m = np.eye(4) if m is None else m
        lin = m[:3, :3]
        if p.type in ("point", "spot"):
            if p.has("position"):
                if p.has("to_world"):
                    raise p.err("give either 'position' or 'to_world', not both", "position")
                lt.position = p.point("position", None)
            else:
                lt.position = m[:3, 3].astype(np.float64)
        if p.type in ("spot", "directional"):
            if p.type == "directional" and p.has("direction"):
                if p.has("to_world"):
                    raise p.err("give either 'direction' or 'to_world', not both", "direction")
                dvec = p.point("direction", None)
            else:
                dvec = lin @ np.array([0.0, 0.0, 1.0])
            n = float(np.linalg.norm(dvec))
            if not n > 0:
                raise p.err("the emitter's direction has zero length", "direction")
            lt.direction = dvec / n
        if p.type == "spot":
            lt.cutoff_angle = p.float("cutoff_angle", 20.0, positive=True)
            lt.beam_width = p.float("beam_width", lt.cutoff_angle * 3.0 / 4.0, positive=True)
            if lt.cutoff_angle > 180:
                raise p.err(f"cutoff_angle must be <= 180 degrees, got {lt.cutoff_angle}", "cutoff_angle")
            if lt.beam_width > lt.cutoff_angle:
                raise p.err(
                    f"beam_width ({lt.beam_width}) must not exceed cutoff_angle ({lt.cutoff_angle})",
                    "beam_width",
                )
            if p.has("texture"):
                raise p.err("a spot light's projected texture is not supported", "texture")
        if p.type == "envmap":
            if p.has("bitmap"):
                raise p.err("an in-memory 'bitmap' is not supported here: give 'filename'", "bitmap")
            path = self.file_path(p, "filename")
            p.string("filter_type", "bilinear", ("bilinear",))
            if p.has("mis_compensation"):
                p.bool("mis_compensation")
                self.note(p, "mis_compensation", "the map is sampled by its own luminance")
            try:
                image = load_bitmap(path)
            except SceneError as exc:
                raise p.err(f"envmap {path.name}: {exc.reason}", "filename") from None
            if not np.all(np.isfinite(image)) or image.min() < 0:
                raise p.err(f"envmap {path.name}: texel values must be finite and >= 0", "filename")
            if image.shape[0] < 2:
                raise p.err(
                    f"envmap {path.name}: needs at least 2 rows (it has {image.shape[0]})", "filename"
                )
            lt.image, lt.path = image, str(path)
            if not np.allclose(lin.T @ lin, np.eye(3), atol=1e-4):
                raise p.err("the envmap's to_world must be a rotation (no scale or shear)", "to_world")
            lt.to_local = lin.T.copy()
        p.children(())
        p.finish()
        return lt

    # }}}

    # {{{ sensor, integrator

    def sensor(self, d) -> Camera:
        p = _Params(self, d, "sensor")
        cam = Camera(kind=p.type)
        m = p.transform("to_world")
        m = np.eye(4) if m is None else m
        lin = m[:3, :3]
        if not np.allclose(lin.T @ lin, np.eye(3), atol=1e-4) or not np.array_equal(m[3], [0, 0, 0, 1]):
            raise p.err(
                "the camera to_world must be a rigid transform (rotation + translation): "
                "scale factors are not allowed (as in Mitsuba)",
                "to_world",
            )
        cam.to_world = m
        if p.has("fov") and p.has("focal_length"):
            raise p.err("give either 'fov' or 'focal_length', not both", "fov")
        if p.has("fov"):
            cam.fov = p.float("fov", positive=True)
            cam.fov_axis = p.string("fov_axis", "x", ("x", "y", "diagonal", "smaller", "larger"))
        else:
            fl = p.raw("focal_length", "50mm")
            try:
                f = float(str(fl).strip().removesuffix("mm"))
            except ValueError:
                raise p.err(f'could not parse focal_length {fl!r} (e.g. "50mm")', "focal_length") from None
            if not (f > 0 and math.isfinite(f)):
                raise p.err(f"focal_length must be > 0, got {fl!r}", "focal_length")
            cam.fov = math.degrees(2 * math.atan(math.hypot(36.0, 24.0) / (2 * f)))
            cam.fov_axis = "diagonal"
            p.string(
                "fov_axis", "x", ("x", "y", "diagonal", "smaller", "larger")
            )  # accepted, unused (as Mitsuba)
        if not cam.fov < 180:
            raise p.err(f"fov must be below 180 degrees, got {cam.fov}", "fov")
        cam.near_clip = p.float("near_clip", 1e-2, positive=True)
        cam.far_clip = p.float("far_clip", 1e4, positive=True)
        if cam.far_clip <= cam.near_clip:
            raise p.err(f"far_clip ({cam.far_clip}) must exceed near_clip ({cam.near_clip})", "far_clip")
        if cam.kind == "perspective":
            cam.principal_point = (
                p.float("principal_point_offset_x", 0.0),
                p.float("principal_point_offset_y", 0.0),
            )
            if p.has("focus_distance"):  # Mitsuba's perspective reads it and has no use for it
                p.float("focus_distance", positive=True)
                self.note(p, "focus_distance", "a pinhole camera has no focus")
        if p.has("srf"):
            p.raw("srf")
            self.note(p, "srf", "the sensor's spectral response applies to spectral rendering only")
        cam.shutter_open = p.float("shutter_open", 0.0, minimum=0.0)
        cam.shutter_close = cam.shutter_open + p.float("shutter_open_time", 0.0, minimum=0.0)
        if cam.kind == "thinlens":
            cam.aperture_radius = p.float("aperture_radius", minimum=0.0)
            cam.focus_distance = p.float("focus_distance", positive=True)
        film = sampler = None
        for key, cls, child in p.children(("film", "sampler")):
            if cls == "film":
                if film is not None:
                    raise p.err("only one film per sensor", key)
                film = child
            else:
                if sampler is not None:
                    raise p.err("only one sampler per sensor", key)
                sampler = child
        p.finish()
        self.film(film or {"type": "hdrfilm"}, cam)
        self.sampler(sampler or {"type": "independent"}, cam)
        return cam

    def film(self, d, cam: Camera):
        p = _Params(self, d, "film")
        cam.width = p.int("width", 768, minimum=1, maximum=MAX_FILM_SIDE)
        cam.height = p.int("height", 576, minimum=1, maximum=MAX_FILM_SIDE)
        if cam.width * cam.height > MAX_FILM_PIXELS:
            raise p.err(f"film of {cam.width} x {cam.height} pixels exceeds {MAX_FILM_PIXELS} pixels")
        # Mitsuba's own output file: the image is written as the -o suffix says (linear RGB EXR or PNG)
        for key, choices in (
            ("file_format", ("openexr", "exr", "rgbe", "pfm")),
            ("pixel_format", ("rgb", "rgba", "luminance", "luminance_alpha", "xyz", "xyza")),
            ("component_format", ("float16", "float32", "uint32")),
        ):
            if p.has(key):
                v = p.string(key).lower()
                if v not in choices:
                    raise p.err(f"parameter '{key}' must be one of {', '.join(choices)}; got {v!r}", key)
                self.note(p, key, "Mitsuba's output format; radiosity-cl writes what the -o suffix says")
        for key in ("banner", "compensate"):
            if p.has(key):
                p.bool(key)
                self.note(p, key, "about Mitsuba's film storage")
        crop = [p.has(k) for k in ("crop_offset_x", "crop_offset_y", "crop_width", "crop_height")]
        if any(crop):
            ox = p.int("crop_offset_x", 0, minimum=0)
            oy = p.int("crop_offset_y", 0, minimum=0)
            cw = p.int("crop_width", cam.width, minimum=1)
            ch = p.int("crop_height", cam.height, minimum=1)
            if ox + cw > cam.width or oy + ch > cam.height:
                raise p.err(
                    f"crop window offset ({ox}, {oy}) + size ({cw}, {ch}) exceeds the film "
                    f"({cam.width} x {cam.height}), as Mitsuba refuses",
                    "crop_width",
                )
            if (ox, oy, cw, ch) != (0, 0, cam.width, cam.height):
                cam.crop_offset_x, cam.crop_offset_y, cam.crop_width, cam.crop_height = ox, oy, cw, ch
        if p.has("sample_border") and p.bool("sample_border"):
            self.note(
                p,
                "sample_border",
                "the pixels at the image's edge filter only the samples inside it "
                "(Mitsuba's default, sample_border=false)",
            )
        kids = p.children(("rfilter",))
        p.finish()
        if len(kids) > 1:
            raise p.err("only one rfilter per film")
        rf = kids[0][2] if kids else {"type": "gaussian"}
        q = _Params(self, rf, "rfilter")
        cam.rfilter = q.type
        if q.type == "box":
            cam.rfilter_radius = 0.5
        elif q.type == "tent":
            cam.rfilter_radius = q.float("radius", 1.0, positive=True)
        else:
            cam.rfilter_stddev = q.float("stddev", 0.5, positive=True)
            cam.rfilter_radius = 4 * cam.rfilter_stddev
        q.children(())
        q.finish()

    def sampler(self, d, cam: Camera):
        p = _Params(self, d, "sampler")
        cam.sampler = "stratified" if p.type == "stratified" else "independent"
        cam.spp_given = p.has("sample_count")
        cam.spp = p.int("sample_count", 4, minimum=1, maximum=MAX_SPP)
        cam.seed = p.int("seed", 0, minimum=0)
        if p.type in ("multijitter", "orthogonal", "ldsampler"):
            # the sampler changes the noise pattern only, never the expected image
            if p.type != "ldsampler":
                p.bool("jitter", True)
            if p.type == "orthogonal":
                p.int("strength", 2, minimum=2)
            self.note(p, None, "sampled with the independent sampler (same expected image, other noise)")
        if p.type == "stratified":
            cam.jitter = p.bool("jitter", True)
            r = math.isqrt(cam.spp - 1) + 1  # ceil(sqrt(spp)), as Mitsuba rounds
            if r * r != cam.spp:
                self.warn(
                    f"stratified sample_count {cam.spp} is not a square: rounded up to {r * r} (as Mitsuba)"
                )
            cam.spp = r * r
        p.children(())
        p.finish()

    def integrator_dict(self, d) -> dict:
        p = _Params(self, d, "integrator")
        if p.type == "moment":
            # Mitsuba's moment wraps integrators to add second-moment AOVs; the image is the inner one's
            kids = p.children(("integrator",))
            p.finish()
            if len(kids) != 1:
                raise p.err(f"moment must wrap exactly one integrator here (found {len(kids)})")
            self.note(p, None, "its second-moment AOVs; the wrapped integrator renders the image")
            return self.integrator_dict(kids[0][2])
        out = {"type": p.type}
        if p.type == "volpath":
            # without media (which the subset refuses) Mitsuba's volpath is its path tracer
            self.note(p, None, "read as 'path' (no participating media here)")
            out["type"] = "path"
        if p.type in ("path", "volpath"):
            out["max_depth"] = p.int("max_depth", -1, minimum=-1)
            out["rr_depth"] = p.int("rr_depth", 5, minimum=1)
            if out["rr_depth"] != 5:
                # Russian roulette changes the noise, not the expected image
                self.note(p, "rr_depth", "the path kernel starts Russian roulette at depth 5")
        else:
            out["emitter_samples"] = p.int("emitter_samples", 1, minimum=0)
            out["bsdf_samples"] = p.int("bsdf_samples", 1, minimum=0)
            if p.has("shading_samples"):
                out["shading_samples"] = p.int("shading_samples", minimum=0)
        out["hide_emitters"] = p.bool("hide_emitters", False)
        if out["hide_emitters"]:
            path, line = p.where("hide_emitters")
            self.warn(
                f"{path}{f':{line}' if line else ''}: integrator '{p.type}': hide_emitters=true is not "
                "applied (emitters seen directly stay visible)"
            )
        for key in ("samples_per_pass", "timeout"):
            if p.has(key):
                p.float(key) if key == "timeout" else p.int(key)
                self.note(p, key, "about Mitsuba's scheduling")
        p.children(())
        p.finish()
        return out

    # }}}

    def assemble(self) -> Scene:
        if not self.pieces:
            raise SceneError(self.path, "the scene has no shapes (no triangles)")
        V = np.concatenate([pc[1] for pc in self.pieces])
        moving = any(pc[6] is not None for pc in self.pieces)
        close = (
            np.concatenate([pc[6] if pc[6] is not None else pc[1] for pc in self.pieces]) if moving else None
        )
        allv = V if close is None else np.concatenate([V, close])
        # the bounding-box centre, or the bulk's when one far object would cost the rest their
        # float32 precision (recentre.py)
        offset = recentring_offset(allv)
        with np.errstate(over="ignore", invalid="ignore"):
            V32 = (V - offset).astype(np.float32)
            C32 = None if close is None else (close - offset).astype(np.float32)
        if not np.isfinite(V32).all() or (C32 is not None and not np.isfinite(C32).all()):
            raise SceneError(
                self.path, "the scene's extent does not fit float32 (|x| > 3.4e38 after recentring)"
            )
        tris, tri_shape = [], []
        normals_needed = any(pc[7] for pc in self.pieces)
        uvs_needed = any(pc[4] is not None for pc in self.pieces)
        N = np.zeros((len(V), 3), np.float32) if normals_needed else None
        UV = np.zeros((len(V), 2), np.float32) if uvs_needed else None
        shapes = []
        base = 0
        dropped = 0
        first = 0
        for si, (shape, v, tri, normals, uvs, quads, _vclose, _) in enumerate(self.pieces):
            g = tri + base
            p0, p1, p2 = (V32[g[:, i]].astype(np.float64) for i in range(3))
            cross = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
            l2 = np.max(
                np.stack([((p1 - p0) ** 2).sum(1), ((p2 - p1) ** 2).sum(1), ((p0 - p2) ** 2).sum(1)]), axis=0
            )
            ok = (cross > DEGENERATE_REL * l2) & (cross > 0)
            n_drop = int((~ok).sum())
            dropped += n_drop
            if n_drop:
                self.warn(
                    f"{shape.source}: dropped {n_drop} zero-area (degenerate) triangle(s) of shape "
                    f"'{shape.id or shape.kind}'"
                )
            g = g[ok]
            if quads is not None:
                qok = ok[0::2] & ok[1::2]
                shape.quads = (quads[qok] + base).astype(np.int32)
            shape.first_tri, shape.tri_count = first, len(g)
            shape.first_vertex, shape.vertex_count = base, len(v)
            first += len(g)
            tris.append(g)
            tri_shape.append(np.full(len(g), si, np.int32))
            if N is not None and normals is not None:
                N[base : base + len(v)] = normals
            if UV is not None and uvs is not None:
                UV[base : base + len(v)] = uvs
            shapes.append(shape)
            base += len(v)
        T = np.concatenate(tris).astype(np.int32)
        if len(T) == 0:
            raise SceneError(
                self.path, f"the scene has no triangles left ({dropped} degenerate triangle(s) dropped)"
            )
        scene = Scene(
            V32,
            T,
            np.concatenate(tri_shape),
            shapes,
            self.bsdfs,
            textures=self.textures,
            normals=N,
            uvs=UV,
            vertices_close=C32,
            camera=self.camera,
            offset=offset,
            dropped_triangles=dropped,
            warnings=self.warnings,
        )
        if self.camera is not None:
            self.camera.to_world = self.camera.to_world.copy()
            self.camera.to_world[:3, 3] -= offset
        scene.integrator = self.integrator
        for lt in self.lights:
            lt.position = np.asarray(lt.position, np.float64) - offset
        scene.lights = self.lights
        if not any(s.is_emitter for s in shapes) and not any(np.any(lt.color > 0) for lt in self.lights):
            self.warn(
                f"{self.path}: the scene has no emitter (no area emitter with radiance > 0 and no light): "
                "it will render black"
            )
        return scene

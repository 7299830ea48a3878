"""The host–kernel interface, declared once: integer codes, flags, AOV channels, kernel arguments.

Why: the host and the kernels must agree on every material code, lobe bit, flag, filter code and
AOV channel, and on the position of every kernel argument. Each is declared here, in one table
per group (in the spirit of Cycles' ``kernel/data_template.h``); the build path generates the
header ``interface.h`` from these tables (:func:`header`, inlined by
:func:`radiosity_cl.device.programs.expand_source`, so the program cache key covers it), and the
host builds argument tuples by name with :meth:`ArgList.pack`. Adding a material type or an AOV
is one edit here (plus its kernel code). ``tests/kernels/test_interface.py`` proves every value
and every argument position on the device, as ``tests/kernels/test_layout.py`` does for the
struct mirrors (``radiosity_cl/device/layout.py``; the structs themselves are declared in the
kernel headers).

Groups whose kernel text is still written by hand in another file (:data:`HAND_WRITTEN_ARGS`,
:data:`MIRRORED`) are declared here too, so the same test checks them against the compiled
kernels.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from ..errors import RadiosityError
from ..scene.bsdf_tables import ROUGH_TABLE
from . import layout


class InterfaceError(RadiosityError):
    """A kernel argument tuple was asked for with missing, unknown or mistyped values."""


# {{{ integer codes


@dataclasses.dataclass(frozen=True)
class Codes:
    """A group of integer ``#define``\\ s: ``prefix + key.upper()`` = value, in table order."""

    prefix: str
    values: Mapping[str, int]
    doc: str

    def __getitem__(self, key: str) -> int:
        return self.values[key]

    def __contains__(self, key) -> bool:
        return key in self.values

    def __iter__(self):
        return iter(self.values)

    def __len__(self) -> int:
        return len(self.values)

    def keys(self):
        return self.values.keys()

    def items(self):
        return self.values.items()

    def define(self, key: str) -> str:
        return self.prefix + key.upper()

    def defines(self) -> list[tuple[str, int]]:
        return [(self.define(k), v) for k, v in self.values.items()]


#: material type codes (Material.info.x, kernels/materials.h); keys are the scene's BSDF types
MATERIAL_TYPES = Codes(
    "MAT_",
    {
        "diffuse": 0,
        "plastic": 1,
        "roughplastic": 2,
        "conductor": 3,
        "roughconductor": 4,
        "dielectric": 5,
        "thindielectric": 6,
    },
    "material types (Material.info.x)",
)

#: BSDF lobe bits (materials.h bsdf_eval / bsdf_sample lobe masks)
LOBES = Codes("LOBE_", {"diffuse": 1, "glossy": 2, "delta": 4, "all": 7}, "BSDF lobe bits")

#: AOV layers in kernel channel order; channel 0 is the radiance, so layer i is channel i + 1
AOV_NAMES = ("direct", "indirect", "specular", "albedo", "normal", "element", "depth")
AOVS = Codes(
    "AOV_",
    {name: i + 1 for i, name in enumerate(AOV_NAMES)},
    "AOV channels after the radiance channel 0 (NCH channels per sample with RCL_AOVS)",
)
#: channels per sample with and without RCL_AOVS
NCH_AOVS, NCH_PLAIN = 1 + len(AOV_NAMES), 1

#: the scene buffers' ``flags`` argument (SCENE_PARAMS)
SCENE_FLAGS = Codes(
    "FLAG_",
    {
        "normals": 1,
        "uvs": 2,
        "vtx_rad": 4,
        # vtx_rad interleaves (front, back) per vertex: two-sided surfaces
        # have back elements (render.cl VTX_ROW)
        "vtx_back": 8,
        # vtx_rad and tri_element belong to a radiosity mesh's refined triangles (el_tris), found
        # from a hit on the scene's triangles by the element lookup (kernels/element_lookup.h);
        # unset: they belong to the scene's own triangles
        "lookup": 16,
    },
    "bits of SCENE_PARAMS' flags",
)

#: film reconstruction filters (film_gather's filter_type); keys are the scene's rfilter names
FILTERS = Codes("FILTER_", {"box": 0, "tent": 1, "gaussian": 2}, "film reconstruction filters")

#: render_probe.cl probe_warp's ``which``
PROBE_WARPS = Codes(
    "PROBE_WARP_",
    {"cosine_hemisphere": 0, "disk_concentric": 1, "triangle": 2},
    "render_probe.cl probe_warp's which",
)

#: emitters that are not shapes (kernels/lights.h; records packed by render/lights.py)
LIGHT_TYPES = Codes(
    "LIGHT_",
    {"point": 1, "spot": 2, "directional": 3, "constant": 4, "envmap": 5},
    "light types (lights.h: the type of a light record)",
)

CODES = (MATERIAL_TYPES, LOBES, AOVS, SCENE_FLAGS, FILTERS, PROBE_WARPS, LIGHT_TYPES)

#: plain constants shared by host and kernels: (C name, value, comment)
CONSTANTS = (
    ("RCL_ROUGH_TABLE", ROUGH_TABLE, "entries of a roughplastic's transmittance table (bsdf_tables.py)"),
    ("LIGHT_STRIDE", 7, "float4 entries of one light record (lights.h, render/lights.py)"),
    ("LIGHT_NODE_STRIDE", 4, "float4 entries of one light-tree node (light_tree.h, render/lights.py)"),
)

# }}}


# {{{ kernel arguments

#: OpenCL scalar and vector element types -> numpy dtype of one element on the host
_CL_TYPES = {
    "char": "i1",
    "uchar": "u1",
    "short": "i2",
    "ushort": "u2",
    "int": "i4",
    "uint": "u4",
    "long": "i8",
    "ulong": "u8",
    "float": "f4",
}
_CL_TYPES.update({f"{t}{n}": (base, (n,)) for t, base in list(_CL_TYPES.items()) for n in (2, 4, 8, 16)})


@dataclasses.dataclass(frozen=True)
class Param:
    """One kernel parameter: its name and its OpenCL declaration (qualifiers, type, ``*``)."""

    name: str
    cl: str

    @property
    def is_buffer(self) -> bool:
        return self.cl.endswith("*")

    @property
    def cl_base(self) -> str:
        """The type without qualifiers or pointer: ``float4``, ``Material``, ``int``."""
        words = self.cl.rstrip("*").split()
        return [w for w in words if w not in ("global", "constant", "local", "const", "restrict")][-1]

    @property
    def host_dtype(self) -> np.dtype:
        """numpy dtype of the scalar, or of one element of the buffer (a struct: its registered
        mirror in :mod:`radiosity_cl.device.layout`)."""
        base = self.cl_base
        if base in _CL_TYPES:
            t = _CL_TYPES[base]
            return np.dtype(t) if isinstance(t, str) else np.dtype((t[0], t[1]))

        if base not in layout.REGISTRY:
            raise InterfaceError(f"kernel parameter {self.name}: struct {base} has no registered host mirror")
        return layout.REGISTRY[base].dtype


def _params(text: str) -> tuple[Param, ...]:
    """``"global const float4* verts, const int n"`` -> Params (the last word is the name)."""
    out = []
    for decl in text.split(","):
        decl = " ".join(decl.split())
        cl_type, _, name = decl.rpartition(" ")
        if name.startswith("*"):
            cl_type, name = cl_type + "*", name[1:]
        out.append(Param(name, cl_type.replace(" *", "*")))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class ArgList:
    """The parameters of a kernel group, in kernel order.

    ``macro``: the header defines ``<macro>_PARAMS`` (the declarations) and ``<macro>_ARGS``
    (the names, to pass the group on to a device function) when ``generated`` is true.
    """

    macro: str
    params: tuple[Param, ...]
    doc: str
    generated: bool = True

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def params_text(self) -> str:
        return ", ".join(f"{p.cl} {p.name}" for p in self.params)

    def args_text(self) -> str:
        return ", ".join(self.names)

    def pack(self, values: Mapping | None = None, /, **named) -> tuple:
        """The kernel arguments of this group in table order, from name -> value (a mapping or
        keywords). Scalars are converted to the parameter's numpy type; buffers must be OpenCL
        memory objects. Missing or unknown names are refused."""
        vals = {**(values or {}), **named}
        missing = [n for n in self.names if n not in vals]
        extra = sorted(set(vals) - set(self.names))
        if missing or extra:
            raise InterfaceError(f"{self.macro} arguments: missing {missing}, unknown {extra}")
        out = []
        for p in self.params:
            v = vals[p.name]
            if p.is_buffer:
                if not isinstance(v, cl.MemoryObjectHolder):
                    raise InterfaceError(
                        f"{self.macro} argument {p.name} ({p.cl}): expected a device "
                        f"buffer, got {type(v).__name__}"
                    )
                out.append(v)
            else:
                if isinstance(v, cl.MemoryObjectHolder):
                    raise InterfaceError(
                        f"{self.macro} argument {p.name} ({p.cl}): expected a scalar, got a buffer"
                    )
                out.append(p.host_dtype.type(v))
        return tuple(out)


#: the scene as the render kernels read it (packed by render/buffers.py scene_buffers)
SCENE = ArgList(
    "SCENE",
    _params(
        "global const float4* verts, global const float4* verts_close, global const float4* vnormals, "
        "global const float2* uvs, global const int4* tris, global const Material* mats, "
        "global const float4* tri_emit, global const int* light_tris, global const float* light_cdf, "
        "const int n_lights, global const float4* lights, global const float4* env_data, "
        "global const float* env_cdf, const int n_analytic, const int n_infinite, "
        "global const float4* light_nodes, global const ulong* light_bits, global const int* tri_light, "
        "global const float4* tex_data, global const int4* tex_info, "
        "global const float4* vtx_rad, global const int* tri_element, global const float* rough_tables, "
        "const int flags, global const int4* el_tris, global const int2* el_tri_info, "
        "global const int* el_cell_start, global const int* el_cand, global const float4* el_child"
    ),
    "scene buffers of the render kernels (render/buffers.py)",
)

#: render.cl render_samples(BVH_PARAMS, SCENE_PARAMS, RENDER_SAMPLES_PARAMS)
RENDER_SAMPLES = ArgList(
    "RENDER_SAMPLES",
    _params(
        "global const CameraData* camera, const uint seed, const uint sample0, const int chunk, "
        "const int strata, const int max_depth, const int shadow_rays, const int pixel0, const int n_items, "
        "global float4* out, global float4* gather, global uint* ray_count"
    ),
    "render_samples after the BVH and scene (render/api.py)",
)

#: render.cl film_gather(FILM_GATHER_PARAMS)
FILM_GATHER = ArgList(
    "FILM_GATHER",
    _params(
        "const uint seed, const uint sample0, const int chunk, const int strata, const int W, const int H, "
        "const int pixel0, const int n_pixels, const int filter_type, const float radius, const "
        "float stddev, "
        "global const float4* samples, global float4* accum"
    ),
    "film_gather (render/api.py)",
)

GENERATED_ARGS = (SCENE, RENDER_SAMPLES, FILM_GATHER)

#: groups still declared by hand in their kernel file (named there), checked by the test
BVH = ArgList(
    "BVH",
    _params("global const BVHNode8* bvh_nodes, global const float4* bvh_tris"),
    "kernels/bvh.h BVH_PARAMS (geometry/raycast.py DeviceBVH.args)",
    generated=False,
)
FORMFACTOR = ArgList(
    "FF",
    _params(
        "global const float4* ff_verts, global const int4* ff_corners, global const float4* ff_enormal, "
        "global const int* ff_elem_tri_start, global const int* ff_elem_tris, global const float* "
        "ff_tri_cdf, "
        "global const int4* ff_tris, global const float4* ff_tri_normal"
    ),
    "kernels/formfactor.cl FF_PARAMS (radiosity/formfactors.py ff_args)",
    generated=False,
)
ELEMENT_HIT = ArgList(
    "EH",
    _params(
        "global const int2* eh_tri_info, global const int* eh_cell_start, global const int* eh_cand, "
        "global const float4* eh_child, global const int* eh_src_mat, global const Material* eh_mats, "
        "global const float* eh_rough"
    ),
    "kernels/element_hit.h EH_PARAMS (radiosity/formfactors.py eh_args)",
    generated=False,
)
HAND_WRITTEN_ARGS = (BVH, FORMFACTOR, ELEMENT_HIT)

#: kernel -> (source file, the groups its parameter list starts with, whether they are all of it)
KERNELS = {
    "render_samples": ("render.cl", (BVH, SCENE, RENDER_SAMPLES), True),
    "film_gather": ("render.cl", (FILM_GATHER,), True),
    "intersect_rays": ("raycast.cl", (BVH,), False),
    "occluded_rays": ("raycast.cl", (BVH,), False),
    "formfactor_trace": ("formfactor.cl", (BVH, FORMFACTOR, ELEMENT_HIT), False),
    "element_hit_locate": ("formfactor.cl", (ELEMENT_HIT,), False),
    "stochastic_shoot": ("stochastic.cl", (BVH, FORMFACTOR, ELEMENT_HIT), False),
    "formfactor_rays": ("formfactor.cl", (FORMFACTOR,), False),
}

#: constants written by hand in a kernel file whose host copy lives elsewhere:
#: (C name, kernel file that defines it, "module:attribute" of the host copy)
MIRRORED = (
    ("BVH_STACK_SIZE", "bvh.h", "radiosity_cl.geometry.bvh:STACK_SIZE"),
    ("GATHER_FIELDS", "gather.cl", "radiosity_cl.render.gather:FIELDS"),
)

# }}}


def header() -> str:
    """The text of the generated header ``interface.h``."""
    lines = [
        "/* interface.h — generated from radiosity_cl/device/interface.py by the build path",
        " * (radiosity_cl/device/programs.py); there is no such file: edit the tables. */",
        "#ifndef RCL_INTERFACE_H",
        "#define RCL_INTERFACE_H",
        "",
    ]
    for group in CODES:
        lines.append(f"/* {group.doc} */")
        lines += [f"#define {name} {value}" for name, value in group.defines()]
        lines.append("")
    lines += ["#ifdef RCL_AOVS", f"#define NCH {NCH_AOVS}", "#else", f"#define NCH {NCH_PLAIN}", "#endif", ""]
    for name, value, doc in CONSTANTS:
        lines += [f"/* {doc} */", f"#define {name} {value}", ""]
    for group in GENERATED_ARGS:
        lines += [
            f"/* {group.doc} */",
            f"#define {group.macro}_PARAMS {group.params_text()}",
            f"#define {group.macro}_ARGS {group.args_text()}",
            "",
        ]
    lines.append("#endif")
    return "\n".join(lines) + "\n"

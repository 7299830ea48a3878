"""The declared host–kernel interface (radiosity_cl/device/interface.py) holds on every device.

The oracle is the device compiler itself, as in test_layout.py: a probe kernel appended to the
kernel file as the build path expands it writes every code and constant as the compiled kernel
sees it; for each parameter list a probe kernel declared with the same parameter macro writes
back a marker read from each argument (a scalar's bits, the first word of a buffer's element 1,
so a buffer's element size counts too) while the host packs the markers by name, so any swapped
position or wrong type fails; and the real kernels' compiled signatures (OpenCL kernel argument
info) must match the tables. The scene loader's plugin lists are the outside oracle for the keys,
and a scene's own counts (vertices, triangles, materials, texels) for the sizes of the buffers the
host uploads for each declared element type.
"""

import importlib

import numpy as np
import pyopencl as cl
import pytest
from conftest import DATA

import radiosity_cl
from radiosity_cl.device import interface, programs
from radiosity_cl.geometry import raycast  # noqa: F401  (registers the BVHNode8 mirror)
from radiosity_cl.render import buffers  # also registers the Material and CameraData mirrors
from radiosity_cl.scene.build import PLUGINS

#: render.cl needs a method define; RCL_AOVS selects NCH
RENDER_DEFINES = {"RCL_METHOD_PATH": None, "RCL_AOVS": None}


def _build(ctx, text, defines=None, extra=()):
    opts = [f"-I{programs.pyopencl_include_dir()}"]
    opts += [f"-D{k}" if v is None else f"-D{k}={v}" for k, v in (defines or {}).items()]
    return cl.Program(ctx.cl, text).build(options=opts + list(extra))


def _run(ctx, prog, name, n, *args, dtype=np.int64):
    out = np.zeros(n, dtype)
    buf = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, max(out.nbytes, 16))
    ctx.launch("interface_probe", cl.Kernel(prog, name), (1,), None, *args, buf)
    cl.enqueue_copy(ctx.queue, out, buf)
    ctx.finish()
    return out


def device_values(ctx, file, names, defines=None, text_after=""):
    """The values of the integer macros *names* as kernel *file* (expanded by the build path) sees them."""
    body = "".join(f"    out[{i}] = (long)({n});\n" for i, n in enumerate(names))
    src = (
        programs.expand_source(file)
        + "\n"
        + text_after
        + f"\nkernel void probe_values(global long* out) {{\n{body}}}\n"
    )
    return [int(v) for v in _run(ctx, _build(ctx, src, defines), "probe_values", len(names))]


# {{{ codes and constants

CODE_FILES = [("render.cl", RENDER_DEFINES), ("render_probe.cl", None)]


@pytest.mark.parametrize("file,defines", CODE_FILES, ids=[f for f, _ in CODE_FILES])
def test_codes_on_device(ctx, file, defines):
    names, values = [], []
    for group in interface.CODES:
        for cname, v in group.defines():
            names.append(cname)
            values.append(v)
    for cname, v, _ in interface.CONSTANTS:
        names.append(cname)
        values.append(v)
    assert device_values(ctx, file, names, defines) == values


def test_channel_count_follows_the_aov_define(ctx):
    assert device_values(ctx, "render.cl", ["NCH"], {"RCL_METHOD_PATH": None, "RCL_AOVS": None}) == [
        1 + len(interface.AOV_NAMES)
    ]
    assert device_values(ctx, "render.cl", ["NCH"], {"RCL_METHOD_PATH": None}) == [1]


@pytest.mark.parametrize("cname,file,host", interface.MIRRORED, ids=[m[0] for m in interface.MIRRORED])
def test_hand_written_constants_match_the_host(ctx, cname, file, host):
    module, attr = host.split(":")
    assert device_values(ctx, file, [cname]) == [getattr(importlib.import_module(module), attr)]


def test_codes_are_distinct_and_name_what_the_scene_loader_accepts():
    for group in interface.CODES:
        if group is not interface.LOBES:  # LOBE_ALL is the union of the bits
            assert len(set(group.values.values())) == len(group), group.prefix
    assert set(interface.MATERIAL_TYPES) == set(PLUGINS["bsdf"]) - {"twosided"}
    assert set(interface.FILTERS) == set(PLUGINS["rfilter"])
    bits = [interface.SCENE_FLAGS[k] for k in interface.SCENE_FLAGS]
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)
    lobes = interface.LOBES
    assert lobes["all"] == lobes["diffuse"] | lobes["glossy"] | lobes["delta"]


def test_probe_sees_a_wrong_code(ctx):
    """A header that disagrees with the table is caught (the check can fail)."""
    got = device_values(
        ctx,
        "render_probe.cl",
        ["MAT_DIELECTRIC"],
        text_after="#undef MAT_DIELECTRIC\n#define MAT_DIELECTRIC 6",
    )
    assert got != [interface.MATERIAL_TYPES["dielectric"]]


# }}}


# {{{ argument positions


def _marker(i):
    return 0x5A000000 + 0x10101 * (i + 1)


def _mark_expr(p):
    """C expression: the marker the probe reads from parameter *p*."""
    if p.is_buffer:
        return f"((global const uint*)({p.name} + 1))[0]"
    assert p.host_dtype.itemsize == 4, p
    return f"as_uint({p.name})"


def _host_value(ctx, p, i):
    """What the host passes for parameter *p*: a scalar whose bits are the marker (ints) or a float
    of known bits, or a buffer of two elements whose element 1 starts with the marker."""
    m = _marker(i)
    if not p.is_buffer:
        t = p.host_dtype
        return np.float32(i + 0.25) if t.kind == "f" else m
    raw = np.zeros(2 * p.host_dtype.itemsize, np.uint8)
    raw[p.host_dtype.itemsize : p.host_dtype.itemsize + 4] = np.frombuffer(np.uint32(m).tobytes(), np.uint8)
    return cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=raw)


def _expected(p, i):
    if not p.is_buffer and p.host_dtype.kind == "f":
        return int(np.float32(i + 0.25).view(np.uint32))
    return _marker(i)


PROBE_LISTS = {
    "render_samples": (interface.BVH, interface.SCENE, interface.RENDER_SAMPLES),
    "film_gather": (interface.FILM_GATHER,),
}


def device_marks(ctx, groups, text_after=""):
    """Launch a probe declared as render.cl declares *groups* (their _PARAMS macros), with every
    argument packed by name; returns (marks read on the device, marks expected)."""
    params = [p for g in groups for p in g.params]
    body = "".join(f"    probe_out[{i}] = {_mark_expr(p)};\n" for i, p in enumerate(params))
    decl = ", ".join(f"{g.macro}_PARAMS" for g in groups)
    src = (
        programs.expand_source("render.cl")
        + "\n"
        + text_after
        + f"\nkernel void probe_args({decl}, global uint* probe_out) {{\n{body}}}\n"
    )
    prog = _build(ctx, src, RENDER_DEFINES)
    values, k = [], 0
    for g in groups:
        named = {}
        for p in g.params:
            named[p.name] = _host_value(ctx, p, k)
            k += 1
        values += g.pack(named)
    got = _run(ctx, prog, "probe_args", len(params), *values, dtype=np.uint32)
    return [int(v) for v in got], [_expected(p, i) for i, p in enumerate(params)]


@pytest.mark.parametrize("kernel", list(PROBE_LISTS))
def test_argument_positions_on_device(ctx, kernel):
    got, want = device_marks(ctx, PROBE_LISTS[kernel])
    assert got == want


def test_probe_sees_swapped_arguments(ctx):
    """Two parameters of the same type swapped in the declaration are caught (the check can fail)."""
    g = interface.SCENE
    names = list(g.names)
    i, j = names.index("verts"), names.index("verts_close")
    params = list(g.params)
    params[i], params[j] = params[j], params[i]
    swapped = interface.ArgList("SCENE", tuple(params), "swapped")
    got, want = device_marks(ctx, (g,), f"#undef SCENE_PARAMS\n#define SCENE_PARAMS {swapped.params_text()}")
    assert got != want and got[i] == want[j] and got[j] == want[i]


def _arg_info(kernel, i):
    info = cl.kernel_arg_info
    return (
        kernel.get_arg_info(i, info.NAME),
        kernel.get_arg_info(i, info.TYPE_NAME),
        kernel.get_arg_info(i, info.ADDRESS_QUALIFIER),
        kernel.get_arg_info(i, info.TYPE_QUALIFIER),
    )


@pytest.mark.parametrize("kernel", list(interface.KERNELS))
def test_compiled_kernel_signatures_match_the_tables(ctx, kernel):
    """The real kernels, built from their files, take the declared parameters in table order
    (covers the groups still written by hand in bvh.h and formfactor.cl)."""
    file, groups, complete = interface.KERNELS[kernel]
    defines = RENDER_DEFINES if file == "render.cl" else None
    prog = _build(ctx, programs.expand_source(file), defines, ["-cl-kernel-arg-info"])
    k = cl.Kernel(prog, kernel)
    params = [p for g in groups for p in g.params]
    if complete:
        assert k.num_args == len(params)
    aq = cl.kernel_arg_address_qualifier
    for i, p in enumerate(params):
        name, type_name, address, qualifier = _arg_info(k, i)
        assert (name, type_name) == (p.name, p.cl_base + ("*" if p.is_buffer else "")), (kernel, i)
        if p.is_buffer:
            assert address == (aq.GLOBAL if "global" in p.cl.split() else aq.CONSTANT), p
            assert bool(qualifier & cl.kernel_arg_type_qualifier.CONST) == ("const" in p.cl.split()), p


# }}}


# {{{ host side


def test_pack_refuses_missing_unknown_and_mistyped(ctx):
    g = interface.FILM_GATHER
    buf = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, 16)
    good = {p.name: (buf if p.is_buffer else 1) for p in g.params}
    assert len(g.pack(good)) == len(g.params)
    assert [type(v) for v in g.pack(good)][:2] == [np.uint32, np.uint32]
    with pytest.raises(interface.InterfaceError, match="missing .'accum'"):
        g.pack({k: v for k, v in good.items() if k != "accum"})
    with pytest.raises(interface.InterfaceError, match="unknown .'extra'"):
        g.pack(good, extra=1)
    with pytest.raises(interface.InterfaceError, match="expected a device buffer"):
        g.pack(good, samples=np.zeros(4, np.float32))
    with pytest.raises(interface.InterfaceError, match="expected a scalar"):
        g.pack(good, W=buf)


def test_scene_buffers_hold_the_declared_element_types(ctx):
    """Each buffer render/buffers.py uploads holds whole elements of its declared type, as many as
    the scene says (an upload of another element type would change the byte count)."""
    s = radiosity_cl.load_file(str(DATA / "render" / "textured_small.xml"))
    V, T, M = len(s.vertices), len(s.triangles), len(s.bsdfs)
    assert s.uvs is not None and s.normals is None and s.vertices_close is None and len(s.textures) == 1
    lights = int((s.tri_emission().max(1) > 0).sum())
    texels = sum(t.image.shape[0] * t.image.shape[1] for t in s.textures)
    rng = np.random.default_rng(3)
    sb = buffers.scene_buffers(
        ctx,
        s,
        vertex_values=rng.random((V, 3)),
        tri_element=np.arange(T),
        vertex_values_back=rng.random((V, 3)),
    )
    counts = {
        "verts": V,
        "verts_close": 1,
        "vnormals": 1,
        "uvs": V,
        "tris": T,
        "mats": M,
        "tri_emit": T,
        "light_tris": lights,
        "light_cdf": lights,
        "tex_data": texels,
        "tex_info": len(s.textures),
        "vtx_rad": 2 * V,
        "tri_element": T,
        "rough_tables": M * interface.CONSTANTS[0][1],
        # no non-area lights, no light tree: one-element placeholders
        "lights": 1,
        "env_data": 1,
        "env_cdf": 1,
        "light_nodes": 1,
        "light_bits": 1,
        "tri_light": 1,
    }
    # no radiosity mesh: the values belong to the scene's triangles, the lookup is a placeholder
    counts.update(el_tris=T, el_tri_info=1, el_cell_start=2, el_cand=1, el_child=2)
    assert interface.CONSTANTS[0][0] == "RCL_ROUGH_TABLE"
    values = dict(zip(interface.SCENE.names, sb.args))
    for p in interface.SCENE.params:
        if p.is_buffer:
            assert values[p.name].size == counts[p.name] * p.host_dtype.itemsize, p.name
    flags = interface.SCENE_FLAGS
    assert values["n_lights"] == lights
    assert values["flags"] == flags["uvs"] | flags["vtx_rad"] | flags["vtx_back"]


def test_light_buffers_hold_the_declared_element_types(ctx):
    """The same for the light records, the envmap's tables and the light tree (render/lights.py)."""
    from radiosity_cl.render import lights as lt

    for name in ("lights_envmap.xml", "lights_many.xml"):
        s = radiosity_cl.load_file(str(DATA / "render" / name))
        T = len(s.triangles)
        n_tri = int((s.tri_emission().max(1) > 0).sum())
        n_an = len(s.lights)
        tree = "lighttree" in s.features()
        env = [x for x in s.lights if x.type == "envmap"]
        H, W = env[0].image.shape[:2] if env else (0, 0)
        sb = buffers.scene_buffers(ctx, s)
        values = dict(zip(interface.SCENE.names, sb.args))
        n_nodes = 2 * (n_tri + sum(not x.is_infinite for x in s.lights)) - 1 if tree else 1
        counts = {
            "lights": n_an * lt.STRIDE,
            "env_data": 1 + H * W,
            "env_cdf": 1 + (H + (H - 1) * (W + 1) if env else 0),
            "light_nodes": n_nodes * lt.NODE_STRIDE,
            "light_bits": n_tri + n_an if tree else 1,
            "tri_light": T if tree else 1,
            "light_cdf": n_tri + n_an,
        }
        for p in interface.SCENE.params:
            if p.name in counts:
                assert values[p.name].size == counts[p.name] * p.host_dtype.itemsize, (name, p.name)
        assert values["n_analytic"] == n_an and values["n_lights"] == n_tri
        assert values["n_infinite"] == sum(x.is_infinite for x in s.lights)


def test_generated_header_is_part_of_the_build_key(monkeypatch):
    before = programs.expand_source("render.cl")
    codes = dict(interface.MATERIAL_TYPES.values, dielectric=9)
    patched = interface.Codes("MAT_", codes, interface.MATERIAL_TYPES.doc)
    monkeypatch.setattr(interface, "CODES", (patched,) + interface.CODES[1:])
    after = programs.expand_source("render.cl")
    assert "#define MAT_DIELECTRIC 9" in after and after != before


# }}}

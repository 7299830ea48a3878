"""Every registered host struct mirror matches the C struct on every device (size and offsets).

The oracle is the device compiler itself: a generated kernel writes sizeof() and offsetof()
of each field, and the numpy dtype registered in radiosity_cl.device.layout must agree.
"""

import importlib
import pkgutil

import numpy as np
import pyopencl as cl
import pytest

import radiosity_cl
from radiosity_cl.device import layout
from radiosity_cl.device.programs import expand_source, pyopencl_include_dir


def _import_all():
    # Struct mirrors are registered by the modules that own them: import every module.
    for m in pkgutil.walk_packages(radiosity_cl.__path__, "radiosity_cl."):
        if m.name.endswith((".cli", "profile_cli")) or ".bench" in m.name:
            continue
        importlib.import_module(m.name)


_import_all()
MIRRORS = sorted(layout.REGISTRY.values(), key=lambda m: m.name)


def test_registry_not_empty():
    assert any(m.name == "Hit" for m in MIRRORS)


def device_layout(ctx, name, header, fields):
    """(sizeof, [offsets]) of C struct *name* as the device compiler lays it out."""
    src = (
        expand_source(header)
        + "\n"
        + (
            f"kernel void probe(global ulong* out) {{\n  {name} s;\n  out[0] = sizeof({name});\n"
            + "".join(
                f"  out[{i + 1}] = (ulong)((private char*)&s.{n} - (private char*)&s);\n"
                for i, n in enumerate(fields)
            )
            + "}\n"
        )
    )
    prog = cl.Program(ctx.cl, src).build(options=[f"-I{pyopencl_include_dir()}"])
    out = np.zeros(len(fields) + 1, np.uint64)
    buf = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, out.nbytes)
    ctx.launch("layout_probe", prog.probe, (1,), None, buf)
    cl.enqueue_copy(ctx.queue, out, buf)
    ctx.finish()
    return int(out[0]), [int(o) for o in out[1:]]


@pytest.mark.parametrize("mirror", MIRRORS, ids=[m.name for m in MIRRORS])
def test_struct_layout_on_device(ctx, mirror):
    names = list(mirror.dtype.names)
    size, offsets = device_layout(ctx, mirror.name, mirror.header, names)
    assert size == mirror.dtype.itemsize, f"sizeof({mirror.name})"
    assert offsets == [mirror.dtype.fields[n][1] for n in names], f"offsets of {mirror.name}"


def test_probe_catches_a_wrong_mirror(ctx):
    """float3-style packing (no 16-byte alignment of a vector member) differs from the device."""
    header = "types.h"
    import radiosity_cl.device.programs as programs

    src_struct = "typedef struct { float a; float4 b; } ProbeCheck;"
    orig = programs.expand_source
    try:
        programs.expand_source = lambda h: orig(h) + "\n" + src_struct
        globals()["expand_source"] = programs.expand_source
        size, offsets = device_layout(ctx, "ProbeCheck", header, ["a", "b"])
    finally:
        programs.expand_source = orig
        globals()["expand_source"] = orig
    naive = np.dtype([("a", "f4"), ("b", "f4", (4,))])  # packed: b at 4, size 20
    assert (size, offsets) != (naive.itemsize, [0, naive.fields["b"][1]])
    mirror = layout.struct("_ProbeCheck", header, [("a", "f4"), ("b", "f4", (4,))])
    layout.REGISTRY.pop("_ProbeCheck")
    assert (size, offsets) == (mirror.itemsize, [0, mirror.fields["b"][1]])

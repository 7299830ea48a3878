"""Host wrappers of kernels/render_probe.cl: run the render pass's warps and BSDFs on a batch.

Why: tests check the exact device code the render kernels inline (sampling.h, materials.h)
against numpy closed forms and Mitsuba 3; this module hides the buffer plumbing.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pyopencl as cl

from ..device.interface import LOBES, PROBE_WARPS
from ..scene.scene import BSDF
from .buffers import pack_materials, pack_rough_tables

LOBE_DIFFUSE, LOBE_GLOSSY, LOBE_DELTA, LOBE_ALL = (LOBES[k] for k in ("diffuse", "glossy", "delta", "all"))


@dataclasses.dataclass(frozen=True)
class ProbeMaterial:
    """One material as the renderer packs it: its Material record and roughplastic table."""

    record: np.ndarray  # (1,) buffers.MATERIAL
    table: np.ndarray  # (ROUGH_TABLE,) float32


def _f4(a):
    a = np.asarray(a, np.float32)
    out = np.zeros((len(a), 4), np.float32)
    out[:, : a.shape[1]] = a
    return out


def _run(ctx, kernel, n, out_shape, *args):
    prog = ctx.program("render_probe.cl")
    mf = cl.mem_flags
    conv = []
    for a in args:
        if (
            isinstance(a, np.ndarray)
            and a.ndim >= 1
            and a.dtype != np.float32
            or isinstance(a, np.ndarray)
            and a.ndim == 2
        ):
            conv.append(cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a)))
        else:
            conv.append(a)
    out = np.zeros(out_shape, np.float32)
    b_out = cl.Buffer(ctx.cl, mf.WRITE_ONLY, max(out.nbytes, 16))
    ctx.launch(kernel, ctx.kernel(prog, kernel), (max(n, 1),), None, *conv, b_out)
    cl.enqueue_copy(ctx.queue, out, b_out)
    ctx.queue.finish()
    return out


def warp(ctx, which: str, u):
    u = _f4(u)
    code = PROBE_WARPS[which]
    return _run(ctx, "probe_warp", len(u), (len(u), 4), np.int32(code), u, np.int32(len(u)))[:, :3]


def spherical_triangle(ctx, x, a, b, c, u):
    u = _f4(u)
    v = [np.array([*p, 0], np.float32) for p in (x, a, b, c)]
    out = _run(ctx, "probe_spherical_triangle", len(u), (len(u), 4), *v, u, np.int32(len(u)))
    return out[:, :3], 1.0 / out[0, 3]


def rng(ctx, seed, pixel, sample, stream):
    return _run(
        ctx, "probe_rng", 1, (8,), np.uint32(seed), np.uint32(pixel), np.uint32(sample), np.uint32(stream)
    )


def material(
    type,
    reflectance=0.5,
    specular=1.0,
    transmit=1.0,
    alpha=0.1,
    ggx=False,
    int_ior=1.5046,
    ext_ior=1.000277,
    eta=(0, 0, 0),
    k=(1, 1, 1),
    twosided=False,
    nonlinear=False,
) -> ProbeMaterial:
    """One material packed by the renderer's own buffers.pack_materials / pack_rough_tables, from
    a one-material scene-like object (the parameters are the scene BSDF's)."""

    def rgb(v):
        return np.broadcast_to(np.asarray(v, np.float32), (3,)).copy()

    b = BSDF(
        type=type,
        twosided=bool(twosided),
        reflectance=rgb(reflectance),
        specular_reflectance=rgb(specular),
        specular_transmittance=rgb(transmit),
        alpha=float(alpha),
        distribution="ggx" if ggx else "beckmann",
        int_ior=float(int_ior),
        ext_ior=float(ext_ior),
        eta=rgb(eta),
        k=rgb(k),
        nonlinear=bool(nonlinear),
    )
    scene = types.SimpleNamespace(bsdfs=[b], textures=[])
    return ProbeMaterial(pack_materials(scene), pack_rough_tables(scene))


def _mat_args(mat: ProbeMaterial):
    return mat.record, mat.table.reshape(1, -1)  # 2-D: _run uploads it as a buffer


def bsdf_eval(ctx, mat, wi, wo, lobes=LOBE_ALL, rho=(0.5, 0.5, 0.5)):
    """(f cos (N,3), pdf (N,)) for local directions wi, wo (N,3)."""
    wi, wo = _f4(wi), _f4(wo)
    r = np.array([*rho, 0], np.float32)
    out = _run(
        ctx,
        "probe_bsdf_eval",
        len(wi),
        (len(wi), 4),
        *_mat_args(mat),
        r,
        wi,
        wo,
        np.int32(lobes),
        np.int32(len(wi)),
    )
    return out[:, :3], out[:, 3]


def bsdf_sample(ctx, mat, wi, u, lobes=LOBE_ALL, rho=(0.5, 0.5, 0.5)):
    """(wo (N,3), pdf (N,), weight (N,3), sampled lobe (N,), crossed eta != 1 (N,))."""
    wi, u = _f4(wi), _f4(u)
    r = np.array([*rho, 0], np.float32)
    out = _run(
        ctx,
        "probe_bsdf_sample",
        len(wi),
        (len(wi), 2, 4),
        *_mat_args(mat),
        r,
        wi,
        u,
        np.int32(lobes),
        np.int32(len(wi)),
    )
    code = out[:, 1, 3].astype(int)
    return out[:, 0, :3], out[:, 0, 3], out[:, 1, :3], code % 8, code >= 8


def film_offsets(ctx, seed, spp, strata, n_pixels):
    """(n_pixels, spp, 2) film positions within the pixel, as the render and film kernels use."""
    out = _run(
        ctx,
        "probe_film_offsets",
        n_pixels * spp,
        (n_pixels * spp, 2),
        np.uint32(seed),
        np.int32(spp),
        np.int32(strata),
        np.int32(n_pixels),
    )
    return out.reshape(n_pixels, spp, 2)


def diffuse_albedo(ctx, mat, wi, rho=(0.5, 0.5, 0.5)):
    """(N,3) albedo of the diffuse lobe seen from wi (materials.h diffuse_albedo)."""
    wi = _f4(wi)
    r = np.array([*rho, 0], np.float32)
    out = _run(ctx, "probe_diffuse_albedo", len(wi), (len(wi), 4), *_mat_args(mat), r, wi, np.int32(len(wi)))
    return out[:, :3]

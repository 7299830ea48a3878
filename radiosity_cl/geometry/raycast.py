"""Ray casting on the device: the BVH's device buffers and batch intersect/occluded.

Why: every ray kernel of the engine (form factors, shadow rays, camera rays) traverses the same
BVH through ``kernels/bvh.h``; this module builds it once per scene, uploads it once per
(context, scene) into the context's :class:`~radiosity_cl.device.scene_cache.DeviceScene`, and
hands other kernels its buffers in ``BVH_ARGS`` order::

    bvh = device_bvh(ctx, scene)                        # host build once per scene, upload once per ctx
    prog = ctx.program("formfactor.cl", scene=scene)    # scene: -DRCL_HAS_MOTION matches the buffers
    ctx.launch("formfactor", kernel, (n_padded,), (LOCAL_SIZE,), *bvh.args, my_buf, ..., rays=n)

``intersect`` / ``occluded`` are the numpy-in, numpy-out batch API (``Context.intersect`` and
``Context.occluded`` call them). They take rays in one of two frames:

- ``frame="scene"`` (the default): the scene file's own coordinates (``scene.vertices +
  scene.offset``). Origins may be float64: ``scene.offset`` is subtracted in float64 and only
  the difference is rounded to float32, so a ray keeps the precision of the geometry it goes to.
- ``frame="render"``: the loader's recentred frame, the one ``scene.vertices``, ``scene.camera``
  and :meth:`~radiosity_cl.scene.scene.Camera.generate_ray` use (internal callers that already
  work there: the benchmarks, tests that build rays with the camera).

A translation changes neither ``t`` nor ``tmax`` (both are in units of the ray's direction).
"""

from __future__ import annotations

import ctypes
import dataclasses
import mmap

import numpy as np
import pyopencl as cl

from ..device import layout
from ..device.launch import LOCAL_SIZE, padded
from ..device.scene_cache import IdentityWeakMap
from ..errors import RadiosityError
from . import bvh as _bvh

#: numpy mirror of ``BVHNode8`` in kernels/bvh.h
BVH_NODE8 = layout.struct(
    "BVHNode8",
    "bvh.h",
    [
        ("origin", "f4", (4,)),
        ("scale", "f4", (4,)),
        ("child", "i4", (8,)),
        ("qlo_x", "u1", (8,)),
        ("qhi_x", "u1", (8,)),
        ("qlo_y", "u1", (8,)),
        ("qhi_y", "u1", (8,)),
        ("qlo_z", "u1", (8,)),
        ("qhi_z", "u1", (8,)),
        ("count", "u1", (8,)),
        ("pad", "u1", (8,)),
    ],
)

CHUNK = 1 << 20  # rays per launch


@dataclasses.dataclass
class DeviceBVH:
    args: tuple  # pyopencl Buffers in BVH_ARGS order (bvh_nodes, bvh_tris)
    build_seconds: float  # host build time
    nbytes: int  # device memory of the buffers
    host: _bvh.WideBVH
    motion: bool
    keep: tuple = ()  # host memory behind USE_HOST_PTR buffers (kept alive with them)


_HUGE = 2 << 20


def _read_only_buffer(ctx, arr):
    """A read-only buffer holding *arr*. On CPU devices, large ones live in host memory advised
    for transparent huge pages (this machine: THP "madvise" only): incoherent rays touch the BVH
    at random and 4 KiB pages cost TLB misses (measured ~6% on cosine rays; Embree does the same)."""
    mf = cl.mem_flags
    arr = np.ascontiguousarray(arr)
    cpu = all(d.type & cl.device_type.CPU for d in ctx.devices)
    if cpu and arr.nbytes >= _HUGE and hasattr(mmap, "MADV_HUGEPAGE"):
        try:
            m = mmap.mmap(-1, arr.nbytes + 2 * _HUGE, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
            addr = ctypes.addressof(ctypes.c_char.from_buffer(m))
            off = (-addr) % _HUGE
            m.madvise(mmap.MADV_HUGEPAGE)
            view = np.frombuffer(m, np.uint8, count=arr.nbytes, offset=off)
            view[:] = arr.view(np.uint8).reshape(-1)
            return cl.Buffer(ctx.cl, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=view), (m, view)
        except (OSError, ValueError, cl.Error):
            pass
    return cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=arr), None


#: scene -> (key, WideBVH): the host builds, shared by every context (a build is host work)
_HOST_BVH = IdentityWeakMap()


def host_bvh(scene) -> _bvh.WideBVH:
    """The scene's host BVH, built once per scene object while its geometry arrays are the same
    objects (replace an array to change the geometry, do not edit it in place)."""
    key = (id(scene.vertices), id(scene.triangles), id(scene.vertices_close), len(scene.triangles))
    cached = _HOST_BVH.get(scene)
    if cached is not None and cached[0] == key:
        return cached[1]
    wide = _bvh.build(scene.vertices, scene.triangles, scene.vertices_close)
    _HOST_BVH.set(scene, (key, wide))
    return wide


def device_bvh(ctx, scene) -> DeviceBVH:
    """The scene's BVH on *ctx*'s device(s): uploaded once per (context, host build)."""
    wide = host_bvh(scene)
    # the entry holds its host build, so the build's id cannot be reused while the entry lives
    key = id(wide)
    dev = ctx.device_scene.get("bvh", scene, key)
    if dev is not None:
        return dev
    nodes = np.ascontiguousarray(wide.nodes)
    tris = np.ascontiguousarray(wide.packets.reshape(-1, 4))
    if len(tris) == 0:
        tris = np.zeros((1, 4), np.float32)
    with ctx.launcher.host_phase("bvh upload"):
        b_nodes, k1 = _read_only_buffer(ctx, nodes)
        b_tris, k2 = _read_only_buffer(ctx, tris)
    dev = DeviceBVH(
        (b_nodes, b_tris), wide.build_seconds, nodes.nbytes + tris.nbytes, wide, wide.motion, (k1, k2)
    )
    return ctx.device_scene.put("bvh", scene, key, dev)


#: the frames ``intersect`` / ``occluded`` take rays in (see the module docstring)
FRAMES = ("scene", "render")


def _frame_offset(scene, frame):
    """float64 (3,) subtracted from ray origins to bring them into the render frame, or None."""
    if frame not in FRAMES:
        raise RadiosityError(f"frame must be one of {', '.join(map(repr, FRAMES))}, not {frame!r}")
    if frame == "render":
        return None
    return np.asarray(scene.offset, np.float64).reshape(3)


def _pack_rays(origins, directions, tmax, time, offset=None):
    """Rays as the kernels' float4 pairs. *offset* (float64 (3,), or None) is subtracted from the
    origins in float64 before they are rounded to float32: far from the origin, rounding first
    would lose the digits that the subtraction keeps."""
    if offset is None:
        o = np.asarray(origins, np.float32).reshape(-1, 3)
    else:
        o = np.asarray(origins, np.float64).reshape(-1, 3) - offset
    d = np.asarray(directions, np.float32).reshape(-1, 3)
    if o.shape != d.shape:
        raise RadiosityError(f"{len(o)} ray origins but {len(d)} directions (they are paired)")
    n = len(o)
    ro = np.empty((n, 4), np.float32)
    rd = np.empty((n, 4), np.float32)
    ro[:, :3] = o
    rd[:, :3] = d
    ro[:, 3] = np.inf if tmax is None else np.broadcast_to(np.asarray(tmax, np.float32), (n,))
    rd[:, 3] = 0.0 if time is None else np.broadcast_to(np.asarray(time, np.float32), (n,))
    return ro, rd


def _run(ctx, scene, kernel_name, out_dtype, origins, directions, tmax, time, frame):
    ro, rd = _pack_rays(origins, directions, tmax, time, _frame_offset(scene, frame))
    n = len(ro)
    out = np.empty(n, out_dtype)
    if n == 0:
        return out
    dev = device_bvh(ctx, scene)
    kernel = ctx.kernel(ctx.program("raycast.cl", scene=scene), kernel_name)
    mf = cl.mem_flags
    m = min(n, CHUNK)
    b_o = cl.Buffer(ctx.cl, mf.READ_ONLY, m * 16)
    b_d = cl.Buffer(ctx.cl, mf.READ_ONLY, m * 16)
    b_out = cl.Buffer(ctx.cl, mf.WRITE_ONLY, m * out.itemsize)
    q = ctx.queue
    for s in range(0, n, CHUNK):
        e = min(n, s + CHUNK)
        k = e - s
        cl.enqueue_copy(q, b_o, ro[s:e])
        cl.enqueue_copy(q, b_d, rd[s:e])
        ctx.launch(
            kernel_name, kernel, (padded(k),), (LOCAL_SIZE,), *dev.args, b_o, b_d, b_out, np.int32(k), rays=k
        )
        cl.enqueue_copy(q, out[s:e], b_out)
    q.finish()
    return out


def intersect(ctx, scene, origins, directions, tmax=None, time=None, frame="scene") -> dict:
    """Closest hits (0 < t < tmax) of a batch of rays given in *frame* (``"scene"``: the scene
    file's coordinates, float64 accepted; ``"render"``: the recentred frame of ``scene.vertices``
    and the camera; see the module docstring).

    Returns dict of numpy arrays: t (float32, inf on miss; the same in either frame), prim (int32
    index into scene.triangles, -1 on miss), u, v (barycentric weights of vertices 1 and 2), and
    p: float64 (n, 3) hit positions ``origin + t * direction`` in *frame* (NaN on miss). The hit is
    found on the float32 geometry about ``scene.offset``: t and p are accurate to a few float32
    ulps of the hit's distance from ``scene.offset`` (not from the scene frame's origin)."""
    h = _run(ctx, scene, "intersect_rays", layout.HIT, origins, directions, tmax, time, frame)
    t = h["t"].copy()
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        p = o + t[:, None].astype(np.float64) * d
    p[~np.isfinite(t)] = np.nan
    return {"t": t, "prim": h["prim"].copy(), "u": h["u"].copy(), "v": h["v"].copy(), "p": p}


def occluded(ctx, scene, origins, directions, tmax, time=None, frame="scene") -> np.ndarray:
    """Any hit with 0 < t < tmax per ray given in *frame* (as :func:`intersect`): bool numpy array."""
    return _run(ctx, scene, "occluded_rays", np.uint8, origins, directions, tmax, time, frame).astype(bool)


def offset_points(ctx, points, normals) -> np.ndarray:
    """``offset_ray(p, ng)`` of kernels/intersect.h for arrays of points (tests, host tools)."""
    p = np.zeros((len(points), 4), np.float32)
    nrm = np.zeros((len(points), 4), np.float32)
    p[:, :3] = points
    nrm[:, :3] = normals
    out = np.empty_like(p)
    if len(p) == 0:
        return out[:, :3]
    prog = ctx.program("raycast.cl")
    mf = cl.mem_flags
    b_p = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=p)
    b_n = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=nrm)
    b_out = cl.Buffer(ctx.cl, mf.WRITE_ONLY, out.nbytes)
    ctx.launch(
        "offset_points", ctx.kernel(prog, "offset_points"), (len(p),), None, b_p, b_n, b_out, np.int32(len(p))
    )
    cl.enqueue_copy(ctx.queue, out, b_out)
    ctx.queue.finish()
    return out[:, :3]

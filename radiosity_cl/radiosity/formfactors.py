"""Monte Carlo form factors: rays from every element, integer hit counts, sparse F.

Why: F_ij = (rays from i whose first hit is the front of j) / K. The kernel
(``kernels/formfactor.cl``) writes one integer code per ray; here the codes of each element's K
rays are sorted and run-length encoded into a CSR matrix of counts. No float atomics anywhere,
so the result is bit-identical for a given seed and device, and every row sums to exactly K
minus its escaped and absorbed rays.

Back-face hits: the back of a one-sided surface (or of an emitter, whose emission is one-sided)
absorbs the ray (counted in ``absorbed``, not in F); the back of a non-emitting surface with a
``twosided`` BSDF counts as a hit on that element (elements are one-sided, so such an element's
single radiosity stands for both sides).
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pyopencl as cl

from .solvers import SparseRows

#: rays in flight per launch (the code buffer is 4 bytes per ray)
BATCH_RAYS = 1 << 21
#: fixed work-group size (see kernels/formfactor.cl)
LOCAL_SIZE = 64


def _padded(n):
    return ((n + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE


@dataclasses.dataclass
class FormFactors:
    F: SparseRows              # F_ij = counts / K
    counts: np.ndarray         # int32 (nnz,), aligned with F.cols
    rays_per_element: int
    escaped: np.ndarray        # int32 (N,): rays from i that left the scene
    absorbed: np.ndarray       # int32 (N,): rays from i that hit the back of a one-sided surface or emitter
    seed: int
    seconds_trace: float = 0.0
    seconds_assemble: float = 0.0

    @property
    def rays(self) -> int:
        return self.rays_per_element * self.F.n

    def row_sums(self) -> np.ndarray:
        """Counted hits per row (int64): K - escaped - absorbed."""
        rows = np.repeat(np.arange(self.F.n), np.diff(self.F.row_ptr))
        return np.bincount(rows, self.counts, self.F.n).astype(np.int64)


def default_strata(K: int) -> int:
    return max(1, math.isqrt(int(K)))


class DeviceMesh:
    """The element mesh and its BVH on the device (shared by the trace and ray kernels)."""

    def __init__(self, ctx, mesh):
        from ..geometry import raycast
        mf = cl.mem_flags
        c = ctx.cl
        sc = mesh.scene

        def buf(a):
            a = np.ascontiguousarray(a)
            return cl.Buffer(c, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a if a.size else np.zeros(4, a.dtype))
        v4 = np.zeros((len(sc.vertices), 4), np.float32)
        v4[:, :3] = sc.vertices
        t4 = np.zeros((len(sc.triangles), 4), np.int32)
        t4[:, :3] = sc.triangles
        tn = np.zeros((len(sc.triangles), 4), np.float32)
        tn[:, :3] = sc.tri_normals()
        en = np.zeros((mesh.n_elements, 4), np.float32)
        en[:, :3] = mesh.normal
        # per listed triangle: cumulative area fraction within its element
        ta = sc.tri_areas()[mesh.elem_tris]
        owner = np.repeat(np.arange(mesh.n_elements), np.diff(mesh.elem_tri_start))
        cum = np.cumsum(ta)
        base = np.r_[0.0, cum][mesh.elem_tri_start[:-1]][owner]
        tot = np.bincount(owner, ta, mesh.n_elements)[owner]
        cdf = ((cum - base) / np.maximum(tot, 1e-300)).astype(np.float32)
        last = mesh.elem_tri_start[1:] - 1
        cdf[last] = 1.0
        # the kernel samples a parallelogram only for quad elements (a cluster's corners are a proxy)
        from ..geometry.elements import KIND_QUAD
        corners = mesh.corners.astype(np.int32).copy()
        corners[mesh.kind != KIND_QUAD, 3] = -1
        self.ff_args = (buf(v4), buf(corners), buf(en), buf(mesh.elem_tri_start),
                        buf(mesh.elem_tris), buf(cdf), buf(t4), buf(tn))
        self.tri_element = buf(mesh.tri_element)
        self.bvh = raycast.device_bvh(ctx, sc)
        self.program = ctx.program("formfactor.cl", scene=sc)
        self.k_trace = cl.Kernel(self.program, "formfactor_trace")
        self.k_rays = cl.Kernel(self.program, "formfactor_rays")


def _batches(n_elements, K, batch_rays):
    per = max(1, batch_rays // K)
    for first in range(0, n_elements, per):
        yield first, min(per, n_elements - first)


def back_counts_as_hit(mesh) -> np.ndarray:
    """bool (N,): whether a back-face hit on element j counts as a hit on j (see module doc)."""
    twosided = np.array([bool(b.twosided) for b in mesh.scene.bsdfs], bool)
    return twosided[mesh.bsdf] & ~np.any(mesh.emission > 0, axis=1)


def assemble(codes: np.ndarray, first: int, n_elements: int, back_ok: np.ndarray):
    """Hit codes (nb, K) of elements first..first+nb -> (row nnz, cols, counts, escaped, absorbed)."""
    nb, K = codes.shape
    codes = codes.copy()
    back = codes <= -2
    if back.any():
        j = -codes[back] - 2
        codes[back] = np.where(back_ok[j], j, -2)
    codes.sort(axis=1)
    escaped = (codes == -1).sum(1).astype(np.int32)
    absorbed = (codes == -2).sum(1).astype(np.int32)
    flat = codes.ravel()
    rows = np.repeat(np.arange(nb, dtype=np.int64), K)
    valid = flat >= 0
    key = rows[valid] * n_elements + flat[valid]
    if len(key) == 0:
        return np.zeros(nb, np.int64), np.zeros(0, np.int32), np.zeros(0, np.int32), escaped, absorbed
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[start, len(key)]).astype(np.int32)
    ukey = key[start]
    r = ukey // n_elements
    cols = (ukey - r * n_elements).astype(np.int32)
    nnz_row = np.bincount(r, minlength=nb)
    return nnz_row, cols, counts, escaped, absorbed


def compute_form_factors(ctx, mesh, rays_per_element: int, seed: int = 0, device_mesh: DeviceMesh | None = None,
                         batch_rays: int = BATCH_RAYS) -> FormFactors:
    """Trace *rays_per_element* rays from every element of *mesh* and assemble F (see module doc)."""
    K = int(rays_per_element)
    if K < 1:
        from ..errors import RadiosityError
        raise RadiosityError(f"--rays-per-element must be >= 1 (got {rays_per_element})")
    N = mesh.n_elements
    if N * K >= 2 ** 31:
        from ..errors import RadiosityError
        raise RadiosityError(f"{N} elements x {K} rays per element exceeds 2^31 rays (int32 counts and "
                             f"indices): use fewer elements or rays per element")
    dm = device_mesh or DeviceMesh(ctx, mesh)
    back_ok = back_counts_as_hit(mesh)
    strata = default_strata(K)
    per = max(1, batch_rays // K)
    queues = list(getattr(ctx, "queues", None) or [ctx.queue])
    # one output buffer per queue: on a split device the sub-devices trace batches side by side
    out_bufs = [cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 4 * per * K) for _ in queues]
    nnz_rows, cols_l, counts_l, esc_l, abs_l = [], [], [], [], []
    t_asm = 0.0
    t_start = time.perf_counter()
    batches = list(_batches(N, K, batch_rays))
    for r0 in range(0, len(batches), len(queues)):
        group = batches[r0:r0 + len(queues)]
        for (first, nb), q, ob in zip(group, queues, out_bufs):
            ctx.launch("formfactor_trace", dm.k_trace, (_padded(K), nb), (LOCAL_SIZE, 1), *dm.bvh.args, *dm.ff_args,
                       dm.tri_element, np.int32(first), np.int32(K), np.int32(strata),
                       np.uint32(seed & 0xFFFFFFFF), np.int32(nb), ob, queue=q, rays=nb * K)
            q.flush()
        for (first, nb), q, ob in zip(group, queues, out_bufs):
            codes = np.empty((nb, K), np.int32)
            cl.enqueue_copy(q, codes, ob)
            t1 = time.perf_counter()
            r = assemble(codes, first, N, back_ok)
            t_asm += time.perf_counter() - t1
            for lst, x in zip((nnz_rows, cols_l, counts_l, esc_l, abs_l), r):
                lst.append(x)
    t_trace = time.perf_counter() - t_start - t_asm
    nnz_row = np.concatenate(nnz_rows)
    row_ptr = np.r_[0, np.cumsum(nnz_row)].astype(np.int32)
    cols = np.concatenate(cols_l).astype(np.int32)
    counts = np.concatenate(counts_l).astype(np.int32)
    F = SparseRows(row_ptr, cols, (counts / np.float64(K)).astype(np.float32))
    return FormFactors(F=F, counts=counts, rays_per_element=K, escaped=np.concatenate(esc_l),
                       absorbed=np.concatenate(abs_l), seed=int(seed), seconds_trace=t_trace, seconds_assemble=t_asm)


def generate_rays(ctx, mesh, rays_per_element: int, seed: int = 0, first_element: int = 0, n_elements=None,
                  device_mesh: DeviceMesh | None = None):
    """The exact rays :func:`compute_form_factors` traces for elements [first, first+n): (org, dir) float32 (R, 3)."""
    K = int(rays_per_element)
    n = mesh.n_elements - first_element if n_elements is None else int(n_elements)
    dm = device_mesh or DeviceMesh(ctx, mesh)
    R = n * K
    ob = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 16 * R)
    db = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 16 * R)
    ctx.launch("formfactor_rays", dm.k_rays, (_padded(K), n), (LOCAL_SIZE, 1), *dm.ff_args, np.int32(first_element),
               np.int32(K), np.int32(default_strata(K)), np.uint32(seed & 0xFFFFFFFF), np.int32(n), ob, db)
    org = np.empty((R, 4), np.float32)
    dr = np.empty((R, 4), np.float32)
    cl.enqueue_copy(ctx.queue, org, ob)
    cl.enqueue_copy(ctx.queue, dr, db)
    return org[:, :3].copy(), dr[:, :3].copy()

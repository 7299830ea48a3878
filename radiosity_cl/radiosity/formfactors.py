"""Monte Carlo form factors: rays from every element, integer hit counts, sparse F.

Why: F_ij = (rays from i whose first hit is the front of j) / K. The kernel
(``kernels/formfactor.cl``) writes one integer code per ray; here the codes of each element's K
rays are sorted and run-length encoded into a CSR matrix of counts. No float atomics anywhere,
so the result is bit-identical for a given seed and device, and every row sums to exactly K
minus its escaped and absorbed rays.

Back-face hits: the back of a one-sided surface (or of an emitter, whose emission is one-sided)
absorbs the ray (counted in ``absorbed``, not in F). A surface with a ``twosided`` BSDF has one
element per side (``geometry.elements``: back elements with the flipped normal, which shoot
their own rays), and a hit on its back face is a hit on its back element.

Small next to large (reciprocity): every element shoots the same K rays, so an element i far
larger than its neighbour j (``A_i >= RECIPROCITY_RATIO * A_j``) sees j with only a handful of
hits (often 0). For such pairs F_ij is estimated from BOTH directions, ``c_ij / K`` and the
reciprocal ``(A_j / A_i) c_ji / K``, combined with inverse-variance weights (both variances are
~ F_ij / K times 1 and A_j/A_i), which gives ``F_ij = A_j (c_ij + c_ji) / (K (A_i + A_j))``: exactly
reciprocal, unbiased, with the accuracy of the small element's K rays. The rest of row i is
then scaled so that the row keeps its measured sum (the fraction of i's rays that hit
something: closed scenes stay closed). The small element's own row is left as measured.
``F.estimator`` (:class:`~.sparse.EstimatorTerms`) records, per entry, what the error estimate
(``api.relative_errors``) needs: the weight of the row's own counts, the hit probability, and the
variance contributed by the other row.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pyopencl as cl

from ..device.launch import LOCAL_SIZE, padded
from ..errors import RadiosityError
from ..geometry import element_lookup, raycast
from ..geometry.elements import KIND_QUAD
from ..render import buffers
from . import pooled as _pooled
from .memory import F_HOST_BYTES_PER_NONZERO, check_request_fits
from .sparse import EstimatorTerms, SparseRows

#: rays in flight per launch (the code buffer is 4 bytes per ray)
BATCH_RAYS = 1 << 21
#: deposits recorded per ray (FF_SLOTS in kernels/formfactor.cl) and the flag of those reached by way of
#: a non-diffuse scattering (FF_EXT)
SLOTS = 3
EXT_FLAG = 0x40000000
#: kernels/element_hit.h EH_SRC_EMITTER: the flag of an emitting source triangle in its material word
EH_SRC_EMITTER = 0x40000000
#: pairs with A_i >= RECIPROCITY_RATIO * A_j get a reciprocity-combined F_ij (see the module doc)
RECIPROCITY_RATIO = 16.0


@dataclasses.dataclass
class FormFactors:
    F: SparseRows  # F_ij = counts / K
    counts: np.ndarray  # int32 (nnz,), aligned with F.cols
    rays_per_element: int
    escaped: np.ndarray  # int32 (N,): rays from i that left the scene
    absorbed: np.ndarray  # int32 (N,): rays from i that hit the back of a one-sided surface or emitter
    seed: int
    # float64 (N, 3): per row, the emission reached by way of a non-diffuse scattering / K: the part
    # of F E that the renderer's shadow rays do not recompute (see assemble)
    emitted_ext: np.ndarray | None = None
    seconds_trace: float = 0.0
    seconds_assemble: float = 0.0

    @property
    def rays(self) -> int:
        return self.rays_per_element * self.F.n

    def row_sums(self) -> np.ndarray:
        """Counted deposits per row (int64): K - escaped - absorbed plus the further deposits of
        chains through non-diffuse surfaces."""
        rows = self.F.entry_rows()
        return np.bincount(rows, self.counts, self.F.n).astype(np.int64)


def default_strata(K: int) -> int:
    return max(1, math.isqrt(int(K)))


class DeviceMesh:
    """The element mesh on the device for the first pass: the buffers rays start from (refined
    triangles, ``origin_args`` in FF_PARAMS order), the scene's own BVH (``bvh``: built once per
    scene, the one everything else tracing the scene uses) and the lookup from its hits to the
    refined triangles and their elements, with the materials of the chains through non-diffuse
    surfaces (EH_PARAMS, ``kernels/element_hit.h``; ``ff_args`` is FF_PARAMS then EH_PARAMS)."""

    def __init__(self, ctx, mesh):
        mf = cl.mem_flags
        c = ctx.cl
        sc = mesh.scene

        def buf(a):
            a = np.ascontiguousarray(a)
            return cl.Buffer(
                c, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a if a.size else np.zeros(4, a.dtype)
            )

        v4 = np.zeros((len(sc.vertices), 4), np.float32)
        v4[:, :3] = sc.vertices
        t4 = np.zeros((len(sc.triangles), 4), np.int32)
        t4[:, :3] = sc.triangles
        tn = np.zeros((len(sc.triangles), 4), np.float32)
        tn[:, :3] = sc.tri_normals()
        en = np.zeros((mesh.n_elements, 4), np.float32)
        en[:, :3] = mesh.normal
        en[mesh.is_back, 3] = -1.0  # back elements: triangle normals flipped in the kernel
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
        corners = mesh.corners.astype(np.int32).copy()
        corners[mesh.kind != KIND_QUAD, 3] = -1
        self.origin_args = (
            buf(v4),
            buf(corners),
            buf(en),
            buf(mesh.elem_tri_start),
            buf(mesh.elem_tris),
            buf(cdf),
            buf(t4),
            buf(tn),
        )
        src = mesh.source_scene
        self.lookup = element_lookup.cached(mesh)  # the renderer reads the same table
        lk = self.lookup
        emits = np.array([bool(np.any(np.asarray(s.emission) > 0)) for s in src.shapes] or [False], bool)
        shape_mat = np.array([s.bsdf for s in src.shapes] or [0], np.int64)
        ts = np.asarray(src.tri_shape, np.int64)
        src_mat = (shape_mat[ts] | np.where(emits[ts], EH_SRC_EMITTER, 0)).astype(np.int32)
        self.eh_args = (
            buf(lk.tri_info),
            buf(lk.cell_start),
            buf(lk.cand),
            buf(lk.child.reshape(-1, 4)),
            buf(src_mat),
            buf(buffers.pack_materials(src)),
            buf(buffers.pack_rough_tables(src)),
        )
        self.ff_args = self.origin_args + self.eh_args
        # chains through non-diffuse surfaces make further deposits only where a material has a
        # delta or glossy lobe
        nondiffuse = any(b.type != "diffuse" for b in src.bsdfs)
        self.slots = SLOTS if nondiffuse else 1
        self.tri_element = buf(mesh.tri_element)
        self.tri_element_back = buf(mesh.tri_element_back)
        self.bvh = raycast.device_bvh(ctx, src)
        self.program = ctx.program("formfactor.cl", scene=src)
        self.k_trace = cl.Kernel(self.program, "formfactor_trace")
        self.k_rays = cl.Kernel(self.program, "formfactor_rays")


def _batches(n_elements, K, batch_rays):
    per = max(1, batch_rays // K)
    for first in range(0, n_elements, per):
        yield first, min(per, n_elements - first)


def assemble(codes: np.ndarray, first: int, n_elements: int, emission=None):
    """Hit codes (nb, K, SLOTS) of elements first..first+nb -> (row nnz, cols, counts, escaped,
    absorbed, emitted_ext). Slot 0 is the ray's first deposit or why it has none: -1 escaped, a
    back-face hit on a one-sided element j (-(j + 2)) or a chain that ended without a deposit
    (-2) absorbed (the back faces of two-sided surfaces are elements of their own, which the
    kernel reports as hits); later slots are the chain's further deposits or -1. Deposits with
    EXT_FLAG came by way of a non-diffuse scattering: F counts them like the others, and
    ``emitted_ext`` (float64 (nb, 3)) sums the *emission* (N, 3) of the emitters they reached, / K:
    the part of F E that the renderer's shadow rays do not recompute (L S+ D, kernels/README.md)."""
    nb, K = codes.shape[:2]
    codes = codes.reshape(nb, K, -1)
    c0 = codes[:, :, 0]
    ext0 = (c0 >= 0) & ((c0 & EXT_FLAG) != 0)
    c0 = np.where(ext0, c0 & ~EXT_FLAG, np.maximum(c0, -2))
    c0.sort(axis=1)
    escaped = (c0 == -1).sum(1).astype(np.int32)
    absorbed = (c0 == -2).sum(1).astype(np.int32)
    rows0 = np.repeat(np.arange(nb, dtype=np.int64), K)
    flat0 = c0.ravel()
    v0 = flat0 >= 0
    key = rows0[v0] * n_elements + flat0[v0]  # ascending (rows sorted)
    emitted_ext = np.zeros((nb, 3))
    more = codes[:, :, 1:]
    rr, kk, ss = np.nonzero(more >= 0)
    if len(rr) or ext0.any():
        # the chains' further deposits (all EXT) and the EXT first deposits
        r1, k1 = np.nonzero(ext0)
        j_ext = np.concatenate([codes[r1, k1, 0], more[rr, kk, ss]]) & ~EXT_FLAG
        r_ext = np.concatenate([r1, rr]).astype(np.int64)
        if emission is not None:
            em = np.asarray(emission, np.float64)[j_ext]
            for ch in range(3):
                emitted_ext[:, ch] = np.bincount(r_ext, em[:, ch], nb) / K
        if len(rr):
            k_more = np.sort(r_ext[len(r1) :] * n_elements + j_ext[len(r1) :])
            key = np.sort(np.concatenate([key, k_more]), kind="stable")  # merges two sorted runs
    if len(key) == 0:
        z = np.zeros(0, np.int32)
        return np.zeros(nb, np.int64), z, z, escaped, absorbed, emitted_ext
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[start, len(key)]).astype(np.int32)
    ukey = key[start]
    r = ukey // n_elements
    cols = (ukey - r * n_elements).astype(np.int32)
    nnz_row = np.bincount(r, minlength=nb)
    return nnz_row, cols, counts, escaped, absorbed, emitted_ext


def compute_form_factors(
    ctx,
    mesh,
    rays_per_element: int,
    seed: int = 0,
    device_mesh: DeviceMesh | None = None,
    batch_rays: int = BATCH_RAYS,
    memory_check: str | None = None,
) -> FormFactors:
    """Trace *rays_per_element* rays from every element of *mesh* and assemble F (see module doc).

    *memory_check*: the request's description; then, after each group of batches, F's nonzeros so
    far are extrapolated to all elements and the pass is refused (RadiosityError) if F would not
    fit in host or device memory (``memory.check_request_fits``)."""
    K = int(rays_per_element)
    if K < 1:
        raise RadiosityError(f"rays per element must be >= 1 (got {rays_per_element})")
    N = mesh.n_elements
    if N * K >= 2**31:
        raise RadiosityError(
            f"{N} elements x {K} rays per element exceeds 2^31 rays (int32 counts and "
            f"indices): use fewer elements or rays per element"
        )
    strata = default_strata(K)
    per = max(1, batch_rays // K)
    nnz_rows, cols_l, counts_l, esc_l, abs_l, ext_l = [], [], [], [], [], []
    t_asm = 0.0
    t_start = time.perf_counter()
    batches = list(_batches(N, K, batch_rays))
    pooled_rows = _pooled.trace(ctx, mesh, K, strata, seed, per)  # several devices: over the pool
    if pooled_rows is None:  # one device: its mesh here (a pool's members hold their own)
        dm = device_mesh or DeviceMesh(ctx, mesh)
        queues = list(getattr(ctx, "queues", None) or [ctx.queue])
        # one output buffer per queue: on a split device the sub-devices trace batches side by side
        slots = dm.slots
        out_bufs = [cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 4 * per * K * slots) for _ in queues]
    else:
        queues = [None]  # the loop below runs no batch
        for r in pooled_rows:
            for lst, x in zip((nnz_rows, cols_l, counts_l, esc_l, abs_l, ext_l), r):
                lst.append(x)
        if memory_check is not None:
            nnz = sum(len(c) for c in cols_l)
            check_request_fits(
                ctx, memory_check, N, K, nnz=nnz, host_held=mesh.nbytes() + nnz * F_HOST_BYTES_PER_NONZERO
            )
        batches = []  # traced: the loop below is the one-device path
    for r0 in range(0, len(batches), len(queues)):
        group = batches[r0 : r0 + len(queues)]
        for (first, nb), q, ob in zip(group, queues, out_bufs):
            ctx.launch(
                "formfactor_trace",
                dm.k_trace,
                (padded(K), nb),
                (LOCAL_SIZE, 1),
                *dm.bvh.args,
                *dm.ff_args,
                dm.tri_element,
                dm.tri_element_back,
                np.int32(first),
                np.int32(K),
                np.int32(strata),
                np.uint32(seed & 0xFFFFFFFF),
                np.int32(nb),
                np.int32(slots),
                ob,
                queue=q,
                rays=nb * K,
            )
            q.flush()
        for (first, nb), q, ob in zip(group, queues, out_bufs):
            codes = np.empty((nb, K, slots), np.int32)
            cl.enqueue_copy(q, codes, ob)
            t1 = time.perf_counter()
            r = assemble(codes, first, N, mesh.emission)
            t_asm += time.perf_counter() - t1
            for lst, x in zip((nnz_rows, cols_l, counts_l, esc_l, abs_l, ext_l), r):
                lst.append(x)
        if memory_check is not None:
            done = group[-1][0] + group[-1][1]
            nnz_so_far = sum(len(c) for c in cols_l)
            check_request_fits(
                ctx,
                memory_check,
                N,
                K,
                nnz=int(nnz_so_far * N / max(done, 1)),
                host_held=mesh.nbytes() + nnz_so_far * F_HOST_BYTES_PER_NONZERO,
            )
    t_trace = time.perf_counter() - t_start - t_asm
    nnz_row = np.concatenate(nnz_rows)
    row_ptr = np.r_[0, np.cumsum(nnz_row)].astype(np.int32)
    cols = np.concatenate(cols_l).astype(np.int32)
    counts = np.concatenate(counts_l).astype(np.int32)
    F, counts = reciprocity_combined(row_ptr, cols, counts, K, mesh.area)
    return FormFactors(
        F=F,
        counts=counts,
        rays_per_element=K,
        escaped=np.concatenate(esc_l),
        absorbed=np.concatenate(abs_l),
        seed=int(seed),
        emitted_ext=np.concatenate(ext_l),
        seconds_trace=t_trace,
        seconds_assemble=t_asm,
    )


def reciprocity_combined(row_ptr, cols, counts, K, area, ratio=RECIPROCITY_RATIO):
    """F from the counts c_ij of K rays per element, with the small-next-to-large pairs combined
    from both directions (see the module doc). Returns ``(F, counts)`` where ``counts`` (int32,
    aligned with ``F.cols``) are row i's own counts, 0 at entries only the reciprocal direction saw.
    Cost: O(nnz) vector work plus O(m log nnz) for the m combined entries (no sort of F)."""
    n = len(row_ptr) - 1
    Kf = np.float64(K)
    a = np.asarray(area, np.float64)
    if n == 0 or len(cols) == 0 or not a.max() >= ratio * max(a.min(), 1e-300):
        return SparseRows(row_ptr, cols, (counts / Kf).astype(np.float32)), counts
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(row_ptr))
    cols64 = cols.astype(np.int64)
    ar, ac = a[rows], a[cols64]
    small = np.flatnonzero(ac >= ratio * ar)  # entries (j, i): small row j towards large i
    large = ar >= ratio * ac  # entries (i, j): large row i towards small j
    if len(small) == 0 and not large.any():
        return SparseRows(row_ptr, cols, (counts / Kf).astype(np.float32)), counts
    key = rows * n + cols64  # ascending (CSR rows, ascending columns)
    # entries (i, j) of large rows seen only by the small row j: insert them (count 0)
    rkey = cols64[small] * n + rows[small]
    pos = np.searchsorted(key, rkey)
    present = (pos < len(key)) & (key[np.minimum(pos, len(key) - 1)] == rkey)
    cnt = counts.astype(np.int64)
    r, c = rows, cols64
    if not present.all():
        miss = ~present
        order = np.argsort(rkey[miss], kind="stable")
        at = pos[miss][order]
        ins_r, ins_c = cols64[small][miss][order], rows[small][miss][order]
        r = np.insert(rows, at, ins_r)
        c = np.insert(cols64, at, ins_c)
        cnt = np.insert(cnt, at, 0)
        large = np.insert(large, at, True)  # a[i] >= ratio a[j] by the choice of (j, i)
    comb = np.flatnonzero(large)  # the combined entries (large i, small j)
    rc, cc = r[comb], c[comb]
    tkey = cc * n + rc  # (j, i) in the ORIGINAL counts (sorted keys, before insertion)
    p2 = np.searchsorted(key, tkey)
    p2c = np.minimum(p2, len(key) - 1)
    c_ji = np.where((p2 < len(key)) & (key[p2c] == tkey), counts[p2c], 0).astype(np.int64)
    arc, acc = a[rc], a[cc]
    wsum = arc + acc
    w = acc / wsum  # weight of each direction's counts / K
    vals = cnt / Kf
    vals_comb = w * (cnt[comb] + c_ji) / Kf
    # keep each touched row's measured sum: scale its other entries
    S = np.bincount(r, vals, n)
    t_old = np.bincount(rc, vals[comb], n)
    t_new = np.bincount(rc, vals_comb, n)
    rest_old, rest_new = S - t_old, S - t_new
    scale = np.where((rest_old > 0) & (rest_new >= 0), rest_new / np.where(rest_old > 0, rest_old, 1.0), 1.0)
    wd = scale[r]
    p_hit = vals.copy()
    vals = vals * wd
    vals[comb] = vals_comb
    wd[comb] = w
    p_hit[comb] = vals_comb
    other_var = np.zeros(len(r))
    p_ji = np.clip(arc * vals_comb / acc, 0.0, 1.0)  # the small row's hit probability (reciprocity)
    other_var[comb] = w * w * p_ji * (1.0 - p_ji) / Kf
    keep = (vals > 0) | (cnt > 0)
    if not keep.all():
        r, c, vals, wd, p_hit, other_var, cnt = (x[keep] for x in (r, c, vals, wd, p_hit, other_var, cnt))
    row_ptr2 = np.r_[0, np.cumsum(np.bincount(r, minlength=n))].astype(np.int32)
    est = EstimatorTerms(
        direct_weight=wd.astype(np.float32), hit_prob=p_hit.astype(np.float32), other_var=other_var
    )
    return SparseRows(row_ptr2, c.astype(np.int32), vals.astype(np.float32), estimator=est), cnt.astype(
        np.int32
    )


def generate_rays(
    ctx,
    mesh,
    rays_per_element: int,
    seed: int = 0,
    first_element: int = 0,
    n_elements=None,
    device_mesh: DeviceMesh | None = None,
):
    """The exact rays :func:`compute_form_factors` traces for elements [first, first+n):
    (org, dir) float32 (R, 3)."""
    K = int(rays_per_element)
    n = mesh.n_elements - first_element if n_elements is None else int(n_elements)
    dm = device_mesh or DeviceMesh(ctx, mesh)
    R = n * K
    ob = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 16 * R)
    db = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 16 * R)
    ctx.launch(
        "formfactor_rays",
        dm.k_rays,
        (padded(K), n),
        (LOCAL_SIZE, 1),
        *dm.origin_args,
        np.int32(first_element),
        np.int32(K),
        np.int32(default_strata(K)),
        np.uint32(seed & 0xFFFFFFFF),
        np.int32(n),
        ob,
        db,
    )
    org = np.empty((R, 4), np.float32)
    dr = np.empty((R, 4), np.float32)
    cl.enqueue_copy(ctx.queue, org, ob)
    cl.enqueue_copy(ctx.queue, dr, db)
    return org[:, :3].copy(), dr[:, :3].copy()

"""Radiosity solvers over a sparse form-factor matrix: Jacobi on the device, Southwell shooting.

Why: the radiosity system B = E + rho * (F B) (RGB, per element) is solved two ways.
- :func:`jacobi` sweeps on the device (``kernels/solve.cl``), float32, fixed-order row sums
  (bit-reproducible), and stops on the a-posteriori bound
  ``||B_k - B*|| <= q/(1-q) ||B_k - B_{k-1}||`` in the max norm, with ``q = max rho``
  (``||rho F||_inf <= q`` because every row of F sums to at most 1; where a row combined by
  reciprocity sums to more, q = max_i rho_i * rowsum_i). It keeps the residual of
  every sweep and warns when it reaches the iteration cap.
- :func:`shooting` is progressive refinement in Southwell order (always shoot the element with
  the most unshot power), on the host: shooting element i spreads its unshot power
  ``A_i dB_i`` over its own row of F (the rays that left i), which conserves energy exactly
  even though a Monte Carlo F is only approximately reciprocal. It stops when the fraction of
  energy distributed ``1 - (unshot power)/(emitted power)`` reaches *fraction* (the seed used 80%),
  then adds the ambient term for what is left (Cohen et al. 1988):
  ``B += rho * R * sum(A dB)/sum(A)`` with ``R = 1/(1 - area-weighted mean rho)``.

Reflectance >= 1 in any channel is rejected (the iteration would not converge).
"""
from __future__ import annotations

import dataclasses
import logging
import time
import warnings

import numpy as np
import pyopencl as cl

from ..errors import RadiosityError

log = logging.getLogger(__name__)

DEFAULT_TOLERANCE = 1e-4
DEFAULT_MAX_ITERATIONS = 20000
DEFAULT_SHOOT_FRACTION = 0.8


@dataclasses.dataclass
class EstimatorTerms:
    """How the Monte Carlo estimate of each entry of F was made (``formfactors.reciprocity_combined``):
    ``F_ij = direct_weight_ij * c_ij / K + (a term from row j's rays)``, where c_ij counts row i's
    K rays that hit j with probability ``hit_prob_ij``, and the other row's term has variance
    ``other_var_ij``. Aligned with ``SparseRows.cols``."""
    direct_weight: np.ndarray   # float32 (nnz,)
    hit_prob: np.ndarray        # float32 (nnz,)
    other_var: np.ndarray       # float64 (nnz,)


@dataclasses.dataclass
class SparseRows:
    """A row-compressed matrix (CSR): row i's entries are ``vals[row_ptr[i]:row_ptr[i+1]]`` at
    columns ``cols[...]`` (ascending)."""
    row_ptr: np.ndarray   # int32 (n+1,)
    cols: np.ndarray      # int32 (nnz,)
    vals: np.ndarray      # float32 (nnz,)
    estimator: EstimatorTerms | None = None   # None: F_ij = c_ij / K from row i's own rays only

    @property
    def n(self) -> int:
        return len(self.row_ptr) - 1

    @property
    def nnz(self) -> int:
        return int(self.row_ptr[-1])

    def nbytes(self) -> int:
        return int(self.row_ptr.nbytes + self.cols.nbytes + self.vals.nbytes)

    def to_dense(self, dtype=np.float64) -> np.ndarray:
        out = np.zeros((self.n, self.n), dtype)
        rows = np.repeat(np.arange(self.n), np.diff(self.row_ptr))
        out[rows, self.cols] = self.vals
        return out

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """float64 host product (tests, shooting)."""
        rows = np.repeat(np.arange(self.n), np.diff(self.row_ptr))
        prod = self.vals.astype(np.float64)[:, None] * np.asarray(x, np.float64)[self.cols]
        out = np.zeros((self.n,) + prod.shape[1:])
        np.add.at(out, rows, prod)
        return out

    @classmethod
    def from_dense(cls, F) -> "SparseRows":
        F = np.asarray(F)
        r, c = np.nonzero(F)
        row_ptr = np.r_[0, np.cumsum(np.bincount(r, minlength=F.shape[0]))].astype(np.int32)
        return cls(row_ptr, c.astype(np.int32), F[r, c].astype(np.float32))


def check_reflectance(rho, what="element"):
    """Reject rho >= 1 (or negative, or not finite) in any channel with a clear message."""
    rho = np.asarray(rho)
    bad = ~np.isfinite(rho) | (rho >= 1.0) | (rho < 0.0)
    if np.any(bad):
        i = int(np.flatnonzero(bad.any(axis=1) if rho.ndim == 2 else bad)[0])
        raise RadiosityError(f"{what} {i}: diffuse reflectance {np.asarray(rho[i]).tolist()} must be in [0, 1) in "
                             f"every channel (rho >= 1 makes the radiosity iteration diverge)")


#: fixed work-group size: PoCL compiles a work-group function per local size, so a size picked per
#: launch (per element count) would recompile for every new N. It is also the number of rows whose
#: segments of one column block lie together in :class:`BlockedRows` (the kernels' barrier groups).
LOCAL_SIZE = 128
#: columns per block of :class:`BlockedRows`: 2048 float4 = 32 KiB of X, the L1 of one core here
BLOCK_COLUMNS = 2048


def _padded(n):
    return max(LOCAL_SIZE, ((n + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE)


def _rgb4(a):
    a = np.asarray(a, np.float32)
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out


def _segment_starts(cnt, n, nb, G):
    """Where each (row, block) segment of :class:`BlockedRows` starts, given its entry count: padded
    to a multiple of 8, stored in the order (group of G rows, block, row)."""
    pcnt = (np.asarray(cnt, np.int64) + 7) // 8 * 8
    seg_id = np.arange(n * nb, dtype=np.int64)
    seg_row = seg_id // nb
    order = np.lexsort((seg_row, seg_id % nb, seg_row // G))
    start_sorted = np.r_[0, np.cumsum(pcnt[order])]
    start = np.empty(n * nb, np.int64)
    start[order] = start_sorted[:-1]
    return start, pcnt, order, int(start_sorted[-1])


@dataclasses.dataclass
class BlockedRows:
    """F laid out for ``kernels/solve.cl``: row i cut at every BLOCK_COLUMNS columns into segments
    (entries in CSR order), each padded with zero values to a multiple of 8 (a padding entry repeats
    the segment's first column, so it reads only what the row reads anyway), stored in the order
    (group of LOCAL_SIZE rows, block, row). ``seg[i, b] = [start, end)`` of row i's segment b."""
    seg: np.ndarray       # int32 (n, blocks, 2)
    cols: np.ndarray      # int32 (padded entries,)
    vals: np.ndarray      # float32 (padded entries,)
    blocks: int

    @classmethod
    def from_rows(cls, F: "SparseRows", block_columns: int = None, group_rows: int = None) -> "BlockedRows":
        W = int(block_columns or BLOCK_COLUMNS)
        G = int(group_rows or LOCAL_SIZE)
        n, nnz = F.n, F.nnz
        nb = max(1, -(-n // W))
        ktype = np.int32 if n * nb < 2 ** 31 else np.int64
        # (int32 throughout and in place: fresh memory is slow to touch here, and int64 // is slow)
        key = np.repeat(np.arange(n, dtype=ktype) * nb, np.diff(F.row_ptr))
        key += (F.cols >> (W.bit_length() - 1)) if W & (W - 1) == 0 else F.cols // W
        cnt = np.bincount(key, minlength=n * nb)           # entries per segment (CSR order = segment order)
        start, pcnt, order, total = _segment_starts(cnt, n, nb, G)
        first_of_seg = np.r_[0, np.cumsum(cnt)][:-1]        # CSR index of each segment's first entry
        # padding first (stored segments lie back to back): each entry its segment's first column
        first_col = np.asarray(F.cols if nnz else np.zeros(1, np.int32), np.int32)[np.minimum(first_of_seg, max(nnz - 1, 0))]
        out_cols = np.repeat(first_col[order], pcnt[order]) if total else np.zeros(1, np.int32)
        out_vals = np.zeros(max(total, 1), np.float32)
        if nnz:
            ptype = np.int32 if total < 2 ** 31 else np.int64
            pos = np.repeat((start - first_of_seg).astype(ptype), cnt)
            pos += np.arange(nnz, dtype=ptype)
            out_cols[pos] = F.cols
            out_vals[pos] = F.vals
        seg = np.stack([start, start + pcnt], 1).astype(np.int32).reshape(n, nb, 2)
        return cls(seg, out_cols, out_vals, nb)


class DeviceMatrix:
    """F uploaded once to the device (as :class:`BlockedRows`), for repeated sweeps and gathers."""

    def __init__(self, ctx, F: SparseRows):
        self.ctx, self.F = ctx, F
        mf = cl.mem_flags
        c = ctx.cl
        self.n = F.n
        W, G = BLOCK_COLUMNS, LOCAL_SIZE
        n, nnz = F.n, F.nnz
        nb = max(1, -(-n // W))
        self.blocks = np.int32(nb)
        self.program = ctx.program("solve.cl")
        # the layout is built on the device from CSR (host BlockedRows.from_rows takes ~0.3 s at 10 M entries)
        ro = mf.READ_ONLY | mf.COPY_HOST_PTR
        row_ptr = cl.Buffer(c, ro, hostbuf=np.ascontiguousarray(F.row_ptr, np.int32))
        csr_cols = cl.Buffer(c, ro, hostbuf=np.ascontiguousarray(F.cols if nnz else np.zeros(1, np.int32), np.int32))
        csr_vals = cl.Buffer(c, ro, hostbuf=np.ascontiguousarray(F.vals if nnz else np.zeros(1, np.float32), np.float32))
        segs = n * nb
        count = np.zeros(max(segs, 1), np.int32)
        gsize = (max(segs, 1) + 63) // 64 * 64
        if segs:
            count_buf = cl.Buffer(c, mf.WRITE_ONLY, 4 * segs)
            ctx.launch("blocked_counts", cl.Kernel(self.program, "blocked_counts"), (gsize,), (64,),
                       row_ptr, csr_cols, count_buf, np.int32(n), np.int32(nb), np.int32(W))
            cl.enqueue_copy(ctx.queue, count, count_buf)
        start, pcnt, _, total = _segment_starts(count[:segs], n, nb, G)
        seg = np.stack([start, start + pcnt], 1).astype(np.int32) if segs else np.zeros((1, 2), np.int32)
        self.padded_entries = total
        self.seg = cl.Buffer(c, ro, hostbuf=np.ascontiguousarray(seg))
        self.cols = cl.Buffer(c, mf.READ_WRITE, 4 * max(total, 1))
        self.vals = cl.Buffer(c, mf.READ_WRITE, 4 * max(total, 1))
        if segs:
            ctx.launch("blocked_fill", cl.Kernel(self.program, "blocked_fill"), (gsize,), (64,),
                       row_ptr, csr_cols, csr_vals, self.seg, self.cols, self.vals, np.int32(n), np.int32(nb),
                       np.int32(W))
        ctx.finish()
        self._seg_bytes = seg.nbytes
        self.k_gather = cl.Kernel(self.program, "csr_gather_rgb")
        self.k_jacobi = cl.Kernel(self.program, "jacobi_step_rgb")

    def nbytes(self) -> int:
        """Bytes of F on the device (padded entries and segment table)."""
        return int(self._seg_bytes + 8 * max(self.padded_entries, 1))

    def layout(self) -> "BlockedRows":
        """The device layout, read back (tests)."""
        n, nb, t = self.n, int(self.blocks), max(self.padded_entries, 1)
        seg = np.empty((max(n * nb, 1), 2), np.int32)
        cols, vals = np.empty(t, np.int32), np.empty(t, np.float32)
        for host, dev in ((seg, self.seg), (cols, self.cols), (vals, self.vals)):
            cl.enqueue_copy(self.ctx.queue, host, dev)
        return BlockedRows(seg[:n * nb].reshape(n, nb, 2), cols, vals, nb)

    def buffer(self, rgb=None):
        mf = cl.mem_flags
        if rgb is None:
            return cl.Buffer(self.ctx.cl, mf.READ_WRITE, max(16 * self.n, 16))
        return cl.Buffer(self.ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=_rgb4(rgb))

    def gather(self, X) -> np.ndarray:
        """F X on the device (float32, fixed order)."""
        xb = self.buffer(X)
        yb = self.buffer()
        self.ctx.launch("csr_gather_rgb", self.k_gather, (_padded(self.n),), (LOCAL_SIZE,),
                        self.seg, self.cols, self.vals, xb, yb, np.int32(self.n), self.blocks)
        out = np.empty((self.n, 4), np.float32)
        cl.enqueue_copy(self.ctx.queue, out, yb)
        return out[:, :3].copy()


def jacobi(ctx, F: SparseRows, E, rho, tol: float = DEFAULT_TOLERANCE,
           max_iterations: int = DEFAULT_MAX_ITERATIONS, device_matrix: DeviceMatrix | None = None):
    """Solve B = E + rho * (F B) by Jacobi sweeps on the device from B_0 = E.

    Stops at the first k with ``q/(1-q) * ||B_k - B_{k-1}||_inf <= tol * ||B_k||_inf``
    (q = max rho): then the relative max-norm error against the exact solution of this F is
    at most *tol* (up to float32 rounding). Returns ``(B float32 (N,3), info)`` where info has
    ``iterations``, ``residuals`` (``||B_k - B_{k-1}||_inf`` per sweep), ``error_bound``,
    ``converged``, ``seconds``.
    """
    E = np.asarray(E, np.float32)
    rho = np.asarray(rho, np.float32)
    check_reflectance(rho)
    if not np.all(np.isfinite(E)) or np.any(E < 0):
        raise RadiosityError("emission must be finite and >= 0 in every element")
    n = len(E)
    # q bounds ||rho F||_inf: max rho when every row of F sums to <= 1 (rays counted once); rows
    # combined by reciprocity (formfactors) may exceed 1 by noise, then max_i rho_i * rowsum_i
    rowsum = np.bincount(np.repeat(np.arange(F.n), np.diff(F.row_ptr)), F.vals.astype(np.float64), F.n)
    q = float(rho.max()) if n else 0.0
    if n:
        q = max(q, float((rho.max(axis=1) * rowsum).max()))
    if q >= 1.0:
        raise RadiosityError(f"the radiosity iteration cannot converge: max_i rho_i * (row sum of F)_i = {q:.6g} >= 1")
    dm = device_matrix or DeviceMatrix(ctx, F)
    eb, rb = dm.buffer(E), dm.buffer(rho)
    b_in, b_out = dm.buffer(E), dm.buffer()
    change_buf = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, max(8 * n, 8))
    change = np.empty((n, 2), np.float32)
    residuals = []
    factor = q / (1.0 - q)
    converged = False
    bound = float("inf")
    t0 = time.perf_counter()
    it = 0
    for it in range(1, max_iterations + 1):
        ctx.launch("jacobi_step_rgb", dm.k_jacobi, (_padded(n),), (LOCAL_SIZE,),
                   dm.seg, dm.cols, dm.vals, eb, rb, b_in, b_out, change_buf, np.int32(n), dm.blocks)
        cl.enqueue_copy(ctx.queue, change, change_buf)
        d = float(change[:, 0].max()) if n else 0.0
        bmax = float(change[:, 1].max()) if n else 0.0
        if not (np.isfinite(d) and np.isfinite(bmax)):
            raise RadiosityError(f"Jacobi iteration produced a non-finite radiosity at sweep {it}")
        residuals.append(d)
        b_in, b_out = b_out, b_in
        bound = factor * d
        if bound <= tol * bmax or d == 0.0:
            converged = True
            break
    seconds = time.perf_counter() - t0
    B = np.empty((n, 4), np.float32)
    cl.enqueue_copy(ctx.queue, B, b_in)
    if not converged:
        msg = (f"Jacobi stopped at the iteration cap ({max_iterations}) with error bound {bound:.3g} "
               f"> tol {tol:g} x max B (max rho = {q:.4g})")
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        log.warning(msg)
    info = dict(iterations=it, residuals=residuals, error_bound=bound,
                relative_error_bound=bound / max(float(np.abs(B[:, :3]).max()) if n else 1.0, 1e-300),
                converged=converged, seconds=seconds, q=q)
    return B[:, :3].copy(), info


def shooting(F: SparseRows, E, rho, area, fraction: float = DEFAULT_SHOOT_FRACTION,
             max_shots: int | None = None, ambient: bool = True):
    """Progressive refinement (Southwell order) on the host; see the module docstring.

    Returns ``(B float32 (N,3), info)``; info has ``shots``, ``distributed`` (fraction of
    energy distributed at the stop), ``ambient`` (the RGB ambient exitance added, times rho),
    ``unshot_power``, ``residuals`` (unshot power fraction after each shot), ``seconds``.
    """
    E = np.asarray(E, np.float64)
    rho = np.asarray(rho, np.float64)
    check_reflectance(rho)
    area = np.asarray(area, np.float64)
    n = len(E)
    if not 0.0 < fraction <= 1.0:
        raise RadiosityError(f"shooting fraction must be in (0, 1] (got {fraction})")
    B = E.copy()
    dB = E.copy()
    emitted = float((area[:, None] * E).sum())
    t0 = time.perf_counter()
    shots = 0
    residuals = []
    if max_shots is None:
        max_shots = max(100 * n, 10000)
    row_ptr, cols, vals = F.row_ptr, F.cols, F.vals.astype(np.float64)
    power = area * dB.sum(1)
    unshot = float(power.sum())
    distributed = 1.0 if emitted <= 0 else 1.0 - unshot / emitted
    while emitted > 0 and distributed < fraction and shots < max_shots:
        i = int(np.argmax(power))
        if power[i] <= 0:
            break
        s, e = row_ptr[i], row_ptr[i + 1]
        j = cols[s:e]
        # power landing on j: A_i dB_i F_ij; its radiosity grows by rho_j * that / A_j
        inc = (area[i] * vals[s:e] / area[j])[:, None] * dB[i][None, :] * rho[j]
        shot = dB[i].copy()
        dB[i] = 0.0
        B[j] += inc                                 # columns of a row are unique
        dB[j] += inc
        power[i] = 0.0
        power[j] = area[j] * dB[j].sum(1)
        unshot += float(area[j] @ inc.sum(1)) - area[i] * float(shot.sum())
        shots += 1
        distributed = 1.0 - unshot / emitted
        residuals.append(1.0 - distributed)
        if shots % 4096 == 0:                      # re-sum to keep the running total honest
            unshot = float(power.sum())
    unshot_rgb = (area[:, None] * dB).sum(0)
    amb = np.zeros(3)
    if ambient and area.sum() > 0:
        rho_avg = (area[:, None] * rho).sum(0) / area.sum()
        amb = unshot_rgb / area.sum() / (1.0 - rho_avg)
        B = B + rho * amb[None, :]
    info = dict(shots=shots, distributed=distributed, ambient=amb.tolist(), unshot_power=unshot_rgb.tolist(),
                residuals=residuals, seconds=time.perf_counter() - t0,
                converged=distributed >= fraction or emitted <= 0)
    if not info["converged"]:
        msg = f"shooting stopped at {shots} shots having distributed {distributed:.3%} < {fraction:.0%}"
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        log.warning(msg)
    return B.astype(np.float32), info

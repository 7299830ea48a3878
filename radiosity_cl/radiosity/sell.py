"""F laid out for the device's sweeps (``kernels/solve.cl``): the SELL plan and its device build.

Why: a Jacobi sweep is a sparse gather, and on PoCL/CPU its speed is that of F's layout (see the
header of ``kernels/solve.cl``). F is cut into column blocks (the block of X being gathered stays
in L1 while F streams past) and, per block, into chunks of 8 rows stored interleaved, the rows
sorted by length inside windows so that a chunk's rows are about equally long, following
SELL-C-sigma (Kreutzer et al. 2014). The entries of each row's two value classes, most of a Monte
Carlo F's c/K entries, are stored as columns only and summed without a multiply per entry.
:class:`DeviceMatrix` builds the layout on the device from CSR (``row_segments``, then
:func:`sell_plan` on the host from the segment counts, then ``sell_fill``) and runs the gathers
and sweeps over it; :meth:`SellRows.from_rows` is its host reference.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pyopencl as cl

from ..device.launch import LOCAL_SIZE, padded
from ..errors import RadiosityError
from .sparse import SparseRows

#: columns per block of :class:`SellRows`: 1024 packed RGB elements = 12.8 KiB of X, which stays in a
#: 32 KiB L1 while F streams past (measured best of 512..2048 here, benchmarks/README.md)
BLOCK_COLUMNS = 1024
#: at most this many column blocks (beyond 16k elements the blocks widen): bounds the partial sums
#: to MAX_BLOCKS packed RGB sums (12 bytes) per element
MAX_BLOCKS = 16
#: rows per chunk (one work-item, one accumulator per row; the kernel is written for 8)
CHUNK_ROWS = 8
#: rows are sorted by segment length inside windows of this many rows before they are cut into
#: chunks (SELL-C-sigma's sigma): padding each of a chunk's three segments to its longest row there
#: then costs 11% of the stored columns (Cornell box, 16k elements; 5-16% from 4k to 90k)
SORT_WINDOW = 1024


def _rgb4(a):
    a = np.asarray(a, np.float32)
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a[:, :3]
    return out


def block_geometry(n: int, block_columns: int | None = None):
    """(blocks, width) of the column blocks for n elements: about *block_columns* wide, at most
    MAX_BLOCKS of them, and width + 1 a multiple of 5 (each block of the packed X then starts a
    64-byte line with its zero slot, :func:`x_offsets`)."""
    W = int(block_columns or BLOCK_COLUMNS)
    nb = max(1, min(-(-n // W), MAX_BLOCKS))
    W = -(-(max(1, -(-n // nb)) + 1) // 5) * 5 - 1
    nb = max(1, -(-n // W))
    if nb * block_bytes(W) > 2**32:
        raise RadiosityError(
            f"{n} elements in column blocks of {W}: the packed X would exceed the 4 GiB of the "
            f"kernels' uint32 byte offsets"
        )
    return nb, W


def block_bytes(width: int) -> int:
    """Bytes of one column block of the packed X: width elements + the zero slot, 5 per line."""
    return (int(width) + 1) // 5 * 64


def column_dtype(width: int):
    """How F's columns are stored: byte offsets from their block's start, 16 bits while a block
    spans at most 64 KiB (up to 5119 columns; wider blocks, beyond MAX_BLOCKS * 5119 elements, store
    32-bit columns: RCL_WIDE_COLUMNS)."""
    return np.uint16 if block_bytes(width) <= 1 << 16 else np.uint32


def layout_defines(width: int) -> dict:
    """The ``kernels/solve.cl`` variant for blocks of *width* columns (the one place that chooses it)."""
    return {} if column_dtype(width) == np.uint16 else {"RCL_WIDE_COLUMNS": "1"}


def column_offsets(cols, width: int) -> np.ndarray:
    """Byte offset of element c from the start of its block in the packed X (slot 0 of a block is
    its zero; element b * width + s is in slot s + 1), as ``kernels/solve.cl: column_in_block``."""
    s = np.asarray(cols, np.int64) % int(width) + 1
    return ((s // 5) * 64 + (s % 5) * 12).astype(np.uint32)


def x_offsets(cols, width: int) -> np.ndarray:
    """Byte offset of element c in the packed X (12 bytes per element, 5 per 64-byte line, blocks
    of :func:`block_bytes`), as ``kernels/solve.cl: x_offset``."""
    c = np.asarray(cols, np.int64)
    return ((c // int(width)) * block_bytes(width) + column_offsets(c, width)).astype(np.uint32)


def packed_x_floats(n: int, width: int) -> int:
    """Floats of a packed X for n elements in blocks of *width* (with every block's zero slot)."""
    return max(1, -(-int(n) // int(width))) * block_bytes(width) // 4


def pack_x(X, width: int) -> np.ndarray:
    """(n, 3+) float array packed as ``kernels/solve.cl`` gathers it."""
    X = np.asarray(X, np.float32)
    out = np.zeros(packed_x_floats(len(X), width), np.float32)
    idx = (x_offsets(np.arange(len(X)), width) // 4)[:, None] + np.arange(3)[None, :]
    out[idx] = X[:, :3]
    return out


def partial_floats(n: int, blocks: int) -> int:
    """Floats of the partial sums P: packed RGB per (block, row) and the spare slot (blocks * n,
    written by the rows that pad a block's last chunk, never read; it also holds the 4th lane of the
    last real partial's unaligned 16-byte read)."""
    return 3 * (int(n) * int(blocks) + 1)


#: consecutive rows (in the window's order) re-sorted by their length outside class 0, inside
#: each window: a chunk's rows then have about equally long class 1 and valued segments too
#: (padding 11% of F instead of 17% on the Cornell box)
SORT_GROUP = 32
#: value classes per row (``kernels/solve.cl: row_segments``; the kernels are written for 2)
VALUE_CLASSES = 2


def row_classes(F: SparseRows) -> np.ndarray:
    """(n, 2) float32: each row's smallest value and its second smallest, each NaN unless at least
    two of the row's entries have it (host reference of ``solve.cl: row_segments``; -0.0 counts as
    +0.0). Entries with a class value are stored as columns only (:class:`SellRows`)."""
    n = F.n
    out = np.full((n, VALUE_CLASSES), np.nan, np.float32)
    if F.nnz == 0:
        return out
    rows = F.entry_rows()
    v = np.asarray(F.vals, np.float32) + np.float32(0)  # -0.0 -> +0.0, as on the device
    nonempty = np.flatnonzero(np.diff(F.row_ptr) > 0)
    starts = F.row_ptr[nonempty]
    left = np.ones(len(v), bool)
    for c in range(VALUE_CLASSES):
        cand = np.where(left, v, np.float32(np.inf))
        q = np.full(n, np.inf, np.float32)
        q[nonempty] = np.minimum.reduceat(cand, starts)
        hit = left & (v == q[rows])
        count = np.bincount(rows[hit], minlength=n)
        out[:, c] = np.where(count >= 2, q, np.nan)
        left &= v > q[rows]
    return out


def entry_segments(F: SparseRows, classes) -> np.ndarray:
    """Segment of each entry: 0 or 1 (it has its row's class value) or 2 (valued), as
    ``solve.cl: entry_segment``."""
    rows = F.entry_rows()
    v = np.asarray(F.vals, np.float32)
    return np.where(v == classes[rows, 0], 0, np.where(v == classes[rows, 1], 1, 2)).astype(np.int64)


@dataclasses.dataclass
class SellPlan:
    """Where every (row, block) segment of F goes in :class:`SellRows`: entry k of row i's segment
    s (0, 1: value classes; 2: valued) in block b is stored at ``slot[i, b, s] + 8 k``, a valued
    entry's value at ``vslot[i, b] + 8 k``."""

    chunk: np.ndarray  # int32 (chunks, 4): class 0, class 1, valued starts and end of each chunk's entries
    chunk_vals: np.ndarray  # int32 (chunks,): start of each chunk's valued values
    chunk_rows: np.ndarray  # int32 (chunks, 8): P index of each chunk row (b * n + i; spare: blocks * n)
    slot: np.ndarray  # int32 (n, blocks, 3)
    vslot: np.ndarray  # int32 (n, blocks)
    entries: int  # stored columns (with padding)
    val_entries: int  # stored values (the valued segments, with padding)


def sell_plan(count, window: int | None = None, group: int | None = None) -> SellPlan:
    """Plan the chunks from the segment lengths ``count[i, b, s]`` (entries of row i in block b in
    segment s): per block (blocks in order), rows sorted by descending length inside windows of
    *window* rows, then inside consecutive groups of *group* rows of a window (in that order) by
    descending length outside class 0 (both stable: ties keep the order), cut into chunks of 8,
    each segment of a chunk padded to its longest row there."""
    count = np.asarray(count, np.int64)
    n, nb = count.shape[:2]
    S = int(window or SORT_WINDOW)
    G = max(1, min(int(group or SORT_GROUP), S))
    C = CHUNK_ROWS
    npad = -(-n // C) * C
    if n == 0 or nb == 0:
        return SellPlan(
            np.zeros((0, 4), np.int32),
            np.zeros(0, np.int32),
            np.zeros((0, C), np.int32),
            np.zeros((n, nb, 3), np.int32),
            np.zeros((n, nb), np.int32),
            0,
            0,
        )
    # all blocks at once: (block, row) arrays, rows n.. padding the last chunk of each block
    L = np.zeros((nb, npad, 3), np.int64)
    L[:, :n] = count.transpose(1, 0, 2)
    rows = np.arange(npad)
    p = rows[None, :]
    # stable sorts (ties keep the order) on one int64 key each, per block: (window, descending
    # length), then (window, group, descending length outside class 0)
    total = L.sum(2)
    top = int(total.max(initial=0)) + 1
    order = np.argsort((rows // S)[None, :] * top + (top - 1 - total), axis=1, kind="stable")
    outside = np.take_along_axis(L[:, :, 1:].sum(2), order, 1)
    top = int(outside.max(initial=0)) + 1
    group_key = (p // S) * -(-S // G) + (p % S) // G
    order = np.take_along_axis(
        order, np.argsort(group_key * top + (top - 1 - outside), axis=1, kind="stable"), 1
    )
    Ls = np.take_along_axis(L, order[:, :, None], 1)  # (nb, npad, 3), sorted rows
    seg = Ls.reshape(nb, npad // C, C, 3).max(axis=2).reshape(-1, 3) * C  # (chunks, 3): block-major
    start = np.r_[0, np.cumsum(seg.sum(1))][:-1]
    bounds = start[:, None] + np.c_[np.zeros(len(seg), np.int64), np.cumsum(seg, 1)]  # (chunks, 4)
    vstart = np.r_[0, np.cumsum(seg[:, 2])][:-1]
    pos, vpos = int(seg.sum()), int(seg[:, 2].sum())
    if pos >= 2**31 or n * nb + 1 >= 2**31:
        raise RadiosityError(
            f"form-factor matrix too large for the device layout ({n} elements, {pos} stored "
            f"entries: int32 entry and partial indices)"
        )
    r_sorted = order.reshape(-1, C)  # (chunks, 8) row of each lane
    blk = np.repeat(np.arange(nb), npad // C)
    chunk_rows = np.where(r_sorted < n, blk[:, None] * n + r_sorted, nb * n)
    real = r_sorted < n
    lane = np.arange(C)[None, :]
    ri, bi = r_sorted[real], np.broadcast_to(blk[:, None], r_sorted.shape)[real]
    slot = np.zeros((n, nb, 3), np.int64)
    for sg in range(3):
        slot[ri, bi, sg] = (bounds[:, sg, None] + lane)[real]
    vslot = np.zeros((n, nb), np.int64)
    vslot[ri, bi] = (vstart[:, None] + lane)[real]
    return SellPlan(
        bounds.astype(np.int32),
        vstart.astype(np.int32),
        chunk_rows.astype(np.int32),
        slot.astype(np.int32),
        vslot.astype(np.int32),
        pos,
        vpos,
    )


def segment_counts(F: SparseRows, nb: int, width: int, classes=None) -> np.ndarray:
    """(n, nb, 3): entries of row i in column block b in segment s (host reference of
    ``solve.cl: row_segments``)."""
    classes = row_classes(F) if classes is None else classes
    rows = F.entry_rows()
    key = (rows * nb + F.cols // width) * 3 + entry_segments(F, classes)
    return np.bincount(key, minlength=F.n * nb * 3).reshape(F.n, nb, 3)


def chunk_scales(chunk_rows, classes, n: int, blocks: int) -> np.ndarray:
    """float32 (chunks, 2, 8): the class values of each chunk's rows, 0 where a row has no such
    class (NaN in *classes*) or pads the chunk (its class segments are then padding only: 0 * 0)."""
    cr = np.asarray(chunk_rows, np.int64)
    q = np.zeros(cr.shape + (VALUE_CLASSES,), np.float32)
    real = cr < int(blocks) * n
    if n and real.any():
        q[real] = np.asarray(classes, np.float32)[cr[real] % n]
    q = np.where(np.isfinite(q), q, np.float32(0))
    return np.ascontiguousarray(np.transpose(q, (0, 2, 1)), np.float32)


@dataclasses.dataclass
class SellRows:
    """F laid out for ``kernels/solve.cl`` (see its header): column blocks of *width* columns; per
    block, chunks of 8 rows whose entries are stored interleaved (entry k of the 8 rows together) in
    three segments: the entries with their row's first and second class value (columns only, the
    value in ``chunk_scale``) and the rest (valued: columns, and values in ``vals``), each padded
    to the chunk's longest row there with offset 0 (the block's zero slot; value 0). ``cols`` are
    byte offsets from the block's start in the packed X (:func:`column_offsets`),
    :func:`column_dtype` wide. Each block has the same number of chunks (``chunks_per_block``: n rows
    padded to 8)."""

    chunk: np.ndarray  # int32 (chunks, 4)
    chunk_vals: np.ndarray  # int32 (chunks,)
    chunk_rows: np.ndarray  # int32 (chunks, 8)
    chunk_scale: np.ndarray  # float32 (chunks, 2, 8)
    cols: np.ndarray  # uint16 or uint32 (entries,)
    vals: np.ndarray  # float32 (val_entries,)
    blocks: int
    width: int

    @classmethod
    def from_rows(
        cls, F: SparseRows, block_columns: int | None = None, window: int | None = None
    ) -> SellRows:
        """The host reference of the layout :class:`DeviceMatrix` builds on the device."""
        nb, W = block_geometry(F.n, block_columns)
        classes = row_classes(F)
        plan = sell_plan(segment_counts(F, nb, W, classes), window)
        cols = np.zeros(max(plan.entries, 1), column_dtype(W))
        vals = np.zeros(max(plan.val_entries, 1), np.float32)
        if F.nnz:
            rows = F.entry_rows()
            blk = F.cols.astype(np.int64) // W
            kind = entry_segments(F, classes)
            # rank of each entry inside its (row, block, segment): CSR order within each
            key = (rows * nb + blk) * 3 + kind
            order = np.lexsort((np.arange(F.nnz), key))
            ks = key[order]
            first = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
            rank = np.empty(F.nnz, np.int64)
            rank[order] = np.arange(F.nnz) - np.repeat(first, np.diff(np.r_[first, F.nnz]))
            dst = plan.slot[rows, blk, kind].astype(np.int64) + 8 * rank
            cols[dst] = column_offsets(F.cols, W)
            v = kind == 2
            vals[plan.vslot[rows[v], blk[v]].astype(np.int64) + 8 * rank[v]] = F.vals[v]
        return cls(
            plan.chunk,
            plan.chunk_vals,
            plan.chunk_rows,
            chunk_scales(plan.chunk_rows, classes, F.n, nb),
            cols,
            vals,
            nb,
            W,
        )


def device_limits(ctx):
    """(global memory, largest single buffer) in bytes: the smallest over the context's devices."""
    devs = list(ctx.cl.devices)
    return min(int(d.global_mem_size) for d in devs), min(int(d.max_mem_alloc_size) for d in devs)


def _check_layout_fits(ctx, n: int, buffers: dict):
    """Refuse (RadiosityError) a planned layout whose build the device cannot hold: *buffers* are
    the layout's buffers (checked before they are allocated) and the build's others alive with
    them (the CSR staged, the slots: already allocated, counted in the total). memory.check_request_fits
    bounds a Monte Carlo F up front; this checks any F (padding depends on how a matrix's row lengths
    and value classes vary). The solver's vectors, allocated later, are not included."""
    total_limit, alloc_limit = device_limits(ctx)
    for what, size in buffers.items():
        if size > alloc_limit:
            raise RadiosityError(
                f"form-factor matrix ({n} elements): the device layout's {what} need "
                f"{size / 2**20:.1f} MiB in one buffer, more than the device's largest "
                f"buffer ({alloc_limit / 2**20:.1f} MiB)"
            )
    if sum(buffers.values()) > total_limit:
        raise RadiosityError(
            f"form-factor matrix ({n} elements): the device layout needs "
            f"{sum(buffers.values()) / 2**20:.1f} MiB, more than the device's memory "
            f"({total_limit / 2**20:.1f} MiB)"
        )


class DeviceMatrix:
    """F uploaded once to the device (as :class:`SellRows`, built there from CSR), for repeated
    sweeps and gathers."""

    def __init__(self, ctx, F: SparseRows, block_columns: int | None = None, window: int | None = None):
        F.check()
        self.ctx, self.F = ctx, F
        mf = cl.mem_flags
        c = ctx.cl
        n, nnz = F.n, F.nnz
        self.n = n
        nb, W = block_geometry(n, block_columns)
        self.blocks, self.width = np.int32(nb), int(W)
        self.program = ctx.program("solve.cl", defines=layout_defines(W))
        self.column_dtype = column_dtype(W)
        ro = mf.READ_ONLY | mf.COPY_HOST_PTR
        segs = n * nb
        classes = np.full((n, VALUE_CLASSES), np.nan, np.float32)
        on_cpu = all(d.type & cl.device_type.CPU for d in c.devices)
        if n and nnz:
            # the staged CSR is read only while the layout is built (before ctx.finish below, while
            # these host arrays are alive): on CPU devices used in place, not copied (82 MB, ~40 ms
            # at 10 M entries); a GPU gets a copy (it would read host memory over the bus)
            staged = [
                np.ascontiguousarray(a, t)
                for a, t in ((F.row_ptr, np.int32), (F.cols, np.int32), (F.vals, np.float32))
            ]
            flags = mf.READ_ONLY | (mf.USE_HOST_PTR if on_cpu else mf.COPY_HOST_PTR)
            row_ptr, csr_cols, csr_vals = (cl.Buffer(c, flags, hostbuf=a) for a in staged)
            class_buf = cl.Buffer(c, mf.READ_WRITE, 8 * n)
            count_buf = cl.Buffer(c, mf.READ_WRITE, 3 * 4 * segs)
            ctx.launch(
                "row_segments",
                ctx.kernel(self.program, "row_segments"),
                (padded(n),),
                (LOCAL_SIZE,),
                row_ptr,
                csr_cols,
                csr_vals,
                class_buf,
                count_buf,
                np.int32(n),
                np.int32(nb),
                np.int32(W),
            )
            count = np.empty(3 * segs, np.int32)
            cl.enqueue_copy(ctx.queue, count, count_buf)
            cl.enqueue_copy(ctx.queue, classes, class_buf)
            count_buf.release()
        else:
            count = np.zeros(3 * segs, np.int32)
        plan = sell_plan(count.reshape(n, nb, 3), window)
        scale = chunk_scales(plan.chunk_rows, classes, n, nb)
        col_bytes = np.dtype(self.column_dtype).itemsize
        self._table_bytes = int(
            plan.chunk.nbytes + plan.chunk_vals.nbytes + plan.chunk_rows.nbytes + scale.nbytes
        )
        # every device buffer alive while sell_fill runs (the staged CSR only where it was copied)
        _check_layout_fits(
            ctx,
            n,
            {
                "columns": col_bytes * max(plan.entries, 1),
                "values": 4 * max(plan.val_entries, 1),
                "partial sums": 4 * partial_floats(n, nb),
                "segment slots": 4 * 3 * segs,
                "value slots": 4 * segs,
                "chunk tables": self._table_bytes,
                "row classes": 8 * max(n, 1),
                "staged CSR": 0 if on_cpu else F.nbytes(),
            },
        )
        #: entries of F stored as columns only (their row's class values)
        self.class_entries = int(count.reshape(-1, 3)[:, :2].sum())
        total, vtotal = max(plan.entries, 1), max(plan.val_entries, 1)
        self.entries, self.val_entries = plan.entries, plan.val_entries
        self.chunks = len(plan.chunk)

        def table(a, empty_shape, dtype):
            return cl.Buffer(
                c, ro, hostbuf=np.ascontiguousarray(a if self.chunks else np.zeros(empty_shape, dtype))
            )

        self.chunk = table(plan.chunk, (1, 4), np.int32)
        self.chunk_vals = table(plan.chunk_vals, (1,), np.int32)
        self.chunk_rows = table(plan.chunk_rows, (1, 8), np.int32)
        self.chunk_scale = table(scale, (1, VALUE_CLASSES, 8), np.float32)
        self.chunks_per_block = np.int32(max(1, self.chunks // nb))
        self.cols = cl.Buffer(c, mf.READ_WRITE, col_bytes * total)
        self.vals = cl.Buffer(c, mf.READ_WRITE, 4 * vtotal)
        cl.enqueue_fill_buffer(ctx.queue, self.cols, np.uint8(0), 0, col_bytes * total)
        cl.enqueue_fill_buffer(ctx.queue, self.vals, np.float32(0), 0, 4 * vtotal)
        if n and nnz:
            slot = cl.Buffer(c, ro, hostbuf=np.ascontiguousarray(plan.slot.reshape(-1)))
            vslot = cl.Buffer(c, ro, hostbuf=np.ascontiguousarray(plan.vslot.reshape(-1)))
            ctx.launch(
                "sell_fill",
                ctx.kernel(self.program, "sell_fill"),
                (padded(n),),
                (LOCAL_SIZE,),
                row_ptr,
                csr_cols,
                csr_vals,
                class_buf,
                slot,
                vslot,
                self.cols,
                self.vals,
                np.int32(n),
                np.int32(nb),
                np.int32(W),
            )
        self.partials = cl.Buffer(c, mf.READ_WRITE, 4 * partial_floats(n, nb))
        ctx.finish()
        if n and nnz:  # the build's buffers, now unused: released while their host arrays are alive
            for b in (row_ptr, csr_cols, csr_vals, class_buf, slot, vslot):
                b.release()
        self.k_gather = ctx.kernel(self.program, "sell_gather")
        self.k_gather_finish = ctx.kernel(self.program, "gather_finish")
        self.k_jacobi_finish = ctx.kernel(self.program, "jacobi_finish")
        self.k_pack = ctx.kernel(self.program, "pack_x")

    def nbytes(self) -> int:
        """Bytes of F on the device (padded columns and values, chunk tables; not the partial sums)."""
        return int(
            self._table_bytes
            + np.dtype(self.column_dtype).itemsize * max(self.entries, 1)
            + 4 * max(self.val_entries, 1)
        )

    def partial_bytes(self) -> int:
        return 4 * partial_floats(self.n, int(self.blocks))

    def layout(self) -> SellRows:
        """The device layout, read back (tests)."""
        k = max(self.chunks, 1)
        ch, cv, cr = np.empty((k, 4), np.int32), np.empty(k, np.int32), np.empty((k, 8), np.int32)
        sc = np.empty((k, VALUE_CLASSES, 8), np.float32)
        cols, vals = (
            np.empty(max(self.entries, 1), self.column_dtype),
            np.empty(max(self.val_entries, 1), np.float32),
        )
        for host, dev in (
            (ch, self.chunk),
            (cv, self.chunk_vals),
            (cr, self.chunk_rows),
            (sc, self.chunk_scale),
            (cols, self.cols),
            (vals, self.vals),
        ):
            cl.enqueue_copy(self.ctx.queue, host, dev)
        m = self.chunks
        return SellRows(ch[:m], cv[:m], cr[:m], sc[:m], cols, vals, int(self.blocks), self.width)

    def buffer(self, rgb=None):
        mf = cl.mem_flags
        if rgb is None:
            return cl.Buffer(self.ctx.cl, mf.READ_WRITE, max(16 * self.n, 16))
        return cl.Buffer(
            self.ctx.cl,
            mf.READ_WRITE | mf.COPY_HOST_PTR,
            hostbuf=_rgb4(rgb) if self.n else np.zeros((1, 4), np.float32),
        )

    def packed(self, rgb=None):
        """A packed X buffer (:func:`pack_x`), filled from *rgb* when given."""
        mf = cl.mem_flags
        if rgb is None:  # zero-filled: the 4 spare bytes of each line are read (lane w, ignored)
            size = 4 * packed_x_floats(self.n, self.width)
            buf = cl.Buffer(self.ctx.cl, mf.READ_WRITE, size)
            cl.enqueue_fill_buffer(self.ctx.queue, buf, np.float32(0), 0, size)
            return buf
        return cl.Buffer(self.ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=pack_x(rgb, self.width))

    def launch_gather(self, x_packed, wait_for=None, name="sell_gather"):
        """The block sums of F X into the partials (``sell_gather``; *name*: the launch record's),
        the chunks split in contiguous shares over the context's queues (one per device; each
        chunk's sums are the same whichever device computes them). Returns the launch events."""
        queues = list(getattr(self.ctx, "queues", None) or [self.ctx.queue])
        bounds = np.linspace(0, self.chunks, len(queues) + 1).round().astype(int)
        events = []
        for q, a, b in zip(queues, bounds[:-1], bounds[1:]):
            if b > a:
                events.append(
                    self.ctx.launch(
                        name,
                        self.k_gather,
                        (padded(int(b - a)),),
                        (LOCAL_SIZE,),
                        self.chunk,
                        self.chunk_vals,
                        self.chunk_rows,
                        self.chunk_scale,
                        self.cols,
                        self.vals,
                        x_packed,
                        self.partials,
                        np.int32(a),
                        np.int32(b - a),
                        self.chunks_per_block,
                        np.int32(self.width),
                        queue=q,
                        wait_for=wait_for,
                    )
                )
        return events

    def launch_sweep(self, E, rho, b_in, b_out, x_in, x_out, change, gather_name="sell_gather"):
        """One Jacobi sweep: the gathers on every device, then ``jacobi_finish`` on the first (it
        waits for all of them). Returns (gather events, finish event)."""
        events = self.launch_gather(x_in, name=gather_name)
        finish = self.ctx.launch(
            "jacobi_finish",
            self.k_jacobi_finish,
            (padded(self.n),),
            (LOCAL_SIZE,),
            self.partials,
            E,
            rho,
            b_in,
            b_out,
            x_out,
            change,
            np.int32(self.n),
            self.blocks,
            np.int32(self.width),
            wait_for=events or None,
        )
        return events, finish

    def gather(self, X) -> np.ndarray:
        """F X on the device (float32, fixed order)."""
        if self.n == 0:
            return np.zeros((0, 3), np.float32)
        xb = self.packed(X)
        yb = self.buffer()
        self.ctx.finish()  # the uploads (first queue) before any device reads them
        events = self.launch_gather(xb)
        self.ctx.launch(
            "gather_finish",
            self.k_gather_finish,
            (padded(self.n),),
            (LOCAL_SIZE,),
            self.partials,
            yb,
            np.int32(self.n),
            self.blocks,
            wait_for=events or None,
        )
        out = np.empty((self.n, 4), np.float32)
        cl.enqueue_copy(self.ctx.queue, out, yb)
        return out[:, :3].copy()

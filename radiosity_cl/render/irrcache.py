"""The irradiance cache of the ``irradiance-cache`` method: where records go, and their grid.

Why: the final gather (Rushmeier's estimator one bounce after the pixel, reading the radiosity
solution where many cosine-distributed rays land) hides the radiosity mesh but costs hundreds of
rays a point; indirect irradiance varies slowly, so it is computed at sparse records and
interpolated with gradients (Ward, Rubinstein and Clear 1988; Ward and Heckbert 1992; Radiance's
ambient cache; Jensen's photon-map final gather). kernels/irrcache.cl computes and reads the
records; this module places them.

How, per render launch (the camera kernel has recorded each sample's first diffuse point, its
normal and its weight w = T * albedo / pi, as for ``reichert``):

1. the points no record is valid at (Ward's error below the accuracy a) are looked up on the
   device; the rest are left alone (records are only ever added, so a valid point stays valid);
2. of those, one candidate per block of b x b pixels and normal direction (the axis and sign of
   its largest component) becomes a new record, in an order fixed by a hash of (seed, sample):
   b starts at the largest reach of a record in pixels and halves each round down to the least
   reach, so early rounds spread records thinly and later ones fill in where records reach less
   far (near corners);
3. the batch of records is computed on the device, its radius clamped, and the grid rebuilt;
   repeat until every point is covered (after ``MAX_ROUNDS`` rounds every remaining point gets
   its own record);
4. ``irrcache_apply`` adds w * E (E interpolated from the records) to every sample.

A record's radius R is Ward's harmonic mean distance of its gather rays, clamped (as in
pbrt-v2's IrradianceCache and Radiance's ambient resolution) so that its reach a * R covers
between ``min_px`` and ``max_px`` pixels at its distance from the eye: the cache's density then
follows the image's resolution, and no record reaches across the room. Everything is keyed by
the seed and the sample order: the cache, and so the image, is the same bit for bit for a seed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pyopencl as cl

from ..device.launch import LOCAL_SIZE, padded

#: float4 per record (kernels/irrcache.cl IRC_STRIDE)
STRIDE = 9
#: most phi strata per record (kernels/irrcache.cl IRC_MAX_N)
MAX_N = 96
#: rounds of block-wise placement before every uncovered point gets a record of its own
MAX_ROUNDS = 16
#: most grid cells and grid entries (the cell size grows until the grid fits)
MAX_CELLS = 1 << 21
MAX_ENTRIES = 1 << 24


@dataclasses.dataclass(frozen=True)
class CacheParams:
    """Settings of the cache (defaults: the ``irradiance-cache`` method's)."""

    accuracy: float = 0.2  # Ward's a: a record is valid where its error epsilon < a
    min_px: float = 3.0  # reach a * R of a record at least this many pixels ...
    max_px: float = 24.0  # ... and at most this many (clamping R)
    rays: int = 256  # gather rays per record (M x N strata, N ~ pi M as Ward and Heckbert)
    gradients: bool = True  # interpolate with the rotation and translation gradients
    batch: int = 8192  # most records per device launch


def strata(rays: int) -> tuple[int, int]:
    """(M, N): theta rings and phi strata for about *rays* gather rays, N = pi M (Ward and
    Heckbert 1992), N at most ``MAX_N``."""
    m = max(1, round(math.sqrt(max(int(rays), 1) / math.pi)))
    n = max(1, min(MAX_N, round(int(rays) / m)))
    return m, n


def _hash(x: np.ndarray, seed: int) -> np.ndarray:
    """splitmix64 of x (uint64) and the seed: a fixed pseudo-random order of the samples."""
    z = x.astype(np.uint64) + np.uint64((int(seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) % (1 << 64))
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def normal_bins(n: np.ndarray) -> np.ndarray:
    """0..5: the axis of a normal's largest component and its sign."""
    ax = np.argmax(np.abs(n), axis=1)
    sign = n[np.arange(len(n)), ax] > 0
    return (2 * ax + sign).astype(np.int64)


@dataclasses.dataclass
class Grid:
    """Records by uniform grid cell, as kernels/irrcache.cl GRID_PARAMS reads them."""

    lo: np.ndarray  # float32 (4,)
    inv_cell: float
    dims: np.ndarray  # int32 (4,)
    cell_start: np.ndarray  # int32 (cells + 1,)
    cell_items: np.ndarray  # int32 (entries,)


def build_grid(p: np.ndarray, reach: np.ndarray) -> Grid:
    """The grid of records at *p* (n, 3) reaching *reach* (n,): each record is listed, in record
    order, in every cell its sphere of reach overlaps."""
    n = len(p)
    if n == 0:
        return Grid(
            np.zeros(4, np.float32), 1.0, np.zeros(4, np.int32), np.zeros(2, np.int32), np.zeros(1, np.int32)
        )
    p = p.astype(np.float64)
    reach = reach.astype(np.float64)
    lo = p.min(axis=0) - 1e-6
    ext = np.maximum(p.max(axis=0) - lo, 1e-6) + 1e-6
    # twice the median reach: a lookup then reads a few more records, but the grid lists each
    # record ~8x less often (rebuilt after every batch, its size is the host's cost)
    cell = max(2.0 * float(np.median(reach)), float(ext.max()) / 256.0)
    while True:
        dims = np.maximum(np.ceil(ext / cell).astype(np.int64), 1)
        a = np.clip(np.floor((p - reach[:, None] - lo) / cell).astype(np.int64), 0, dims - 1)
        b = np.clip(np.floor((p + reach[:, None] - lo) / cell).astype(np.int64), 0, dims - 1)
        span = b - a + 1
        counts = span.prod(axis=1)
        if int(dims.prod()) <= MAX_CELLS and int(counts.sum()) <= MAX_ENTRIES:
            break
        cell *= 1.5
    total = int(counts.sum())
    rec = np.repeat(np.arange(n), counts)
    k = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    sx, sy = span[rec, 0], span[rec, 1]
    x = a[rec, 0] + k % sx
    y = a[rec, 1] + (k // sx) % sy
    z = a[rec, 2] + k // (sx * sy)
    cid = (z * dims[1] + y) * dims[0] + x
    order = np.argsort(cid, kind="stable")  # record order within a cell: fixed sums
    ncell = int(dims.prod())
    start = np.zeros(ncell + 1, np.int64)
    np.cumsum(np.bincount(cid, minlength=ncell), out=start[1:])
    return Grid(
        np.array([*lo, 0.0], np.float32),
        float(np.float32(1.0 / cell)),
        np.array([*dims, 0], np.int32),
        start.astype(np.int32),
        rec[order].astype(np.int32),
    )


class IrradianceCache:
    """The records of one render (or of a test), their grid on the device and the kernels.

    *bvh_args*, *scene_args*: the render's ``DeviceBVH.args`` and ``SceneBuffers.args`` (the
    scene with the solution's per-vertex B - E, as the ``reichert`` branch reads them).
    *eye*, *pixel_angle*: the camera's position and the angle of one pixel (radians), for the
    clamp of the radii (``None``: no clamp)."""

    def __init__(self, ctx, program, bvh_args, scene_args, seed=0, params=None, eye=None, pixel_angle=None):
        self.ctx = ctx
        self.params = params or CacheParams()
        self.M, self.N = strata(self.params.rays)
        self.seed = int(seed) & 0xFFFFFFFF
        self.bvh_args, self.scene_args = tuple(bvh_args), tuple(scene_args)
        self.k_records = ctx.kernel(program, "irrcache_records")
        self.k_lookup = ctx.kernel(program, "irrcache_lookup")
        self.k_apply = ctx.kernel(program, "irrcache_apply")
        self.eye = None if eye is None else np.asarray(eye, np.float64)
        self.pixel_angle = pixel_angle
        self.records = np.zeros((0, STRIDE, 4), np.float32)
        self.rounds = 0
        self._dev = None  # (records, cell_start, cell_items) buffers of the current grid
        self.grid = build_grid(np.zeros((0, 3)), np.zeros(0))
        self._upload()

    # {{{ device state

    def _buf(self, a):
        a = np.ascontiguousarray(a)
        if a.nbytes == 0:
            a = np.zeros(4, a.dtype)
        return cl.Buffer(self.ctx.cl, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=a)

    def _upload(self):
        g = self.grid
        self._dev = (self._buf(self.records), self._buf(g.cell_start), self._buf(g.cell_items))

    def grid_args(self) -> tuple:
        g, (b_rec, b_start, b_items) = self.grid, self._dev
        return (
            b_rec,
            b_start,
            b_items,
            cl.cltypes.make_float4(*(float(v) for v in g.lo)),
            np.float32(g.inv_cell),
            cl.cltypes.make_int4(*(int(v) for v in g.dims)),
            np.float32(self.params.accuracy),
            np.int32(1 if self.params.gradients else 0),
        )

    # }}}

    def reach(self) -> np.ndarray:
        """World-space reach a * R of every record."""
        return self.params.accuracy * self.records[:, 0, 3].astype(np.float64)

    def _clamped(self, R, p, rec=None):
        """Record radii R clamped to the pixel reach; with *rec* (the records), their translation
        gradients limited to the clamped R."""
        R = np.where(np.isfinite(R), R, np.inf).astype(np.float64)
        if self.eye is not None and self.pixel_angle:
            a = self.params.accuracy
            fp = np.linalg.norm(p.astype(np.float64) - self.eye, axis=1) * self.pixel_angle
            R = np.clip(R, self.params.min_px * fp / a, self.params.max_px * fp / a)
        R = np.minimum(R, 3.0e38)
        if rec is not None and self.params.gradients:
            # the gradient's estimate is noisy (its 1 / min distance weights near corners), and
            # one record's gradient extrapolated over a reach that the clamp raised made a 3-pixel
            # blot worth half an image's relMSE: each channel's translation gradient is scaled down
            # to at most E / R, so that inside the reach a R it changes E by at most a E (the bound
            # of Krivanek et al. 2008's gradient limit, applied to the gradient instead of
            # shrinking the reach, which would add records)
            E = rec[:, 2, :3].astype(np.float64)
            g = np.linalg.norm(rec[:, 6:9, :3].astype(np.float64), axis=2)  # (n, 3): |grad| per channel
            lim = E / R[:, None]
            scale = np.where(g > lim, lim / np.maximum(g, 1e-30), 1.0)
            rec[:, 6:9, :3] *= scale[:, :, None].astype(np.float32)
        return R

    def add_records(self, b_points, stride: int, pick: np.ndarray, points_host: np.ndarray) -> int:
        """Compute records at the points *pick* indexes (float4 buffer *b_points*: point q at
        ``stride * q``, its unit normal after it; *points_host* (P, 3) the points on the host) and
        add them; returns the rays cast."""
        rays = 0
        q = self.ctx.queue
        for s in range(0, len(pick), self.params.batch):
            sub = np.ascontiguousarray(pick[s : s + self.params.batch], np.int32)
            n = len(sub)
            out = np.empty((n, STRIDE, 4), np.float32)
            b_pick = self._buf(sub)
            b_out = cl.Buffer(self.ctx.cl, cl.mem_flags.WRITE_ONLY, out.nbytes)
            n_rays = n * self.M * self.N
            self.ctx.launch(
                "irradiance cache records",
                self.k_records,
                (padded(n),),
                (LOCAL_SIZE,),
                *self.bvh_args,
                *self.scene_args,
                b_points,
                np.int32(stride),
                b_pick,
                np.int32(n),
                np.int32(self.M),
                np.int32(self.N),
                np.uint32(self.seed),
                np.int32(len(self.records)),
                b_out,
                rays=n_rays,
            )
            cl.enqueue_copy(q, out, b_out)
            q.finish()
            out[:, 0, 3] = self._clamped(out[:, 0, 3], points_host[sub], out).astype(np.float32)
            self.records = np.concatenate([self.records, out])
            rays += n_rays
        self.grid = build_grid(self.records[:, 0, :3], self.reach())
        self._upload()
        return rays

    def lookup(self, b_gather, idx: np.ndarray) -> np.ndarray:
        """(len(idx), 4) float32: E (xyz) and the weight sum (w) at gather points *idx*."""
        out = np.zeros((len(idx), 4), np.float32)
        if len(idx) == 0 or len(self.records) == 0:
            return out
        b_idx = self._buf(np.ascontiguousarray(idx, np.int32))
        b_out = cl.Buffer(self.ctx.cl, cl.mem_flags.WRITE_ONLY, out.nbytes)
        self.ctx.launch(
            "irradiance cache lookup",
            self.k_lookup,
            (padded(len(idx)),),
            (LOCAL_SIZE,),
            *self.grid_args(),
            b_gather,
            b_idx,
            np.int32(len(idx)),
            b_out,
        )
        cl.enqueue_copy(self.ctx.queue, out, b_out)
        self.ctx.queue.finish()
        return out

    def cover(self, b_gather, g: np.ndarray, chunk: int, width: int) -> int:
        """Add records until a record is valid at every gather point of *g* ((P, 3, 4), the host
        copy of *b_gather*; sample i belongs to pixel i // chunk of an image *width* wide).
        Returns the rays cast."""
        todo = np.flatnonzero(g[:, 0, 3] != 0).astype(np.int64)
        if len(todo) == 0:
            return 0
        rays = 0
        pts = g[:, 0, :3]
        block = max(float(self.params.max_px), 1.0)
        for rnd in range(MAX_ROUNDS + 1):
            if len(self.records):
                todo = todo[self.lookup(b_gather, todo)[:, 3] <= 0.0]
            if len(todo) == 0:
                break
            # keyed on the points still uncovered only (after the first launch, a few)
            pixel = todo // max(int(chunk), 1)
            px, py = pixel % width, pixel // width
            bins = normal_bins(g[todo, 1, :3])
            prio = _hash(todo, self.seed)
            if rnd == MAX_ROUNDS:  # the rest: a record each
                pick = todo[np.argsort(prio, kind="stable")]
            else:
                b = max(int(block), 1)
                key = ((py // b) * (width // b + 1) + px // b) * 6 + bins
                order = np.lexsort((prio, key))
                first = np.ones(len(order), bool)
                first[1:] = key[order][1:] != key[order][:-1]
                chosen = order[first]
                pick = todo[chosen[np.argsort(prio[chosen], kind="stable")]]
                # not below the least reach: a record covers about a block that size around it
                block = max(block / 2.0, float(self.params.min_px))
            rays += self.add_records(b_gather, 3, pick, pts)
            self.rounds += 1
        return rays

    def render_pass(self, b_gather, b_samples, n_items: int, chunk: int, width: int, nch: int) -> int:
        """One render launch's share: cover its gather points, then add w * E to its samples.
        Returns the rays cast."""
        g = np.empty((n_items, 3, 4), np.float32)
        cl.enqueue_copy(self.ctx.queue, g, b_gather)
        self.ctx.queue.finish()
        rays = self.cover(b_gather, g, chunk, width)
        self.apply(b_gather, b_samples, n_items, nch)
        return rays

    def apply(self, b_gather, b_samples, n_items: int, nch: int):
        self.ctx.launch(
            "irradiance cache apply",
            self.k_apply,
            (padded(n_items),),
            (LOCAL_SIZE,),
            *self.grid_args(),
            b_gather,
            np.int32(n_items),
            np.int32(nch),
            b_samples,
        )

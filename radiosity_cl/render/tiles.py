"""One sample pass of a render on a device pool (radiosity_cl/device/pool.py).

Why: :func:`radiosity_cl.render.api.render` runs sample passes; with several devices each pass is
cut into chunks over the pool, and the pass gives the same film as on one device:

1. camera samples: the pass's pixels in ranges, each range's samples ``render_samples`` of
   [sample0, sample0 + chunk) on whichever device takes it (one launch with ``pixel0``). A sample
   is a function of (seed, pixel, sample) alone, so the cut changes nothing; the host puts the
   ranges' samples side by side.
2. film: the image in bands of rows, each band's ``film_gather`` on a device over the samples of
   the band and the filter's reach around it (launched with a global offset at the band's first
   pixel, into a zeroed film), read back and added to the host's film in float32. One device adds
   each pass into its film on the device (``accum += sum``); here the host adds the same ``sum``
   to the same value: one correctly rounded float32 addition either way, so the image is
   bit-identical (``0 + sum`` on the band's zeroed film is ``sum`` exactly).

With the box filter (a sample adds only to its own pixel) both steps run on the same device for
a band of rows, and only the band's film crosses to the host. The ray counts come from the
ranges, each sample counted once. Reichert's method (a host-driven
gather over the whole pass, seeded per pass) keeps the single-device path.
"""

from __future__ import annotations

import time

import numpy as np
import pyopencl as cl

from ..device import pool as _pool
from ..device.launch import LOCAL_SIZE, padded
from ..geometry import raycast
from . import buffers
from .buffers import AOV_NAMES

#: chunks per device and phase: enough for a fast device to take more of them
CHUNKS_PER_DEVICE = 6
#: the fewest samples in a range chunk (smaller chunks spend their time in launch overhead)
MIN_ITEMS = 1 << 13


def _pool_state(job, attr):
    """A job's pickle for worker processes: its scene under a token (a worker that has it keeps
    the object, and so its uploads) and the host BVH build (workers do not redo it)."""
    d = dict(job.__dict__)
    d["_token"] = _pool.token(getattr(job, attr))
    d["_host_bvh"] = raycast.host_bvh(getattr(job, attr))
    return d


def _set_pool_state(job, d, attr):
    wide, tok = d.pop("_host_bvh"), d.pop("_token")
    job.__dict__.update(d)
    g, new = _pool.received(tok, getattr(job, attr))
    setattr(job, attr, g)
    if new:
        key = (id(g.vertices), id(g.triangles), id(g.vertices_close), len(g.triangles))
        raycast._HOST_BVH.set(g, (key, wide))


class SceneData:
    """A render's scene (its host BVH with it) and radiosity values, sent to a cluster's workers
    once per scene and solution (:meth:`PassJob.parts`): a worker keeps the object, so its device
    copies (BVH, scene buffers) stay valid for the next render."""

    def __init__(self, geo, elements=None):
        self.geo, self.elements = geo, elements

    def arrays(self):
        return self.geo, self.elements

    def __getstate__(self):
        return _pool_state(self, "geo")

    def __setstate__(self, d):
        _set_pool_state(self, d, "geo")


class PassJob(_pool.Job):
    """The read-only data of one render on every member (scene, BVH, radiosity values, program)
    and its kinds of chunk: ``("samples", s0, c, p0, p1)``, ``("film", s0, c, y0, y1, q0,
    samples)`` (module docstring) and, for the box filter, ``("fused", s0, c, y0, y1)``: both on
    one device for a band of rows."""

    name = "render pass"

    def __init__(
        self,
        method,
        geo,
        defines,
        camera,
        W,
        H,
        nch,
        seed,
        strata,
        max_depth,
        shadow_rays,
        film,
        elements=None,
    ):
        super().__init__()
        self.method = method
        self.geo, self.defines, self.camera = geo, dict(defines), np.asarray(camera)
        self.W, self.H, self.nch = int(W), int(H), int(nch)
        self.seed, self.strata, self.max_depth, self.shadow_rays = seed, strata, max_depth, shadow_rays
        self.film = film  # (filter code, radius, stddev)
        self.elements = elements  # buffers.RenderElements: the solution's values, or None

    def __getstate__(self):
        if self.__dict__.get("_parted"):  # a cluster's light part: the scene data travel apart
            return dict(self.__dict__)
        return _pool_state(self, "geo")

    def __setstate__(self, d):
        if d.get("_parted"):
            self.__dict__.update(d)
            return
        _set_pool_state(self, d, "geo")

    #: the read-only data a cluster sends to every worker once and keeps between renders
    HEAVY = ("geo", "elements")

    def parts(self):
        """``(key, heavy, light)`` for a cluster: *heavy* the scene and radiosity values
        (:class:`SceneData`, the same for every render of this scene and solution: *key* names it),
        *light* this job without them (camera, size, seed: a few hundred bytes). A worker puts
        them together with :meth:`joined`."""
        arrays = [getattr(self, k) for k in self.HEAVY]
        key = tuple(None if a is None else _pool.token(a) for a in arrays)
        light = object.__new__(type(self))
        light.__dict__.update({k: v for k, v in self.__dict__.items() if k not in self.HEAVY})
        light.__dict__.update({k: None for k in self.HEAVY}, _parted=True)
        return key, SceneData(*arrays), light

    def joined(self, heavy):
        """This light part with *heavy*'s data (on a worker; idempotent)."""
        if self.geo is None:
            for k, v in zip(self.HEAVY, heavy.arrays()):
                setattr(self, k, v)
        return self

    def weight(self, chunk) -> int:
        if chunk[0] == "samples":
            return (chunk[4] - chunk[3]) * chunk[2]
        if chunk[0] == "fused":
            return (chunk[4] - chunk[3]) * self.W * chunk[2]
        return 0  # the film gather alone is not counted as work in the share column

    def setup(self, ctx):
        bvh = raycast.device_bvh(ctx, self.geo)
        sb = buffers.scene_buffers(ctx, self.geo, elements=self.elements)
        prog = ctx.program("render.cl", defines=self.defines)
        mf = cl.mem_flags
        return dict(
            bvh=bvh,
            sb=sb,
            k_render=ctx.kernel(prog, "render_samples"),
            k_film=ctx.kernel(prog, "film_gather"),
            b_cam=cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=self.camera),
            b_film=cl.Buffer(ctx.cl, mf.READ_WRITE, self.W * self.H * self.nch * 16),
            bufs={},
        )

    def _buf(self, ctx, st, name, nbytes):
        b = st["bufs"].get(name)
        if b is None or b.size < nbytes:
            b = st["bufs"][name] = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, max(int(nbytes), 16))
        return b

    def run(self, ctx, st, chunk):
        kind, args = chunk[0], chunk[1:]
        if kind == "samples":
            return self._samples(ctx, st, *args)
        if kind == "film":
            return self._film(ctx, st, *args)
        return self._fused(ctx, st, *args)

    def _trace(self, ctx, st, s0, c, p0, p1):
        """render_samples for pixels p0..p1: (device samples buffer, rays, non-finite samples)."""
        n_items = (p1 - p0) * c
        b_out = self._buf(ctx, st, "samples", n_items * self.nch * 16)
        b_rays = self._buf(ctx, st, "rays", n_items * 4)
        b_gather = self._buf(ctx, st, "gather", 16)
        q = ctx.queue
        ev = ctx.launch(
            f"render {self.method}",
            st["k_render"],
            (padded(n_items),),
            (LOCAL_SIZE,),
            *st["bvh"].args,
            *st["sb"].args,
            *buffers.RENDER_SAMPLES.pack(
                camera=st["b_cam"],
                seed=self.seed,
                sample0=s0,
                chunk=c,
                strata=self.strata,
                max_depth=self.max_depth,
                shadow_rays=self.shadow_rays,
                pixel0=p0,
                n_items=n_items,
                out=b_out,
                gather=b_gather,
                ray_count=b_rays,
            ),
        )
        record = ctx.launcher.records[-1]
        rc = np.empty(n_items, np.uint32)
        cl.enqueue_copy(q, rc, b_rays, wait_for=[ev])
        bad = int((rc >> 31).sum())
        rays = int((rc & np.uint32(0x7FFFFFFF)).sum(dtype=np.int64))
        record.rays = rays
        return b_out, rays, bad

    def _samples(self, ctx, st, s0, c, p0, p1):
        b_out, rays, bad = self._trace(ctx, st, s0, c, p0, p1)
        samples = np.empty(((p1 - p0) * c, self.nch, 4), np.float32)
        cl.enqueue_copy(ctx.queue, samples, b_out)
        return samples, rays, bad

    def _gather(self, ctx, st, s0, c, y0, y1, q0, nq, b_s):
        """film_gather of rows y0..y1 from the samples of pixels q0..q0+nq in *b_s*: the rows'
        film (float32 (pixels nch, 4)) of this pass alone."""
        W, H, nch = self.W, self.H, self.nch
        fcode, radius, stddev = self.film
        q = ctx.queue
        a, e = y0 * W * nch * 16, y1 * W * nch * 16
        cl.enqueue_fill_buffer(q, st["b_film"], np.zeros(1, np.float32), a, e - a)
        n_pix = (y1 - y0) * W
        ctx.launcher.launch(
            "film gather",
            q,
            st["k_film"],
            (padded(n_pix),),
            (LOCAL_SIZE,),
            *buffers.FILM_GATHER.pack(
                seed=self.seed,
                sample0=s0,
                chunk=c,
                strata=self.strata,
                W=W,
                H=H,
                pixel0=q0,
                n_pixels=nq,
                filter_type=fcode,
                radius=radius,
                stddev=stddev,
                samples=b_s,
                accum=st["b_film"],
            ),
            global_offset=(y0 * W,),
        )
        out = np.empty((n_pix * nch, 4), np.float32)
        cl.enqueue_copy(q, out, st["b_film"], src_offset=a)
        q.finish()
        return out

    def _film(self, ctx, st, s0, c, y0, y1, q0, samples):
        b_s = self._buf(ctx, st, "film_samples", samples.nbytes)
        cl.enqueue_copy(ctx.queue, b_s, np.ascontiguousarray(samples))
        return self._gather(ctx, st, s0, c, y0, y1, q0, len(samples) // c, b_s)

    def _fused(self, ctx, st, s0, c, y0, y1):
        """Samples and film of rows y0..y1 on one device: a filter that reaches no other pixel
        (the box) needs no samples from other chunks, so none cross to the host."""
        W = self.W
        b_out, rays, bad = self._trace(ctx, st, s0, c, y0 * W, y1 * W)
        return self._gather(ctx, st, s0, c, y0, y1, y0 * W, (y1 - y0) * W, b_out), rays, bad


class PassRunner:
    """The render's passes on *pool*: :meth:`run_pass` adds one pass to :attr:`accum` (the film,
    float32 (W H nch, 4), as the device film of one device) and returns (rays, non-finite samples,
    first-sample element ids or None). *pool*: a :class:`~radiosity_cl.device.pool.DevicePool`, or
    anything with ``map(job, chunks)`` (results in chunk order), ``len()`` (devices) and
    ``figures(since=)`` (a cluster's map)."""

    def __init__(self, pool, job: PassJob, radius_px: int, want_element: bool):
        self.pool, self.job = pool, job
        self.R = int(radius_px)
        self.want_element = want_element
        W, H, nch = job.W, job.H, job.nch
        self.accum = np.zeros((W * H * nch, 4), np.float32)
        self._mark = pool.figures()
        self._ahead = {}  # (s0, c) -> the submitted first phase of a pass (pools with ``submit``)

    def figures(self) -> list[dict]:
        """The pool's per-device figures of this render's passes."""
        return self.pool.figures(since=self._mark)

    def _rows(self, c):
        parts = CHUNKS_PER_DEVICE * len(self.pool)
        return _pool.chunk_ranges(self.job.H, parts, max(1, MIN_ITEMS // max(self.job.W * c, 1)))

    def _first_phase(self, s0, c):
        """The chunks of a pass's first phase: fused bands (the box filter) or sample ranges."""
        W = self.job.W
        if self.R == 0 and not self.want_element:
            return [("fused", s0, c, y0, y1) for y0, y1 in self._rows(c)]
        return [("samples", s0, c, y0 * W, y1 * W) for y0, y1 in self._rows(c)]

    def _run_first(self, s0, c, then, on_result=None):
        """The first phase's results; with a pool that can ``submit`` (a cluster), the pass *then*
        (s0, c) is submitted before this one is collected."""
        chunks = self._first_phase(s0, c)
        if not hasattr(self.pool, "submit"):
            return chunks, self.pool.map(self.job, chunks, on_result=on_result)
        batch = self._ahead.pop((s0, c), None) or self.pool.submit(self.job, chunks)
        if then is not None and then not in self._ahead:
            self._ahead[then] = self.pool.submit(self.job, self._first_phase(*then))
        return chunks, batch.result(on_result)

    def cancel(self):
        """Cancel the passes submitted ahead (an interrupted render)."""
        for batch in self._ahead.values():
            batch.cancel()
        self._ahead.clear()

    def run_pass(self, s0: int, c: int, then=None):
        """Pass (s0, c); *then*: the pass (s0, c) that comes next, if known (a cluster starts it
        before this one is collected)."""
        job, W, H, nch = self.job, self.job.W, self.job.H, self.job.nch
        npix = W * H
        rows = self._rows(c)
        if self.R == 0 and not self.want_element:  # the box filter: one chunk per rows, both phases
            tally = [0, 0]
            fused, bands = self._run_first(s0, c, then)
            for (_, _, _, y0, y1), (band, rays, bad) in zip(fused, bands):
                self.accum[y0 * W * nch : y1 * W * nch] += band
                tally[0] += rays
                tally[1] += bad
            return tally[0], tally[1], None
        samples = np.empty((npix * c, nch, 4), np.float32)
        tally = [0, 0]
        chunks = self._first_phase(s0, c)

        def put(i, res):
            smp, rays, bad = res
            p0, p1 = chunks[i][3], chunks[i][4]
            samples[p0 * c : p1 * c] = smp
            tally[0] += rays
            tally[1] += bad

        self._run_first(s0, c, then, on_result=put)
        R = self.R
        films = []
        for y0, y1 in rows:
            h0, h1 = max(y0 - R, 0), min(y1 + R, H)
            films.append(("film", s0, c, y0, y1, h0 * W, samples[h0 * W * c : h1 * W * c]))

        bands = self.pool.map(job, films)
        for (_, _, _, y0, y1, _, _), band in zip(films, bands):  # a pass is added whole or not at all
            self.accum[y0 * W * nch : y1 * W * nch] += band
        ids = None
        if s0 == 0 and self.want_element:
            k = 1 + AOV_NAMES.index("element")
            ids = samples.reshape(npix, c, nch, 4)[:, 0, k, :3].copy()
        return tally[0], tally[1], ids


def pass_runner(ctx, rec, geo, defines, camera, W, H, nch, seed, strata, max_depth, shadow_rays, film, **kw):
    """A :class:`PassRunner` for the render, or None where the render stays on one device (one
    device in *ctx*, or a method with a host-driven pass). *film*: (filter code, radius, stddev);
    *kw*: ``element`` (the element AOV is wanted) and :class:`PassJob`'s ``elements`` (the radiosity
    solution's :class:`~.buffers.RenderElements`)."""
    if rec.extra_pass is not None:
        return None
    pool = _pool.of(ctx)
    if pool is None:
        return None
    fcode, radius, _ = film
    # the kernel's reach in rows, ceil(radius - 0.5) in float32, and one more row for rounding:
    # extra rows change nothing (the kernel visits only pixels within its reach)
    R = 0 if fcode == buffers.FILTERS["box"] else int(np.ceil(np.float32(radius) - np.float32(0.5))) + 1
    element = bool(kw.pop("element", False))
    job = PassJob(rec.name, geo, defines, camera, W, H, nch, seed, strata, max_depth, shadow_rays, film, **kw)
    return PassRunner(pool, job, R, want_element=element)


def consistency_report(ctx, scene, mode=None, **render_kwargs) -> list[dict]:
    """The same render on each device of *ctx* alone (a one-device pool each, *mode* as
    :class:`~radiosity_cl.device.pool.DevicePool`), compared with the first device's image: per
    device its name, seconds, the largest per-pixel difference (absolute, and relative to the
    largest value of the first image) and where it is (x, y, channel), and whether the images are
    bit-identical. A radiosity solution is solved once (on *ctx*) and shared, unless given."""
    from ..radiosity import api as rapi  # noqa: PLC0415 (render/api.py imports this module)
    from . import api as render_api  # noqa: PLC0415 (as above)
    from . import methods as _methods  # noqa: PLC0415 (as above)

    kw = dict(render_kwargs)
    if _methods.get(kw.get("method", _methods.DEFAULT)).needs_solution and kw.get("solution") is None:
        kw["solution"] = rapi.solve(ctx, scene, elements=kw.pop("elements", None), seed=kw.get("seed", 0))
    kw.pop("elements", None)
    rows, first = [], None
    for i in range(len(ctx.devices)):
        pool = _pool.DevicePool(ctx, mode=mode, devices=[i])
        old = _pool.attach(ctx, pool, close_old=False)
        try:
            t0 = time.perf_counter()
            image, _ = render_api.render(ctx, scene, **kw)
            secs = time.perf_counter() - t0
        finally:
            _pool.attach(ctx, old)  # closes the one-device pool
        if first is None:
            first = image
        d = np.abs(image.astype(np.float64) - first.astype(np.float64))
        d[~np.isfinite(d)] = np.inf
        k = int(np.argmax(d))
        y, x, ch = np.unravel_index(k, d.shape)
        scale = float(np.nanmax(np.abs(first))) if first.size else 0.0
        rows.append(
            dict(
                device=pool.members[0].name,
                seconds=secs,
                max_abs_diff=float(d.flat[k]),
                max_rel_diff=float(d.flat[k] / scale) if scale > 0 else 0.0,
                at=dict(x=int(x), y=int(y), channel=int(ch)),
                bit_identical=bool(np.array_equal(image.view(np.uint32), first.view(np.uint32))),
            )
        )
    return rows


def format_consistency(rows: list[dict]) -> str:
    head = f"{'device':<60} {'seconds':>8} {'max |diff|':>11} {'relative':>9} {'at (x, y, c)':>14} identical"
    lines = [head]
    for r in rows:
        at = f"({r['at']['x']}, {r['at']['y']}, {r['at']['channel']})"
        lines.append(
            f"{r['device'][:60]:<60} {r['seconds']:>8.3f} {r['max_abs_diff']:>11.3g} "
            f"{r['max_rel_diff']:>9.2g} {at:>14} {'yes' if r['bit_identical'] else 'no'}"
        )
    return "\n".join(lines)

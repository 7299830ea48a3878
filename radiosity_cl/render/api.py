"""``render(ctx, scene, method=...)``: the render pass from scene (+ radiosity solution) to image.

Why: one function drives every method the same way — camera samples in chunks of whole
sample passes, one method kernel (kernels/render.cl, variant chosen by method and scene
features), Reichert's host-side gather where needed, then the splat-free film gather — so
progress, Ctrl-C (a complete image of the finished passes), stats and AOVs work alike for all.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import time

import numpy as np
import pyopencl as cl
from tqdm import tqdm

from ..device import pool as _pool
from ..device.launch import LOCAL_SIZE, padded
from ..device.programs import feature_defines
from ..errors import RadiosityError, SolutionError
from ..geometry import raycast
from ..radiosity import api as rapi
from . import buffers, methods, tiles
from . import gather as _gather
from . import irrcache as _irrcache
from . import lightcut as _lightcut
from .buffers import AOV_NAMES, FILTERS

log = logging.getLogger(__name__)

SAMPLES_PER_LAUNCH = 1 << 18  # work-items per render launch


@dataclasses.dataclass
class RenderInfo:
    """What happened: filled by :func:`render` into ``aovs['_info']`` when asked."""

    method: str
    width: int
    height: int
    spp: int
    spp_done: int
    shadow_rays: int
    max_depth: int
    seed: int
    partial: bool
    rays: int
    seconds: float
    phases: dict
    n_elements: int | None
    device_bytes: int
    #: per device of the pool (device/pool.py figures), None on one device
    devices: list | None = None
    gather: dict | None = None  # reichert: the lightcut's threshold, cut sizes, rays (render/lightcut.py)


def _resolve_solution(ctx, scene, method, solution, elements, seed, phases):
    if not methods.get(method).needs_solution:
        return None
    if solution is None:
        t0 = time.perf_counter()
        solution = rapi.solve(ctx, scene, elements=elements, seed=seed)  # records its own phases
        phases["radiosity"] = time.perf_counter() - t0
    return solution


def render(
    ctx,
    scene,
    method=methods.DEFAULT,
    spp=None,
    shadow_rays=None,
    width=None,
    height=None,
    solution=None,
    elements=None,
    seed=0,
    max_depth=None,
    aovs=(),
    progress=False,
    info=False,
    rfilter=None,
    on_pass=None,
    lightcut_threshold=_lightcut.DEFAULT_THRESHOLD,
    pool=None,
):
    """Render *scene* with *method*; returns ``(image float32 HxWx3, aovs dict name -> HxWx3)``.

    *solution*: a radiosity :class:`~radiosity_cl.radiosity.solution.Solution` (solved here with
    *elements* if a method needs one and none is given). *max_depth*: Mitsuba's semantics
    (longest path, -1 = unbounded; 1 = only emitters seen directly). *aovs*: names from
    ``AOV_NAMES`` (``element``: radiosity element id of the first hit of each pixel's first sample,
    or its triangle id without a solution, -1 for a miss, not filtered; ``depth``: distance to the
    first hit; the others filtered like the image). *rfilter*: ``(name, radius, stddev)`` overriding
    the scene's film filter. *lightcut_threshold*: ``reichert``'s relative error threshold of the
    cut through the element tree (render/lightcut.py); None: the full gather over every element.
    *pool*: where the sample passes run instead of *ctx*'s devices (anything with the device pool's
    ``map``, ``len`` and ``figures``: a :class:`~radiosity_cl.cluster.ClusterPool`); the radiosity
    pass, when solved here, stays on *ctx*.
    With *info*, ``aovs["_info"]`` holds a :class:`RenderInfo`. Ctrl-C after at least one
    sample pass returns the image of the finished passes (``info.partial`` = True).
    """
    rec = methods.get(method)
    method = rec.name
    if scene.camera is None:
        raise RadiosityError(f"scene {scene.path or ''} has no sensor (camera) to render from")
    bad = [a for a in aovs if a not in AOV_NAMES]
    if bad:
        raise RadiosityError(f"unknown AOV(s) {', '.join(bad)} (choose from {', '.join(AOV_NAMES)})")
    t_start = time.perf_counter()
    phases = {}
    cam = scene.camera
    if width and not height:  # one side given: keep the film's aspect ratio
        height = max(1, round(int(width) * cam.height / cam.width))
    elif height and not width:
        width = max(1, round(int(height) * cam.width / cam.height))
    cam = cam.for_image(width, height)  # the film's crop window, if any, is the image
    W, H = cam.width, cam.height
    if W <= 0 or H <= 0:
        raise RadiosityError(f"image size {W}x{H} must be positive")
    if spp is None:  # the file's sample_count, as Mitsuba; else the method's default
        spp = cam.spp if cam.spp_given else rec.spp
    spp = int(spp)
    if spp <= 0:
        raise RadiosityError(f"spp (samples per pixel) must be at least 1, got {spp}")
    shadow_rays = int(shadow_rays if shadow_rays is not None else rec.shadow_rays)
    if shadow_rays <= 0:
        raise RadiosityError(f"shadow_rays must be at least 1, got {shadow_rays}")
    if max_depth is None:  # path: the file's <integrator type="path"> max_depth
        max_depth = rec.max_depth
        if method == "path" and (getattr(scene, "integrator", None) or {}).get("type") == "path":
            max_depth = scene.integrator["max_depth"]
    max_depth = int(max_depth)
    if max_depth == 0 or max_depth < -1:
        raise RadiosityError(f"max_depth must be -1 (unbounded) or at least 1, got {max_depth}")

    solution = _resolve_solution(ctx, scene, method, solution, elements, seed, phases)
    vertex_key = rec.vertex_key
    if solution is not None and vertex_key:
        vals = getattr(solution, vertex_key)
        if not np.all(np.isfinite(vals)):
            raise SolutionError(
                f"the radiosity solution has non-finite (NaN/Inf) values in {vertex_key} "
                f"({int(np.sum(~np.isfinite(vals)))} entries); re-run the radiosity pass"
            )
    t0 = time.perf_counter()
    with ctx.launcher.host_phase("render: BVH + scene upload"):
        # the rays trace the scene's own triangles (its BVH, the one the first pass and everything
        # else tracing the scene share); the solution's values are read on its refined triangles,
        # found from a hit by the element lookup (kernels/element_lookup.h)
        bvh = raycast.device_bvh(ctx, scene)
        elements = None if solution is None else buffers.render_elements(ctx, solution, vertex_key)
        sb = buffers.scene_buffers(ctx, scene, elements=elements)
    phases["bvh_upload"] = time.perf_counter() - t0

    want_aovs = bool(aovs)
    defines = {rec.define: 1}
    if want_aovs:
        defines["RCL_AOVS"] = 1
    if cam.shutter_close <= cam.shutter_open:
        defines["RCL_SHUTTER_CLOSED"] = 1
    feats = scene.features()

    defines.update(feature_defines(feats))
    t0 = time.perf_counter()
    prog = ctx.program("render.cl", defines=defines)
    phases["build"] = time.perf_counter() - t0
    k_render = ctx.kernel(prog, "render_samples")
    k_film = ctx.kernel(prog, "film_gather")
    nch = 1 + len(AOV_NAMES) if want_aovs else 1

    fname, fradius, fstddev = rfilter or (cam.rfilter, cam.rfilter_radius, cam.rfilter_stddev)
    if fname not in FILTERS:
        raise RadiosityError(f"unknown reconstruction filter {fname!r} (box, tent or gaussian)")
    if fname == "gaussian":
        fradius = 4.0 * float(fstddev)
    elif fname == "box":
        fradius = 0.5
    strata = int(np.floor(np.sqrt(spp))) if cam.sampler == "stratified" else 0

    npix = W * H
    chunk = max(1, min(spp, SAMPLES_PER_LAUNCH // max(npix, 1)))
    gather_pass = rec.extra_pass is not None  # the camera kernel records the first diffuse hits
    _check_memory(ctx, W, H, npix * chunk, nch, gather_pass)
    mf = cl.mem_flags
    camera = buffers.pack_camera(cam, W, H)
    b_cam = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=camera)
    n_items_max = npix * chunk
    b_samples = cl.Buffer(ctx.cl, mf.READ_WRITE, n_items_max * nch * 16)
    b_gather = cl.Buffer(ctx.cl, mf.READ_WRITE, (n_items_max * 3 * 16) if gather_pass else 16)
    b_rays = cl.Buffer(ctx.cl, mf.READ_WRITE, n_items_max * 4)
    accum = np.zeros((npix * nch, 4), np.float32)
    b_accum = cl.Buffer(ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=accum)
    device_bytes = bvh.nbytes + sb.nbytes + n_items_max * (nch * 16 + 4) + accum.nbytes
    rays_total = 0
    nonfinite = 0
    gather_stats = {} if gather_pass else None
    element_ids = None
    spp_done = 0
    partial = False
    q = ctx.queue
    bar = None
    if progress:
        try:
            bar = tqdm(
                total=spp,
                unit="spp",
                desc=f"render {method}",
                file=sys.stderr,
                leave=False,
                disable=None,
                delay=1.0,
            )  # only for work that takes more than about a second
        except ImportError:  # pragma: no cover
            bar = None
    # several devices: each pass's pixels and film rows go out in chunks over the device pool
    # *pool*: attached only while the runner takes it, so the radiosity pass stays on ctx's devices
    own_pool = _pool.attach(ctx, pool, close_old=False) if pool is not None else None
    pooled = tiles.pass_runner(
        ctx,
        rec,
        scene,
        defines,
        camera,
        W,
        H,
        nch,
        seed,
        strata,
        max_depth,
        shadow_rays,
        (FILTERS[fname], fradius, fstddev),
        element="element" in aovs,
        elements=elements,
    )
    if pool is not None:
        _pool.attach(ctx, own_pool, close_old=False)
        if pooled is None:
            raise RadiosityError(f"method {method} runs its passes on one device: it cannot use a cluster")
    t_render = time.perf_counter()
    icache = None
    try:
        s0 = 0
        while s0 < spp:
            c = min(chunk, spp - s0)
            n_items = npix * c
            if pooled is not None:
                then = (s0 + c, min(chunk, spp - s0 - c)) if s0 + c < spp else None
                n_rays, n_bad, ids = pooled.run_pass(s0, c, then=then)
                element_ids = ids if ids is not None else element_ids
                nonfinite += n_bad
                rays_total += n_rays
                s0 += c
                spp_done = s0
                if bar is not None:
                    bar.update(c)
                if on_pass is not None:
                    on_pass(spp_done)
                continue
            ev = ctx.launch(
                f"render {method}",
                k_render,
                (padded(n_items),),
                (LOCAL_SIZE,),
                *bvh.args,
                *sb.args,
                *buffers.RENDER_SAMPLES.pack(
                    camera=b_cam,
                    seed=seed,
                    sample0=s0,
                    chunk=c,
                    strata=strata,
                    max_depth=max_depth,
                    shadow_rays=shadow_rays,
                    pixel0=0,
                    n_items=n_items,
                    out=b_samples,
                    gather=b_gather,
                    ray_count=b_rays,
                ),
            )
            record = ctx.launcher.records[-1]
            rc = np.empty(n_items, np.uint32)
            cl.enqueue_copy(q, rc, b_rays, wait_for=[ev])
            if rec.extra_pass == methods.IRRADIANCE_CACHE:  # its gather rays count with the rest
                if icache is None:
                    icache = _new_cache(ctx, feats, bvh, sb, cam, W, seed)
                with ctx.launcher.host_phase("irradiance cache"):
                    rays_total += icache.render_pass(b_gather, b_samples, n_items, c, W, nch)
            elif gather_pass:  # its visibility rays count with the camera paths' rays
                rays_total += _reichert_pass(
                    ctx,
                    solution,
                    b_samples,
                    b_gather,
                    n_items,
                    nch,
                    seed + 7919 * (s0 + 1),
                    q,
                    chunk=c,
                    threshold=lightcut_threshold,
                    stats=gather_stats,
                    width=W,
                )
            if s0 == 0 and "element" in aovs:  # ids are not averaged: the first sample's element per pixel
                first = np.empty((n_items, nch, 4), np.float32)
                cl.enqueue_copy(q, first, b_samples)
                element_ids = first.reshape(npix, c, nch, 4)[:, 0, 1 + AOV_NAMES.index("element"), :3].copy()
            ctx.launch(
                "film gather",
                k_film,
                (padded(npix),),
                (LOCAL_SIZE,),
                *buffers.FILM_GATHER.pack(
                    seed=seed,
                    sample0=s0,
                    chunk=c,
                    strata=strata,
                    W=W,
                    H=H,
                    pixel0=0,
                    n_pixels=npix,
                    filter_type=FILTERS[fname],
                    radius=fradius,
                    stddev=fstddev,
                    samples=b_samples,
                    accum=b_accum,
                ),
            )
            q.finish()
            bad = rc >> 31
            if bad.any():
                nonfinite += int(bad.sum())
                rc &= np.uint32(0x7FFFFFFF)
            n_rays = int(rc.sum(dtype=np.int64))
            record.rays = n_rays  # the kernel counts its rays; the profile table shows Mrays/s
            rays_total += n_rays
            s0 += c
            spp_done = s0
            if bar is not None:
                bar.update(c)
            if on_pass is not None:
                on_pass(spp_done)
    except KeyboardInterrupt:
        if spp_done == 0:
            raise
        partial = True
        q.finish()
        log.warning("interrupted: returning the image of %d of %d samples per pixel", spp_done, spp)
    finally:
        if bar is not None:
            bar.close()
        if pooled is not None:
            pooled.cancel()  # passes a cluster started ahead of an interrupted render
    phases["render"] = time.perf_counter() - t_render
    if nonfinite:
        log.warning(
            "%d of %d samples had non-finite radiance (NaN/Inf); they are kept in the image "
            "(check emission magnitudes and the radiosity solution)",
            nonfinite,
            npix * spp_done,
        )
    if pooled is not None:
        accum = pooled.accum
    else:
        cl.enqueue_copy(q, accum, b_accum)
        q.finish()
    acc = accum.reshape(H, W, nch, 4)
    wsum = acc[:, :, 0, 3:4]
    inv = np.where(wsum > 0, 1.0 / np.maximum(wsum, 1e-30), 0.0)
    image = (acc[:, :, 0, :3] * inv).astype(np.float32)
    bad_pixels = int(np.sum(~np.isfinite(image).all(-1)))
    if bad_pixels and not nonfinite:  # finite samples whose filtered sum overflowed float32
        log.warning(
            "%d pixels are non-finite (NaN/Inf) after the film's filtered sum (float32 overflow: "
            "check emission magnitudes)",
            bad_pixels,
        )
    out = {}
    for name in aovs:
        if name == "element":
            out[name] = element_ids.reshape(H, W, 3).astype(np.float32)
        else:
            out[name] = (acc[:, :, 1 + AOV_NAMES.index(name), :3] * inv).astype(np.float32)
    if info:
        out["_info"] = RenderInfo(
            method,
            W,
            H,
            spp,
            spp_done,
            shadow_rays,
            max_depth,
            int(seed),
            partial,
            rays_total,
            time.perf_counter() - t_start,
            phases,
            solution.n_elements if solution is not None else None,
            int(device_bytes),
            pooled.figures() if pooled is not None else None,
            _lightcut.summarize(gather_stats, lightcut_threshold) if gather_pass else None,
        )
    return image, out


def _new_cache(ctx, feats, bvh, sb, cam, W, seed):
    """The irradiance cache of one render: kernels built for the scene's variant, radii clamped
    by the pixel's footprint (one pixel subtends ~2 tan(fov_x / 2) / W radians)."""
    prog = ctx.program("irrcache.cl", defines=feature_defines(feats))
    pixel_angle = 2.0 * float(np.tan(np.radians(cam.fov_x_degrees()) / 2)) / W
    # a record reaches at least 3 pixels, 6 on a 64-pixel-wide image: at 64 x 64 (Cornell box,
    # 256 elements, 4 and 16 spp) 6 gave the relMSE of 3 with 43 % of the records
    params = _irrcache.CacheParams(min_px=max(3.0, 384.0 / max(W, 1)))
    return _irrcache.IrradianceCache(
        ctx,
        prog,
        bvh.args,
        sb.args,
        seed=seed,
        params=params,
        eye=np.asarray(cam.to_world)[:3, 3],
        pixel_angle=pixel_angle,
    )


def _check_memory(ctx, W, H, n_items, nch, reichert):
    """Refuse a film that cannot fit the device (one clear error instead of a driver traceback)."""
    dev = ctx.devices[0]
    per_launch = n_items * nch * 16
    film = W * H * nch * 16
    total = per_launch + film + n_items * 4 + (n_items * 48 if reichert else 0)
    limit_alloc, limit_total = int(dev.max_mem_alloc_size), int(dev.global_mem_size)
    if max(per_launch, film) > limit_alloc or total > limit_total:
        raise RadiosityError(
            f"image {W}x{H} is too large for the device: the film needs {total / 2**30:.1f} GiB of device "
            f"memory ({max(per_launch, film) / 2**30:.1f} GiB in one buffer) but {dev.name.strip()} allows "
            f"{limit_alloc / 2**30:.1f} GiB per buffer and {limit_total / 2**30:.1f} GiB in all"
        )


def camera_rays(ctx, camera, film, aperture=None, width=None, height=None):
    """Device camera rays for film positions (N,2) in [0,1]^2 and aperture samples (N,2):
    (origins (N,3), directions (N,3), tmax (N,)). For tests against Camera.generate_ray."""
    film = np.asarray(film, np.float32).reshape(-1, 2)
    n = len(film)
    smp = np.zeros((n, 4), np.float32)
    smp[:, :2] = film
    if aperture is not None:
        smp[:, 2:] = np.asarray(aperture, np.float32).reshape(-1, 2)
    defines = {"RCL_METHOD_NORMALS": 1}
    if camera.kind == "thinlens" and camera.aperture_radius > 0:
        defines["RCL_HAS_THINLENS"] = 1
    prog = ctx.program("render.cl", defines=defines)
    mf = cl.mem_flags
    cam = buffers.pack_camera(camera, int(width or camera.width), int(height or camera.height))
    b_cam = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=cam)
    b_s = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=smp)
    out = np.empty((n, 2, 4), np.float32)
    b_o = cl.Buffer(ctx.cl, mf.WRITE_ONLY, out.nbytes)
    ctx.launch("camera rays", ctx.kernel(prog, "camera_rays"), (n,), None, b_cam, b_s, np.int32(n), b_o)
    cl.enqueue_copy(ctx.queue, out, b_o)
    ctx.queue.finish()
    return out[:, 0, :3], out[:, 1, :3], out[:, 0, 3]


def _reichert_pass(
    ctx, solution, b_samples, b_gather, n_items, nch, seed, q, chunk=1, threshold=None, stats=None, width=1
):
    """Reichert (1992): add rho/pi * sum_j (B_j - E_j) F(x->j) V(x,j) at each sample's gather point,
    through a lightcut shared by the samples of blocks of pixels (item = pixel * chunk + sample; image
    *width*) unless *threshold* is None. Returns the visibility rays the gather cast (its launches
    count them)."""

    g = np.empty((n_items, 3, 4), np.float32)
    cl.enqueue_copy(q, g, b_gather)
    samples = np.empty((n_items, nch, 4), np.float32)
    cl.enqueue_copy(q, samples, b_samples)
    q.finish()
    valid = g[:, 0, 3] > 0
    rays = 0
    if np.any(valid):
        idx = np.flatnonzero(valid)
        n0 = len(ctx.launcher.records)
        with ctx.launcher.host_phase("reichert gather"):
            if threshold is None:
                Hg = _gather.gather_indirect(
                    ctx, solution, g[idx, 0, :3], g[idx, 1, :3], seed=int(seed) & 0x7FFFFFFF
                )
            else:
                groups, max_group = _lightcut.render_groups(idx // max(int(chunk), 1), width)
                Hg, st = _lightcut.gather_lightcut(
                    ctx,
                    solution,
                    g[idx, 0, :3],
                    g[idx, 1, :3],
                    seed=int(seed) & 0x7FFFFFFF,
                    threshold=threshold,
                    groups=groups,
                    max_group=max_group,
                )
                _lightcut.accumulate(stats, st)
        rays = sum(int(r.rays) for r in ctx.launcher.records[n0:])
        add = g[idx, 2, :3] * np.asarray(Hg, np.float32)
        add[~np.isfinite(add)] = 0
        samples[idx, 0, :3] += add
        if nch > 1:
            spec = g[idx, 2, 3] > 0.5
            samples[idx[~spec], 2, :3] += add[~spec]  # AOV_INDIRECT
            samples[idx[spec], 3, :3] += add[spec]  # AOV_SPECULAR
        cl.enqueue_copy(q, b_samples, samples)
    return rays

"""``radiosity-cl render SCENE ... -o OUT.exr|OUT.png``: load, (solve), render, write.

Why: the command line is a thin shell around :func:`radiosity_cl.render.api.render`; it turns
options into arguments, shows a progress bar on stderr, writes the image atomically (a
partial image of the finished passes on Ctrl-C, marked in its metadata) and the stats JSON.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..errors import RadiosityError
from . import methods
from .buffers import AOV_NAMES


def add_render_options(p):
    """Options shared by ``render`` and ``profile``."""
    from ..cli import add_define_argument, add_device_argument

    p.add_argument(
        "scene", help="scene file (Mitsuba XML subset; a bare OBJ or PLY loads as a one-shape scene)"
    )
    p.add_argument(
        "--method",
        default=methods.DEFAULT,
        choices=list(methods.METHODS),
        type=lambda v: methods.ALIASES.get(v, v),  # applied before the choices are checked
        help=f"render method (default {methods.DEFAULT}): "
        + "; ".join(f"{m.name}: {m.description}" for m in methods.ALL),
    )
    p.add_argument(
        "--spp",
        type=int,
        default=None,
        help="samples per pixel (default: the scene's sample_count, else per method: "
        + _defaults("spp")
        + ")",
    )
    p.add_argument(
        "--shadow-rays",
        type=int,
        default=None,
        help="shadow rays per shading point (default per method: " + _defaults("shadow_rays") + ")",
    )
    p.add_argument("--width", type=int, default=None, help="image width (default: the scene's film)")
    p.add_argument("--height", type=int, default=None, help="image height (default: the scene's film)")
    p.add_argument("--elements", type=int, default=None, help="radiosity element target (when solving here)")
    p.add_argument("--solution", default=None, help="radiosity solution file from `radiosity-cl solve`")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="random seed (same seed, same image; default: the scene's sampler seed, else 0)",
    )
    p.add_argument(
        "--max-depth",
        type=int,
        default=None,
        help="longest path, Mitsuba's meaning (-1 unbounded; default: the scene's path "
        "integrator max_depth for path, else per method: " + _defaults("max_depth") + ")",
    )
    p.add_argument(
        "--aov",
        default="",
        help=f"comma-separated EXR layers: {','.join(AOV_NAMES)} (needs an .exr output: a PNG has no layers)",
    )
    p.add_argument(
        "--lightcut-threshold",
        default=None,
        help="reichert: relative error threshold of the cut through the element tree (default 0.02, "
        "Walter et al. 2005); 'off': the full gather over every element",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_device_argument(p)
    add_define_argument(p)


def _defaults(field):
    return ", ".join(f"{m.name} {getattr(m, field)}" for m in methods.ALL)


def check_counts(args):
    """The sample and depth options in the CLI's words (the library names its parameters)."""
    if args.spp is not None and args.spp <= 0:
        raise RadiosityError("--spp must be at least 1")
    if args.shadow_rays is not None and args.shadow_rays <= 0:
        raise RadiosityError("--shadow-rays must be at least 1")
    if args.max_depth is not None and (args.max_depth == 0 or args.max_depth < -1):
        raise RadiosityError("--max-depth must be -1 (unbounded) or at least 1")


def add_arguments(p):
    add_render_options(p)
    p.add_argument("-o", "--output", required=True, help="output image: .exr (linear float) or .png (sRGB)")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops (image x 2^exposure)")
    p.add_argument("--stats", default=None, help="write timings, rays, elements and memory to this JSON file")
    p.add_argument(
        "--denoise",
        action="store_true",
        help="denoise with Intel Open Image Denoise, guided by the albedo and normal AOVs (optional "
        "extra: pip install 'radiosity-cl[denoise]'); an .exr output keeps the noisy image as layer 'noisy'",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="spread the render's sample passes over the workers of this Dask scheduler "
        "(tcp://host:8786; optional extra: pip install 'radiosity-cl[cluster]'); the radiosity pass "
        "runs here",
    )


def parse_aovs(text):
    aovs = tuple(a.strip() for a in (text or "").split(",") if a.strip())
    bad = [a for a in aovs if a not in AOV_NAMES]
    if bad:
        raise RadiosityError(f"--aov: unknown layer(s) {', '.join(bad)} (choose from {', '.join(AOV_NAMES)})")
    return aovs


def check_options(args):
    """Refuse option values and combinations that would otherwise be ignored or misread."""
    for name in ("width", "height", "spp", "shadow_rays", "elements"):
        v = getattr(args, name, None)
        if v is not None and v < 1:
            raise RadiosityError(f"--{name.replace('_', '-')} must be at least 1, got {v}")
    if args.solution and args.elements is not None:
        raise RadiosityError(
            "--elements has no effect with --solution (the solution file fixes the "
            "elements); give one or the other"
        )


def prepare(args):
    """Context, scene and (optional) solution from parsed options."""
    from .. import Context
    from ..cli import parse_defines
    from ..scene import loader

    check_options(args)
    path = Path(args.scene)
    if path.is_dir():
        raise RadiosityError(f"{path}: is a directory, not a scene file")
    if not path.is_file():
        raise RadiosityError(f"{path}: no such scene file")
    defines = parse_defines(args.define)
    ctx = Context(args.device)
    with ctx.launcher.host_phase("load scene"):
        scene = loader.load_file(str(path), **defines)
    solution = None
    if not methods.get(args.method).needs_solution:
        for opt, given in (("--solution", args.solution), ("--elements", args.elements is not None)):
            if given:
                print(f"radiosity-cl: note: {opt} is not used by method {args.method}", file=sys.stderr)
    if args.solution:
        from ..radiosity.solution import Solution

        with ctx.launcher.host_phase("load solution"):
            solution = Solution.load(args.solution, scene)
    return ctx, scene, solution


def do_render(args, ctx, scene, solution, aovs, pool=None):
    """``(image, layers)``; with ``--denoise`` the image is denoised and ``layers['noisy']`` is the
    render itself (the guide AOVs stay only where ``--aov`` asked for them)."""
    if not getattr(args, "denoise", False):
        return _render(args, ctx, scene, solution, aovs, pool)
    from . import denoise

    image, layers = _render(args, ctx, scene, solution, denoise.with_guides(aovs), pool)
    with ctx.launcher.host_phase("denoise"):
        clean, seconds = denoise.denoise(image, layers)
    layers["_info"].phases["denoise"] = seconds
    kept = {k: v for k, v in layers.items() if k in aovs or k == "_info"}
    kept["noisy"] = image
    return clean, kept


def _render(args, ctx, scene, solution, aovs, pool=None):
    from . import api

    check_counts(args)
    return api.render(
        ctx,
        scene,
        method=args.method,
        spp=args.spp,
        shadow_rays=args.shadow_rays,
        width=args.width,
        height=args.height,
        solution=solution,
        elements=args.elements,
        seed=args.seed if args.seed is not None else scene.camera.seed if scene.camera else 0,
        max_depth=args.max_depth,
        aovs=aovs,
        progress=not args.quiet,
        info=True,
        lightcut_threshold=lightcut_threshold(getattr(args, "lightcut_threshold", None)),
        pool=pool,
    )


def lightcut_threshold(text):
    """--lightcut-threshold in the library's terms: a float >= 0, None for 'off'."""
    from .lightcut import DEFAULT_THRESHOLD

    if text is None:
        return DEFAULT_THRESHOLD
    if str(text).strip().lower() == "off":
        return None
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (v >= 0 and v < float("inf")):
        raise RadiosityError(f"--lightcut-threshold must be a number >= 0 or 'off', got {text!r}")
    return v


def stats_dict(ctx, info, scene, solution=None):
    rows = ctx.launcher.table()
    d = dict(
        method=info.method,
        width=info.width,
        height=info.height,
        spp=info.spp,
        spp_done=info.spp_done,
        shadow_rays=info.shadow_rays,
        max_depth=info.max_depth,
        seed=info.seed,
        partial=info.partial,
        rays=info.rays,
        seconds=info.seconds,
        rays_per_second=info.rays / info.seconds if info.seconds else None,
        phases=info.phases,
        n_elements=info.n_elements,
        n_triangles=int(len(scene.triangles)),
        device_bytes=info.device_bytes,
        devices=[d.name.strip() for d in ctx.devices],
        device_figures=info.devices,  # per device of the pool (None on one device)
        kernels=rows,
        builds=[dict(file=r.file, seconds=r.seconds, cached=r.cached) for r in ctx.programs.records],
    )
    try:
        import resource

        d["peak_host_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    except Exception:  # pragma: no cover
        pass
    if getattr(info, "gather", None):
        d["gather"] = info.gather
    if solution is not None and getattr(solution, "stats", None):
        d["radiosity"] = {k: v for k, v in solution.stats.items() if k not in ("residuals",)}
    return d


def run(args) -> int:
    from .film import write_image

    aovs = parse_aovs(args.aov)
    out = Path(args.output)
    if out.suffix.lower() not in (".exr", ".png"):
        raise RadiosityError(f"output {out}: unsupported image type {out.suffix!r} (use .exr or .png)")
    if aovs and out.suffix.lower() != ".exr":
        raise RadiosityError(
            f"--aov {','.join(aovs)}: a {out.suffix} image has no layers; write an .exr "
            "(e.g. -o out.exr) to keep them"
        )
    from ..output import check_writable

    check_writable(out)
    if args.denoise:
        from .denoise import _require

        _require()  # before minutes of rendering, not after
    if args.stats:
        check_writable(args.stats, "stats file")
    pool = None
    if getattr(args, "scheduler", None):  # before the scene loads: an unreachable one fails at once
        from ..cluster import ClusterPool

        pool = ClusterPool(args.scheduler)
    try:
        ctx, scene, solution = prepare(args)
        t0 = time.perf_counter()
        image, layers = do_render(args, ctx, scene, solution, aovs, pool)
    finally:
        if pool is not None:
            pool.close()
    info = layers.pop("_info")
    meta = dict(
        method=info.method,
        spp=info.spp_done,
        shadow_rays=info.shadow_rays,
        seed=info.seed,
        scene=str(args.scene),
        partial="1" if info.partial else "0",
    )
    if args.denoise:
        meta["denoiser"] = "Intel Open Image Denoise (RT filter, albedo + normal guides)"
    write_image(out, image, layers, meta, exposure=args.exposure)
    if args.stats:
        from ..output import atomic_path

        d = stats_dict(ctx, info, scene, solution)
        d["wall_seconds"] = time.perf_counter() - t0
        with atomic_path(args.stats, "stats file") as tmp:
            Path(tmp).write_text(json.dumps(d, indent=2, default=_json_default))
    if not args.quiet:
        state = " (partial: interrupted)" if info.partial else ""
        print(
            f"wrote {out} ({info.width}x{info.height}, {info.method}, {info.spp_done} spp, "
            f"{info.seconds:.2f} s, {info.rays / max(info.seconds, 1e-9) / 1e6:.1f} Mrays/s){state}",
            file=sys.stderr,
        )
    return 130 if info.partial else 0


def _json_default(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)

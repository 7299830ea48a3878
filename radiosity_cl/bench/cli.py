"""``radiosity-cl bench``: speed against error across scenes x methods x settings x devices.

Why: the command a user runs to learn which method gives the least error for the time they
have, on their scene and device; and the gate (``--compare``) that says what got slower or
less accurate than a baseline. Writes ``OUT/bench.json`` (rows, see :mod:`.schema`),
``OUT/summary.md`` and ``OUT/plots/*.png``. Exit codes: 0 ok, 1 ``--compare`` found a
regression, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import RadiosityError
from ..radiosity import DEFAULT_SOLVER
from ..render import methods as _methods
from .report import DEFAULT_BUDGETS

#: every method that estimates the image (the debug views left out)
DEFAULT_METHODS = ",".join(_methods.names(debug=False))
_DEFAULT_BUDGETS = ",".join(f"{b:g}" for b in DEFAULT_BUDGETS)


def _int_list(text: str, what: str) -> list[int]:
    try:
        vals = [int(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise RadiosityError(f"--{what} {text!r}: expected a comma-separated list of integers") from None
    if not vals or any(v < 1 for v in vals):
        raise RadiosityError(f"--{what} {text!r}: expected positive integers")
    return vals


def _budgets(text: str) -> list[float]:
    try:
        vals = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise RadiosityError(f"--budgets: expected comma-separated seconds, got {text!r}") from None
    if not vals or any(not (v > 0) or v == float("inf") for v in vals):
        raise RadiosityError(f"--budgets: expected positive seconds, got {text!r}")
    return sorted(vals)


def _rays_per_element(text):
    if str(text).lower() == "auto":
        return None
    return _int_list(text, "rays-per-element")[0]


def _method_spp(items, methods, what="method-spp") -> dict:
    out = {}
    for item in items or ():
        name, sep, levels = item.partition("=")
        if not sep or name.strip() not in methods:
            raise RadiosityError(
                f"--{what} {item!r}: expected METHOD=LIST with METHOD one of {', '.join(methods)}"
            )
        out[name.strip()] = _int_list(levels, what)
    return out


def add_arguments(p):
    from ..cli import add_define_argument, add_device_argument

    p.add_argument(
        "scenes",
        nargs="*",
        metavar="SCENE",
        help="scene XML files or names under scenes/ (default: the Cornell box); SCENE@WxH gives "
        "that scene its own image size (e.g. cornell_glossy@64x52)",
    )
    p.add_argument("--methods", default=DEFAULT_METHODS, help=f"comma-separated (default {DEFAULT_METHODS})")
    p.add_argument(
        "--budgets",
        default=_DEFAULT_BUDGETS,
        help=f"time budgets in seconds of the equal-time table against Mitsuba (default {_DEFAULT_BUDGETS})",
    )
    p.add_argument("--spp", default="1,4,16", help="samples per pixel, comma-separated (default 1,4,16)")
    p.add_argument(
        "--denoise",
        default="path,rushmeier",
        help="methods that also get denoised rows, METHOD+denoise (Open Image Denoise on a render "
        "with the albedo/normal AOVs, timed); 'none' for none (default path,rushmeier, where pyoidn "
        "is installed and the methods run)",
    )
    p.add_argument(
        "--method-spp",
        action="append",
        default=[],
        metavar="METHOD=LIST",
        help="spp levels for one method instead of --spp (repeatable), e.g. reichert=1,4",
    )
    p.add_argument(
        "--method-elements",
        action="append",
        default=[],
        metavar="METHOD=LIST",
        help="element counts for one radiosity method instead of --elements (repeatable)",
    )
    p.add_argument(
        "--elements",
        default="256,1024",
        help="radiosity element counts for "
        + "/".join(_methods.names(needs_solution=True))
        + " (default 256,1024)",
    )
    p.add_argument(
        "--devices",
        default=None,
        help="'all' or a comma-separated list of anything --device accepts; 'cpu:split=2' is one "
        "configuration (default: --device)",
    )
    add_device_argument(p)
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--height", type=int, default=64)
    p.add_argument("--shadow-rays", type=int, default=1)
    p.add_argument(
        "--rays-per-element",
        default="256",
        help="form-factor rays per element (default 256: fixed work); 'auto' lets the engine pick "
        "by a pilot pass",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="fixed Jacobi sweeps (default: sweep to the solver's tolerance, the same work for the "
        "same scene and seed)",
    )
    p.add_argument(
        "--solver",
        default=DEFAULT_SOLVER,
        help=f"first-pass solver of the radiosity methods (default {DEFAULT_SOLVER}, the engine's: the bench "
        "measures what a user gets; bench.json files made before 2026-12-20 used jacobi)",
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="repeats of every configuration, seeds SEED..SEED+N-1: their spread is the noise "
        "--compare measures against (default 1)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mitsuba-spp", default="1,4,16,64", help="spp levels of the Mitsuba 3 peer curve")
    p.add_argument("--no-mitsuba", action="store_true", help="no Mitsuba peer curve")
    p.add_argument(
        "--reference",
        default=None,
        help="reference EXR (one scene); default: tests/data/references, "
        "benchmarks/references, else Mitsuba (cached)",
    )
    p.add_argument(
        "--reference-spp", type=int, default=1024, help="spp of a Mitsuba-made reference (default 1024)"
    )
    add_define_argument(p)
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny preset for a smoke run: 32x32, spp 1,4, elements 64,256, Mitsuba 1,4, reference 256 spp",
    )
    p.add_argument("-o", "--output", default="bench_results", help="output folder (default bench_results)")
    p.add_argument(
        "--from-json",
        default=None,
        metavar="FILE",
        help="do not run: report (and --compare) the rows of an earlier bench.json",
    )
    p.add_argument(
        "--compare",
        default=None,
        metavar="BASELINE.json",
        help="print what got slower or less accurate than BASELINE beyond noise; exit 1 if anything did",
    )
    p.add_argument(
        "--k", type=float, default=3.0, help="--compare: multiples of the pooled per-run std (default 3)"
    )
    p.add_argument(
        "--time-floor", type=float, default=0.10, help="--compare: relative time floor (default 0.10)"
    )
    p.add_argument(
        "--time-abs", type=float, default=0.005, help="--compare: absolute time floor, s (default 0.005)"
    )
    p.add_argument(
        "--error-floor", type=float, default=0.05, help="--compare: relative relMSE floor (default 0.05)"
    )
    p.add_argument(
        "--device-figures",
        action="store_true",
        help="also run the stage benchmarks that exist (benchmarks/rays.py, radiosity.py, gather.py; small "
        "settings) and report their engine/device ratios beside the rows",
    )
    p.add_argument(
        "--normalize-by-peer",
        action="store_true",
        help="--compare: divide the new run's engine times by how much slower the Mitsuba peer "
        "got on the same scene (machine load), see radiosity_cl/bench/compare.py",
    )
    p.add_argument("--no-plots", action="store_true")
    p.add_argument(
        "--no-warmup", action="store_true", help="skip the warm-up (builds then land in the first rows)"
    )
    p.add_argument(
        "--flip",
        action="store_true",
        help="also score images with HDR-FLIP (needs the optional flip-evaluator package; about 1 s "
        "per 64x64 image on a 2-core machine)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the grid's cells (a scene on a device configuration; the Mitsuba peer per scene) as "
        "tasks on the workers of a Dask scheduler (tcp://host:8786; the 'cluster' extra), each cell "
        "on one worker's devices as it runs here; start each worker with --nthreads 1",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def resolve_scene(arg: str) -> str:
    from .runner import default_scene

    p = Path(arg)
    if p.is_file():
        return str(p)
    named = Path(default_scene()).parent.parent / arg / "scene.xml"
    if named.is_file():
        return str(named)
    raise RadiosityError(f"scene {arg!r}: no such file, and no scenes/{arg}/scene.xml")


def _denoise_methods(text, methods) -> list[str]:
    """The ``--denoise`` list: methods of this run; empty (with a note) where pyoidn is missing."""
    from ..render import denoise

    names = [] if text.strip().lower() == "none" else [m.strip() for m in text.split(",") if m.strip()]
    every = _methods.names(debug=False)
    unknown = [m for m in names if m not in every]
    if unknown:
        raise RadiosityError(f"--denoise: unknown {unknown} (choose from {', '.join(every)}, or none)")
    names = [m for m in names if m in methods]
    ok, why = denoise.available()
    if names and not ok:
        print(f"radiosity-cl bench: note: no denoised rows (pyoidn does not import: {why})", file=sys.stderr)
        return []
    return names


def config_from_args(args):
    from ..cli import parse_defines
    from .runner import ALL_METHODS, BenchConfig, default_scene, parse_devices

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in ALL_METHODS]
    if unknown or not methods:
        raise RadiosityError(f"--methods: unknown {unknown} (choose from {', '.join(ALL_METHODS)})")
    if args.width < 1 or args.height < 1 or args.repeat < 1 or args.shadow_rays < 0:
        raise RadiosityError("--width/--height/--repeat must be >= 1 and --shadow-rays >= 0")
    scenes, sizes = [], {}
    for spec in args.scenes:
        name, _, size = spec.rpartition("@") if "@" in spec else (spec, "", "")
        path = resolve_scene(name)
        scenes.append(path)
        if size:
            try:
                w, h = (int(v) for v in size.lower().split("x"))
                assert w > 0 and h > 0
            except (ValueError, AssertionError):
                raise RadiosityError(f"scene {spec!r}: expected SCENE@WIDTHxHEIGHT") from None
            sizes[path] = [w, h]
    scenes = scenes or [default_scene()]
    devices = parse_devices(args.devices if args.devices is not None else args.device)
    cfg = BenchConfig(
        scenes=scenes,
        methods=methods,
        spp=_int_list(args.spp, "spp"),
        elements=_int_list(args.elements, "elements"),
        devices=devices,
        sizes=sizes,
        width=args.width,
        height=args.height,
        shadow_rays=args.shadow_rays,
        rays_per_element=_rays_per_element(args.rays_per_element),
        iterations=args.iterations,
        solver=args.solver,
        repeat=args.repeat,
        seed=args.seed,
        mitsuba_spp=[] if args.no_mitsuba else _int_list(args.mitsuba_spp, "mitsuba-spp"),
        reference_spp=args.reference_spp,
        reference=args.reference,
        defines=parse_defines(args.define),
        warmup=not args.no_warmup,
        flip=args.flip,
        method_spp=_method_spp(args.method_spp, methods),
        method_elements=_method_spp(args.method_elements, methods, "method-elements"),
        denoise=_denoise_methods(args.denoise, methods),
        budgets=_budgets(args.budgets),
    )
    if args.quick:
        cfg.width, cfg.height, cfg.spp, cfg.elements = 32, 32, [1, 4], [64, 256]
        cfg.mitsuba_spp = [] if args.no_mitsuba else [1, 4]
        cfg.reference_spp = 256
    return cfg


def dump_document(doc: dict) -> str:
    """JSON with one row per line (readable, and diffs of a committed run stay small)."""
    head = {k: v for k, v in doc.items() if k != "rows"}
    text = json.dumps(head, indent=1)
    rows = ",\n".join("  " + json.dumps(r, separators=(",", ":")) for r in doc["rows"])
    return text[:-2] + ',\n "rows": [\n' + rows + "\n ]\n}\n"


def run(args, engine=None, reference_fn=None, peer=None) -> int:
    """The subcommand; *engine*, *reference_fn*, *peer* are for tests (see :func:`runner.run_bench`)."""
    from ..output import atomic_path
    from .compare import Thresholds, compare, format_findings, load_document
    from .report import write_report
    from .schema import validate_document

    outdir = Path(args.output)
    base = load_document(args.compare) if args.compare else None  # a bad baseline fails before a long run
    if args.from_json:
        doc = load_document(args.from_json)
    else:
        from .runner import run_bench

        cfg = config_from_args(args)
        doc = run_bench(
            cfg,
            engine=engine,
            reference_fn=reference_fn,
            peer=peer,
            quiet=args.quiet,
            scheduler=getattr(args, "scheduler", None),
        )
        if args.device_figures:
            from .device_figures import run_scripts

            if not args.quiet:
                print("[bench] device figures: running benchmarks/*.py", file=sys.stderr)
            doc["device_figures"] = run_scripts()
        validate_document(doc, "this run")
        outdir.mkdir(parents=True, exist_ok=True)
        with atomic_path(outdir / "bench.json") as tmp:
            tmp.write_text(dump_document(doc))
    if not args.no_plots:
        summary, plots = write_report(doc, outdir)
        if not args.quiet:
            print(f"[bench] wrote {summary} and {len(plots)} plot(s)", file=sys.stderr)
    failures = doc.get("failures") or []
    for f in failures:
        print(
            f"radiosity-cl bench: {f['scene']} on {f['device']}: {f['what']} {f.get('method') or ''} "
            f"spp={f.get('spp')} elements={f.get('elements')} failed: {f['error']}",
            file=sys.stderr,
        )
    if base is not None:
        th = Thresholds(
            k=args.k, time_floor=args.time_floor, time_abs=args.time_abs, error_floor=args.error_floor
        )
        findings = compare(base["rows"], doc["rows"], th, normalize_by_peer=args.normalize_by_peer)
        if args.normalize_by_peer:
            from .compare import peer_factors

            factors = peer_factors(base["rows"], doc["rows"])
            print(
                "machine slowdown from the Mitsuba peer (new/base, engine times divided by it): "
                + (
                    ", ".join(f"{k} {v:.2f}x" for k, v in sorted(factors.items()))
                    or "no peer rows in both runs"
                )
            )
        lb, ln = (d.get("machine", {}).get("loadavg_start") for d in (base, doc))
        if lb and ln:  # times from a busier machine are not comparable: say how busy each was
            print(
                f"load average at the start: baseline {lb[0]:.2f}, this run {ln[0]:.2f} "
                f"({base.get('machine', {}).get('cpu_count')} vs "
                f"{doc.get('machine', {}).get('cpu_count')} cores)"
            )
        print(format_findings(findings, th))
        if any(f["regression"] for f in findings):
            return 1
    if doc.get("partial"):
        return 130
    return 2 if failures and not args.from_json else 0

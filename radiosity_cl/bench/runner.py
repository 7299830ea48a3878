"""The benchmark runner: scenes x devices x methods x settings, fixed work, one JSON row per run.

Why: speed-against-error numbers are only comparable when every run does a fixed amount of
work (no adaptive stops, no time budgets) and when every second is attributed to a phase
from the same records the ``profile`` command reads (the launch wrapper's events, the host
phases, the program cache's build records). The engine is reached through :class:`Engine`
so tests can inject a stand-in, and so the runner does not care which module owns a stage.

Order of work (per device configuration, per scene):
1. load the scene (timed: ``seconds.load``) and find its reference image;
2. warm-up: one untimed solve (smallest element count) and one untimed render per method and
   spp level, whose cold kernel builds are the rows' ``seconds.build`` (builds are not part of
   ``total``; drivers such as PoCL also compile per launch size, so every size is warmed);
3. for each repeat r (seed = base seed + r): one solve per element count, shared by every
   radiosity-based method and spp of that repeat (its seconds are charged to each row that
   uses it), then one render per method x spp (x element count for radiosity methods).
Mitsuba 3 then renders the same XML file at each ``mitsuba_spp`` on the same machine.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import os
import platform
import sys
import time
import weakref
from pathlib import Path

import numpy as np

from ..radiosity import DEFAULT_SOLVER
from ..render import methods as _methods
from . import metrics
from .references import MitsubaPeer, Reference, find_reference_file, mitsuba_reference, scene_name
from .report import DEFAULT_BUDGETS, DENOISE_SUFFIX
from .schema import FORMAT_VERSION, PHASES, validate_row

log = logging.getLogger(__name__)

#: every method that estimates the image (the debug views left out)
ALL_METHODS = _methods.names(debug=False)
#: Methods that read a radiosity solution (they get an ``elements`` axis and a solve per count).
RADIOSITY_METHODS = frozenset(_methods.names(needs_solution=True))


@dataclasses.dataclass
class BenchConfig:
    scenes: list[str]
    methods: list[str] = dataclasses.field(default_factory=lambda: list(ALL_METHODS))
    spp: list[int] = dataclasses.field(default_factory=lambda: [1, 4, 16])
    elements: list[int] = dataclasses.field(default_factory=lambda: [256, 1024])
    devices: list[str] = dataclasses.field(default_factory=lambda: ["cpu"])
    width: int = 64
    height: int = 64
    shadow_rays: int = 1
    rays_per_element: int | None = 256  # fixed work: None lets the engine pick K by a pilot pass
    solver: str = DEFAULT_SOLVER
    repeat: int = 1
    seed: int = 0
    mitsuba_spp: list[int] = dataclasses.field(default_factory=lambda: [1, 4, 16, 64])
    iterations: int | None = None  # fixed Jacobi sweeps (default: the solver's tolerance)
    reference_spp: int = 1024
    reference: str | None = None  # an explicit reference EXR (one scene only)
    defines: dict = dataclasses.field(default_factory=dict)
    warmup: bool = True
    flip: bool = False  # HDR-FLIP where flip-evaluator is installed (slow: ~1 s per 64x64 image)
    method_spp: dict = dataclasses.field(default_factory=dict)  # method -> spp levels instead of ``spp``
    method_elements: dict = dataclasses.field(default_factory=dict)  # method -> element counts instead
    sizes: dict = dataclasses.field(default_factory=dict)  # scene path -> [width, height] instead
    # methods that also get a denoised row ("METHOD+denoise": its own render with the guide AOVs,
    # then Open Image Denoise, both timed)
    denoise: list[str] = dataclasses.field(default_factory=list)
    # time budgets (s) of the report's equal-time table
    budgets: list = dataclasses.field(default_factory=lambda: list(DEFAULT_BUDGETS))

    def for_scene(self, scene_path: str) -> BenchConfig:
        """This configuration with the scene's own image size, if it has one."""
        size = self.sizes.get(scene_path)
        return dataclasses.replace(self, width=int(size[0]), height=int(size[1])) if size else self

    def spp_for(self, method: str) -> list[int]:
        return list(self.method_spp.get(method) or self.spp)

    def elements_for(self, method: str) -> list:
        if method not in RADIOSITY_METHODS:
            return [None]
        return list(self.method_elements.get(method) or self.elements)

    def solve_elements(self) -> list[int]:
        """Every element count some radiosity method of the run needs (one solve each per repeat)."""
        return sorted({n for m in self.methods if m in RADIOSITY_METHODS for n in self.elements_for(m)})

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


# {{{ the engine as the runner sees it


class Engine:
    """The real engine. A stand-in for tests implements the same methods."""

    #: One Context per device spec for the process: program builds stay cached across runs, and a
    #: PoCL context is never released while LLVM still holds IR of another (PoCL aborts the process).
    _contexts: dict = {}

    def context(self, spec: str):
        from ..context import Context

        if spec not in Engine._contexts:
            Engine._contexts[spec] = Context(spec)
        ctx = Engine._contexts[spec]
        ctx.launcher.clear()
        return ctx

    def describe(self, ctx, spec: str) -> dict:
        from ..device.devices import describe

        infos = [describe(d, i) for i, d in enumerate(ctx.devices)]
        first = infos[0]
        return dict(
            spec=str(spec),
            name=" + ".join(i.name for i in infos),
            platform=first.platform,
            driver=first.driver_version,
            compute_units=sum(i.compute_units for i in infos),
            sub_devices=len(infos),
            opencl_version=first.opencl_version,
            device_type=first.device_type,
        )

    def load(self, path: str, width: int, height: int, spp: int, defines: dict):
        import radiosity_cl

        return radiosity_cl.load_file(path, width=width, height=height, spp=spp, **defines)

    def solve(self, ctx, scene, elements, rays_per_element, solver, seed, iterations=None):
        from ..radiosity import api

        kw = {}
        if iterations:  # fixed sweep count: tolerance 0 never stops early
            kw.update(tol=0.0, max_iterations=int(iterations))
        return api.solve(
            ctx, scene, elements=elements, rays_per_element=rays_per_element, solver=solver, seed=seed, **kw
        )

    def render(
        self, ctx, scene, method, spp, shadow_rays, width, height, solution, elements, seed, denoise=False
    ):
        """The image, and what the renderer reports about itself (rays traced, its buffer bytes).
        With *denoise*, the render carries the guide AOVs and the image is denoised (timed here)."""
        from ..render import api
        from ..render import denoise as _denoise

        image, aovs = api.render(
            ctx,
            scene,
            method=method,
            spp=spp,
            shadow_rays=shadow_rays,
            width=width,
            height=height,
            solution=solution,
            elements=elements,
            seed=seed,
            info=True,
            aovs=_denoise.GUIDES if denoise else (),
        )
        if denoise:
            with ctx.launcher.host_phase("denoise"):
                image, _ = _denoise.denoise(image, aovs)
        info = aovs.get("_info")
        if info is None:
            return image
        if getattr(info, "partial", False):
            from ..errors import RadiosityError

            raise RadiosityError(f"{method}: the render stopped after {info.spp_done} of {spp} spp")
        return image, dict(
            rays=int(info.rays),
            device_bytes=int(info.device_bytes),
            phases={k: float(v) for k, v in (info.phases or {}).items()},
            devices=getattr(info, "devices", None),
        )


def engine_available() -> tuple[bool, str]:
    """Whether the real loader, solver and renderer are importable (and why not)."""
    import importlib

    for mod in ("radiosity_cl.scene.loader", "radiosity_cl.radiosity.api", "radiosity_cl.render.api"):
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            return False, f"{mod}: {exc}"
    return True, ""


# }}}


# {{{ memory accounting


class BufferTracker:
    """Live and peak bytes of every ``pyopencl.Buffer`` created while active.

    Why: PoCL reports no per-process device memory use, so the benchmark counts what the engine
    allocates: ``pyopencl.Buffer`` is replaced by a subclass that adds each buffer's size on
    creation and subtracts it when the Python object is freed (``pyopencl.array`` allocates
    through it too). Buffers created before :meth:`__enter__` are not seen; images and other
    non-buffer memory objects are not counted. Reported as source ``"pyopencl.Buffer accounting"``.
    """

    source = (
        "pyopencl.Buffer accounting: peak bytes of the buffers the row's own solve and render "
        "allocated (buffers that already existed, e.g. a BVH cached in the warm-up, not counted)"
    )

    def __init__(self):
        self.live = 0
        self.peak = 0
        self.base = 0
        self._orig = None

    def reset_peak(self):
        """Start a measurement: :attr:`peak_delta` counts from the bytes live now."""
        self.peak = self.base = self.live

    @property
    def peak_delta(self) -> int:
        return self.peak - self.base

    @property
    def live_delta(self) -> int:
        return self.live - self.base

    def _freed(self, n):
        self.live -= n

    def __enter__(self):
        try:
            import pyopencl as cl
        except ImportError:
            return self
        self._orig = orig = cl.Buffer
        tracker = self

        class TrackedBuffer(orig):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                n = int(self.size)
                tracker.live += n
                tracker.peak = max(tracker.peak, tracker.live)
                weakref.finalize(self, tracker._freed, n)

        TrackedBuffer.__name__ = TrackedBuffer.__qualname__ = "Buffer"
        cl.Buffer = TrackedBuffer
        return self

    def __exit__(self, *exc):
        if self._orig is not None:
            import pyopencl as cl

            cl.Buffer = self._orig
            self._orig = None
        return False


# }}}


# {{{ attributing records to phases

#: words of the engine's launch and host-phase names (``ctx.launch``, ``launcher.host_phase``)
_PHASE_WORDS = (
    ("bvh", ("bvh",)),
    ("meshing", ("mesh",)),
    ("form_factors", ("formfactor",)),
    ("solve", ("jacobi",)),
    ("load", ("load",)),
)


def phase_of(name: str, default: str) -> str:
    """The benchmark phase of a launch or host-phase record named *name*."""
    low = name.lower().replace("[host]", "").strip()
    for phase, words in _PHASE_WORDS:
        if any(w in low for w in words):
            return phase
    return default


def _apply_render_report(span, extra: dict):
    """Prefer what the renderer reports about itself: its sample loop's wall time as ``render``
    (kernel event durations can add up to more than the wall time when launches overlap), its BVH
    and scene upload as ``bvh``, and the rays it counted."""
    phases = extra.get("phases") or {}
    if isinstance(phases.get("render"), (int, float)):
        span.phases["render"] = float(phases["render"])
        span.phases["bvh"] = float(phases.get("bvh_upload", span.phases["bvh"]))
        span.ray_seconds = span.phases["render"] if extra.get("rays") else span.ray_seconds
    if extra.get("rays"):
        span.rays = int(extra["rays"])
        span.ray_seconds = span.ray_seconds or span.phases["render"]


def _ctx_records(ctx):
    launcher = getattr(ctx, "launcher", None)
    return launcher.records if launcher is not None else []


def _ctx_builds(ctx):
    programs = getattr(ctx, "programs", None)
    return programs.records if programs is not None else []


class Span:
    """What the engine recorded between :meth:`start` and :meth:`stop` on one context."""

    def __init__(self, ctx, default_phase: str):
        self.ctx = ctx
        self.default = default_phase
        self.phases = {p: 0.0 for p in PHASES}
        self.rays = 0
        self.ray_seconds = 0.0
        self.build = 0.0
        self.wall = 0.0

    def __enter__(self):
        self._r0 = len(_ctx_records(self.ctx))
        self._b0 = len(_ctx_builds(self.ctx))
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, exc_type, *rest):
        finish = getattr(self.ctx, "finish", None)
        if exc_type is None and finish is not None:
            finish()
        self.wall = time.perf_counter() - self._t0
        if exc_type is not None:
            return False
        for rec in _ctx_records(self.ctx)[self._r0 :]:
            secs = rec.seconds()
            self.phases[phase_of(rec.name, self.default)] += secs
            if rec.rays:
                self.rays += int(rec.rays)
                self.ray_seconds += secs
        self.build = sum(
            b.seconds for b in _ctx_builds(self.ctx)[self._b0 :] if not getattr(b, "cached", False)
        )
        return False


#: ``solution.stats["timings"]`` keys of the radiosity pass -> benchmark phase (summed per phase).
#: ``pilot`` (the pass that picks rays per element when none is given) counts as form factors.
_STAT_PHASES = {
    "bvh_upload": "bvh",
    "meshing": "meshing",
    "form_factor_trace": "form_factors",
    "form_factor_assembly": "form_factors",
    "pilot": "form_factors",
    "solve": "solve",
    "gather": "solve",
}


def stats_phases(stats) -> dict[str, float]:
    """Phase seconds the radiosity pass reports in ``solution.stats['timings']`` (or 'seconds')."""
    if not isinstance(stats, dict):
        return {}
    src = next((stats[k] for k in ("timings", "seconds") if isinstance(stats.get(k), dict)), stats)
    out: dict[str, float] = {}
    for key, val in src.items():
        k = str(key).lower()
        for suffix in ("_seconds", "_s", "_time"):
            if k.endswith(suffix):
                k = k[: -len(suffix)]
        if k in _STAT_PHASES and isinstance(val, (int, float)) and not isinstance(val, bool):
            out[_STAT_PHASES[k]] = out.get(_STAT_PHASES[k], 0.0) + float(val)
    return out


def _jsonable(obj, depth=0):
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict) and depth < 3:
        return {
            str(k): _jsonable(v, depth + 1)
            for k, v in obj.items()
            if not isinstance(v, (np.ndarray, bytes)) and not callable(v)
        }
    if isinstance(obj, (list, tuple)) and depth < 3 and len(obj) <= 64:
        return [_jsonable(v, depth + 1) for v in obj]
    return None


def _solution_stats(solution) -> dict:
    stats = getattr(solution, "stats", None)
    if dataclasses.is_dataclass(stats) and not isinstance(stats, type):
        stats = dataclasses.asdict(stats)
    return stats if isinstance(stats, dict) else {}


def _element_count(solution) -> int | None:
    for attr in ("n_elements", "num_elements", "element_count"):
        v = getattr(solution, attr, None)
        if isinstance(v, (int, np.integer)):
            return int(v)
    for attr in ("B", "radiosity"):
        v = getattr(solution, attr, None)
        if isinstance(v, np.ndarray) and v.ndim >= 1:
            return int(v.shape[0])
    return None


def _engine_memory(stats: dict) -> int | None:
    for key in ("device_bytes_peak", "device_bytes", "memory_bytes", "peak_device_bytes"):
        v = stats.get(key)
        if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            return int(v)
    return None


# }}}


def machine_info() -> dict:
    info = dict(
        hostname=platform.node(),
        system=platform.platform(),
        python=sys.version.split()[0],
        cpu_count=os.cpu_count(),
        processor=platform.processor() or platform.machine(),
    )
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def _project_version() -> str:
    from .. import __version__

    return __version__


def _progress(msg: str, quiet: bool):
    if not quiet:
        print(f"[bench] {msg}", file=sys.stderr, flush=True)


def get_reference(config: BenchConfig, scene_path: str, quiet=True) -> Reference:
    if config.reference:
        from .references import read_exr

        chans = read_exr(config.reference)
        return Reference(chans["RGB"], None, "given", str(config.reference), None)
    ref = find_reference_file(
        scene_path, config.width, config.height, max_depth=int(config.defines.get("max_depth", -1))
    )
    if ref is None:
        _progress(
            f"no reference file for {scene_name(scene_path)} at {config.width}x{config.height}: "
            f"rendering one with Mitsuba ({config.reference_spp} spp, cached)",
            quiet,
        )
        ref = mitsuba_reference(scene_path, config.width, config.height, config.reference_spp, config.defines)
    return ref


def run_bench(
    config: BenchConfig, engine=None, reference_fn=None, peer=None, quiet: bool = True, scheduler=None
) -> dict:
    """Run the suite described by *config*; return the benchmark document (rows validated).

    *engine*: the :class:`Engine` (default: the real one); *reference_fn(config, scene_path)*
    returns a :class:`Reference` (default: :func:`get_reference`); *peer*: the Mitsuba peer
    (default :class:`MitsubaPeer`; ``None`` is replaced by it, pass ``False`` for none).
    *scheduler*: a Dask scheduler's address or a ``distributed.Client``: the grid's cells run as
    Dask tasks on its workers (:func:`_cluster_cells`).
    """
    if scheduler is not None:
        return _run_on_cluster(config, scheduler, engine, reference_fn, peer, quiet)
    engine = engine or Engine()
    reference_fn = reference_fn or (lambda cfg, path: get_reference(cfg, path, quiet))
    if peer is None:
        peer = MitsubaPeer() if config.mitsuba_spp else False
    version = _project_version()
    load_start = _loadavg()
    rows: list[dict] = []
    if config.reference and len(config.scenes) != 1:
        from ..errors import RadiosityError

        raise RadiosityError("--reference names one image: use it with exactly one scene")

    references = {}
    for scene_path in config.scenes:
        references[scene_path] = reference_fn(config.for_scene(scene_path), scene_path)

    failures: list[dict] = []
    partial = False
    try:
        for spec in config.devices:
            ctx = engine.context(spec)
            device = engine.describe(ctx, spec)
            _progress(f"device {spec}: {device['name']}", quiet)
            for scene_path in config.scenes:
                rows.extend(
                    _bench_scene(
                        config.for_scene(scene_path),
                        engine,
                        ctx,
                        device,
                        scene_path,
                        references[scene_path],
                        version,
                        quiet,
                        failures,
                    )
                )
        if peer:
            for scene_path in config.scenes:
                rows.extend(
                    _bench_peer(
                        config.for_scene(scene_path), peer, scene_path, references[scene_path], version, quiet
                    )
                )
    except KeyboardInterrupt:  # keep what was measured; the document says it is partial
        partial = True
        _progress(f"interrupted: keeping the {len(rows)} rows measured so far", quiet)

    # FLIP after all timing: its worker threads must not compete with a timed run
    pending = [r for r in rows if "_flip" in r]
    if pending:
        _progress(f"FLIP of {len(pending)} images", quiet)
    for row in pending:
        image, reference = row.pop("_flip")
        row["error"]["flip"] = metrics.flip(image, reference) if np.all(np.isfinite(image)) else None
    for row in rows:
        validate_row(row)
    machine = machine_info()
    machine.update(loadavg_start=load_start, loadavg_end=_loadavg())  # other work on the machine skews times
    source = source_info()
    return dict(
        format_version=FORMAT_VERSION,
        tool="radiosity-cl bench",
        project_version=version,
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        machine=machine,
        config=config.as_dict(),
        rows=rows,
        failures=failures,
        partial=partial,
        source=source,
    )


def _worker_name() -> str | None:
    try:
        from distributed import get_worker  # noqa: PLC0415 (runs on a Dask worker)

        return get_worker().address
    except (ImportError, ValueError):
        return None


def _bench_cell(config, spec, scene_path, ref, version, engine=None):
    """One cell of the grid on a Dask worker: one scene on one device configuration, warm-up,
    solves and renders exactly as :func:`run_bench` runs them in one process (``_bench_scene``), on
    the worker's devices. Returns (rows, failures, worker)."""
    import platform  # noqa: PLC0415

    engine = engine or Engine()
    ctx = engine.context(spec)
    worker = _worker_name()
    device = dict(engine.describe(ctx, spec), host=platform.node(), worker=worker)
    failures: list[dict] = []
    rows = _bench_scene(
        config.for_scene(scene_path), engine, ctx, device, scene_path, ref, version, True, failures
    )
    return rows, failures, worker


def _peer_cell(config, peer, scene_path, ref, version):
    """The Mitsuba peer's rows of one scene on a Dask worker: (rows, [], worker)."""
    import platform  # noqa: PLC0415

    rows = _bench_peer(config.for_scene(scene_path), peer, scene_path, ref, version, True)
    for r in rows:
        r["device"] = dict(r["device"], host=platform.node(), worker=_worker_name())
    return rows, [], _worker_name()


def _run_on_cluster(config, scheduler, engine, reference_fn, peer, quiet) -> dict:
    """:func:`run_bench` with every cell of the grid (a scene on a device configuration, and each
    scene's peer rows) a Dask task (Rocklin 2015): each runs on one worker as the cell runs in one
    process (its own warm-up, then the repeats: solves shared by methods and spp, timed renders),
    so its rows mean what a local run's mean; the worker's host and address are added to each
    row's device. References are made on the client and sent with the cells; the rows come back
    in the local run's order (devices, then scenes, then the peer), FLIP is scored here after
    every cell is in. Timings are only as clean as the workers are alone: one worker with one
    thread per machine keeps two cells from sharing its cores."""
    from ..cluster import _require, connect  # noqa: PLC0415 (the optional extra)

    distributed = _require()
    own = not isinstance(scheduler, distributed.Client)
    client = connect(scheduler) if own else scheduler
    reference_fn = reference_fn or (lambda cfg, path: get_reference(cfg, path, quiet))
    if peer is None:
        peer = MitsubaPeer() if config.mitsuba_spp else False
    version = _project_version()
    load_start = _loadavg()
    if config.reference and len(config.scenes) != 1:
        from ..errors import RadiosityError

        raise RadiosityError("--reference names one image: use it with exactly one scene")
    references = {p: reference_fn(config.for_scene(p), p) for p in config.scenes}
    cells = [(spec, p) for spec in config.devices for p in config.scenes]
    futures = [
        client.submit(
            _bench_cell, config, spec, p, references[p], version, engine, pure=False, key=f"bench-{k}-{spec}"
        )
        for k, (spec, p) in enumerate(cells)
    ]
    labels = [f"{scene_name(p)} on {spec}" for spec, p in cells]
    if peer:
        for p in config.scenes:
            futures.append(client.submit(_peer_cell, config, peer, p, references[p], version, pure=False))
            labels.append(f"{scene_name(p)}: Mitsuba peer")
    _progress(f"{len(futures)} cells on the cluster at {client.scheduler.address}", quiet)
    results = [None] * len(futures)
    index = {f.key: i for i, f in enumerate(futures)}
    partial = False
    try:
        for fut in distributed.as_completed(futures, loop=client.loop):
            i = index[fut.key]
            results[i] = fut.result()
            _progress(f"cell {labels[i]} done on worker {results[i][2]}: {len(results[i][0])} rows", quiet)
    except KeyboardInterrupt:
        partial = True
        client.cancel(futures)
        _progress("interrupted: keeping the cells finished so far", quiet)
    finally:
        workers = sorted(client.nthreads())
        if own:
            client.close()
    rows, failures = [], []
    for res in results:
        if res is not None:
            rows.extend(res[0])
            failures.extend(res[1])
    pending = [r for r in rows if "_flip" in r]
    for row in pending:
        image, reference = row.pop("_flip")
        row["error"]["flip"] = metrics.flip(image, reference) if np.all(np.isfinite(image)) else None
    for row in rows:
        validate_row(row)
    machine = machine_info()
    machine.update(loadavg_start=load_start, loadavg_end=_loadavg())
    return dict(
        format_version=FORMAT_VERSION,
        tool="radiosity-cl bench",
        project_version=version,
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        machine=machine,
        cluster=dict(scheduler=str(client.scheduler.address), workers=workers),
        config=config.as_dict(),
        rows=rows,
        failures=failures,
        partial=partial,
        source=source_info(),
    )


def source_info() -> dict | None:
    """The git commit of the source tree that ran, and whether tracked files differed from it."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    changed = [ln[3:] for ln in dirty.stdout.splitlines() if ln.strip()]
    return dict(commit=head.stdout.strip(), modified_files=changed[:50], dirty=bool(changed))


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _scene_info(scene, scene_path) -> dict:
    tris = getattr(scene, "triangles", None)
    return dict(
        name=scene_name(scene_path),
        path=str(scene_path),
        triangles=int(len(tris)) if tris is not None else None,
    )


def _bench_scene(
    config, engine, ctx, device, scene_path, ref: Reference, version, quiet, failures
) -> list[dict]:
    """Rows of one scene on one device configuration. A method or solve that raises is recorded in
    *failures* (and skipped from then on in this scene and device) instead of ending the run."""
    name = scene_name(scene_path)
    methods = list(config.methods)
    broken: set = set()  # methods that failed, and ("solve", n) for element counts that failed

    def fail(what, method, spp, elements, exc):
        log.debug("bench failure", exc_info=exc)
        failures.append(
            dict(
                scene=name,
                device=device["spec"],
                what=what,
                method=method,
                spp=spp,
                elements=elements,
                error=f"{type(exc).__name__}: {exc}"[:500],
            )
        )
        _progress(f"{name} {method or ''} {what} FAILED: {type(exc).__name__}: {str(exc)[:200]}", quiet)

    with BufferTracker() as tracker:
        with Span(ctx, "load") as load_span:
            scene = engine.load(scene_path, config.width, config.height, min(config.spp), config.defines)
        load_seconds = load_span.wall
        scene_info = _scene_info(scene, scene_path)

        build = {m: 0.0 for m in methods}
        if config.warmup:
            _progress(f"{name}: warm-up (kernel builds)", quiet)
            warm_solution = None
            solve_build = 0.0
            if any(m in RADIOSITY_METHODS for m in methods):
                try:
                    with Span(ctx, "solve") as s:
                        warm_solution = engine.solve(
                            ctx,
                            scene,
                            min(config.solve_elements()),
                            config.rays_per_element,
                            config.solver,
                            config.seed,
                            config.iterations,
                        )
                    solve_build = s.build
                except Exception as exc:  # noqa: BLE001 - recorded, and the other methods still run
                    fail("warm-up solve", None, None, min(config.solve_elements()), exc)
                    broken.update(m for m in methods if m in RADIOSITY_METHODS)
            for m in methods:
                if m in broken:
                    continue
                build[m] = solve_build if m in RADIOSITY_METHODS else 0.0
                if True in _denoise_variants(config, m):
                    build[f"{m}{DENOISE_SUFFIX}"] = build[m]
                # every spp level: a launch of a new global size may be compiled anew by the driver
                # (PoCL specialises per work-group size), which must not land in a timed row
                for spp, dn in [(p, d) for p in config.spp_for(m) for d in _denoise_variants(config, m)]:
                    label = f"{m}{DENOISE_SUFFIX}" if dn else m
                    if m in broken:
                        break
                    if label in broken:
                        continue
                    try:
                        with Span(ctx, "render") as s:
                            engine.render(
                                ctx,
                                scene,
                                m,
                                spp,
                                config.shadow_rays,
                                config.width,
                                config.height,
                                warm_solution if m in RADIOSITY_METHODS else None,
                                min(config.solve_elements()) if m in RADIOSITY_METHODS else None,
                                config.seed,
                                **({"denoise": True} if dn else {}),
                            )
                    except Exception as exc:  # noqa: BLE001
                        fail(
                            "warm-up render",
                            label,
                            spp,
                            min(config.solve_elements()) if m in RADIOSITY_METHODS else None,
                            exc,
                        )
                        broken.add(label)
                        continue
                    build[label] += s.build
            del warm_solution

        rows = []
        for rep in range(config.repeat):
            seed = config.seed + rep
            solutions = {}
            if any(m in RADIOSITY_METHODS and m not in broken for m in methods):
                for n in config.solve_elements():
                    if ("solve", n) in broken:
                        continue
                    _progress(f"{name}: solve, {n} elements, seed {seed}", quiet)
                    tracker.reset_peak()
                    try:
                        with Span(ctx, "solve") as s:
                            sol = engine.solve(
                                ctx, scene, n, config.rays_per_element, config.solver, seed, config.iterations
                            )
                    except Exception as exc:  # noqa: BLE001
                        fail("solve", None, None, n, exc)
                        broken.add(("solve", n))
                        continue
                    stats = _solution_stats(sol)
                    phases = dict(s.phases)
                    reported = stats_phases(stats)
                    if reported:  # the pass's own timings replace the guess from record names
                        for p in ("bvh", "meshing", "form_factors", "solve"):
                            phases[p] = reported.get(p, 0.0)
                    # the solve's own peak, and what its Solution keeps alive into the renders
                    solutions[n] = dict(
                        solution=sol,
                        span=s,
                        phases=phases,
                        stats=stats,
                        peak=tracker.peak_delta,
                        retained=tracker.live_delta,
                        live_peak=tracker.peak,
                    )
            for m in methods:
                for n in config.elements_for(m):
                    if n is not None and n not in solutions:
                        continue
                    for spp, dn in [(p, d) for p in config.spp_for(m) for d in _denoise_variants(config, m)]:
                        label = f"{m}{DENOISE_SUFFIX}" if dn else m
                        if m in broken:
                            break
                        if label in broken:
                            continue
                        solved = solutions.get(n) if n is not None else None
                        tracker.reset_peak()
                        try:
                            with Span(ctx, "render") as s:
                                image = engine.render(
                                    ctx,
                                    scene,
                                    m,
                                    spp,
                                    config.shadow_rays,
                                    config.width,
                                    config.height,
                                    solved["solution"] if solved else None,
                                    n,
                                    seed,
                                    **({"denoise": True} if dn else {}),
                                )
                        except Exception as exc:  # noqa: BLE001
                            fail("render", label, spp, n, exc)
                            broken.add(label)
                            continue
                        image, extra = image if isinstance(image, tuple) else (image, {})
                        _apply_render_report(s, extra)
                        rows.append(
                            _row(
                                config,
                                version,
                                device,
                                scene_info,
                                label,
                                spp,
                                n,
                                seed,
                                rep,
                                s,
                                solved,
                                image,
                                ref,
                                load_seconds,
                                build.get(label, 0.0),
                                tracker,
                                extra,
                            )
                        )
                        e = rows[-1]["error"]["relmse"]
                        _progress(
                            f"{name} {label} spp={spp}"
                            + (f" elements={n}" if n else "")
                            + f": {rows[-1]['seconds']['total']:.3f} s, relMSE "
                            + (f"{e:.4g}" if e is not None else "non-finite"),
                            quiet,
                        )
            solutions.clear()
    return rows


def _denoise_variants(config, method) -> tuple:
    """(False,) or (False, True): whether *method* also gets denoised rows."""
    return (False, True) if method in (config.denoise or ()) else (False,)


def _row(
    config,
    version,
    device,
    scene_info,
    method,
    spp,
    elements,
    seed,
    rep,
    span,
    solved,
    image,
    ref,
    load_seconds,
    build_seconds,
    tracker,
    extra=None,
) -> dict:
    seconds = {p: 0.0 for p in PHASES}
    for p, v in span.phases.items():
        seconds[p] += v
    rays, ray_seconds, total = span.rays, span.ray_seconds, span.wall
    engine_stats = {}
    peak = tracker.peak_delta
    live_peak = tracker.peak
    if solved:
        for p, v in solved["phases"].items():
            seconds[p] += v
        rays += solved["span"].rays
        ray_seconds += solved["span"].ray_seconds
        total += solved["span"].wall
        engine_stats = _jsonable(solved["stats"]) or {}
        peak = max(solved["peak"], solved["retained"] + peak)
        live_peak = max(live_peak, solved["live_peak"])
    seconds["build"] = build_seconds
    seconds["load"] = load_seconds
    seconds["total"] = total
    covered = sum(seconds[p] for p in ("bvh", "meshing", "form_factors", "solve", "render"))
    seconds["other"] = max(0.0, total - covered)
    engine_peak = _engine_memory(engine_stats)
    memory = (
        dict(device_bytes_peak=engine_peak, source="engine (solution.stats)")
        if engine_peak is not None
        else dict(
            device_bytes_peak=int(peak) if tracker._orig is not None or peak else None, source=tracker.source
        )
    )
    if tracker._orig is not None:
        memory["live_bytes_peak"] = int(live_peak)  # every tracked buffer alive at the peak (other rows' too)
    if extra and extra.get("device_bytes") is not None:
        memory["render_reported_bytes"] = int(
            extra["device_bytes"]
        )  # the renderer's own count of its buffers
    if (
        engine_stats.get("memory", {}).get("total_bytes")
        if isinstance(engine_stats.get("memory"), dict)
        else None
    ):
        memory["solution_reported_bytes"] = int(
            engine_stats["memory"]["total_bytes"]
        )  # F + mesh + solution arrays
    if extra and extra.get("devices"):  # several devices: the render's per-device figures
        engine_stats = dict(engine_stats, render_devices=extra["devices"])
    image = np.asarray(image, dtype=np.float32)
    if image.shape != ref.mean.shape:
        from ..errors import RadiosityError

        raise RadiosityError(
            f"{scene_info['path']}: {method} rendered an image of shape {image.shape}, but the "
            f"reference ({ref.path or ref.source}) has shape {ref.mean.shape}"
        )
    errors = metrics.image_errors(image, ref.mean, ref.variance, with_flip=False)
    return dict(
        format_version=FORMAT_VERSION,
        project_version=version,
        kind="engine",
        scene=dict(scene_info),
        method=method,
        device=dict(device),
        params=dict(
            width=config.width,
            height=config.height,
            spp=int(spp),
            shadow_rays=int(config.shadow_rays) if method.removesuffix(DENOISE_SUFFIX) != "path" else None,
            elements=int(elements) if elements is not None else None,
            rays_per_element=config.rays_per_element if elements is not None else None,
            solver=config.solver if elements is not None else None,
            seed=int(seed),
            repeat=int(rep),
            defines=dict(config.defines),
        ),
        seconds=seconds,
        rays=int(rays),
        rays_per_s=(rays / ray_seconds) if rays and ray_seconds > 0 else None,
        memory=memory,
        error=errors,
        reference=ref.describe(),
        elements_actual=_element_count(solved["solution"]) if solved else None,
        engine_stats=engine_stats,
        **({"_flip": (image, ref.mean)} if config.flip and errors["nonfinite"] == 0 else {}),
    )


def _bench_peer(config, peer, scene_path, ref: Reference, version, quiet) -> list[dict]:
    if not peer.available():
        _progress("Mitsuba 3 is not installed: no peer curve", quiet)
        return []
    load_seconds = peer.load(scene_path, config.width, config.height, config.defines)
    if config.warmup:  # untimed: thread pool and first-use costs must not land in a row
        peer.render(scene_path, config.width, config.height, 1, config.seed + 7777)
    device = peer.describe()
    rows = []
    for rep in range(config.repeat):
        seed = config.seed + rep
        for spp in config.mitsuba_spp:
            image, secs = peer.render(scene_path, config.width, config.height, spp, seed)
            seconds = {p: 0.0 for p in PHASES}
            seconds.update(load=load_seconds, render=secs, total=secs)
            rows.append(
                dict(
                    format_version=FORMAT_VERSION,
                    project_version=version,
                    kind="mitsuba",
                    scene=dict(name=scene_name(scene_path), path=str(scene_path), triangles=None),
                    method=peer.name,
                    device=device,
                    params=dict(
                        width=config.width,
                        height=config.height,
                        spp=int(spp),
                        shadow_rays=None,
                        elements=None,
                        rays_per_element=None,
                        solver=None,
                        seed=int(seed),
                        repeat=int(rep),
                        defines=dict(config.defines),
                    ),
                    seconds=seconds,
                    rays=0,
                    rays_per_s=None,
                    memory=dict(device_bytes_peak=None, source="not measured (Mitsuba)"),
                    error=metrics.image_errors(image, ref.mean, ref.variance, with_flip=False),
                    reference=ref.describe(),
                    elements_actual=None,
                    engine_stats={},
                    **({"_flip": (image, ref.mean)} if config.flip else {}),
                )
            )
            _progress(
                f"{scene_name(scene_path)} mitsuba spp={spp}: {secs:.3f} s, relMSE "
                f"{rows[-1]['error']['relmse']:.4g}",
                quiet,
            )
    return rows


def parse_devices(value: str | None) -> list[str]:
    """A comma-separated list of anything ``--device`` accepts; ``all`` (alone or in the list) stands
    for every discovered device index. ``cpu:split=2`` is one device configuration (a context over
    two sub-devices). Duplicates are dropped, order kept."""
    if value is None or value.strip() == "":
        return ["cpu"]
    out = []
    for part in value.split(","):
        part = part.strip()
        if not part:
            continue
        if part.lower() == "all":
            from ..device.devices import discover

            n = len(discover())
            if n == 0:
                from ..errors import DeviceError

                raise DeviceError("--devices all: no OpenCL device found")
            out.extend(str(i) for i in range(n))
        else:
            out.append(part)
    return list(dict.fromkeys(out))


def default_scene() -> str:
    return str(Path(__file__).resolve().parents[2] / "scenes" / "cornell_box" / "scene.xml")

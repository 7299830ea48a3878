"""Reference images for the benchmark, and Mitsuba 3 as a peer renderer.

Why: every benchmark row is scored against the scene's converged image. The preferred source
is a committed or generated reference EXR (``benchmarks/make_references.py`` writes them,
small ones under ``tests/data/references/``, a metadata JSON beside each); when none matches
the benchmark's size, one is rendered here with Mitsuba 3 ``scalar_rgb`` in independent
batches (mean + variance of the mean) and cached under ``~/.cache/radiosity-cl/references``
(``$RADIOSITY_CL_CACHE`` moves it), so a benchmark never depends on a file that may be absent.

Mitsuba also runs as the peer curve of the speed/error plots: :class:`MitsubaPeer` times
``mi.render`` of the same XML file at several spp on the same machine in the same run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from ..errors import RadiosityError

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
#: Folders searched for reference EXRs (a metadata JSON with the same stem sits beside each).
SEARCH_DIRS = (ROOT / "tests" / "data" / "references", ROOT / "benchmarks" / "references")


@dataclasses.dataclass
class Reference:
    mean: np.ndarray  # HxWx3 float32, linear
    variance: np.ndarray | None  # HxWx3 variance of the mean, or None
    source: str  # "file" | "mitsuba-cache" | "mitsuba" | "given"
    path: str | None
    spp: int | None

    def describe(self) -> dict:
        return dict(source=self.source, path=self.path, spp=self.spp)


def scene_name(path) -> str:
    """``scenes/cornell_box/scene.xml`` -> ``cornell_box``; ``foo/bar.xml`` -> ``bar``."""
    p = Path(path)
    return p.parent.name if p.stem == "scene" else p.stem


def cache_root() -> Path:
    base = os.environ.get("RADIOSITY_CL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "radiosity-cl"
    )
    return Path(base) / "references"


def scene_fingerprint(path, defines: dict | None = None) -> str:
    """Hash of the XML text, the names and sizes of the files beside it, and the defines.

    Hidden files and Python's byte-code caches are not the scene's data: a ``__pycache__`` that a
    converter's import leaves beside the scene must not invalidate its cached references."""
    p = Path(path)
    h = hashlib.sha256(p.read_bytes())
    for f in sorted(p.parent.rglob("*")):
        rel = f.relative_to(p.parent)
        if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
            continue
        if f.is_file() and f != p:
            h.update(f"{rel}:{f.stat().st_size}".encode())
    h.update(json.dumps(sorted((defines or {}).items())).encode())
    return h.hexdigest()[:16]


# {{{ EXR input


def read_exr(path) -> dict[str, np.ndarray]:
    """Channels of an EXR as float32 arrays: 'RGB' (HxWx3) when R, G, B exist, plus any others."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        chans = {k: np.asarray(v.pixels, dtype=np.float32) for k, v in f.channels().items()}
    if "RGB" not in chans and all(c in chans for c in "RGB"):
        chans["RGB"] = np.stack([chans["R"], chans["G"], chans["B"]], axis=-1)
    if "RGBA" in chans and "RGB" not in chans:
        chans["RGB"] = chans["RGBA"][..., :3]
    return chans


def _variance_from(chans: dict, exr_path: Path, meta: dict) -> np.ndarray | None:
    for key in ("variance.RGB", "var.RGB", "variance", "var"):
        if key in chans and chans[key].ndim == 3 and chans[key].shape[-1] == 3:
            return chans[key]
    files = meta.get("files") if isinstance(meta.get("files"), dict) else {}
    names = [files["variance_of_mean"]] if isinstance(files.get("variance_of_mean"), str) else []
    names += [exr_path.stem + "_var.exr", exr_path.stem + ".var.exr", exr_path.stem + "_variance.exr"]
    for name in names:
        cand = exr_path.parent / name
        if cand.is_file():
            rgb = read_exr(cand).get("RGB")
            if rgb is not None:
                return rgb
    return None


# }}}


def find_reference_file(
    scene_path, width: int, height: int, dirs=None, max_depth: int = -1
) -> Reference | None:
    """The highest-spp reference EXR in *dirs* for this scene at exactly width x height.

    The metadata JSON (``benchmarks/make_references.py``'s format: scene, width, height, spp per run,
    runs, max_depth, files) must not say another max_depth than *max_depth* (-1: full transport), so
    a direct-lighting-only reference is never taken for the full one.
    """
    if dirs is None:
        dirs = SEARCH_DIRS + (Path(os.environ.get("RADIOSITY_CL_REFERENCES") or cache_root()),)
    name = scene_name(scene_path)
    best = None
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            continue
        for exr in sorted(d.rglob("*.exr")):
            if exr.stem.endswith(("_var", ".var", "_variance")):
                continue
            meta_path = exr.with_suffix(".json")
            meta = {}
            if meta_path.is_file():
                try:
                    meta = json.loads(meta_path.read_text())
                except ValueError:
                    log.warning("ignoring unreadable reference metadata %s", meta_path)
            scene_field = str(meta.get("scene") or meta.get("scene_path") or "")
            named = scene_name(scene_field) if scene_field.endswith(".xml") else scene_field
            if named != name and not exr.stem.startswith(name):
                continue
            if (
                "width" in meta
                and "height" in meta
                and (int(meta["width"]), int(meta["height"])) != (width, height)
            ):
                continue
            if meta.get("max_depth") is not None and int(meta["max_depth"]) != int(max_depth):
                continue
            try:
                chans = read_exr(exr)
            except Exception as exc:  # a broken file must not stop the benchmark; say so
                log.warning("ignoring unreadable reference %s: %s", exr, exc)
                continue
            rgb = chans.get("RGB")
            if rgb is None or rgb.shape != (height, width, 3):
                continue
            spp = meta.get("spp")
            spp = int(spp) * int(meta.get("runs", 1)) if isinstance(spp, (int, float)) else None
            if best is None or (spp or 0) > (best.spp or 0):
                best = Reference(rgb, _variance_from(chans, exr, meta), "file", str(exr), spp)
    return best


# {{{ Mitsuba


def _mitsuba():
    try:
        import mitsuba as mi
    except ImportError as exc:
        raise RadiosityError(
            f"Mitsuba 3 is needed for references and the peer curve: {exc} "
            "(pip install mitsuba, or pass --no-mitsuba and --reference FILE.exr)"
        ) from None
    if mi.variant() != "scalar_rgb":
        mi.set_variant("scalar_rgb")
    return mi


def mitsuba_version() -> str | None:
    try:
        import mitsuba
    except ImportError:
        return None
    return mitsuba.__version__


def mitsuba_load(scene_path, width: int, height: int, spp: int = 1, defines: dict | None = None):
    mi = _mitsuba()
    params = {k: str(v) for k, v in (defines or {}).items()}
    params.update(width=str(width), height=str(height), spp=str(spp))
    try:
        return mi.load_file(str(scene_path), **params)
    except Exception as exc:
        raise RadiosityError(f"{scene_path}: Mitsuba 3 could not load the scene: {exc}") from None


def mitsuba_render(scene, spp: int, seed: int) -> np.ndarray:
    mi = _mitsuba()
    return np.array(mi.render(scene, spp=int(spp), seed=int(seed)), dtype=np.float32)[..., :3]


def mitsuba_reference(
    scene_path,
    width: int,
    height: int,
    spp: int,
    defines: dict | None = None,
    batches: int = 4,
    seed: int = 1_000_003,
) -> Reference:
    """Mitsuba's image at *spp* samples in *batches* independent runs, cached on disk."""
    batches = max(2, min(batches, spp))
    per = max(1, spp // batches)
    fingerprint = scene_fingerprint(scene_path, defines)
    key = f"{scene_name(scene_path)}-{fingerprint}-{width}x{height}-{per * batches}spp"
    cache = cache_root() / f"{key}.npz"
    if cache.is_file():
        with np.load(cache) as z:
            return Reference(z["mean"], z["variance"], "mitsuba-cache", str(cache), int(z["spp"]))
    log.info(
        "rendering a %dx%d reference of %s with Mitsuba (%d spp)", width, height, scene_path, per * batches
    )
    scene = mitsuba_load(scene_path, width, height, per, defines)
    imgs = np.stack([mitsuba_render(scene, per, seed + b) for b in range(batches)]).astype(np.float64)
    mean = imgs.mean(axis=0)
    var = imgs.var(axis=0, ddof=1) / batches
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(cache.stem + f".{os.getpid()}.tmp.npz")
    np.savez(tmp, mean=mean.astype(np.float32), variance=var.astype(np.float32), spp=per * batches)
    os.replace(tmp, cache)
    return Reference(mean.astype(np.float32), var.astype(np.float32), "mitsuba", str(cache), per * batches)


class MitsubaPeer:
    """Times Mitsuba 3 ``scalar_rgb`` rendering the same XML file (the peer curve)."""

    name = "mitsuba-path"

    def __init__(self):
        self._scenes = {}

    def available(self) -> bool:
        return mitsuba_version() is not None

    def describe(self) -> dict:
        return dict(
            spec="mitsuba:scalar_rgb",
            name=f"Mitsuba 3 scalar_rgb on the host CPU ({os.cpu_count()} threads)",
            platform=f"mitsuba {mitsuba_version()}",
            driver="",
            compute_units=os.cpu_count(),
            sub_devices=1,
        )

    def load(self, scene_path, width, height, defines=None) -> float:
        t0 = time.perf_counter()
        self._scenes[(str(scene_path), width, height)] = mitsuba_load(scene_path, width, height, 1, defines)
        return time.perf_counter() - t0

    def render(self, scene_path, width, height, spp, seed) -> tuple[np.ndarray, float]:
        scene = self._scenes[(str(scene_path), width, height)]
        t0 = time.perf_counter()
        img = mitsuba_render(scene, spp, seed)
        return img, time.perf_counter() - t0


# }}}

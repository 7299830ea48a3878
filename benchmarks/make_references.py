#!/usr/bin/env python
"""Render reference images of the bundled scenes with Mitsuba 3 (scalar_rgb path tracer).

Why: every radiosity-cl method is measured against an independent unbiased renderer reading the same
XML file. A reference is the per-pixel mean of R independent Mitsuba renders (different seeds) plus a
per-pixel estimate of the variance of that mean, so tests can run z-tests and benchmarks can subtract
the reference's own noise.

Files per reference NAME (all written atomically: temporary name, then rename; the JSON is written last,
so a reference is complete exactly when its JSON exists):
- NAME.exr      float32 RGB, the mean of the R runs (channel "RGB", ZIP compression)
- NAME.var.exr  float32 RGB, the estimated variance of that mean: s^2 / R, where s^2 is the unbiased sample
                variance of the R per-run pixel values. (Per-run variance = var * R; the variance of a
                single sample is about var * R * spp.)
- NAME.json     metadata: scene, scene_sha256, width, height, spp (per run), runs, seeds, mitsuba version,
                variant, integrator, max_depth, rfilter, seconds, files.
All scenes use a box pixel filter, so a reference at half resolution is exactly the 2x2 block mean of a
full-resolution one (and its variance the 2x2 block sum / 16).

Presets:
- ``--preset tests`` (default): the small references committed under tests/data/references/ (about 2
  minutes on a 2-core machine).
- ``--preset full``: every scene at its default film size into the cache folder
  (``$RADIOSITY_CL_REFERENCES`` or ~/.cache/radiosity-cl/references); tens of minutes per scene. Never run
  by a test.
Or a single reference: ``--scene cornell_box --size 128x128 --spp 256 --runs 8 --max-depth -1 [--out DIR]``.
``--smoke``: one 16x16 reference of the Cornell box (2 runs x 4 spp) into a temporary folder (or --out),
read back and checked against what was written (seconds; the test suite runs it so the script stays alive).

Reading one back: ``load_reference(json_path) -> (mean, var_of_mean, meta)``.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
TEST_REFERENCES = ROOT / "tests" / "data" / "references"
SCENE_NAMES = ("cornell_box", "cornell_glossy", "bathroom", "office")


def cache_dir() -> Path:
    env = os.environ.get("RADIOSITY_CL_REFERENCES")
    return Path(env) if env else Path.home() / ".cache" / "radiosity-cl" / "references"


@dataclass(frozen=True)
class Spec:
    name: str
    scene: str
    width: int
    height: int
    spp: int  # samples per pixel of each run
    runs: int  # independent runs (seeds seed_base .. seed_base + runs - 1)
    max_depth: int  # Mitsuba path max_depth: -1 unbounded (Russian roulette), 2 = direct lighting only
    seed_base: int = 1


# Small references committed for tests: 64 px wide, 16 runs (variance estimate with 15 degrees of freedom).
TEST_SPECS = (
    Spec("cornell_box_64_full", "cornell_box", 64, 64, 256, 16, -1),
    Spec("cornell_box_64_direct", "cornell_box", 64, 64, 128, 16, 2),
    Spec("cornell_glossy_64_full", "cornell_glossy", 64, 52, 256, 16, -1),
)

# Large references, on demand into the cache folder, at each scene's default film size.
FULL_SPECS = (
    Spec("cornell_box_512_full", "cornell_box", 512, 512, 256, 8, -1),
    Spec("cornell_box_512_direct", "cornell_box", 512, 512, 128, 8, 2),
    Spec("cornell_glossy_512_full", "cornell_glossy", 512, 416, 256, 8, -1),
    Spec("bathroom_512_full", "bathroom", 512, 512, 64, 4, -1),
    Spec("office_512_full", "office", 512, 512, 64, 4, -1),
)


def scene_path(scene: str) -> Path:
    return SCENES / scene / "scene.xml"


def scene_sha256(scene: str) -> str:
    """Hash of scene.xml and every file under the scene's meshes/ and textures/ (detects stale references)."""
    folder = SCENES / scene
    h = hashlib.sha256()
    files = [folder / "scene.xml"] + sorted(
        p
        for d in ("meshes", "textures")
        for p in (folder / d).rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )
    for p in files:
        h.update(str(p.relative_to(folder)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


# {{{ EXR I/O (OpenEXR, float32 RGB)


def _readable(tmp: Path) -> None:
    """Temporary files are created 0600; give the final file the usual umask-derived mode."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)


def write_exr(path: Path, rgb: np.ndarray) -> None:
    import OpenEXR

    from radiosity_cl.output import atomic_path

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        OpenEXR.File(header, {"RGB": np.ascontiguousarray(rgb, np.float32)}).write(str(tmp))
        _readable(tmp)


def read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        return np.array(f.channels()["RGB"].pixels, np.float32)


def write_json(path: Path, data: dict) -> None:
    from radiosity_cl.output import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        _readable(tmp)


def load_reference(json_path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(mean H x W x 3, variance of the mean H x W x 3, metadata) of a reference written by this script."""
    json_path = Path(json_path)
    meta = json.loads(json_path.read_text())
    mean = read_exr(json_path.parent / meta["files"]["mean"])
    var = read_exr(json_path.parent / meta["files"]["variance_of_mean"])
    return mean, var, meta


# }}}


def render_runs(spec: Spec, progress=print) -> tuple[np.ndarray, np.ndarray, float]:
    """R independent Mitsuba renders -> (mean, variance of the mean, seconds)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    scene = mi.load_file(
        str(scene_path(spec.scene)),
        width=spec.width,
        height=spec.height,
        spp=spec.spp,
        max_depth=spec.max_depth,
    )
    t0 = time.perf_counter()
    total = np.zeros((spec.height, spec.width, 3))
    total_sq = np.zeros_like(total)
    for i in range(spec.runs):
        t = time.perf_counter()
        img = np.array(mi.render(scene, seed=spec.seed_base + i), np.float64)[..., :3]
        if not np.all(np.isfinite(img)):
            raise RuntimeError(f"{spec.name}: Mitsuba returned non-finite pixels in run {i}")
        total += img
        total_sq += img * img
        progress(
            f"  {spec.name}: run {i + 1}/{spec.runs} seed {spec.seed_base + i}: "
            f"{time.perf_counter() - t:.1f} s, mean {img.mean():.5f}"
        )
    r = spec.runs
    mean = total / r
    sample_var = np.maximum(total_sq - r * mean * mean, 0.0) / (r - 1)
    return mean.astype(np.float32), (sample_var / r).astype(np.float32), time.perf_counter() - t0


def make_reference(spec: Spec, out: Path, progress=print) -> Path:
    import mitsuba as mi

    if spec.runs < 2:
        raise ValueError("at least 2 runs are needed for a variance estimate")
    progress(
        f"{spec.name}: {spec.scene} {spec.width}x{spec.height}, {spec.runs} runs x {spec.spp} spp, "
        f"max_depth {spec.max_depth}"
    )
    mean, var, seconds = render_runs(spec, progress)
    out.mkdir(parents=True, exist_ok=True)
    files = {"mean": f"{spec.name}.exr", "variance_of_mean": f"{spec.name}.var.exr"}
    write_exr(out / files["mean"], mean)
    write_exr(out / files["variance_of_mean"], var)
    meta = {
        "format": 1,
        "name": spec.name,
        "scene": f"scenes/{spec.scene}/scene.xml",
        "scene_sha256": scene_sha256(spec.scene),
        "width": spec.width,
        "height": spec.height,
        "spp": spec.spp,
        "runs": spec.runs,
        "seeds": list(range(spec.seed_base, spec.seed_base + spec.runs)),
        "defines": {"width": spec.width, "height": spec.height, "spp": spec.spp, "max_depth": spec.max_depth},
        "renderer": "mitsuba",
        "mitsuba_version": mi.__version__,
        "variant": "scalar_rgb",
        "integrator": "path",
        "max_depth": spec.max_depth,
        "rfilter": "box",
        "sampler": "independent",
        "variance": "variance_of_mean = unbiased sample variance over runs / runs (per pixel, per channel)",
        "image_mean_rgb": [float(x) for x in mean.reshape(-1, 3).astype(np.float64).mean(0)],
        "seconds": round(seconds, 2),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "files": files,
    }
    write_json(out / f"{spec.name}.json", meta)
    progress(f"{spec.name}: {seconds:.1f} s -> {out / (spec.name + '.json')}")
    return out / f"{spec.name}.json"


def parse_size(s: str) -> tuple[int, int]:
    w, _, h = s.lower().partition("x")
    return int(w), int(h or w)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Render Mitsuba 3 reference EXRs of the bundled scenes.")
    ap.add_argument(
        "--preset",
        choices=("tests", "full"),
        default=None,
        help="tests: small committed references (default); full: every scene into the cache",
    )
    ap.add_argument("--only", nargs="*", default=None, help="restrict a preset to these reference names")
    ap.add_argument("--scene", choices=SCENE_NAMES, help="render one custom reference of this scene")
    ap.add_argument("--size", type=parse_size, default=None, help="WxH (custom reference)")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel per run (custom reference)")
    ap.add_argument("--runs", type=int, default=8, help="independent runs (custom reference)")
    ap.add_argument("--max-depth", type=int, default=-1, help="Mitsuba path max_depth (custom reference)")
    ap.add_argument("--seed-base", type=int, default=1)
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: tests/data/references for --preset tests, else the cache)",
    )
    ap.add_argument("--list", action="store_true", help="list the presets and exit")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a tiny reference into a temporary folder (or --out), read back and checked",
    )
    args = ap.parse_args(argv)
    if args.smoke:
        return _smoke(args.out)

    if args.list:
        for label, specs in (("tests", TEST_SPECS), ("full", FULL_SPECS)):
            for s in specs:
                print(
                    f"{label:5s} {s.name:26s} {s.scene:15s} {s.width}x{s.height} {s.runs} x {s.spp} spp "
                    f"max_depth {s.max_depth}"
                )
        print(f"cache folder: {cache_dir()}")
        return 0

    if args.scene:
        w, h = args.size or (64, 64)
        name = f"{args.scene}_{w}x{h}_spp{args.spp}x{args.runs}_d{args.max_depth}"
        specs = [Spec(name, args.scene, w, h, args.spp, args.runs, args.max_depth, args.seed_base)]
        out = args.out or cache_dir()
    else:
        preset = args.preset or "tests"
        specs = list(TEST_SPECS if preset == "tests" else FULL_SPECS)
        if args.only:
            unknown = set(args.only) - {s.name for s in specs}
            if unknown:
                ap.error(f"unknown reference names for preset {preset}: {sorted(unknown)}")
            specs = [s for s in specs if s.name in args.only]
        out = args.out or (TEST_REFERENCES if preset == "tests" else cache_dir())
    for spec in specs:
        make_reference(spec, out, progress=lambda m: print(m, file=sys.stderr, flush=True))
    return 0


def _smoke(out: Path | None) -> int:
    import tempfile

    spec = Spec("smoke_cornell_box", "cornell_box", 16, 16, 4, 2, -1)
    with tempfile.TemporaryDirectory(prefix="make_references_smoke_") as tmp:
        folder = out or Path(tmp)
        mean, var, meta = load_reference(make_reference(spec, folder, progress=print))
        ok = (
            mean.shape == var.shape == (spec.height, spec.width, 3)
            and np.all(np.isfinite(mean))
            and np.all(var >= 0)
            and meta["runs"] == spec.runs
        )
        written = np.array(meta["image_mean_rgb"])
        ratio = mean.reshape(-1, 3).astype(np.float64).mean(0) / np.maximum(written, 1e-30)
        print(
            f"smoke: read back {mean.shape[1]}x{mean.shape[0]}, mean RGB / JSON's image_mean_rgb = "
            + " ".join(f"{r:.6f}x" for r in ratio)
        )
    return 0 if ok and np.allclose(ratio, 1.0, rtol=1e-5) else 1


if __name__ == "__main__":
    sys.exit(main())

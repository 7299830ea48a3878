"""Render every bundled scene with every method at a tiny size and print a hash per image.

Why: refactors that must not change behaviour are checked by comparing this script's JSON
output before and after the change (same seed, same device): equal hashes mean
bit-identical images (and solutions, since every radiosity method reads one).

    python tools/image_hashes.py > before.json   # on the old commit
    python tools/image_hashes.py > after.json    # on the new one
    python tools/image_hashes.py --compare before.json after.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENES = ("cornell_box", "cornell_glossy", "office", "bathroom")
METHODS = ("normals", "direct", "two-pass", "rushmeier", "reichert", "path")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--size", type=int, default=24)
    ap.add_argument("--elements", type=int, default=128)
    ap.add_argument(
        "--rays-per-element",
        type=int,
        default=None,
        help="fixed form-factor rays (default: the pilot's choice, which a change of the "
        "error estimate moves)",
    )
    ap.add_argument("--methods", default=",".join(METHODS))
    a = ap.parse_args(argv)
    if a.compare:
        x, y = (json.loads(pathlib.Path(p).read_text()) for p in a.compare)
        shared = set(x) & set(y)
        diff = sorted(k for k in shared if x[k] != y[k])
        for k in diff:
            print(f"DIFFERENT {k}: {x[k]} != {y[k]}")
        only = sorted(set(x) ^ set(y))
        print(f"{len(shared) - len(diff)} equal, {len(diff)} different, {len(only)} in one file only")
        return 1 if diff else 0
    import radiosity_cl

    ctx = radiosity_cl.Context()
    out = {}
    for name in a.scenes.split(","):
        scene = radiosity_cl.load_file(ROOT / "scenes" / name / "scene.xml")
        sol = ctx.solve(
            scene, elements=a.elements, rays_per_element=a.rays_per_element, seed=3, solver="jacobi"
        )
        h = hashlib.sha256()
        for key in ("B", "H_direct", "H_indirect", "vertex_H_indirect", "vertex_B_reflected"):
            v = getattr(sol, key, None)
            if v is not None:
                h.update(np.ascontiguousarray(v).tobytes())
        out[f"{name}/solution"] = h.hexdigest()[:16]
        for m in a.methods.split(","):
            kw = dict(method=m, spp=2, width=a.size, height=a.size, seed=5)
            if m in ("two-pass", "rushmeier", "reichert"):
                kw["solution"] = sol
            img, aovs = ctx.render(scene, aovs=("direct", "indirect", "albedo", "element"), **kw)
            h = hashlib.sha256(np.ascontiguousarray(img).tobytes())
            for k in sorted(aovs):
                h.update(np.ascontiguousarray(aovs[k]).tobytes())
            out[f"{name}/{m}"] = h.hexdigest()[:16]
            print(f"{name}/{m}: {out[f'{name}/{m}']}", file=sys.stderr)
    print(json.dumps(out, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())

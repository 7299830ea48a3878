"""Convert Bitterli's Contemporary Bathroom (shared GLB + materials.json + camera.json) into this folder.

Why: the scene must be in the supported Mitsuba 3 XML subset so radiosity-cl and Mitsuba 3 load the same
file. The work is done by scenes/tools/convert_glb.py; this file holds only the bathroom's attribution and
the overrides for what materials.json cannot give (the rug's texture is missing upstream).

Run: ``python scenes/bathroom/convert.py [--src PATH]`` (default source: ../shared/scenes/bathroom beside the
checkout, or /work/shared/scenes/bathroom).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tools"))
from convert_glb import convert  # noqa: E402

ATTRIBUTION = """
**Attribution.** "Contemporary Bathroom" by **Mareck** (<http://www.blendswap.com/blends/view/75302>), \
converted
by Benedikt Bitterli, "Rendering Resources" (<https://benedikt-bitterli.me/resources/>). Released under \
**CC0 /
public domain** (`LICENSE.txt`); crediting the artist is encouraged. Source files: GitHub mirror
gonsolo/bitterli @ dc0bfae2c89c8fc4579bab209ec56f288a6764bf (`bathroom/pbrt/models/Mesh*.ply`,
`bathroom/pbrt/scene-v4.pbrt`, `bathroom/mitsuba/textures/*`), merged per material into a GLB by the project's
shared data tools (see ../shared/scenes/bathroom/SOURCE.md).
"""

NOTES = """
## Known differences from the original

- **Rug**: its texture (`textures/rug.png`) is missing from every upstream copy, and its opacity mask
  (`textures/rug_mask.png`, a Mitsuba `mask` BSDF in Bitterli's version) is outside the supported subset. \
The rug
  is a constant grey diffuse (0.5) and fully opaque.
- **Bump/displacement** maps (Foam: foam_bump, Floor: floor_tiles) are dropped.
- **coateddiffuse** (pbrt's stochastic layered coat) becomes Mitsuba `roughplastic`/`plastic` with GGX, IOR \
1.5 and
  `nonlinear` — the same choice as Bitterli's own Mitsuba version of this scene.
- **BulbGlass** stays `dielectric` as in the pbrt-v4 file (Bitterli's Mitsuba version uses `thindielectric`).
- **Mirror** (pbrt `metal-Ag` spectra) uses the RGB eta/k Mitsuba 3 derives for silver; Bitterli's Mitsuba \
version
  uses a perfect mirror.
- **MetalPlate** follows pbrt-v4 (no 0.4259 specular scale as in Bitterli's Mitsuba version).
- Lighting: one area light (2 triangles, L = 30) just outside the window; the bulb meshes ("Light") are not
  emissive, as in the original.
- The Tungsten reference render (1024², ../shared/scenes/bathroom/reference/) includes all original materials;
  compare qualitatively only.
"""

OVERRIDES = {
    "Rug": {
        "pbrt_params": {"reflectance": [0.5, 0.5, 0.5]},
        "notes": [
            "texture rug.png missing upstream and rug_mask.png opacity unsupported: constant grey 0.5, opaque"
        ],
    },
}


def default_source() -> Path:
    for p in (HERE.parents[2] / "shared" / "scenes" / "bathroom", Path("/work/shared/scenes/bathroom")):
        if p.exists():
            return p
    return Path("/work/shared/scenes/bathroom")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=default_source())
    args = ap.parse_args()
    info = convert(
        args.src,
        HERE,
        title="bathroom — Contemporary Bathroom (Mareck / Bitterli)",
        header_comment=(
            "Contemporary Bathroom by Mareck (blendswap 75302), converted by Benedikt Bitterli; CC0."
        ),
        attribution_md=ATTRIBUTION,
        width=512,
        height=512,
        spp=64,
        overrides=OVERRIDES,
        extra_notes_md=NOTES,
    )
    (HERE / "LICENSE.txt").write_text((args.src / "LICENSE.txt").read_text())
    print(info)


if __name__ == "__main__":
    main()

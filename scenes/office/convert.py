"""Convert the Modern Hall (shared GLB + materials.json + camera.json) into this folder as the "office" scene.

Why: the project needs an office-like interior lit by many area lights; the Modern Hall (Bitterli's
"staircase2", 13 area lights, CC BY 3.0) is the redistributable interior closest to it. The work is done by
scenes/tools/convert_glb.py; this file holds the scene's attribution and notes.

Run: ``python scenes/office/convert.py [--src PATH]`` (default source: ../shared/scenes/modern_hall beside the
checkout, or /work/shared/scenes/modern_hall).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tools"))
from convert_glb import convert  # noqa: E402

ATTRIBUTION = """
**Attribution.** "Modern Hall" by **NewSee2l035** (<http://www.blendswap.com/blends/view/51997>), converted by
Benedikt Bitterli ("staircase2", "Rendering Resources", <https://benedikt-bitterli.me/resources/>). Licensed
**CC BY 3.0** (<https://creativecommons.org/licenses/by/3.0/>, `LICENSE.txt`). Source files: GitHub mirror
gonsolo/bitterli @ dc0bfae2c89c8fc4579bab209ec56f288a6764bf (`staircase2/pbrt/scene-v4.pbrt`,
`staircase2/pbrt/models/*.ply`); textures Tiles.jpg, Wallpaper.jpg, wood5.jpg from
jgarciapueyo/mitsuba2-transient-scenes @ ab67c4caa9228aa9d4115aeb90c3d3bab0aaf7b5 `staircase2/textures/`.
Merged per material into a GLB by the project's shared data tools (../shared/scenes/modern_hall/SOURCE.md).

**Changes (CC BY requires saying so).** Converted to Mitsuba 3 XML + PLY by `convert.py`; materials mapped \
as listed
below; pbrt's 5 disk lights were tessellated to 32 triangles each by the shared GLB conversion. It stands in \
for the
project's "office" scene (an interior lit by area lights); the folder is named for that role.
"""

NOTES = """
## Known differences from the original

- **coateddiffuse** (pbrt's layered coat) becomes Mitsuba `roughplastic` with GGX, IOR 1.5 and `nonlinear`.
- **SpotHolder** has reflectance 1.0 in the original; radiosity-cl rejects reflectance >= 1 (it creates \
energy), so
  it is clamped to 0.99.
- 2432 zero-area triangles of **Wall** (collinear duplicates) are dropped by the converter.
- 13 area emitters: 5 disks (32 triangles each) and 8 quads (2 triangles each), radiance from materials.json.
- The Tungsten reference render (1024², ../shared/scenes/modern_hall/reference/) is for qualitative \
comparison.
"""


def default_source() -> Path:
    for p in (HERE.parents[2] / "shared" / "scenes" / "modern_hall", Path("/work/shared/scenes/modern_hall")):
        if p.exists():
            return p
    return Path("/work/shared/scenes/modern_hall")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=default_source())
    args = ap.parse_args()
    info = convert(
        args.src,
        HERE,
        title="office — Modern Hall (NewSee2l035 / Bitterli)",
        header_comment=(
            "Modern Hall by NewSee2l035 (blendswap 51997), converted by Benedikt Bitterli; CC BY 3.0."
        ),
        attribution_md=ATTRIBUTION,
        width=512,
        height=512,
        spp=64,
        extra_notes_md=NOTES,
    )
    (HERE / "LICENSE.txt").write_text((args.src / "LICENSE.txt").read_text())
    print(info)


if __name__ == "__main__":
    main()

"""No light leaks under walls (tests/data/scenes/two_rooms.xml).

Oracle: the dark room receives no light at all, so every pixel of an unbiased render of it is
exactly 0 (Mitsuba 3.9 scalar_rgb, 24x16 at 16 spp, renders max 0.0 for wall_x = 0 and 0.1234,
and the lit room mean 0.79/0.75; the tests below check `path` and `direct` too). The goal of
issue 14 is <= 1e-4 per pixel for every method (light radiance 20, lit-room pixels ~0.1-1).
Without the cut along contact lines (geometry/split.py) the floor, ceiling and partition glow
there (two-pass up to ~0.2-0.4): the last test plants that bug and checks that the scene shows it.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA

import radiosity_cl
from radiosity_cl.geometry import split
from radiosity_cl.render import api

SCENE = DATA / "scenes" / "two_rooms.xml"
METHODS = ["two-pass", "rushmeier", "reichert", "path", "direct"]
LIMIT = 1e-4


def renders(ctx, wall_x, elements, **defines):
    s = radiosity_cl.load_file(str(SCENE), wall_x=wall_x, **defines)
    sol = ctx.solve(s, elements=elements, seed=3, solver="jacobi")
    return (
        s,
        sol,
        {
            m: api.render(ctx, s, method=m, spp=4, width=24, height=16, solution=sol, seed=5)[0]
            for m in METHODS
        },
    )


# wall_x = 0 puts the partition on element boundaries (only vertices are shared across it);
# 0.1234 puts it through elements (they must be cut)
@pytest.mark.parametrize("wall_x,elements", [("0", 300), ("0.1234", 150)])
def test_dark_room_is_dark(ctx, wall_x, elements):
    _, sol, imgs = renders(ctx, wall_x, elements)
    st = sol.stats["split"]
    assert st is not None and st["vertices_unshared"] > 0
    if wall_x != "0":
        assert st["triangles_cut"] > 0 and st["elements_split"] > 0
    for m, img in imgs.items():
        assert np.isfinite(img).all()
        assert float(img.max()) <= LIMIT, (m, float(img.max()))


def test_lit_room_is_lit(ctx):
    """The same solution seen from the lit room is bright (the test above is not vacuous)."""
    _, _, imgs = renders(ctx, "0.1234", 150, origin="-1.8, 1.6, 0.85", target="0, 0.4, -0.4")
    for m, img in imgs.items():
        assert float(img.mean()) > 0.05, (m, float(img.mean()))
    # and two-pass agrees with path there to within the radiosity pass's indirect error
    assert abs(imgs["two-pass"].mean() / imgs["path"].mean() - 1) < 0.15


def test_planted_no_split_leaks(ctx, monkeypatch):
    """Planted bug: meshing that ignores contacts. The radiosity methods must then leak."""
    monkeypatch.setattr(split, "ENABLED", False)
    _, sol, imgs = renders(ctx, "0.1234", 150)
    assert sol.stats["split"] is None
    assert float(imgs["two-pass"].max()) > 100 * LIMIT
    assert float(imgs["path"].max()) <= LIMIT

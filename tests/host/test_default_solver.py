"""Which solver a solve gets when none is named (radiosity.api.default_solver).

Why: the stochastic pass is the default only where it carries everything the render methods
expect from the first pass; a scene with non-area lights or with glossy/specular materials gets
the stored-F pass (the tests of those passes: test_lights, test_glossy_room, test_extended_ff).
"""

from __future__ import annotations

from conftest import DATA, ROOT

import radiosity_cl
from radiosity_cl.radiosity import DEFAULT_SOLVER
from radiosity_cl.radiosity.api import default_solver


def test_default_solver_by_scene():
    diffuse = radiosity_cl.load_file(str(ROOT / "scenes" / "cornell_box" / "scene.xml"))
    assert default_solver(diffuse) == DEFAULT_SOLVER == "stochastic"
    for path in (
        ROOT / "scenes" / "cornell_glossy" / "scene.xml",  # rough plastic
        DATA / "scenes" / "glossy_room.xml",  # mirror, glossy floor, metal
        DATA / "render" / "lights_point.xml",  # a point light
    ):
        assert default_solver(radiosity_cl.load_file(str(path))) == "jacobi", path

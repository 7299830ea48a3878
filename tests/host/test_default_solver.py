"""Which solver a solve gets when none is named (radiosity.api.default_solver).

Why: the stochastic pass is the default only where it carries everything the render methods
expect from the first pass; a scene with non-area lights gets the stored-F pass (test_lights). Glossy
and specular materials do not: both passes split the light that came by way of them the same way
(test_glossy_room and test_extended_ff test both).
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
    ):
        assert default_solver(radiosity_cl.load_file(str(path))) == "stochastic", path
    assert default_solver(radiosity_cl.load_file(str(DATA / "render" / "lights_point.xml"))) == "jacobi"

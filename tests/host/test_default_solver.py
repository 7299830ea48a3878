"""Which solver a solve gets when none is named (radiosity.api.default_solver).

Why: the stochastic pass is the default only where it carries everything the render methods
expect from the first pass, which is now every scene: glossy and specular materials (both passes
split the light that came by way of them the same way; test_glossy_room and test_extended_ff test
both) and non-area lights (test_lights: it agrees with Jacobi under a point and a spot light).
"""

from __future__ import annotations

from conftest import DATA, ROOT

import radiosity_cl
from radiosity_cl.radiosity import DEFAULT_SOLVER
from radiosity_cl.radiosity.api import default_solver


def test_default_solver_by_scene():
    corpus = DATA / "corpus" / "mitsuba-data" / "docs" / "scenes"
    for path in (
        ROOT / "scenes" / "cornell_box" / "scene.xml",  # diffuse, an area light
        corpus / "bsdf_twosided_cbox.xml",  # diffuse, a constant environment
    ):
        assert default_solver(radiosity_cl.load_file(str(path))) == DEFAULT_SOLVER == "stochastic", path
    point = radiosity_cl.load_string(
        '<scene version="3.0.0"><shape type="rectangle"><bsdf type="diffuse"/></shape>'
        '<emitter type="point"><point name="position" x="0" y="0" z="1"/></emitter></scene>'
    )
    assert default_solver(point) == "stochastic"
    for path in (
        ROOT / "scenes" / "cornell_glossy" / "scene.xml",  # rough plastic
        DATA / "scenes" / "glossy_room.xml",  # mirror, glossy floor, metal
    ):
        assert default_solver(radiosity_cl.load_file(str(path))) == "stochastic", path
    assert default_solver(radiosity_cl.load_file(str(DATA / "render" / "lights_point.xml"))) == "stochastic"

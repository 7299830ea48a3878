"""Every file of the bad-input corpus (tests/data/bad) fails with one SceneError naming the file and
reason."""

from __future__ import annotations

import warnings

import pytest

import radiosity_cl
from radiosity_cl.errors import SceneError
from radiosity_cl.scene.loader import SceneWarning
from tests.conftest import DATA

BAD = DATA / "bad"

#: scene -> (file the message must name, substrings of the reason)
EXPECTED = {
    "malformed.xml": ("malformed.xml:4", ["malformed XML", "mismatched tag"]),
    "entity_expansion.xml": ("entity_expansion.xml", ["refused XML", "Entities"]),
    "wrong_version.xml": ("wrong_version.xml:1", ["unsupported scene version '0.6.0'"]),
    "unknown_plugin.xml": ("unknown_plugin.xml:3", ['<shape type="serialized">', "unsupported shape plugin"]),
    "unused_parameter.xml": (
        "unused_parameter.xml:5",
        ["unused parameter", "'roughness'", 'bsdf type="diffuse"'],
    ),
    "undefined_parameter.xml": ("undefined_parameter.xml:4", ["undefined parameter $fov"]),
    "missing_mesh.xml": ("missing_mesh.xml:4", ["'does_not_exist.obj' not found"]),
    "include_cycle.xml": (
        "include_cycle_b.xml:2",
        ["include cycle", "include_cycle.xml -> include_cycle_b.xml -> include_cycle.xml"],
    ),
    "include_cycle_b.xml": ("include_cycle.xml:3", ["include cycle"]),
    "truncated_ply.xml": ("truncated.ply", ["truncated PLY", "4 vertex, 2 face"]),
    "huge_ply_header.xml": ("huge_header.ply", ["1000000000000 face"]),
    "ply_out_of_range.xml": ("out_of_range.ply", ["refers to vertex 7", "3 vertices"]),
    "points_only_ply.xml": ("points_only.ply", ["no triangles", "3 vertices but no faces"]),
    "obj_out_of_range.xml": ("out_of_range.obj:4", ["refers to vertex 4", "3 vertices"]),
    "obj_relative_out_of_range.xml": ("relative_out_of_range.obj:4", ["relative face index -4"]),
    "obj_zero_index.xml": ("zero_index.obj:4", ["face index 0", "start at 1"]),
    "nan_vertex.xml": ("nan_vertex.obj:2", ["non-finite coordinate"]),
    "inf_vertex.xml": ("inf_vertex.obj:3", ["non-finite coordinate"]),
    "overflow_vertex.xml": (
        "overflow_vertex.obj:2",
        ["non-finite coordinate after the float32 cast", "1e+39"],
    ),
    "points_only.xml": ("points_only.obj", ["no triangles", "3 vertices but no faces"]),
    "empty_mesh.xml": ("empty.obj", ["no triangles"]),
    "reflectance_one.xml": ("reflectance_one.xml:4", ["'reflectance'", "[0, 1)"]),
    "negative_emission.xml": ("negative_emission.xml:3", ["radiance", "must be >= 0"]),
    "zero_film.xml": ("zero_film.xml:5", ["'width' must be >= 1"]),
}


def test_corpus_is_covered():
    """Every scene in the corpus has a row here (and every row a file)."""
    files = {p.name for p in BAD.glob("*.xml")} - {"no_emitter.xml"}
    assert files == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_scene_is_refused(name):
    where, reasons = EXPECTED[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneWarning)  # the error must come first, not a warning
        with pytest.raises(SceneError) as info:
            radiosity_cl.load_file(BAD / name)
    msg = str(info.value)
    assert "\n" not in msg
    file_part, _, line_part = where.partition(":")
    assert file_part in msg, msg
    if line_part:
        assert f"{file_part}:{line_part}:" in msg, msg
    for r in reasons:
        assert r in msg, msg


def test_no_emitter_warns():
    with pytest.warns(SceneWarning, match="no emitter"):
        scene = radiosity_cl.load_file(BAD / "no_emitter.xml")
    assert any("no emitter" in w for w in scene.warnings)
    assert scene.emitter_shapes == []

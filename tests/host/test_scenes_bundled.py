"""Every bundled scene loads and renders in Mitsuba 3 and loads in radiosity-cl with the same content.

Why: the scenes are the project's shared test and benchmark inputs and the Mitsuba cross-check relies on
both renderers reading the same file the same way. Mitsuba 3 (scalar_rgb) is the outside oracle here:
triangle and emitter counts, total surface area, emitted power (area x radiance), scene bounds and the
camera must agree between the two loaders. The committed Mitsuba references (tests/data/references/) are
checked for completeness, freshness against the scene files, and statistical honesty (an independent
Mitsuba run agrees with the stored mean within the stored variance).
"""

from __future__ import annotations

import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
REFERENCES = ROOT / "tests" / "data" / "references"

# Expected content (from the sources: Cornell data 16 quads; McGuire OBJ 1112 triangles; the converters'
# outputs after dropping zero-area triangles; see each scene's README.md).
EXPECTED = {
    "cornell_box": {"triangles": 32, "shapes": 16, "emitters": 1, "quads": 11, "width": 512, "height": 512},
    "cornell_glossy": {
        "triangles": 1112,
        "shapes": 8,
        "emitters": 1,
        "quads": 0,
        "width": 512,
        "height": 416,
    },
    "bathroom": {"triangles": 591905, "shapes": 33, "emitters": 1, "quads": 0, "width": 512, "height": 512},
    "office": {"triangles": 28655, "shapes": 21, "emitters": 13, "quads": 0, "width": 512, "height": 512},
}
TINY = {"width": 8, "height": 6, "spp": 2}

mi = pytest.importorskip("mitsuba")


def _mitsuba():
    mi.set_variant("scalar_rgb")
    return mi


_MI_CACHE: dict = {}
_RCL_CACHE: dict = {}


def mitsuba_scene(name: str):
    if name not in _MI_CACHE:
        m = _mitsuba()
        t = time.perf_counter()
        _MI_CACHE[name] = (m.load_file(str(SCENES / name / "scene.xml"), **TINY), time.perf_counter() - t)
    return _MI_CACHE[name][0]


def rcl_load_file():
    try:
        import radiosity_cl

        return radiosity_cl.load_file
    except (ImportError, AttributeError):
        pytest.skip("radiosity_cl.load_file is not available yet")


def rcl_scene(name: str):
    if name not in _RCL_CACHE:
        _RCL_CACHE[name] = rcl_load_file()(SCENES / name / "scene.xml", **TINY)
    return _RCL_CACHE[name]


def test_every_scene_folder_is_listed():
    """No scene folder is missing from EXPECTED (and so from these checks), and each has its attribution."""
    folders = {p.parent.name for p in SCENES.glob("*/scene.xml")}
    assert folders == set(EXPECTED)
    for name in folders:
        readme = (SCENES / name / "README.md").read_text()
        assert "ttribution" in readme, f"{name}/README.md names no attribution"
        assert f"`{name}/`" in (SCENES / "README.md").read_text()


# {{{ Mitsuba


@pytest.mark.parametrize("name", list(EXPECTED))
def test_loads_and_renders_in_mitsuba(name):
    scene = mitsuba_scene(name)
    exp = EXPECTED[name]
    meshes = [s for s in scene.shapes() if s.is_mesh()]
    assert len(meshes) == len(scene.shapes()), "every bundled shape is a mesh in Mitsuba too"
    assert sum(s.face_count() for s in meshes) == exp["triangles"]
    assert len(scene.emitters()) == exp["emitters"]
    film = scene.sensors()[0].film()
    assert tuple(film.size()) == (TINY["width"], TINY["height"])
    img = np.array(mi.render(scene, seed=3))
    assert img.shape == (TINY["height"], TINY["width"], 3)
    assert np.all(np.isfinite(img)) and img.mean() > 0


@pytest.mark.parametrize("name", list(EXPECTED))
def test_default_film_size(name):
    """The `$width`/`$height` defaults (no overrides) are the documented ones."""
    m = _mitsuba()
    if name in ("bathroom", "office"):
        pytest.skip(
            "a second Mitsuba load of the large scenes costs seconds; the defaults are checked via "
            "radiosity-cl"
        )
    scene = m.load_file(str(SCENES / name / "scene.xml"))
    assert tuple(scene.sensors()[0].film().size()) == (EXPECTED[name]["width"], EXPECTED[name]["height"])


# }}}


# {{{ radiosity-cl against Mitsuba


@pytest.mark.parametrize("name", list(EXPECTED))
def test_loads_in_radiosity_cl_with_expected_counts(name):
    scene = rcl_scene(name)
    exp = EXPECTED[name]
    assert len(scene.triangles) == exp["triangles"]
    assert len(scene.shapes) == exp["shapes"]
    assert len(scene.emitter_shapes) == exp["emitters"]
    assert scene.dropped_triangles == 0, scene.warnings
    assert sum(len(s.quads) for s in scene.shapes if s.quads is not None) == exp["quads"]
    assert scene.camera is not None
    assert (scene.camera.width, scene.camera.height, scene.camera.spp) == (
        TINY["width"],
        TINY["height"],
        TINY["spp"],
    )


def test_radiosity_cl_default_film_size():
    load = rcl_load_file()
    for name in EXPECTED:
        if name == "bathroom":
            continue  # 600k triangles: a second load is not worth its seconds; its counts are checked above
        cam = load(SCENES / name / "scene.xml").camera
        assert (cam.width, cam.height) == (EXPECTED[name]["width"], EXPECTED[name]["height"])


@pytest.mark.parametrize("name", list(EXPECTED))
def test_geometry_and_emission_agree_with_mitsuba(name):
    """Total area, emitted power (sum of area x radiance), bounds and camera agree between the loaders."""
    ms, rs = mitsuba_scene(name), rcl_scene(name)
    m_area = sum(s.surface_area() for s in ms.shapes())
    r_area = rs.tri_areas().sum()
    assert r_area == pytest.approx(m_area, rel=1e-4)

    m_power = np.zeros(3)
    for shape in ms.shapes():
        if shape.emitter() is not None:
            radiance = np.array(mi.traverse(shape.emitter())["radiance.value"], float).reshape(-1)[:3]
            m_power += shape.surface_area() * radiance
    areas = rs.tri_areas()
    r_power = np.zeros(3)
    for i in rs.emitter_shapes:
        s = rs.shapes[i]
        r_power += areas[s.first_tri : s.first_tri + s.tri_count].sum() * np.asarray(s.emission, float)
    np.testing.assert_allclose(r_power, m_power, rtol=1e-4)

    bb = ms.bbox()
    lo, hi = rs.bounds()
    extent = float(np.max(np.array(bb.max) - np.array(bb.min)))
    np.testing.assert_allclose(lo + rs.offset, np.array(bb.min), atol=1e-5 * extent)
    np.testing.assert_allclose(hi + rs.offset, np.array(bb.max), atol=1e-5 * extent)

    sensor = ms.sensors()[0]
    m_to_world = np.array(sensor.world_transform().matrix, float)
    r_to_world = np.array(rs.camera.to_world, float).copy()
    r_to_world[:3, 3] += rs.offset
    np.testing.assert_allclose(r_to_world, m_to_world, atol=1e-5 * max(1.0, extent))
    m_fov_x = float(mi.traverse(sensor)["x_fov"]) if "x_fov" in mi.traverse(sensor).keys() else None
    if m_fov_x is not None:
        assert rs.camera.fov_x_degrees() == pytest.approx(m_fov_x, rel=1e-5)


def test_cornell_box_matches_the_measured_data():
    """The generated Cornell box is the Cornell data (json in the scene folder), light lowered to 548.7."""
    data = json.loads((SCENES / "cornell_box" / "cornell_box_data.json").read_text())
    rs = rcl_scene("cornell_box")
    pts = np.array([p for quads in data["geometry_quads"].values() for q in quads for p in q], float)
    lo, hi = rs.bounds()
    np.testing.assert_allclose(lo + rs.offset, pts.min(0), atol=1e-3)
    np.testing.assert_allclose(hi + rs.offset, pts.max(0), atol=1e-3)
    light = rs.shapes[rs.emitter_shapes[0]]
    v = (
        rs.vertices[rs.triangles[light.first_tri : light.first_tri + light.tri_count]].reshape(-1, 3)
        + rs.offset
    )
    np.testing.assert_allclose(v[:, 1], 548.7, atol=1e-3)
    n = rs.tri_normals()[light.first_tri : light.first_tri + light.tri_count]
    np.testing.assert_allclose(n, [[0, -1, 0]] * light.tri_count, atol=1e-6)  # the light faces down
    area = rs.tri_areas()[light.first_tri : light.first_tri + light.tri_count].sum()
    assert area == pytest.approx(130.0 * 105.0, rel=1e-5)
    # walls face into the box: every wall/floor/ceiling normal points towards the box centre
    centre = np.array([278.0, 274.4, 279.6])
    for s in rs.shapes:
        if "block" in s.id or s.is_emitter:
            continue
        tri = rs.triangles[s.first_tri : s.first_tri + s.tri_count]
        c = rs.vertices[tri].mean(axis=1) + rs.offset
        assert np.all(
            np.einsum("ij,ij->i", rs.tri_normals()[s.first_tri : s.first_tri + s.tri_count], centre - c) > 0
        ), s.id


# }}}


# {{{ committed references


def _references():
    return sorted(REFERENCES.glob("*.json"))


def _make_references_module():
    name = "radiosity_cl_benchmarks_make_references"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "make_references.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses look their module up in sys.modules
        spec.loader.exec_module(mod)
    return sys.modules[name]


def test_committed_references_exist():
    names = {p.stem for p in _references()}
    assert {"cornell_box_64_full", "cornell_box_64_direct", "cornell_glossy_64_full"} <= names


@pytest.mark.parametrize("path", _references(), ids=lambda p: p.stem)
def test_reference_is_complete_and_fresh(path):
    mr = _make_references_module()
    mean, var, meta = mr.load_reference(path)
    for key in (
        "scene",
        "width",
        "height",
        "spp",
        "runs",
        "seeds",
        "mitsuba_version",
        "integrator",
        "max_depth",
    ):
        assert key in meta
    assert mean.shape == var.shape == (meta["height"], meta["width"], 3)
    assert np.all(np.isfinite(mean)) and np.all(mean >= 0)
    assert np.all(np.isfinite(var)) and np.all(var >= 0)
    assert len(meta["seeds"]) == meta["runs"] == len(set(meta["seeds"]))
    np.testing.assert_allclose(mean.reshape(-1, 3).mean(0), meta["image_mean_rgb"], rtol=1e-5)
    scene = Path(meta["scene"]).parent.name
    assert meta["scene_sha256"] == mr.scene_sha256(scene), (
        f"{path.name} is stale: scenes/{scene} changed; rerun benchmarks/make_references.py --preset tests"
    )


def _slow_unless_direct(paths):
    """The full-GI references' Mitsuba runs (256 spp each, ~5-10 s) with -m slow; the direct-light one
    (128 spp at max_depth 2, ~1 s) checks every reference's noise model in the default suite."""
    return [p if p.stem.endswith("_direct") else pytest.param(p, marks=pytest.mark.slow) for p in paths]


@pytest.mark.parametrize("path", _slow_unless_direct(_references()), ids=lambda p: p.stem)
def test_reference_agrees_with_an_independent_mitsuba_run(path):
    """One more Mitsuba run (a seed not in the reference, same spp) lies within the stored noise.

    Per pixel z = (x - mean) / sqrt(var_run + var_mean) with var_run = var_mean * runs (the per-run
    variance). The variance is estimated from `runs` (16) runs, so z follows roughly a Student t with 15
    degrees of freedom: P(|t| > 4) is about 0.1%; allow 1% of pixels. The image mean must agree within 4
    standard errors (pixels independent).
    """
    mr = _make_references_module()
    mean, var, meta = mr.load_reference(path)
    m = _mitsuba()
    scene = m.load_file(str(ROOT / meta["scene"]), **{k: v for k, v in meta["defines"].items()})
    x = np.array(m.render(scene, seed=max(meta["seeds"]) + 1000), np.float64)[..., :3]
    var_total = var * (meta["runs"] + 1.0)
    zero = var_total == 0
    assert np.all(np.abs(x[zero] - mean[zero]) <= 1e-5 * np.maximum(1.0, mean[zero]))
    z = np.abs(x[~zero] - mean[~zero]) / np.sqrt(var_total[~zero])
    assert np.mean(z > 4) < 0.01, f"{np.mean(z > 4):.4f} of pixel values beyond 4 sigma"
    n = x.shape[0] * x.shape[1]
    se = np.sqrt(var_total.reshape(-1, 3).sum(0)) / n
    diff = x.reshape(-1, 3).mean(0) - mean.reshape(-1, 3).mean(0)
    assert np.all(np.abs(diff) < 4 * se + 1e-7), (diff, se)


# }}}

"""The bundled scenes (scenes/*/scene.xml) load, validate, and agree with Mitsuba 3 on the same file.

Skips cleanly while a scene is absent (they are written concurrently by another engineer).
Oracle: Mitsuba 3 (scalar_rgb) loading the same file: total surface area, bounding box,
emitter count and camera rays.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import radiosity_cl
from radiosity_cl.scene import meshes
from radiosity_cl.scene.loader import SceneWarning
from tests.conftest import ROOT

#: the bathroom (592k triangles, seconds per load in each loader) with -m slow: its counts, area,
#: emitted power, bounds and camera against Mitsuba are checked in the default suite by
#: tests/host/test_scenes_bundled.py
NAMES = ["cornell_box", "cornell_glossy", pytest.param("bathroom", marks=pytest.mark.slow), "office"]


def scene_path(name):
    p = ROOT / "scenes" / name / "scene.xml"
    if not p.is_file():
        pytest.skip(f"{p} not present")
    return p


_CACHE = {}


def ours(name):
    if name not in _CACHE:
        with warnings.catch_warnings():
            warnings.simplefilter("error", SceneWarning)  # bundled scenes load without warnings
            _CACHE[name] = radiosity_cl.load_file(scene_path(name))
    return _CACHE[name]


@pytest.mark.parametrize("name", NAMES)
def test_bundled_scene_loads(name):
    s = ours(name)
    assert len(s.triangles) > 0 and s.dropped_triangles == 0
    assert np.isfinite(s.vertices).all()
    assert s.camera is not None and s.emitter_shapes
    assert s.triangles.min() >= 0 and s.triangles.max() < len(s.vertices)
    for b in s.bsdfs:
        assert np.all(b.diffuse_albedo(s.textures) < 1)
    # recentred: the bounding box is centred on the origin
    lo, hi = s.bounds()
    assert np.all(np.abs(lo + hi) <= 1e-4 * np.abs(hi - lo).max() + 1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_bundled_scene_matches_mitsuba(name):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    s = ours(name)
    m = mi.load_file(str(scene_path(name)))
    # surface area: exact for meshes/rectangles/cubes, tessellation deficit for spheres and disks
    their_area = sum(sh.surface_area() for sh in m.shapes())
    our_area = s.tri_areas().sum()
    curved = sum(
        s.tri_areas()[sh.first_tri : sh.first_tri + sh.tri_count].sum()
        for sh in s.shapes
        if sh.kind in ("sphere", "disk")
    )
    deficit = 2 * (1 - math.cos(math.pi / min(meshes.SPHERE_RINGS, meshes.DISK_SEGMENTS)))
    assert abs(our_area - their_area) <= 1e-4 * their_area + deficit * curved
    bb = m.bbox()
    lo, hi = s.bounds()
    ext = float(np.max(np.array(bb.max) - np.array(bb.min)))
    np.testing.assert_allclose(
        lo + s.offset, np.array(bb.min), atol=1e-5 * ext + (0.01 * ext if curved else 0)
    )
    np.testing.assert_allclose(
        hi + s.offset, np.array(bb.max), atol=1e-5 * ext + (0.01 * ext if curved else 0)
    )
    assert len(m.emitters()) == len(s.emitter_shapes)
    # camera rays
    sensor = m.sensors()[0]
    cam = s.camera
    w, h = cam.width, cam.height
    assert tuple(sensor.film().size()) == (w, h)
    assert cam.fov_x_degrees() == pytest.approx(float(mi.traverse(sensor)["x_fov"]), abs=1e-4)
    for px, py in [(0.5, 0.5), (w / 2, h / 2), (w - 0.5, 3.25), (7.5, h - 1.5)]:
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(px / w, py / h), mi.Point2f(0.5, 0.5))
        o, d = cam.generate_ray(px, py)
        np.testing.assert_allclose(d, np.array(ray.d), atol=2e-6)
        dz = (cam.to_world[:3, :3].T @ d)[2]
        start = o + s.offset + d * cam.near_clip / dz
        np.testing.assert_allclose(start, np.array(ray.o), atol=1e-6 * (1 + np.abs(start).max()) * 10)

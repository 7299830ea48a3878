"""Every render-method kernel variant builds with every scene feature on (and AOVs), and renders.

Why: variants are chosen by defines; a typo inside an #ifdef of a rarely used combination would
otherwise only show when a user's scene needs it. Oracle: the build itself, plus finite,
non-negative images of a scene that has every feature (textures, glossy, specular, motion,
thin lens).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA

from radiosity_cl.device.programs import FEATURES, feature_defines
from radiosity_cl.render import api, methods


@pytest.mark.parametrize("method", methods.names())
def test_variant_builds_with_all_features(ctx, method):
    defines = {methods.get(method).define: 1, "RCL_AOVS": 1}
    defines.update(feature_defines(FEATURES))
    prog = ctx.program("render.cl", defines=defines)
    assert "render_samples" in prog.get_info(__import__("pyopencl").program_info.KERNEL_NAMES)


def test_render_scene_with_every_feature(ctx):
    import radiosity_cl

    s = radiosity_cl.load_file(str(DATA / "render" / "textured_small.xml"))
    s.bsdfs[2].type = "roughplastic"  # glossy
    s.bsdfs[2].alpha = 0.2
    s.bsdfs[3].type = "dielectric"  # specular
    s.vertices_close = s.vertices + np.float32(0.02)
    s.camera.kind, s.camera.aperture_radius, s.camera.focus_distance = "thinlens", 0.05, 3.4
    s.camera.shutter_open, s.camera.shutter_close = 0.0, 1.0
    # the light features (point/spot/directional/environment lights, the light tree) need scenes
    # of their own: tests/render/test_lights.py renders every method with them
    assert s.features() == frozenset(FEATURES) - {"lights", "envmap", "lighttree"}
    sol = ctx.solve(s, elements=60, seed=1, solver="jacobi")
    for method in methods.names():
        img, aov = api.render(
            ctx,
            s,
            method=method,
            spp=2,
            width=8,
            height=8,
            solution=sol if methods.get(method).needs_solution else None,
            aovs=("direct", "depth"),
        )
        assert img.shape == (8, 8, 3) and np.all(np.isfinite(img)) and img.min() >= 0, method
        assert img.max() > 0, method


def _edit_material(scene):
    scene.bsdfs[0].reflectance = np.array([0.9, 0.1, 0.1], np.float32)


def _edit_emission(scene):
    scene.shapes[-1].emission = np.asarray(scene.shapes[-1].emission) * 0.5


def _edit_vertices(scene):
    scene.vertices = scene.vertices + np.float32(0.01)


@pytest.mark.parametrize("edit", [_edit_material, _edit_emission, _edit_vertices])
def test_scene_buffers_are_uploaded_once_and_follow_edits(ctx, edit):
    """The scene's own device buffers are made once per (context, scene) and reused by later
    renders; an edit of a material, of an emission, or a replaced vertex array is seen by the next
    render, which then equals the same render of a freshly loaded scene with the same edit (same seed:
    bit for bit) and differs from the unedited render."""
    import radiosity_cl
    from radiosity_cl.render import buffers

    path = str(DATA / "render" / "textured_small.xml")
    s = radiosity_cl.load_file(path)
    kw = dict(method="direct", spp=2, width=12, height=12, seed=3)
    first = buffers.scene_buffers(ctx, s).args
    assert all(a is b for a, b in zip(first[:9], buffers.scene_buffers(ctx, s).args[:9]))
    before = api.render(ctx, s, **kw)[0]
    edit(s)
    after = api.render(ctx, s, **kw)[0]
    fresh = radiosity_cl.load_file(path)
    edit(fresh)
    assert np.array_equal(after, api.render(ctx, fresh, **kw)[0])
    assert not np.array_equal(after, before)

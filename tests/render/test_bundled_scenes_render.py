"""Every bundled scene renders at a tiny size with every method (issue 5).

Oracle: not the image values (those are checked against Mitsuba and closed forms elsewhere) but
that each method runs end to end on each real scene, gives a finite, non-negative image of the
requested size, and that emitters or lit surfaces make it non-black. One radiosity solution per
scene is shared by the three methods that need one (the big scenes cost seconds to mesh).
"""

from pathlib import Path

import numpy as np
import pytest

import radiosity_cl as rc
from radiosity_cl.render import methods

ROOT = Path(__file__).resolve().parents[2]
SCENES = sorted(p.parent.name for p in (ROOT / "scenes").glob("*/scene.xml"))
#: with -m slow: the bathroom (592k triangles: ~30 s to load, mesh and build its BVHs) and the glossy
#: box (its kernel variants, glossy only, are built by no other test; the office's have its features
#: and more); of the office, every method but two-pass (each method is a kernel variant of
#: its own for the office's features: seconds to build on a clean machine; every method is built and
#: run with all features on by tests/render/test_variants.py)
METHODS = methods.names()
SLOW_SCENES = {"bathroom", "cornell_glossy"}
SLOW_CASES = {("office", m) for m in METHODS if m != "two-pass"}
W, H = 12, 10


def _cases():
    return [
        pytest.param(n, m, marks=pytest.mark.slow) if n in SLOW_SCENES or (n, m) in SLOW_CASES else (n, m)
        for n in SCENES
        for m in METHODS
    ]


@pytest.fixture(scope="module")
def context():
    from conftest import DEVICE_SPECS, get_context

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device")
    return get_context(DEVICE_SPECS[0])


_CACHE = {}


def _scene_and_solution(context, name):
    if name not in _CACHE:
        scene = rc.load_file(ROOT / "scenes" / name / "scene.xml")
        solution = context.solve(scene, elements=300, rays_per_element=64, seed=1)
        _CACHE[name] = (scene, solution)
    return _CACHE[name]


def test_every_bundled_scene_is_covered():
    assert {"cornell_box", "cornell_glossy", "bathroom", "office"} <= set(SCENES)


@pytest.mark.parametrize("name, method", _cases(), ids=lambda v: v)
def test_scene_renders_with_method(context, name, method):
    scene, solution = _scene_and_solution(context, name)
    img, _ = context.render(
        scene,
        method=method,
        spp=1,
        shadow_rays=1,
        width=W,
        height=H,
        seed=2,
        solution=solution if methods.get(method).needs_solution else None,
        max_depth=4,
    )
    assert img.shape == (H, W, 3) and img.dtype == np.float32
    assert np.all(np.isfinite(img)), f"{name}/{method}: non-finite pixels"
    assert img.min() >= 0, f"{name}/{method}: negative radiance"
    assert img.max() > 0, f"{name}/{method}: black image"

"""Far from the origin (issue 7 §1): float32 geometry rotated and moved to 1e4 / 1e5.

Oracles
- A closed box (built from arrays, rotated by an arbitrary rotation, moved to 1e4 and 1e5 and
  loaded through ``load_dict`` so the loader's recentring applies): every form-factor ray hits
  the front of some wall. Exact: 0 escaped and 0 absorbed rays; each row of counts sums to K.
- The Cornell box (scenes/cornell_box/scene.xml) under the same rotation + translation renders
  the same image as the untransformed box at the origin, within noise, with every method: the
  two image stacks (independent seeds) agree by the relative-mean t-test and the mean per-pixel t^2 of
  :func:`tests.robustness._util.two_sample_stats`. (The ``normals`` debug view shows world
  normals, which rotate: its reference is the rotated box at the origin.)
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.radiosity import api as rapi
from radiosity_cl.radiosity import testscenes
from radiosity_cl.render import api as render_api
from radiosity_cl.render import methods
from radiosity_cl.scene import loader
from tests.robustness._util import ARBITRARY_R, CORNELL, affine, load_transformed, two_sample_stats

FAR = [1e4, 1e5]
DIRECTION = np.array([0.6, -0.64, 0.48])  # unit vector: the box is moved along it


def closed_box_dict(M, size=2.0):
    """A closed cube of six inward-facing rectangles as a Mitsuba dict, each quad given as an
    explicit mesh-free rectangle transform composed with *M* (so the loader does the float64
    transform and the recentring)."""
    d = {"type": "scene"}
    for i, q in enumerate(testscenes.box_quads(size)):
        q = np.asarray(q, np.float64)
        c = q.mean(0)
        # Mitsuba's rectangle is [-1,1]^2 at z=0 facing +z: map (x, y) to the quad's edge halves
        ex = (q[1] - q[0]) / 2
        ey = (q[3] - q[0]) / 2
        n = np.cross(ex, ey)
        n /= np.linalg.norm(n)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = ex, ey, n, c
        d[f"wall{i}"] = {
            "type": "rectangle",
            "to_world": M @ T,
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}},
            **(
                {"emitter": {"type": "area", "radiance": {"type": "rgb", "value": [1, 1, 1]}}}
                if i == 3
                else {}
            ),
        }
    return d


@pytest.mark.parametrize("distance, size", [(0.0, 2.0), (1e4, 2.0), (1e5, 2.0), (1e5, 600.0)])
def test_closed_box_far_away_no_ray_escapes(ctx, distance, size):
    M = affine(ARBITRARY_R, distance * DIRECTION)
    scene = loader.load_dict(closed_box_dict(M, size=size))
    assert np.allclose(scene.offset, distance * DIRECTION, atol=1e-6 * max(distance, 1))
    K = 2048
    sol = rapi.solve(ctx, scene, elements=96, rays_per_element=K, seed=11, solver="jacobi")
    ff = sol.form_factors
    assert sol.stats["escaped_rays"] == 0, sol.stats["escaped_rays"]
    assert sol.stats["absorbed_rays"] == 0, sol.stats["absorbed_rays"]
    assert np.all(ff.row_sums() == K)
    assert np.all(np.isfinite(sol.B))


#: per method: (spp per render, renders per position) — tiny images, independent seeds; the
#: method's default spp (path: half of it)
METHODS = {m: (32 if m == "path" else methods.get(m).spp, 6) for m in methods.names()}
#: the methods that read a radiosity solution solve once per seed and position (~5 s each): -m slow;
#: the far box's solution itself is checked above
SLOW_METHODS = {m for m in methods.names() if methods.get(m).needs_solution}
SIZE = 12
#: bound on the mean t^2 over pixel-channels. With independent pixels it stays well under 2. A
#: radiosity solution spreads its noise over all the pixels of its ~60 elements, so few of the 432
#: pixel-channels are independent: ten null pairs of two-pass stacks (both at the origin, 6
#: renders each) gave 0.74-1.77 (mean 1.23, sd 0.4); a 2x2 block at half brightness gives 4.4
T2_BOUND = {False: 2.0, True: 3.0}


def _stack(ctx, scene, method, seeds):
    spp, _ = METHODS[method]
    out = []
    for s in seeds:
        sol = None
        if methods.get(method).needs_solution:
            # one solution per seed: its Monte Carlo noise is part of each render's variance
            sol = rapi.solve(ctx, scene, elements=60, rays_per_element=256, seed=1000 + s, solver="jacobi")
        img, _ = render_api.render(
            ctx, scene, method=method, spp=spp, width=SIZE, height=SIZE, solution=sol, seed=s
        )
        out.append(img)
    return np.stack(out)


@pytest.fixture(scope="module")
def cornell_scenes():
    scenes = {0.0: loader.load_file(CORNELL), "rotated": load_transformed(CORNELL, affine(ARBITRARY_R))}
    for dist in FAR:
        scenes[dist] = load_transformed(CORNELL, affine(ARBITRARY_R, dist * DIRECTION))
    return scenes


@pytest.mark.parametrize(
    "method", [pytest.param(m, marks=pytest.mark.slow) if m in SLOW_METHODS else m for m in METHODS]
)
def test_cornell_box_far_renders_same_image(ctx, cornell_scenes, method):
    n = METHODS[method][1]
    # the normals view shows the rotated normals: its reference is the rotated box at the origin
    ref_scene = cornell_scenes["rotated" if method == "normals" else 0.0]
    ref = _stack(ctx, ref_scene, method, range(1, n + 1))
    assert np.all(np.isfinite(ref)) and ref.mean() > 0
    for dist in FAR:
        far = _stack(ctx, cornell_scenes[dist], method, range(101, 101 + n))
        assert np.all(np.isfinite(far)), dist
        z, t2 = two_sample_stats(far, ref)
        print(f"far-from-origin {method} at {dist:g}: z={z:+.2f} mean t^2={t2:.2f}")
        assert abs(z) <= 5.0 and t2 <= T2_BOUND[method in SLOW_METHODS], (method, dist, z, t2)

"""Small next to large (issue 7 §1): an element 1e-4 of the area of its neighbour.

Oracles (closed forms): Howell C-14 for a 1 x 1e-4 strip standing on the edge of a 1 x 1 plate
(perpendicular, sharing the edge: area ratio 1e-4, and the strip is a 1e4:1 sliver), and the
point-to-parallel-rectangle form factor (Howell B-?, by superposition of four corner rectangles)
for a 0.01 x 0.01 square facing the centre of a 1 x 1 square at distance 0.5 (area ratio 1e-4).
A K-ray estimate of F has binomial standard error sqrt(F (1 - F) / K); the engine's stated
per-element error (``radiosity.api.relative_errors``, the quantity behind ``rel_error_*``) must
cover the actual error of each element's estimate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api as rapi
from radiosity_cl.radiosity import testscenes
from radiosity_cl.radiosity.formfactors import compute_form_factors
from tests.robustness._util import ARBITRARY_R
from tests.robustness.test_adjacent_elements import howell_c14

K = 4096


def point_to_parallel_square_centre(half, c):
    """dA facing the centre of a 2 half x 2 half square at distance c (4 corner rectangles)."""
    A = B = half / c
    one = (
        A / math.sqrt(1 + A * A) * math.atan(B / math.sqrt(1 + A * A))
        + B / math.sqrt(1 + B * B) * math.atan(A / math.sqrt(1 + B * B))
    ) / (2 * math.pi)
    return 4 * one


def strip_scene():
    h = 1e-4
    big = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)  # z = 0, facing +z
    strip = np.array([[0, 0, 0], [0, 1, 0], [0, 1, h], [0, 0, h]], np.float64)  # x = 0, facing +x
    return testscenes.quads_scene([big @ ARBITRARY_R.T, strip @ ARBITRARY_R.T]), (
        howell_c14(1, 1, h),
        howell_c14(1, h, 1),
    )


def facing_scene():
    big = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], np.float64)
    s = 0.005
    small = np.array([[-s, -s, 0.5], [-s, s, 0.5], [s, s, 0.5], [s, -s, 0.5]], np.float64)  # facing -z
    f_sl = point_to_parallel_square_centre(0.5, 0.5)
    return testscenes.quads_scene([big @ ARBITRARY_R.T, small @ ARBITRARY_R.T]), (f_sl * 1e-4, f_sl)


SCENES = {"strip on edge": strip_scene, "square facing": facing_scene}


def _two_elements(ctx, make, seed=21):
    scene, (f_large_small, f_small_large) = make()
    mesh = build_elements(scene, element_size=10.0)
    assert mesh.n_elements == 2
    assert mesh.area[1] / mesh.area[0] == pytest.approx(1e-4, rel=1e-3)
    ff = compute_form_factors(ctx, mesh, K, seed=seed)
    return mesh, ff, ff.F.to_dense(), f_large_small, f_small_large


@pytest.mark.parametrize("name", ["strip on edge", "square facing"])
def test_small_elements_estimate_within_binomial_error(ctx, name):
    mesh, ff, D, f_ls, f_sl = _two_elements(ctx, SCENES[name])
    sigma = math.sqrt(f_sl * (1 - f_sl) / K)
    assert abs(D[1, 0] - f_sl) <= 5 * sigma, (D[1, 0], f_sl, sigma)
    # reciprocity gives the large element's F to the small one with the small one's accuracy
    recip = mesh.area[1] * D[1, 0] / mesh.area[0]
    assert abs(recip - f_ls) <= 5 * sigma * mesh.area[1] / mesh.area[0]
    # the engine's stated error of the small element's row covers its actual error
    rel, _ = rapi.relative_errors(ff.F, np.array([1.0, 0.0]), K, mesh.area)
    assert np.isfinite(rel[1]) and abs(D[1, 0] - f_sl) <= 5 * rel[1] * D[1, 0]


@pytest.mark.parametrize("name", list(SCENES))
def test_large_elements_estimate_within_its_stated_error(ctx, name):
    # over 8 seeds (a 5-sigma statement must hold for all of them)
    for seed in range(21, 29):
        mesh, ff, D, f_ls, f_sl = _two_elements(ctx, SCENES[name], seed=seed)
        rel, rms = rapi.relative_errors(ff.F, np.array([0.0, 1.0]), K, mesh.area)
        stated = rel[0] * D[0, 1]
        assert np.isfinite(stated), f"seed {seed}: no error stated for the large element's estimate {D[0, 1]}"
        assert abs(D[0, 1] - f_ls) <= 5 * stated, (seed, D[0, 1], f_ls, stated)


def test_form_factor_ray_origins_stay_over_their_element(ctx):
    """Minimal reproduction of the bias above: the rays of the strip (rotated, 1 x 1e-4) start at
    points whose projection onto the strip's plane lies on the strip (up to float32 rounding of the
    rotation, ~1e-7), i.e. the offset off the surface is along the normal only."""
    from radiosity_cl.radiosity.formfactors import generate_rays

    scene, _ = strip_scene()
    mesh = build_elements(scene, element_size=10.0)
    org, _ = generate_rays(ctx, mesh, 1024, seed=21, first_element=1, n_elements=1)
    local = org.astype(np.float64) @ ARBITRARY_R  # back to the unrotated frame: strip at x = 0
    assert local[:, 2].min() >= -1e-6 and local[:, 2].max() <= 1e-4 + 1e-6, (
        local[:, 2].min(),
        local[:, 2].max(),
    )

"""Adjacent elements (issue 7 §1): form factors between elements that share an edge.

Oracle: Howell's catalogue C-14, two perpendicular rectangles sharing an edge of length l, plate 1
of width w and plate 2 of height h (W = w/l, H = h/l):

  F_12 = 1/(pi W) [ W atan(1/W) + H atan(1/H) - sqrt(H^2+W^2) atan(1/sqrt(H^2+W^2))
         + 1/4 ln( (1+W^2)(1+H^2)/(1+W^2+H^2)
                   * (W^2 (1+W^2+H^2) / ((1+W^2)(W^2+H^2)))^(W^2)
                   * (H^2 (1+H^2+W^2) / ((1+H^2)(H^2+W^2)))^(H^2) ) ]

(0.200044 for unit squares). Where a point-to-point kernel fails (x0.05 of the truth at 1% of
an element from the shared edge, shared/notes/numerics.md), a ray estimator that spreads its
origins over the element is unbiased; its error is binomial, sqrt(F (1 - F) / K).
Tolerance: 5% (issue 7), which is > 5 binomial standard errors at the K used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.radiosity.formfactors import compute_form_factors
from radiosity_cl.scene import loader
from tests.robustness._util import CORNELL


def howell_c14(l, w, h):
    """F from plate 1 (l x w) to plate 2 (l x h), perpendicular, sharing the edge of length l."""
    W, H = w / l, h / l
    r = math.hypot(W, H)
    W2, H2, R2 = W * W, H * H, W * W + H * H
    log_arg = (
        (1 + W2)
        * (1 + H2)
        / (1 + R2)
        * (W2 * (1 + R2) / ((1 + W2) * R2)) ** W2
        * (H2 * (1 + R2) / ((1 + H2) * R2)) ** H2
    )
    return (W * math.atan(1 / W) + H * math.atan(1 / H) - r * math.atan(1 / r) + 0.25 * math.log(log_arg)) / (
        math.pi * W
    )


def test_howell_c14_transcription():
    assert howell_c14(1, 1, 1) == pytest.approx(0.200044, abs=2e-6)
    # reciprocity A1 F12 = A2 F21 exercises the asymmetric terms
    for l, w, h in [(1, 0.3, 2.0), (2.5, 1.0, 0.1), (1, 1e-4, 1)]:
        assert w * howell_c14(l, w, h) == pytest.approx(h * howell_c14(l, h, w), rel=1e-9)
    # a thin strip along the edge sees half of its hemisphere filled by a wide, tall plate
    assert howell_c14(1e3, 1e-3, 1e6) == pytest.approx(0.5, abs=1e-3)


def rays_for(f, rel=0.05, sigmas=5.0):
    """Rays per element for which *sigmas* binomial standard errors of F = f are under *rel* f."""
    return int(math.ceil((sigmas / rel) ** 2 * (1 - f) / f / 1024.0)) * 1024


K = rays_for(0.19)  # Cornell pairs: F ~ 0.2


def _rect_bounds(mesh, e):
    p = mesh.scene.vertices[mesh.corners[e]].astype(np.float64)
    return p.min(0), p.max(0)


def test_cornell_ceiling_and_right_wall_corner_elements(ctx):
    """The Cornell box's ceiling (a rectangle facing down) and green right wall (facing +x) share
    the edge x = 0, y = 548.8 (before recentring): every pair of grid elements that share a piece
    of that edge is a C-14 pair."""
    scene = loader.load_file(CORNELL)
    names = [s.id for s in scene.shapes]
    ceil, wall = names.index("ceiling"), names.index("right_wall_green")
    # one element size for every shape, so the two grids line up along the edge (an element count
    # lets each shape pick its own edge length to meet the count)
    mesh = build_elements(scene, element_size=140.0)
    off = scene.offset
    x_edge, y_edge = 0.0 - off[0], 548.8 - off[1]
    pairs = []
    for i in np.flatnonzero(mesh.shape == ceil):
        lo_i, hi_i = _rect_bounds(mesh, i)
        if abs(lo_i[0] - x_edge) > 1e-3:
            continue
        for j in np.flatnonzero(mesh.shape == wall):
            lo_j, hi_j = _rect_bounds(mesh, j)
            if abs(hi_j[1] - y_edge) > 1e-3:
                continue
            if abs(lo_i[2] - lo_j[2]) < 1e-3 and abs(hi_i[2] - hi_j[2]) < 1e-3:
                pairs.append((i, j, hi_i[2] - lo_i[2], hi_i[0] - lo_i[0], hi_j[1] - lo_j[1]))
    assert len(pairs) >= 3, "the grids of the two walls must line up along the shared edge"
    # ceiling at the corner with the back wall, in the middle, and at the open front
    ff = compute_form_factors(ctx, mesh, K, seed=5)
    F = ff.F
    for i, j, l, w, h in pairs:
        row = slice(F.row_ptr[i], F.row_ptr[i + 1])
        cols, vals = F.cols[row], F.vals[row]
        f_ij = float(vals[cols == j].sum())
        exact = howell_c14(l, w, h)
        sigma = math.sqrt(exact * (1 - exact) / K)
        assert 5 * sigma < 0.05 * exact
        assert abs(f_ij - exact) <= 0.05 * exact, (i, j, l, w, h, f_ij, exact)
        # and the other way round (wall element -> ceiling element)
        row = slice(F.row_ptr[j], F.row_ptr[j + 1])
        f_ji = float(F.vals[row][F.cols[row] == i].sum())
        exact_ji = howell_c14(l, h, w)
        assert abs(f_ji - exact_ji) <= 0.05 * exact_ji, (j, i, f_ji, exact_ji)


@pytest.mark.parametrize("l, w, h", [(1.0, 1.0, 1.0), (1.0, 0.3, 2.0), (0.4, 1.3, 0.2)])
def test_perpendicular_rectangles_axb(ctx, l, w, h):
    """Plate 1 in z = 0 (x in [0, w], y in [0, l]) facing +z, plate 2 in x = 0 (z in [0, h])
    facing +x, each one element, rotated arbitrarily (no axis-aligned edges)."""
    from tests.robustness._util import ARBITRARY_R

    q1 = np.array([[0, 0, 0], [w, 0, 0], [w, l, 0], [0, l, 0]], np.float64)
    q2 = np.array([[0, 0, 0], [0, l, 0], [0, l, h], [0, 0, h]], np.float64)
    scene = testscenes.quads_scene([q1 @ ARBITRARY_R.T, q2 @ ARBITRARY_R.T])
    mesh = build_elements(scene, element_size=10.0)
    assert mesh.n_elements == 2
    f12, f21 = howell_c14(l, w, h), howell_c14(l, h, w)
    k = rays_for(min(f12, f21))
    ff = compute_form_factors(ctx, mesh, k, seed=9)
    D = ff.F.to_dense()
    for a, b, exact in [(0, 1, f12), (1, 0, f21)]:
        assert abs(D[a, b] - exact) <= 0.05 * exact, (a, b, D[a, b], exact)

"""Lambert's polygon formula: an independent float64 numpy version checked against closed forms,
then the gather kernel's near-field form factor checked against both.

Why: the Reichert gather uses the analytic unoccluded form factor where an element is close
(kernels/gather.cl, lambert_polygon_pi); its oracle must come from outside the kernel: Howell's
catalogue (B-3: differential element to a perpendicular rectangle with a corner on the element's
normal plane), the coaxial disk R^2/(R^2+h^2), and the horizon-straddling case where clipping
matters (shared/notes/numerics.md: unclipped gave 0 instead of the true value).
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from radiosity_cl.render import gather
from tests.lambert_oracle import lambert_ff  # the oracle, shared with the render tests


def howell_b3(a, b, c):
    """Howell B-3: element at the origin (normal +z), rectangle x in [0, a], z in [0, c] in the plane
    y = b (perpendicular to the element's plane, one edge on it)."""
    r = np.hypot(b, c)
    return (np.arctan(a / b) - b / r * np.arctan(a / r)) / (2 * np.pi)


def b3_rect(a, b, c):
    """The B-3 rectangle, counter-clockwise seen from the element (its normal points to -y)."""
    return np.array([[0, b, 0], [a, b, 0], [a, b, c], [0, b, c]], np.float64)


def _ccw_normal(poly):
    p = np.asarray(poly, np.float64)
    return np.cross(p[1] - p[0], p[2] - p[0])


@pytest.mark.parametrize("a,b,c", [(1.0, 1.0, 1.0), (2.0, 0.5, 1.5), (0.3, 2.0, 0.7)])
def test_numpy_lambert_matches_howell_b3(a, b, c):
    poly = b3_rect(a, b, c)
    assert _ccw_normal(poly)[1] < 0  # faces the element at the origin
    assert lambert_ff([0, 0, 0], [0, 0, 1], poly) == pytest.approx(howell_b3(a, b, c), rel=1e-12)


@pytest.mark.parametrize("R,h", [(1.0, 1.0), (0.5, 2.0), (3.0, 0.25)])
def test_numpy_lambert_matches_coaxial_disk(R, h):
    # a fine inscribed polygon: its area falls short of the disk's by ~(2 pi/N)^2/6 ~ 4e-7
    N = 4096
    phi = -2 * np.pi * np.arange(N) / N  # clockwise seen from above = counter-clockwise from below
    poly = np.stack([R * np.cos(phi), R * np.sin(phi), np.full(N, h)], 1)
    assert _ccw_normal(poly)[2] < 0
    assert lambert_ff([0, 0, 0], [0, 0, 1], poly) == pytest.approx(R * R / (R * R + h * h), rel=2e-6)


def test_numpy_lambert_horizon_clipping():
    # rectangle x in [-a, a], z in [-c, c] at y = b straddles the element's horizon: the visible
    # half is two B-3 rectangles; the unclipped formula cancels it to ~0 (the wrong answer)
    a, b, c = 1.0, 0.7, 1.2
    poly = np.array([[-a, b, -c], [a, b, -c], [a, b, c], [-a, b, c]], np.float64)
    truth = 2 * howell_b3(a, b, c)
    assert lambert_ff([0, 0, 0], [0, 0, 1], poly) == pytest.approx(truth, rel=1e-12)
    assert abs(lambert_ff([0, 0, 0], [0, 0, 1], poly, clip=False)) < 1e-12


# {{{ the kernel's near field against the oracle


def stand_in_solution(polys, W=None):
    """A minimal solution (types.SimpleNamespace) whose elements are the given quads (K, 4, 3)
    (a triangle repeats its last corner, stored as corner -1), radiosity W = B - E (default 1)."""
    polys = np.asarray(polys, np.float64)
    M = len(polys)
    verts = polys.reshape(-1, 3).astype(np.float32)
    corners = np.arange(4 * M, dtype=np.int32).reshape(M, 4)
    tri = np.all(polys[:, 3] == polys[:, 2], axis=1)
    corners[tri, 3] = -1
    cr = np.cross(polys[:, 1] - polys[:, 0], polys[:, 2] - polys[:, 0]) + np.cross(
        polys[:, 2] - polys[:, 0], polys[:, 3] - polys[:, 0]
    )
    area = 0.5 * np.linalg.norm(cr, axis=1)
    normal = cr / np.linalg.norm(cr, axis=1, keepdims=True)
    # area centroid of the (planar) quad as two triangles
    a1 = 0.5 * np.linalg.norm(np.cross(polys[:, 1] - polys[:, 0], polys[:, 2] - polys[:, 0]), axis=1)
    a2 = area - a1
    c1 = polys[:, [0, 1, 2]].mean(1)
    c2 = polys[:, [0, 2, 3]].mean(1)
    centroid = (a1[:, None] * c1 + a2[:, None] * c2) / area[:, None]
    W = np.ones((M, 3)) if W is None else np.asarray(W, np.float64)
    mesh = types.SimpleNamespace(
        n_elements=M,
        area=area.astype(np.float32),
        normal=normal.astype(np.float32),
        centroid=centroid.astype(np.float32),
        emission=np.zeros((M, 3), np.float32),
        corners=corners,
        rho=np.full((M, 3), 0.5, np.float32),
        scene=types.SimpleNamespace(vertices=verts),
    )
    return types.SimpleNamespace(mesh=mesh, B=W.astype(np.float32), E=np.zeros((M, 3), np.float32))


def test_kernel_lambert_matches_howell_and_clipping(ctx):
    a, b, c = 1.0, 0.7, 1.2
    rect = b3_rect(a, b, c)
    straddle = np.array([[-a, b, -c], [a, b, -c], [a, b, c], [-a, b, c]], np.float64)
    got = []
    for poly in (rect, straddle):
        sol = stand_in_solution([poly])
        got.append(
            gather.gather_indirect(
                ctx, sol, [[0, 0, 0]], [[0, 0, 1]], visibility_samples=0, near_factor=np.inf
            )[0, 0]
        )
    assert got[0] == pytest.approx(howell_b3(a, b, c), rel=2e-5)
    assert got[1] == pytest.approx(2 * howell_b3(a, b, c), rel=2e-5)


def test_kernel_lambert_disk_from_triangle_fan(ctx):
    # the disk as 256 fan triangles (one element each); the summed near-field form factors equal
    # the 256-gon's, whose closed form is the disk's minus the inscribed-area shortfall
    R, h, N = 1.0, 0.8, 256
    phi = -2 * np.pi * np.arange(N + 1) / N
    rim = np.stack([R * np.cos(phi), R * np.sin(phi), np.full(N + 1, h)], 1)
    centre = np.array([0, 0, h])
    polys = np.array([[centre, rim[i], rim[i + 1], rim[i + 1]] for i in range(N)])
    sol = stand_in_solution(polys)
    got = gather.gather_indirect(
        ctx, sol, [[0, 0, 0]], [[0, 0, 1]], visibility_samples=0, near_factor=np.inf
    )[0, 0]
    oracle = lambert_ff([0, 0, 0], [0, 0, 1], rim[:-1])
    assert oracle == pytest.approx(R * R / (R * R + h * h), rel=2e-4)
    assert got == pytest.approx(oracle, rel=2e-5)


def test_kernel_lambert_random_near_field(ctx, rng):
    # random quads around random receivers (many straddle the horizon, some face away): every
    # receiver-element pair against the float64 oracle
    M, P = 24, 32
    centre = rng.uniform(-1, 1, (M, 3))
    nrm = rng.normal(size=(M, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    t1 = np.cross(nrm, rng.normal(size=(M, 3)))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(nrm, t1)
    s = rng.uniform(0.2, 0.8, (M, 2))
    polys = np.stack(
        [
            centre - s[:, :1] * t1 - s[:, 1:] * t2,
            centre + s[:, :1] * t1 - s[:, 1:] * t2,
            centre + s[:, :1] * t1 + s[:, 1:] * t2,
            centre - s[:, :1] * t1 + s[:, 1:] * t2,
        ],
        1,
    )
    assert np.all(np.einsum("ij,ij->i", _ccw_normal_rows(polys), nrm) > 0)
    x = rng.uniform(-1, 1, (P, 3))
    n = rng.normal(size=(P, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    polys32 = polys.astype(np.float32).astype(np.float64)
    x32 = x.astype(np.float32).astype(np.float64)
    F = np.zeros((P, M))
    height = np.einsum("pmk,mk->pm", x32[:, None] - polys32[None, :, 0], nrm)
    for i in range(P):
        for j in range(M):
            if height[i, j] > 0:  # in front of element j (one-sided)
                F[i, j] = lambert_ff(x32[i], n[i], polys32[j])
    decided = np.abs(height) > 1e-3  # leave out receivers within float32 noise of the plane
    assert (F > 0).sum() > P * M // 5  # the test sees many nonzero pairs
    for j in range(M):  # one element at a time: each pair checked, not just the sums
        W = np.zeros((M, 3))
        W[j] = 1
        got = gather.gather_indirect(
            ctx, stand_in_solution(polys32, W), x32, n, visibility_samples=0, near_factor=np.inf
        )
        np.testing.assert_allclose(got[decided[:, j], 0], F[decided[:, j], j], rtol=1e-4, atol=2e-6)


def _ccw_normal_rows(polys):
    return np.cross(polys[:, 1] - polys[:, 0], polys[:, 2] - polys[:, 0])


# }}}

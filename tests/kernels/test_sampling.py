"""The render pass's random numbers and warps (kernels/sampling.h), run on the device.

Oracles: closed-form distributions (chi-square goodness of fit with scipy, alpha = 1e-4 so a
correct warp fails about once in 10^4 runs; fixed inputs make each run deterministic anyway):
cosine hemisphere -> cos^2(theta) and phi uniform; concentric disk -> r^2 and phi uniform;
triangle barycentrics -> (1 - b0)^2 and b1 / (b1 + b2) uniform; Arvo's spherical triangle ->
every direction lands inside the triangle and the share of directions in each of its 4
midpoint sub-triangles equals their solid-angle share (numpy Van Oosterom-Strackee).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from radiosity_cl.render import probe

N = 100_000
ALPHA = 1e-4


def chi2_uniform_2d(a, b, bins=10):
    h, _, _ = np.histogram2d(a, b, bins=bins, range=[[0, 1], [0, 1]])
    return stats.chisquare(h.ravel()).pvalue


def test_rng_deterministic_and_keyed(ctx):
    a = probe.rng(ctx, 7, 100, 3, 2)
    assert np.array_equal(a, probe.rng(ctx, 7, 100, 3, 2))
    for other in [(8, 100, 3, 2), (7, 101, 3, 2), (7, 100, 4, 2), (7, 100, 3, 1)]:
        assert not np.array_equal(a, probe.rng(ctx, *other))
    assert np.all((a >= 0) & (a < 1))


def test_cosine_hemisphere(ctx, rng):
    d = probe.warp(ctx, "cosine_hemisphere", rng.random((N, 2)))
    assert np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-5)
    assert np.all(d[:, 2] >= 0)
    phi = (np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi)) % 1.0
    assert chi2_uniform_2d(d[:, 2] ** 2, phi) > ALPHA


def test_cosine_hemisphere_detects_uniform(rng):
    """The chi-square check has teeth: uniform-hemisphere directions fail it."""
    z = rng.random(N)
    phi = rng.random(N)
    assert chi2_uniform_2d(z**2, phi) < ALPHA


def test_disk_concentric(ctx, rng):
    p = probe.warp(ctx, "disk_concentric", rng.random((N, 2)))
    r2 = (p[:, :2] ** 2).sum(1)
    assert r2.max() <= 1 + 1e-6
    phi = (np.arctan2(p[:, 1], p[:, 0]) / (2 * np.pi)) % 1.0
    assert chi2_uniform_2d(np.minimum(r2, 1 - 1e-9), phi) > ALPHA


def test_triangle(ctx, rng):
    b = probe.warp(ctx, "triangle", rng.random((N, 2)))[:, :2].astype(np.float64)
    b0 = 1 - b.sum(1)
    assert b.min() >= 0 and b0.min() >= -1e-6
    s = np.maximum(b.sum(1), 1e-12)
    assert chi2_uniform_2d(np.clip((1 - b0) ** 2, 0, 1 - 1e-9), np.clip(b[:, 0] / s, 0, 1 - 1e-9)) > ALPHA


def solid_angle(x, a, b, c):
    ua, ub, uc = [(p - x) / np.linalg.norm(p - x) for p in (a, b, c)]
    det = abs(np.dot(ua, np.cross(ub, uc)))
    return 2 * np.arctan2(det, 1 + ua @ ub + ub @ uc + uc @ ua)


@pytest.mark.parametrize(
    "x", [[0.1, -0.3, -1.0], [2.0, 1.0, -0.2], [0.2, 0.1, -0.05]], ids=["front", "oblique", "close"]
)
def test_spherical_triangle_uniform_in_solid_angle(ctx, rng, x):
    x = np.array(x)
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.3, 0.8, 0])
    d, omega_dev = probe.spherical_triangle(ctx, x, a, b, c, rng.random((N, 2)))
    omega = solid_angle(x, a, b, c)
    assert omega_dev == pytest.approx(omega, rel=1e-4)
    # each direction hits the triangle's plane inside the triangle
    t = -x[2] / d[:, 2]
    p = x + t[:, None] * d
    # barycentrics in the triangle's plane
    T = np.array([b - a, c - a])[:, :2].T
    bc = np.linalg.solve(T, (p[:, :2] - a[:2]).T).T
    assert np.all(bc > -1e-3) and np.all(bc.sum(1) < 1 + 1e-3)
    # shares of the 4 midpoint sub-triangles = their solid-angle shares
    mab, mbc, mca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    subs = [(a, mab, mca), (mab, b, mbc), (mca, mbc, c), (mab, mbc, mca)]
    expected = np.array([solid_angle(x, *s) for s in subs]) / omega
    assert expected.sum() == pytest.approx(1, rel=1e-9)
    l0 = 1 - bc.sum(1)
    which = np.where(bc[:, 0] >= 0.5, 1, np.where(bc[:, 1] >= 0.5, 2, np.where(l0 >= 0.5, 0, 3)))
    counts = np.bincount(which, minlength=4)
    assert stats.chisquare(counts, expected * N).pvalue > ALPHA


def test_film_offsets_stratified_and_independent(ctx):
    """Stratified pixel samples put exactly one of the first n*n samples in each cell of an
    n x n grid (jittered inside it); independent ones are uniform (chi-square) and keyed."""
    off = probe.film_offsets(ctx, 3, 16, 4, 64)
    assert off.min() >= 0 and off.max() < 1
    cells = np.floor(off * 4).astype(int)
    ids = np.sort(cells[..., 0] + 4 * cells[..., 1], axis=1)
    assert np.array_equal(ids, np.tile(np.arange(16), (64, 1)))
    ind = probe.film_offsets(ctx, 3, 64, 0, 256).reshape(-1, 2)
    assert chi2_uniform_2d(ind[:, 0], ind[:, 1]) > ALPHA
    assert not np.array_equal(probe.film_offsets(ctx, 4, 4, 0, 8), probe.film_offsets(ctx, 3, 4, 0, 8))
    assert np.array_equal(probe.film_offsets(ctx, 3, 4, 0, 8), probe.film_offsets(ctx, 3, 4, 0, 8))

"""Furnace: a closed box whose every surface has reflectance rho and emits radiance L_e.

Oracle: the closed form. Every point's radiance is L = L_e / (1 - rho) (= E / (pi (1 - rho))
with exitance E = pi L_e) for every method that includes indirect light; `direct` gives
L_e (1 + rho) (emission + one bounce of direct light). Tolerances: 4 standard errors of the
image mean from independent seeds, 5 pooled standard errors per pixel, plus the radiosity
pass's relative tolerance (Jacobi stops at a relative residual of 1e-4; a uniform solution is
interpolated exactly).
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.render import api, methods
from scenes import furnace

RHO, LE = 0.5, 1.0
K = 4

_SOLUTIONS = {}


def solution_for(ctx, scene):
    key = id(ctx)
    if key not in _SOLUTIONS:
        _SOLUTIONS[key] = ctx.solve(scene, elements=96, seed=3, solver="jacobi")
    return _SOLUTIONS[key]


_SCENE = furnace(RHO, LE, width=8, height=8)

METHODS = [
    pytest.param("path", LE / (1 - RHO), dict(spp=256), id="path"),
    pytest.param("direct", LE * (1 + RHO), dict(spp=64), id="direct"),
    pytest.param("two-pass", LE / (1 - RHO), dict(spp=64), id="two-pass"),
    pytest.param("rushmeier", LE / (1 - RHO), dict(spp=256), id="rushmeier"),
    # reichert: tests/render/test_reichert_bias.py (axis-aligned and rotated, rho up to 0.99, its
    # reflected light through the shadow rays and through the gather, with a per-pixel bound
    # calibrated to its heavy-tailed noise: the pooled 5-se bound here fails it for some seeds)
]


@pytest.mark.parametrize("method,expected,kw", METHODS)
def test_furnace(ctx, method, expected, kw):
    sol = solution_for(ctx, _SCENE) if methods.get(method).needs_solution else None
    imgs = np.stack([api.render(ctx, _SCENE, method=method, solution=sol, seed=s, **kw)[0] for s in range(K)])
    lum = imgs.astype(np.float64).mean(-1)  # grey scene: channels are equal
    assert np.allclose(imgs[..., 0], imgs[..., 2], rtol=1e-5)
    means = lum.mean(axis=(1, 2))
    se_mean = means.std(ddof=1) / np.sqrt(K) if K > 1 else 0
    bias_tol = 2e-3 * expected if sol is not None else 0.0
    assert abs(means.mean() - expected) <= 4 * se_mean + bias_tol + 1e-5 * expected, (means, expected)
    pix = lum.mean(0)
    se_pix = np.sqrt(lum.var(0, ddof=1).mean() / K)
    assert np.all(np.abs(pix - expected) <= 5 * se_pix + bias_tol + 1e-5 * expected), (
        pix.min(),
        pix.max(),
        se_pix,
    )

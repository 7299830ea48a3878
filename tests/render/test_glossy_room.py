"""Light by way of non-diffuse surfaces: two-pass and rushmeier against `path` on an interior with
a glossy floor, a mirror and a rough aluminium box (tests/data/scenes/glossy_room.xml).

Oracle: `path` at unbounded depth (the first pass is solved to convergence, so its depth is
unbounded too), its image mean and standard error from independent seeds. Tolerance: 4 standard
errors of the combined noise plus a bias allowance of 3% of the mean, for what the radiosity methods
approximate (constant elements with vertex interpolation, the first pass's Monte Carlo error in
the image mean, grey Russian roulette on the stored-F pass's chains; measured 0.8-0.9% on this
scene at 738 elements, while a first pass that stops at non-diffuse surfaces is 39-40% darker).
`reichert` is not tested here: its gather takes only the light that reaches the receiver straight
from the elements (kernels/README.md, path classes), 26% darker on this scene.
"""

from pathlib import Path

import numpy as np
import pytest

SCENE = Path(__file__).resolve().parents[1] / "data" / "scenes" / "glossy_room.xml"
BIAS = 0.03


@pytest.fixture(scope="module")
def room():
    from radiosity_cl import load_file

    return load_file(str(SCENE))


@pytest.fixture(scope="module")
def path_mean(room):
    """`path`'s image mean at unbounded depth and its standard error (4 seeds)."""
    from conftest import DEVICE_SPECS, get_context

    from radiosity_cl.render.api import render

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device available")
    ctx = get_context(DEVICE_SPECS[0])
    paths = [render(ctx, room, method="path", spp=128, max_depth=-1, seed=s)[0].mean() for s in range(4)]
    return float(np.mean(paths)), float(np.std(paths, ddof=1) / np.sqrt(len(paths)))


@pytest.mark.parametrize("solver", ["jacobi", "stochastic"])
def test_two_pass_and_rushmeier_match_path(ctx, room, path_mean, solver):
    """Both first passes: the stochastic one books its emitter light that came by way of a
    non-diffuse surface as indirect light, as the stored-F pass does (radiosity/stochastic.py); as
    direct light, two-pass on its solution was 16% darker than `path` (0.214 against 0.254)."""
    from radiosity_cl.radiosity import api as rapi
    from radiosity_cl.render.api import render

    ref, se_ref = path_mean
    if solver == "jacobi":
        sol = rapi.solve(ctx, room, elements=600, rays_per_element=1024, seed=2, solver=solver)
    else:
        sol = rapi.solve(ctx, room, elements=600, seed=2, solver=solver)
    got = {}
    for method in ("two-pass", "rushmeier"):
        imgs = [render(ctx, room, method=method, spp=32, solution=sol, seed=s)[0].mean() for s in (1, 2)]
        m = float(np.mean(imgs))
        se = float(abs(imgs[0] - imgs[1]) / 2)  # sd of the mean of two
        got[method] = m
        tol = 4 * np.hypot(se_ref, se) + BIAS * ref
        assert abs(m - ref) <= tol, (method, m, ref, tol)
    assert got  # both compared

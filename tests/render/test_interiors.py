"""The radiosity methods' image mean on a bundled interior against `path` (scenes/office).

Why: the office has what the Cornell boxes lack, a glass railing, rough metals, a glossy floor and
wood, 13 emitters, walls standing on the floor: on it, `two-pass` was 5.8% darker than `path`
because the stored-F pass's chains lost 56% of the light through glass (element_hit.h, grey
roulette at the deposit), and the stochastic pass booked its light through non-diffuse surfaces
as direct light (radiosity/stochastic.py).

Oracle: `path` at unbounded depth, its image mean and standard error from independent seeds.
Tolerance: 4 standard errors of the combined render noise plus a bias allowance of 2% of the mean
(the goal, issue 14), which must also hold the first pass's own Monte Carlo error in the image
mean, which the render seeds do not see: hence 2048 rays per element for the stored-F pass (at
64x48: two-pass 0.4649, rushmeier 0.4713, path 0.4701 +- 0.0006; at the pilot's 527 rays, 0.4745
and 0.4811) and a 1% target error for the stochastic pass (at its default 5%: 0.4679, 0.4755).
`reichert` too: without its secondary ray (the light that reaches its gather point by way of a
non-diffuse surface: kernels/README.md, path classes) it was 13% darker on the office.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

#: about two minutes on a 2-core machine: with -m slow (the default suite has the same two bugs'
#: tests on smaller scenes: test_glossy_room, test_extended_ff's glass slab)
pytestmark = pytest.mark.slow

BIAS = 0.02
W, H = 32, 24


@pytest.fixture(scope="module")
def office():
    import radiosity_cl

    return radiosity_cl.load_file(str(ROOT / "scenes" / "office" / "scene.xml"))


@pytest.fixture(scope="module")
def office_path(office):
    from conftest import DEVICE_SPECS, get_context

    from radiosity_cl.color import luminance
    from radiosity_cl.render.api import render

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device available")
    ctx = get_context(DEVICE_SPECS[0])
    m = [
        float(
            luminance(
                render(ctx, office, method="path", spp=128, width=W, height=H, max_depth=-1, seed=s)[0]
            ).mean()
        )
        for s in range(4)
    ]
    return float(np.mean(m)), float(np.std(m, ddof=1) / np.sqrt(len(m)))


@pytest.mark.parametrize("solver", ["jacobi", "stochastic"])
def test_office_mean_matches_path(ctx, office, office_path, solver):
    from radiosity_cl.color import luminance
    from radiosity_cl.radiosity import api as rapi
    from radiosity_cl.render.api import render

    ref, se_ref = office_path
    kw = dict(rays_per_element=2048) if solver == "jacobi" else dict(target_error=0.01)
    sol = rapi.solve(ctx, office, seed=0, solver=solver, **kw)
    for method in ("two-pass", "rushmeier", "reichert"):
        m = [
            float(
                luminance(
                    render(
                        ctx,
                        office,
                        method=method,
                        spp=32,
                        width=W,
                        height=H,
                        max_depth=-1,
                        seed=s,
                        solution=sol,
                    )[0]
                ).mean()
            )
            for s in (1, 2)
        ]
        got, se = float(np.mean(m)), abs(m[0] - m[1]) / 2
        tol = 4 * np.hypot(se_ref, se) + BIAS * ref
        assert abs(got - ref) <= tol, (solver, method, got, ref, tol)


@pytest.fixture(scope="module")
def bathroom():
    import radiosity_cl

    return radiosity_cl.load_file(str(ROOT / "scenes" / "bathroom" / "scene.xml"))


def test_bathroom_mean_matches_path(ctx, bathroom):
    """The bathroom (592k triangles: mirrors, rough plastics, glass) at 32x32, as the office above: the
    three reconstructions against `path` at unbounded depth, 4 standard errors plus 2% of the mean.
    Measured 2026-12-20 (path 2.5569 +- 0.0038, 4 x 256 spp; a 1% solve; 6 x 64 spp each): two-pass
    +2.40% +- 0.17%, rushmeier +0.71% +- 0.27%, reichert -2.29% +- 0.95% (two-pass's mean is above the
    issue's 2% by more than its noise; this bound, with its noise allowance, does not see that).
    What it cannot catch: the indirect light is 15% of this image (path's AOVs: direct 1.773, indirect
    0.394, specular 0.389), so two-pass's ambient scaled by 0.85 (planted) still passed; two-pass's own
    indirect AOV is +6.8% +- 0.4% above path's there (the 1014-element mesh), rushmeier's -1.2% +- 0.7%."""
    from radiosity_cl.color import luminance
    from radiosity_cl.radiosity import api as rapi
    from radiosity_cl.render.api import render

    bw, bh = 32, 32

    def mean(method, spp, seed, **kw):
        img = render(
            ctx, bathroom, method=method, spp=spp, width=bw, height=bh, max_depth=-1, seed=seed, **kw
        )
        return float(luminance(img[0]).mean())

    m = [mean("path", 256, 100 + s) for s in range(4)]
    ref, se_ref = float(np.mean(m)), float(np.std(m, ddof=1) / np.sqrt(len(m)))
    sol = rapi.solve(ctx, bathroom, seed=0, target_error=0.01)
    for method in ("two-pass", "rushmeier", "reichert"):
        mm = [mean(method, 64, s, solution=sol) for s in range(1, 7)]
        got, se = float(np.mean(mm)), float(np.std(mm, ddof=1) / np.sqrt(len(mm)))
        tol = 4 * np.hypot(se_ref, se) + BIAS * ref
        assert abs(got - ref) <= tol, (method, got, ref, tol)

"""Light by way of non-diffuse surfaces: the radiosity methods against `path` on an interior with
a glossy floor, a mirror and a rough aluminium box (tests/data/scenes/glossy_room.xml).

Oracle: `path` at unbounded depth (the first pass is solved to convergence, so its depth is
unbounded too), 8 independent seeds of 128 spp: its image mean and standard error, and per pixel.

Image mean: 4 standard errors of the combined noise plus a bias allowance of 3% of the mean, for
what the radiosity methods approximate (constant elements with vertex interpolation, the first
pass's Monte Carlo error in the image mean, grey Russian roulette on the stored-F pass's chains;
measured 0.8-0.9% on this scene at 738 elements, while a first pass that stops at non-diffuse
surfaces is 39-40% darker).

Per pixel (`reichert`, whose secondary ray carries the light that reaches its gather point by way
of a non-diffuse surface: kernels/README.md, path classes): Welch's t of the per-pixel difference
of the two estimators' means over their independent seeds, less a bias allowance of BIAS_PX of
the `path` pixel, above t_df(0.995) at no more pixels than Binomial(npix, 0.01) exceeds with
probability 1e-3. The chain term's noise is heavy tailed (a cosine ray, then the floor's glossy
lobe, then the small light: a caustic found by BSDF sampling alone), which makes the t test
anti-conservative where samples are few: measured exceedances at BIAS_PX = 5% (bound 17 of 768)
were 15 / 7 / 4 at 8 x 16 / 32 / 64 spp, and 12 / 20 at 8 x 32 spp with a 2% / no allowance, so
the bias of most pixels is under 2%. Planted bugs (checked when written, 8 x 32 spp): the new term
dropped (image mean -26%, 170 pixels over), the first surface's B - E taken at the gather point too
(counted twice: +31%, 199 pixels). On the "coat" room (the floor a smooth plastic with a black
base: what the camera sees there is the coat's mirror image of walls whose indirect light only the
secondary ray of a later diffuse vertex carries, one gather point a sample) the secondary ray at
the gather vertex only puts 56 pixels over (-1.0% of the image mean, -1.9% on the glossy room:
within the mean test's allowance). Over three more sets of 8 reichert seeds: 6-8 pixels over on the glossy
room, 10-11 on the coat room.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

SCENE = Path(__file__).resolve().parents[1] / "data" / "scenes" / "glossy_room.xml"
BIAS = 0.03
BIAS_PX = 0.05
PATH_SEEDS = 8
_SOLUTIONS = {}


#: the floor of the "coat" room: a smooth plastic coat on a black base
COAT_FLOOR = """<bsdf type="plastic" id="floor_bsdf">
        <float name="int_ior" value="1.5"/>
        <rgb name="diffuse_reflectance" value="0, 0, 0"/>
    </bsdf>"""


def _load(floor):
    import re

    from radiosity_cl import load_file, load_string

    if floor == "glossy":
        return load_file(str(SCENE))
    xml = SCENE.read_text()
    xml, n = re.subn(r'<bsdf type="roughplastic" id="floor_bsdf">.*?</bsdf>', COAT_FLOOR, xml, flags=re.S)
    assert n == 1
    return load_string(xml)


@pytest.fixture(scope="module")
def room():
    return _load("glossy")


@pytest.fixture(scope="module")
def path_images(room):
    """`path` at unbounded depth, (PATH_SEEDS, H, W, 3) float64, one image a seed."""
    return _path_images(room, 128)


@pytest.fixture(scope="module")
def path_mean(path_images):
    """`path`'s image mean and its standard error over the seeds."""
    means = path_images.mean(axis=(1, 2, 3))
    return float(np.mean(means)), float(np.std(means, ddof=1) / np.sqrt(len(means)))


def _path_images(room, spp):
    from conftest import DEVICE_SPECS, get_context

    from radiosity_cl.render.api import render

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device available")
    ctx = get_context(DEVICE_SPECS[0])
    imgs = [render(ctx, room, method="path", spp=spp, max_depth=-1, seed=s)[0] for s in range(PATH_SEEDS)]
    return np.stack(imgs).astype(np.float64)


def _solution(ctx, room, solver):
    from radiosity_cl.radiosity import api as rapi

    key = (id(ctx), id(room), solver)
    if key not in _SOLUTIONS:
        if solver == "jacobi":
            sol = rapi.solve(ctx, room, elements=600, rays_per_element=1024, seed=2, solver=solver)
        else:
            sol = rapi.solve(ctx, room, elements=600, seed=2, solver=solver)
        _SOLUTIONS[key] = sol
    return _SOLUTIONS[key]


@pytest.mark.parametrize("solver", ["jacobi", "stochastic"])
def test_radiosity_methods_match_path(ctx, room, path_mean, solver):
    """Both first passes: the stochastic one books its emitter light that came by way of a
    non-diffuse surface as indirect light, as the stored-F pass does (radiosity/stochastic.py); as
    direct light, two-pass on its solution was 16% darker than `path` (0.214 against 0.254)."""
    from radiosity_cl.render.api import render

    ref, se_ref = path_mean
    sol = _solution(ctx, room, solver)
    got = {}
    for method in ("two-pass", "rushmeier", "reichert", "irradiance-cache"):
        imgs = [render(ctx, room, method=method, spp=32, solution=sol, seed=s)[0].mean() for s in (1, 2)]
        m = float(np.mean(imgs))
        se = float(abs(imgs[0] - imgs[1]) / 2)  # sd of the mean of two
        got[method] = m
        tol = 4 * np.hypot(se_ref, se) + BIAS * ref
        assert abs(m - ref) <= tol, (method, m, ref, tol)
    assert len(got) == 4


def _luminance(x):
    from radiosity_cl.color import luminance

    return np.asarray(luminance(x), np.float64)


@pytest.mark.parametrize("floor", ["glossy", "coat"])
def test_reichert_matches_path_per_pixel(ctx, room, path_images, floor):
    """The coat room's `path` at 64 spp a seed: its pixels are smoother than the glossy room's."""
    from radiosity_cl.render.api import render

    if floor != "glossy":
        room = _load(floor)
        path_images = _path_images(room, 64)
    sol = _solution(ctx, room, "stochastic")
    got = np.stack(
        [
            _luminance(render(ctx, room, method="reichert", spp=32, solution=sol, seed=s)[0])
            for s in range(1, 9)
        ]
    )
    ref = _luminance(path_images)
    va, vb = ref.var(axis=0, ddof=1) / len(ref), got.var(axis=0, ddof=1) / len(got)
    se2 = np.maximum(va + vb, 1e-30)
    df = se2 * se2 / np.maximum(va * va / (len(ref) - 1) + vb * vb / (len(got) - 1), 1e-60)  # Welch
    d = got.mean(axis=0) - ref.mean(axis=0)
    t = np.maximum(np.abs(d) - BIAS_PX * ref.mean(axis=0), 0.0) / np.sqrt(se2)
    over = t > stats.t.isf(0.005, df)
    bound = stats.binom.isf(1e-3, over.size, 0.01)
    w = np.unravel_index(np.argmax(t), t.shape)
    assert over.sum() <= bound, (
        f"reichert differs from path at {int(over.sum())} of {over.size} pixels (bound {bound:.0f}); worst "
        f"{w}: reichert {got.mean(axis=0)[w]:.4g}, path {ref.mean(axis=0)[w]:.4g}, t {t[w]:.1f}"
    )
    # the test has power: the light by way of the floor, the mirror and the box is a quarter of
    # the image (kernels/README.md), far over BIAS_PX
    assert float(ref.mean()) > 0.1

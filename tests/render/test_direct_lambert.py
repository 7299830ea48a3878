"""Direct lighting from shadow rays equals Lambert's polygon formula (with horizon clipping).

Oracle: Lambert's closed form F(dA -> P) = 1/(2 pi) sum_i Theta_i (n . Gamma_i) for the light
polygon clipped to the receiver's upper half-space (numpy, written here), reflected radiance
L = rho * L_e * F. With a parallel occluder inside the light's silhouette the visible part is
the light minus the occluder's central projection onto the light plane. Each chosen point is
rendered as a 1x1 image with a 0.001 degree field of view aimed at it (the pixel footprint is
~1e-5 wide, so the irradiance is constant over it); the tolerance is 4 standard errors from
independent seeds (plus 1e-4 relative for float32).
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.render import api
from radiosity_cl.scene.scene import Camera
from scenes import Builder, lookat
from tests.lambert_oracle import lambert_ff

RHO = 0.6
LE = 5.0


def lambert_form_factor(x, n, poly, clip=True):
    """Point-to-polygon form factor, whichever way the polygon winds (the shared numpy oracle)."""
    return abs(lambert_ff(x, n, poly, clip=clip))


LIGHT = np.array(
    [[0.05, 1.0, -0.15], [0.05, 1.0, 0.35], [0.55, 1.0, 0.35], [0.55, 1.0, -0.15]]
)  # reversed in make_scene: normal -y
WALL_LIGHT = np.array(
    [[1.5, -0.3, -0.4], [1.5, 0.6, -0.4], [1.5, 0.6, 0.4], [1.5, -0.3, 0.4]]
)  # reversed: normal -x
OCC_Y = 0.6
OCC = np.array([[0.25, OCC_Y, 0.05], [0.25, OCC_Y, 0.15], [0.35, OCC_Y, 0.15], [0.35, OCC_Y, 0.05]])


def make_scene(light, occluder=False):
    b = Builder()
    m = b.bsdf(RHO)
    b.quad("floor", [-2, 0, -2], [-2, 0, 2], [1.2, 0, 2], [1.2, 0, -2], m)
    b.quad("light", *light[::-1], b.bsdf(0.0), emission=LE)  # listed with normal +y/+x: reverse
    if occluder:
        b.quad("occluder", *OCC[::-1], b.bsdf(0.0))
    return b.scene()


def render_point(ctx, scene, x, eye, seeds=16, spp=1024, shadow_rays=4):
    scene.camera = Camera(
        to_world=lookat(
            eye, x, [0, 0, 1] if abs(eye[1] - x[1]) > 0.9 * np.linalg.norm(np.subtract(eye, x)) else [0, 1, 0]
        ),
        fov=0.001,
        width=1,
        height=1,
        rfilter="box",
    )
    vals = [
        api.render(ctx, scene, method="direct", spp=spp, shadow_rays=shadow_rays, seed=s)[0][0, 0, 0]
        for s in range(seeds)
    ]
    return float(np.mean(vals)), float(np.std(vals, ddof=1) / np.sqrt(seeds))


CASES = [
    # (light polygon, receiver point, eye)
    ("overhead", LIGHT, [0.3, 0.0, 0.1], [-0.6, 0.8, -0.9]),
    ("overhead_offaxis", LIGHT, [-0.8, 0.0, -0.9], [-1.2, 0.5, -1.6]),
    ("straddles_horizon", WALL_LIGHT, [0.9, 0.0, 0.1], [0.0, 0.7, -0.5]),
    ("straddles_far", WALL_LIGHT, [-0.5, 0.0, 0.3], [-1.0, 0.6, -0.3]),
]


@pytest.mark.parametrize("name,light,x,eye", CASES, ids=[c[0] for c in CASES])
def test_direct_equals_lambert(ctx, name, light, x, eye):
    x = np.array(x, np.float64)
    exact = RHO * LE * lambert_form_factor(x, np.array([0, 1.0, 0]), light)
    if name.startswith("straddles"):
        # the clipping matters: the unclipped polygon gives a different number
        assert abs(
            lambert_form_factor(x, np.array([0, 1.0, 0]), light)
            - lambert_form_factor(x, np.array([0, 1.0, 0]), light, clip=False)
        ) > 0.01 * exact / (RHO * LE)
    mean, se = render_point(ctx, make_scene(light), x, eye)
    assert abs(mean - exact) <= 4 * se + 1e-4 * exact, (mean, exact, se)


def test_direct_with_occluder(ctx):
    x = np.array([0.3, 0.0, 0.1])
    n = np.array([0, 1.0, 0])
    # central projection of the occluder from x onto the light plane y = 1
    s = (1.0 - x[1]) / (OCC_Y - x[1])
    shadow = x + (OCC - x) * s
    f_light, f_shadow = lambert_form_factor(x, n, LIGHT), lambert_form_factor(x, n, shadow)
    assert f_shadow > 0.05 * f_light  # the occluder matters
    exact = RHO * LE * (f_light - f_shadow)
    mean, se = render_point(ctx, make_scene(LIGHT, occluder=True), x, [-0.6, 0.8, -0.9])
    assert abs(mean - exact) <= 4 * se + 1e-4 * exact, (mean, exact, se)


def fresnel_np(c, eta=1.5):
    s_t = np.sqrt(np.maximum(0, 1 - c * c)) / eta
    c_t = np.sqrt(1 - s_t * s_t)
    rs = (c - eta * c_t) / (c + eta * c_t)
    rp = (eta * c - c_t) / (eta * c + c_t)
    return 0.5 * (rs * rs + rp * rp)


def test_direct_through_thin_dielectric_window(ctx, rng):
    """Shadow rays pass a thindielectric pane with its transmittance 1 - R_slab(theta),
    R_slab = r + (1-r)^2 r / (1 - r^2). Oracle: numpy Monte Carlo over the light's area (4M
    samples, its own standard error added to the tolerance)."""
    from radiosity_cl.scene.scene import BSDF

    x = np.array([0.3, 0.0, 0.1])
    pane = np.array([[0.1, OCC_Y, -0.1], [0.1, OCC_Y, 0.3], [0.5, OCC_Y, 0.3], [0.5, OCC_Y, -0.1]])
    b = Builder()
    m = b.bsdf(RHO)
    b.quad("floor", [-2, 0, -2], [-2, 0, 2], [1.2, 0, 2], [1.2, 0, -2], m)
    b.quad("light", *LIGHT[::-1], b.bsdf(0.0), emission=LE)
    b.bsdfs.append(BSDF("thindielectric", int_ior=1.5, ext_ior=1.0))
    b.quad("window", *pane, len(b.bsdfs) - 1)
    scene = b.scene()
    assert "specular" in scene.features()
    # oracle
    n = 4_000_000
    u = rng.random((n, 2))
    lo, hi = LIGHT.min(0), LIGHT.max(0)
    p = np.stack([lo[0] + (hi[0] - lo[0]) * u[:, 0], np.full(n, 1.0), lo[2] + (hi[2] - lo[2]) * u[:, 1]], 1)
    d = p - x
    r2 = (d * d).sum(1)
    r = np.sqrt(r2)
    cos_x, cos_l = d[:, 1] / r, d[:, 1] / r
    t = (OCC_Y - x[1]) / d[:, 1]
    q = x + t[:, None] * d
    inside = (q[:, 0] > 0.1) & (q[:, 0] < 0.5) & (q[:, 2] > -0.1) & (q[:, 2] < 0.3)
    rr = fresnel_np(cos_x)
    slab = rr + (1 - rr) ** 2 * rr / (1 - rr * rr)
    tr = np.where(inside, 1 - slab, 1.0)
    area = (hi[0] - lo[0]) * (hi[2] - lo[2])
    g = RHO * LE / np.pi * cos_x * cos_l / r2 * tr * area
    exact, se_np = g.mean(), g.std() / np.sqrt(n)
    assert inside.mean() > 0.3 and exact < 0.97 * RHO * LE * lambert_form_factor(
        x, np.array([0, 1.0, 0]), LIGHT
    )
    mean, se = render_point(ctx, scene, x, [-0.6, 0.8, -0.9])
    assert abs(mean - exact) <= 4 * se + 4 * se_np + 1e-4 * exact, (mean, exact, se)


# several emitters, picked per shadow ray by the power CDF: (polygon as its normal winds, radiance).
# FAR is small and bright; AWAY faces up, away from the floor (one-sided: it sends nothing to the
# floor although its polygon has a form factor from there)
FAR = np.array([[-1.6, 0.3, 0.0], [-1.6, 0.4, 0.0], [-1.6, 0.4, 0.1], [-1.6, 0.3, 0.1]])  # normal +x
AWAY = LIGHT + np.array([0.0, 0.5, 0.0])  # normal +y
MANY = [
    ("overhead", LIGHT[::-1], 5.0, True),
    ("wall", WALL_LIGHT[::-1], 3.0, True),
    ("far", FAR, 200.0, True),
    ("away", AWAY, 50.0, False),
]


def many_light_scene():
    b = Builder()
    b.quad("floor", [-2, 0, -2], [-2, 0, 2], [1.2, 0, 2], [1.2, 0, -2], b.bsdf(RHO))
    black = b.bsdf(0.0)
    for name, poly, le, _ in MANY:
        b.quad(name, *poly, black, emission=le)
    return b.scene()


@pytest.mark.parametrize("method", ["direct", "path"])
@pytest.mark.parametrize(
    "x, eye", [([0.3, 0.0, 0.1], [-0.6, 0.8, -0.9]), ([-0.8, 0.0, -0.9], [-1.2, 0.5, -1.6])]
)
def test_direct_from_many_lights(ctx, method, x, eye):
    """Four emitters of different power, one facing away: the estimate is rho * sum_k L_k F_k over
    the emitters that face the point (Lambert's formula per polygon, clipped to the horizon). `path`
    checks that the pick probability light_pdf gives MIS for emitters hit by BSDF rays is the one
    the shadow rays used: the floor is the only reflector, so path and direct light agree in
    expectation."""
    scene = many_light_scene()
    x = np.array(x, np.float64)
    n = np.array([0, 1.0, 0])
    exact = sum(RHO * le * lambert_form_factor(x, n, poly) for _, poly, le, faces in MANY if faces)
    assert RHO * 50.0 * lambert_form_factor(x, n, AWAY) > exact  # were it two-sided, it would dominate
    far = RHO * 200.0 * lambert_form_factor(x, n, FAR)
    assert far > 0.05 * exact  # the small far light matters
    scene.camera = Camera(to_world=lookat(eye, x, [0, 1, 0]), fov=0.001, width=1, height=1, rfilter="box")
    vals = [
        api.render(ctx, scene, method=method, spp=1024, shadow_rays=4, seed=s)[0][0, 0, 0] for s in range(16)
    ]
    mean, se = float(np.mean(vals)), float(np.std(vals, ddof=1) / 4.0)
    assert abs(mean - exact) <= 4 * se + 1e-4 * exact, (mean, exact, se)


@pytest.mark.parametrize(
    "floor, pane",
    [
        (dict(type="roughplastic", alpha=0.02), False),
        (dict(type="roughplastic", alpha=0.02), True),
        pytest.param(dict(type="plastic"), False, marks=pytest.mark.slow),
    ],
    ids=["rough", "rough_behind_pane", "smooth"],
)
def test_rushmeier_direct_light_on_a_glossy_floor_is_mis_weighted(ctx, floor, pane):
    """Rushmeier's shadow rays and its secondary ray both find the light on a glossy floor; they are
    combined by MIS (power heuristic) and must still estimate the same radiance as the direct method
    (its own MIS of shadow rays and BSDF-sampled glossy rays): seen in the highlight, with the floor
    the only reflector and the light black (no indirect light), the means agree within 4 standard
    errors from 16 independent seeds each. Cases: a sharp rough plastic (alpha 0.02); the same with a
    thin dielectric pane between floor and light (shadow rays pass it, Rushmeier's secondary ray
    stops on it, so light through a pane must be the shadow rays' alone); a smooth plastic (its
    coating is a delta lobe that neither strategy samples). A weight that does not sum to one over the
    two strategies (the secondary ray's emitter hits left out or unweighted, another lobe mask on one
    side) moves Rushmeier's mean by the BSDF strategy's share of the highlight."""
    from radiosity_cl.scene.scene import BSDF

    b = Builder()
    b.quad("floor", [-2, 0, -2], [-2, 0, 2], [1.2, 0, 2], [1.2, 0, -2], b.bsdf(0.3, **floor))
    b.quad("light", *LIGHT[::-1], b.bsdf(0.0), emission=LE)
    if pane:  # crossed by the light's reflection towards the point, not by the camera ray
        b.bsdfs.append(BSDF("thindielectric", int_ior=1.5, ext_ior=1.0))
        b.quad("pane", [0.0, 0.6, 0.0], [0.0, 0.6, 0.5], [0.6, 0.6, 0.5], [0.6, 0.6, 0.0], len(b.bsdfs) - 1)
    scene = b.scene()
    sol = ctx.solve(scene, elements=60, rays_per_element=256, seed=1, solver="jacobi")
    x = np.array([0.3, 0.0, 0.6])
    eye = x + 1.2 * np.array([0.0, 1.0, 0.5])  # the light's mirror direction: in the highlight
    scene.camera = Camera(to_world=lookat(eye, x, [0, 0, 1]), fov=0.001, width=1, height=1, rfilter="box")
    runs = {
        m: np.array(
            [
                api.render(
                    ctx,
                    scene,
                    method=m,
                    spp=256,
                    shadow_rays=4,
                    seed=s,
                    solution=sol if m == "rushmeier" else None,
                )[0][0, 0, 0]
                for s in range(16)
            ]
        )
        for m in ("direct", "rushmeier")
    }
    d, r = runs["direct"], runs["rushmeier"]
    se = np.sqrt(d.var(ddof=1) / 16 + r.var(ddof=1) / 16)
    assert abs(r.mean() - d.mean()) <= 4 * se, (r.mean(), d.mean(), se)

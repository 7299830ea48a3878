"""Point, spot, directional, constant and envmap emitters, and the light tree.

Oracles: closed forms at a point of a diffuse floor (probed with a 1-pixel camera of tiny fov, as
test_direct_lambert.py): a point light's E = I cos(theta) / r^2, Mitsuba's spot falloff (1 inside
beam_width, linear in the angle to 0 at cutoff_angle), a directional light's E cos(theta), a
constant environment over an open floor (a convex scene: the outgoing radiance is rho L at any
depth, the furnace of an open scene), an envmap's E = int L cos d(omega) by quadrature over the map
(its lookup checked against mitsuba's own envmap eval); the first pass's deposit against the
element averages of those irradiances; and Mitsuba 3 (scalar_rgb) rendering the same files
(tests/data/render/lights_*.xml), with the per-pixel Welch test of test_path_mitsuba.py and an
image-mean tolerance of five standard errors (from the seeds' spread).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DATA
from scipy import stats
from test_path_mitsuba import welch_pass_fraction

from radiosity_cl.color import luminance
from radiosity_cl.render import api
from radiosity_cl.scene.scene import Camera, Light
from scenes import Builder, lookat

RHO = 0.5
SKY = DATA / "render" / "sky_small.exr"


def floor_scene(lights, size=2.0):
    b = Builder()
    b.quad("floor", [-size, 0, -size], [-size, 0, size], [size, 0, size], [size, 0, -size], b.bsdf(RHO))
    scene = b.scene()
    scene.lights = list(lights)
    return scene


def probe(ctx, scene, x, eye=(0.05, 1.5, 0.4), method="direct", seeds=8, spp=256, **kw):
    """(mean, standard error) of the radiance leaving floor point x towards eye."""
    scene.camera = Camera(
        to_world=lookat(list(eye), list(x), [0, 1, 0]), fov=0.001, width=1, height=1, rfilter="box"
    )
    vals = [api.render(ctx, scene, method=method, spp=spp, seed=s, **kw)[0][0, 0] for s in range(seeds)]
    vals = np.array(vals, np.float64)
    return vals.mean(0), vals.std(0, ddof=1) / math.sqrt(seeds)


def point_light(pos, intensity):
    return Light("point", np.full(3, intensity, np.float32), position=np.array(pos, np.float64))


def spot_light(pos, target, intensity, cutoff, beam):
    d = np.subtract(target, pos).astype(np.float64)
    return Light(
        "spot",
        np.full(3, intensity, np.float32),
        position=np.array(pos, np.float64),
        direction=d / np.linalg.norm(d),
        cutoff_angle=cutoff,
        beam_width=beam,
    )


# {{{ closed forms


@pytest.mark.parametrize("x", [[0.0, 0.0, 0.0], [0.9, 0.0, -0.4], [-1.5, 0.0, 1.2]])
def test_point_light_over_a_plane(ctx, x):
    pos, I = np.array([0.2, 1.1, -0.3]), 3.0
    d = pos - np.array(x)
    r2 = d @ d
    exact = RHO / math.pi * I * (d[1] / math.sqrt(r2)) / r2
    mean, se = probe(ctx, floor_scene([point_light(pos, I)]), x, seeds=2, spp=16)
    assert np.allclose(mean, exact, rtol=1e-4), (mean, exact)


def spot_falloff(cos_t, cutoff, beam):
    t = math.acos(min(max(cos_t, -1), 1))
    if t >= math.radians(cutoff):
        return 0.0
    if t <= math.radians(beam):
        return 1.0
    return (math.radians(cutoff) - t) / (math.radians(cutoff) - math.radians(beam))


@pytest.mark.parametrize("x", [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.5, 0.0, 0.1], [0.9, 0.0, 0.0]])
def test_spot_falloff(ctx, x):
    """Inside the beam, in the linear transition and outside the cutoff."""
    pos, I, cut, beam = np.array([0.0, 1.5, 0.0]), 5.0, 25.0, 10.0
    lt = spot_light(pos, [0, 0, 0], I, cut, beam)
    d = pos - np.array(x)
    r = math.sqrt(d @ d)
    f = spot_falloff(float((-d / r) @ lt.direction), cut, beam)
    exact = RHO / math.pi * I * f * (d[1] / r) / (r * r)
    mean, _ = probe(ctx, floor_scene([lt]), x, seeds=2, spp=16)
    assert np.allclose(mean, exact, rtol=1e-4, atol=1e-7), (mean, exact, f)


def test_spot_falloff_cases_cover_the_ramp():
    cut, beam = 25.0, 10.0
    got = [spot_falloff(math.cos(math.atan2(abs(x), 1.5)), cut, beam) for x in (0.0, 0.3, 0.5, 0.9)]
    assert got[0] == 1.0 and 0 < got[2] < 1 and got[3] == 0.0


def test_directional_light_irradiance(ctx):
    d = np.array([0.4, -1.0, -0.5])
    d /= np.linalg.norm(d)
    lt = Light("directional", np.array([2.0, 1.5, 1.0], np.float32), direction=d)
    mean, _ = probe(ctx, floor_scene([lt]), [0.3, 0.0, 0.2], seeds=2, spp=16)
    exact = RHO / math.pi * np.array([2.0, 1.5, 1.0]) * -d[1]
    assert np.allclose(mean, exact, rtol=1e-4), (mean, exact)


@pytest.mark.parametrize("method", ["direct", "path", "two-pass"])
def test_constant_environment_furnace(ctx, method):
    """An open, convex scene under constant radiance L: every point of the floor sees the sky over
    its whole hemisphere and nothing else, so it sends rho L at any depth (two-pass: the first
    pass's deposit B = rho pi L and no interreflection)."""
    L = np.array([0.8, 1.0, 1.2])
    lt = Light("constant", L.astype(np.float32))
    kw = dict(elements=16) if method == "two-pass" else {}
    mean, se = probe(
        ctx,
        floor_scene([lt], size=50.0),
        [0.1, 0.0, -0.2],
        method=method,
        seeds=8,
        spp=128,
        max_depth=-1 if method == "path" else None,
        **kw,
    )
    assert np.all(np.abs(mean - RHO * L) <= 4 * se + 2e-3 * RHO * L), (mean, RHO * L, se)


def env_lookup_np(img, d):
    """Mitsuba's envmap value along local directions d (..., 3) (bilinear, half-texel shift in u)."""
    H, W = img.shape[:2]
    u = np.arctan2(d[..., 0], -d[..., 2]) / (2 * np.pi) - 0.5 / W
    u -= np.floor(u)
    v = np.arccos(np.clip(d[..., 1], -1, 1)) / np.pi
    px, py = u * W, v * (H - 1)
    x0 = np.minimum(px.astype(int), W - 1)
    y0 = np.minimum(py.astype(int), H - 2)
    wx, wy = (px - x0)[..., None], (py - y0)[..., None]
    x1 = (x0 + 1) % W
    return (1 - wy) * ((1 - wx) * img[y0, x0] + wx * img[y0, x1]) + wy * (
        (1 - wx) * img[y0 + 1, x0] + wx * img[y0 + 1, x1]
    )


def env_irradiance_np(img, rot, n=(0.0, 1.0, 0.0), res=2048):
    """int L cos d(omega) over the hemisphere about n (world), by a midpoint rule in (theta, phi)."""
    t = (np.arange(res // 2) + 0.5) / (res // 2) * (np.pi / 2)
    p = (np.arange(res) + 0.5) / res * 2 * np.pi
    T, P = np.meshgrid(t, p, indexing="ij")
    # directions about +y (the floor's normal)
    dw = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1)
    dl = dw @ rot.T  # world -> the map's frame (rot: its to_local)
    L = env_lookup_np(img, dl)
    w = (np.cos(T) * np.sin(T))[..., None] * (np.pi / 2 / (res // 2)) * (2 * np.pi / res)
    return (L * w).sum((0, 1))


def envmap_light(angle=40.0, scale=0.8):
    from radiosity_cl.scene.textures import load_bitmap

    a = math.radians(angle)
    to_world = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    img = load_bitmap(SKY)
    return Light(
        "envmap", np.full(3, scale, np.float32), to_local=to_world.T.copy(), image=img, path=str(SKY)
    )


@pytest.mark.parametrize("method", ["direct", "path"])
def test_envmap_irradiance_on_a_plane(ctx, method):
    """The importance-sampled map (with a small bright sun) gives E = int L cos d(omega)."""
    lt = envmap_light()
    E = 0.8 * env_irradiance_np(lt.image.astype(np.float64), lt.to_local)
    mean, se = probe(
        ctx, floor_scene([lt], size=50.0), [0.1, 0.0, -0.2], method=method, seeds=8, spp=512, max_depth=2
    )
    exact = RHO / math.pi * E
    assert np.all(np.abs(mean - exact) <= 4 * se + 1e-3 * exact), (mean, exact, se)


def test_envmap_lookup_matches_mitsuba():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    from radiosity_cl.scene.textures import load_bitmap

    img = load_bitmap(SKY).astype(np.float64)
    em = mi.load_dict({"type": "envmap", "filename": str(SKY)})
    rng = np.random.default_rng(3)
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ours = env_lookup_np(img, d)
    for k in range(len(d)):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*(-d[k]))
        m = np.array(em.eval(si))
        assert np.allclose(ours[k], m, rtol=1e-4, atol=1e-6), (d[k], ours[k], m)


# }}}

# {{{ the first pass's deposit


def _element_average(mesh, f, n=24):
    """Average of f(points (m, 3)) over each quad element by an n x n midpoint grid."""
    v = mesh.scene.vertices.astype(np.float64)
    s = (np.arange(n) + 0.5) / n
    S, T = np.meshgrid(s, s, indexing="ij")
    S, T = S.ravel()[:, None], T.ravel()[:, None]
    out = []
    for c in mesh.corners:
        a, b, cc, d = v[c[0]], v[c[1]], v[c[2]], v[c[3]]
        p = (1 - S) * (1 - T) * a + S * (1 - T) * b + S * T * cc + (1 - S) * T * d
        out.append(f(p).mean(0))
    return np.array(out)


def test_deposit_of_a_point_and_a_spot_light(ctx):
    """H_L per element = the element average of I falloff cos / r^2 (64 stratified points each)."""
    from radiosity_cl.geometry.elements import build_elements
    from radiosity_cl.radiosity import light_deposit

    pl = point_light([0.2, 1.1, -0.3], 3.0)
    sp = spot_light([0.0, 1.5, 0.0], [0.3, 0, 0], 5.0, 35.0, 20.0)
    scene = floor_scene([pl, sp])
    mesh = build_elements(scene, elements=64)
    H = light_deposit.irradiance(ctx, mesh, seed=1)

    def exact(p):
        d = pl.position - p
        r2 = (d * d).sum(1)
        e = pl.color[0] * d[:, 1] / r2**1.5
        d = sp.position - p
        r = np.sqrt((d * d).sum(1))
        f = np.array([spot_falloff(float(c), 35.0, 20.0) for c in (-d / r[:, None]) @ sp.direction])
        return (e + sp.color[0] * f * d[:, 1] / r**3)[:, None]

    ref = _element_average(mesh, exact)[:, 0]
    assert np.all(mesh.kind == 0)
    err = np.abs(H[:, 0] - ref)
    # smooth parts within 1%; elements cut by the spot's cutoff ring within 6% of the largest
    assert np.median(err / ref.max()) < 2e-3 and err.max() < 0.06 * ref.max(), (err.max(), ref.max())
    assert abs(H[:, 0] @ mesh.area / (ref @ mesh.area) - 1) < 5e-3


def test_deposit_of_an_envmap_on_an_open_plane(ctx):
    from radiosity_cl.geometry.elements import build_elements
    from radiosity_cl.radiosity import light_deposit

    lt = envmap_light()
    scene = floor_scene([lt], size=50.0)
    mesh = build_elements(scene, elements=16)
    H = light_deposit.irradiance(ctx, mesh, seed=2)
    E = 0.8 * env_irradiance_np(lt.image.astype(np.float64), lt.to_local)
    # every element sees the same sky: their mean over 16 x 64 x 4 directions
    se = H.std(0, ddof=1) / math.sqrt(len(H))
    assert np.all(np.abs(H.mean(0) - E) <= 4 * se + 1e-3 * E), (H.mean(0), E, se)


def test_solve_takes_the_lights_as_a_source(ctx):
    """B = E + rho (H_L + F B): on a floor with a wall, the wall's radiosity carries the floor's
    reflection of a point light (without the deposit it would be 0)."""
    from radiosity_cl.radiosity.api import solve

    b = Builder()
    b.quad("floor", [-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1], b.bsdf(RHO))
    b.quad("wall", [-1, 0, -1], [1, 0, -1], [1, 2, -1], [-1, 2, -1], b.bsdf(RHO))
    scene = b.scene()
    scene.lights = [spot_light([0, 1.0, 0.5], [0, 0, 0.5], 4.0, 30.0, 25.0)]  # lights the floor only
    sol = solve(ctx, scene, elements=200, rays_per_element=256)
    on_wall = sol.mesh.centroid[:, 2] < -0.99
    assert sol.B[~on_wall].max() > 0
    np.testing.assert_allclose(sol.B, sol.mesh.rho * (sol.H_direct + sol.H_indirect), rtol=1e-2, atol=1e-5)
    assert sol.B[on_wall].mean() > 0.05 * sol.B[~on_wall].mean()


def open_box(lights):
    """A 2 x 2 x 2 box of diffuse walls (rho 0.5), its front open, lit by *lights* only."""
    b = Builder()
    m = b.bsdf(RHO)
    b.quad("floor", [-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1], m)
    b.quad("ceiling", [-1, 2, -1], [1, 2, -1], [1, 2, 1], [-1, 2, 1], m)
    b.quad("back", [-1, 0, -1], [1, 0, -1], [1, 2, -1], [-1, 2, -1], m)
    b.quad("left", [-1, 0, -1], [-1, 2, -1], [-1, 2, 1], [-1, 0, 1], m)
    b.quad("right", [1, 0, -1], [1, 0, 1], [1, 2, 1], [1, 2, -1], m)
    scene = b.scene()
    scene.lights = list(lights)
    return scene


def _solves(ctx, solver, mesh, seeds):
    from radiosity_cl.radiosity.api import solve

    kw = dict(rays_per_element=512) if solver == "jacobi" else dict(target_error=0.02)
    out = [solve(ctx, mesh.source_scene, mesh=mesh, solver=solver, seed=s, **kw) for s in seeds]
    return {k: np.array([getattr(o, k) for o in out], np.float64) for k in ("B", "H_direct", "H_indirect")}


def test_stochastic_and_jacobi_agree_under_a_point_light(ctx):
    """The stochastic solver takes the lights' deposit as unshot power and keeps it as direct light:
    per element, B, H_direct and H_indirect agree with the stored-F Jacobi solve by Welch's test
    on the spread of 6 seeds each (different seeds: the deposit's noise is independent; family-wise
    false alarm 1e-3), and the elements' z scores have the spread of t's with nu = 10 (mean z^2
    about nu / (nu - 2), their mean about 0)."""
    from radiosity_cl.geometry.elements import build_elements
    from radiosity_cl.radiosity.api import default_solver

    scene = open_box(
        [point_light([0.3, 1.5, -0.2], 4.0), spot_light([-0.5, 1.9, 0.5], [-0.5, 0, 0.5], 3, 40, 30)]
    )
    assert default_solver(scene) == "stochastic"
    mesh = build_elements(scene, elements=120)
    k = 6
    st = _solves(ctx, "stochastic", mesh, range(100, 100 + k))
    ja = _solves(ctx, "jacobi", mesh, range(k))
    nu = 2 * (k - 1)
    for q in ("B", "H_direct", "H_indirect"):
        a, b = luminance(st[q].reshape(-1, 3)).reshape(k, -1), luminance(ja[q].reshape(-1, 3)).reshape(k, -1)
        va, vb = a.var(0, ddof=1) / k, b.var(0, ddof=1) / k
        z = (a.mean(0) - b.mean(0)) / np.sqrt(va + vb)
        # each element's Welch test (Welch-Satterthwaite degrees of freedom), Bonferroni over all
        dof = (va + vb) ** 2 / (va**2 / (k - 1) + vb**2 / (k - 1))
        p = 2 * stats.t.sf(np.abs(z), dof)
        assert p.min() >= 1e-3 / (3 * len(z)), (q, np.abs(z).max(), p.min())
        assert np.mean(z**2) <= 2.0 * nu / (nu - 2), (q, np.mean(z**2))
        assert abs(z.mean()) * math.sqrt(len(z)) <= 4 * math.sqrt(nu / (nu - 2)), (q, z.mean())
    # both carry light reflected by the walls to the ceiling
    ceiling = mesh.centroid[:, 1] > 1.99
    assert ja["H_indirect"].mean(0)[ceiling].min() > 0 and st["H_indirect"].mean(0)[ceiling].min() > 0


TREE_X = np.array([0.2, 0.0, -0.1])


def _shadows(q, p, x=TREE_X):
    """Whether horizontal quad q (lower) hides part of horizontal quad p (higher) from x."""
    t = q[0, 1] / p[0, 1]
    # p's corners projected from x onto q's plane: an axis-aligned box there
    c = x + t * (p - x)
    return not (
        c[:, 0].max() < q[0, 0]
        or c[:, 0].min() > q[1, 0]
        or c[:, 2].max() < q[0, 2]
        or c[:, 2].min() > q[2, 2]
    )


def tree_scene():
    """A floor under 20 downward-facing area lights of 0.3 x 0.3 at heights 0.4 .. 1.6, some
    beside the point and low (the light tree's receiver and emitter cones both matter); placed so
    that none hides another from TREE_X (Lambert's sum is then exact)."""
    b = Builder()
    b.quad("floor", [-3, 0, -3], [-3, 0, 3], [3, 0, 3], [3, 0, -3], b.bsdf(RHO))
    black = b.bsdf(0.0)
    rng = np.random.default_rng(5)
    polys = []
    while len(polys) < 20:
        cx, cz = rng.uniform(-2, 2, 2)
        y = rng.uniform(0.4, 1.6)
        poly = np.array([[cx, y, cz], [cx + 0.3, y, cz], [cx + 0.3, y, cz + 0.3], [cx, y, cz + 0.3]])
        if any(_shadows(*sorted((poly, q), key=lambda a: a[0, 1])) for q, _ in polys):
            continue
        polys.append((poly, float(rng.uniform(1, 10))))
    for k, (poly, le) in enumerate(polys):
        b.quad(f"l{k}", *poly, black, emission=le)
    return b.scene(), polys


@pytest.mark.parametrize("method", ["direct", "path"])
def test_light_tree_direct_light_equals_lambert(ctx, method):
    """Through the light tree (40 emitter triangles): rho sum_k L_k F_k (Lambert's formula). `path`
    checks that the tree's probability of an emitter hit by a BSDF ray (MIS) is the one its shadow
    rays were chosen with; the floor is the only reflector, so path equals direct in expectation."""
    from test_direct_lambert import lambert_form_factor

    scene, polys = tree_scene()
    assert "lighttree" in scene.features()
    x = TREE_X
    exact = sum(RHO * le * lambert_form_factor(x, np.array([0, 1.0, 0]), poly) for poly, le in polys)
    mean, se = probe(
        ctx, scene, x, eye=(0.1, 0.6, 0.4), method=method, seeds=16, spp=512, shadow_rays=1, max_depth=2
    )
    assert np.all(np.abs(mean - exact) <= 4 * se + 1e-4 * exact), (mean, exact, se)


# }}}

# {{{ against Mitsuba 3


def test_envmap_from_radiance_hdr(ctx, tmp_path):
    """The envmap scene with its map as a Radiance .hdr (written by Mitsuba) renders exactly as
    with the same texels in an EXR, and the two files hold the same texels for Mitsuba too."""
    import shutil

    import radiosity_cl

    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    src = DATA / "render"
    for f in ("lights_envmap.xml", "lights_geometry.xml"):
        shutil.copy(src / f, tmp_path / f)
    mi.Bitmap(np.array(mi.Bitmap(str(SKY)), np.float32)).write(str(tmp_path / "sky.hdr"))
    texels = np.array(mi.Bitmap(str(tmp_path / "sky.hdr")), np.float32)  # quantised to RGBE
    mi.Bitmap(texels).write(str(tmp_path / "sky.exr"))
    assert np.array_equal(np.array(mi.Bitmap(str(tmp_path / "sky.exr")), np.float32), texels)
    assert not np.array_equal(texels, np.array(mi.Bitmap(str(SKY)), np.float32))
    xml = (tmp_path / "lights_envmap.xml").read_text()
    imgs = []
    for name in ("sky.hdr", "sky.exr"):
        f = tmp_path / f"env_{name}.xml"
        f.write_text(xml.replace("sky_small.exr", name))
        s = radiosity_cl.load_file(str(f), max_depth=2)
        assert np.array_equal(s.lights[0].image, texels)
        imgs.append(api.render(ctx, s, method="path", spp=8, max_depth=2, seed=3)[0])
    assert imgs[0].mean() > 0 and np.array_equal(imgs[0], imgs[1])


def _mitsuba(scene, spp, k, max_depth):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    sc = mi.load_file(str(scene), spp=spp, max_depth=max_depth)
    return np.stack([np.array(mi.render(sc, seed=1000 + i), np.float64)[..., :3] for i in range(k)])


def _ours(ctx, scene, spp, k, max_depth, method="path"):
    import radiosity_cl

    s = radiosity_cl.load_file(str(scene), max_depth=max_depth)
    return np.stack(
        [api.render(ctx, s, method=method, spp=spp, max_depth=max_depth, seed=i)[0] for i in range(k)]
    ).astype(np.float64)


def _check(ref, ours):
    ma, mb = ref.mean((1, 2, 3)), ours.mean((1, 2, 3))
    se = math.sqrt(ma.var(ddof=1) / len(ma) + mb.var(ddof=1) / len(mb))
    assert abs(mb.mean() - ma.mean()) <= 5 * se + 1e-3 * ma.mean(), (mb.mean(), ma.mean(), se)
    frac = welch_pass_fraction(ref, ours)
    assert frac >= 0.99, f"per-pixel t-test passed on only {frac:.2%} of pixels"


@pytest.mark.parametrize(
    "light, spp",
    [("point", 16), ("spot", 16), ("directional", 16), ("constant", 32), ("envmap", 64), ("many", 32)],
)
def test_lights_match_mitsuba(ctx, light, spp):
    """Direct light (max_depth 2) from each light type, and from 30 lights through the light tree."""
    scene = DATA / "render" / f"lights_{light}.xml"
    _check(_mitsuba(scene, spp, 6, 2), _ours(ctx, scene, spp, 6, 2))


@pytest.mark.slow
@pytest.mark.parametrize("light", ["point", "spot", "directional", "constant", "envmap", "many"])
def test_lights_match_mitsuba_unbounded(ctx, light):
    scene = DATA / "render" / f"lights_{light}.xml"
    _check(_mitsuba(scene, 64, 6, -1), _ours(ctx, scene, 64, 6, -1))


# }}}

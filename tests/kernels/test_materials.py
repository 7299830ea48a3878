"""The render pass's BSDFs (kernels/materials.h) on the device.

Oracles:
- Mitsuba 3 (scalar_rgb) evaluates the same BSDFs (eval = f cos; pdf: GGX with visible-normal
  sampling as Mitsuba's default, Beckmann with sample_visible off, D(m) cos) for diffuse, smooth
  plastic (its diffuse lobe), rough conductors (complex eta + ik); agreement to float32 rounding.
- Closed-form optics in numpy, written here: Fresnel equations for a dielectric (amplitudes
  from Snell's law) and a conductor (complex index), Snell's law for refraction, the thin
  slab's R + T^2 R / (1 - R^2).
- Sampling against pdf (chi-square over (cos theta, phi) bins, alpha 1e-4, Mitsuba's test
  idea) and the sample weight against eval / pdf at the sampled direction.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from radiosity_cl.render import probe
from radiosity_cl.render.probe import LOBE_ALL, LOBE_DELTA, LOBE_DIFFUSE, LOBE_GLOSSY

GOLD_ETA, GOLD_K = (0.2, 0.9, 1.1), (3.9, 2.4, 2.2)


def random_dirs(rng, n, upper=True):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    if upper:
        v[:, 2] = np.abs(v[:, 2])
    return v


# {{{ Mitsuba comparison

CASES = {
    "diffuse": (
        dict(type="diffuse", reflectance={"type": "rgb", "value": [0.2, 0.5, 0.8]}),
        dict(type="diffuse", reflectance=(0.2, 0.5, 0.8)),
        (0.2, 0.5, 0.8),
    ),
    "plastic": (
        dict(type="plastic", diffuse_reflectance={"type": "rgb", "value": [0.3, 0.6, 0.2]}, int_ior=1.6),
        dict(type="plastic", reflectance=(0.3, 0.6, 0.2), int_ior=1.6, ext_ior=1.000277),
        (0.3, 0.6, 0.2),
    ),
    "plastic_nonlinear": (
        dict(
            type="plastic",
            diffuse_reflectance={"type": "rgb", "value": [0.3, 0.6, 0.2]},
            nonlinear=True,
            int_ior=1.49,
        ),
        dict(type="plastic", reflectance=(0.3, 0.6, 0.2), nonlinear=True, int_ior=1.49),
        (0.3, 0.6, 0.2),
    ),
    "roughconductor_ggx": (
        dict(
            type="roughconductor",
            distribution="ggx",
            alpha=0.3,
            sample_visible=True,
            eta={"type": "rgb", "value": list(GOLD_ETA)},
            k={"type": "rgb", "value": list(GOLD_K)},
        ),
        dict(type="roughconductor", ggx=True, alpha=0.3, eta=GOLD_ETA, k=GOLD_K),
        (0.5,) * 3,
    ),
    "roughconductor_beckmann": (
        dict(
            type="roughconductor",
            distribution="beckmann",
            alpha=0.2,
            sample_visible=False,
            eta={"type": "rgb", "value": list(GOLD_ETA)},
            k={"type": "rgb", "value": list(GOLD_K)},
        ),
        dict(type="roughconductor", ggx=False, alpha=0.2, eta=GOLD_ETA, k=GOLD_K),
        (0.5,) * 3,
    ),
    # rough plastic: Mitsuba's tabulated rough-interface transmittance (we tabulate it by our own
    # quadrature: agreement to the quadratures' accuracy, 0.2% GGX / 1% Beckmann at grazing);
    # Beckmann pdfs differ by design (we sample D cos, Mitsuba visible normals)
    "roughplastic_ggx": (
        dict(
            type="roughplastic",
            distribution="ggx",
            alpha=0.3,
            int_ior=1.5,
            ext_ior=1.0,
            diffuse_reflectance={"type": "rgb", "value": [0.3, 0.6, 0.2]},
        ),
        dict(type="roughplastic", ggx=True, alpha=0.3, reflectance=(0.3, 0.6, 0.2), int_ior=1.5, ext_ior=1.0),
        (0.3, 0.6, 0.2),
    ),
    "roughplastic_beckmann": (
        dict(
            type="roughplastic",
            distribution="beckmann",
            alpha=0.1,
            int_ior=1.5,
            ext_ior=1.0,
            diffuse_reflectance={"type": "rgb", "value": [0.3, 0.6, 0.2]},
        ),
        dict(
            type="roughplastic", ggx=False, alpha=0.1, reflectance=(0.3, 0.6, 0.2), int_ior=1.5, ext_ior=1.0
        ),
        (0.3, 0.6, 0.2),
    ),
}
RTOL = {"roughplastic_ggx": 2e-3, "roughplastic_beckmann": 1e-2}
NO_PDF = ("plastic", "plastic_nonlinear", "roughplastic_beckmann")


@pytest.mark.parametrize("case", list(CASES))
def test_eval_matches_mitsuba(ctx, rng, case):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    mi_dict, ours, rho = CASES[case]
    bsdf = mi.load_dict(mi_dict)
    wi = random_dirs(rng, 300)
    wo = random_dirs(rng, 300)
    wi[:, 2] = np.maximum(wi[:, 2], 0.05)
    wo[:, 2] = np.maximum(wo[:, 2], 0.05)
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    mat = probe.material(**ours)
    val, pdf = probe.bsdf_eval(ctx, mat, wi, wo, LOBE_ALL, rho)
    bctx = mi.BSDFContext()
    ref_v, ref_p = [], []
    for a, b in zip(wi, wo):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*a)
        si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
        ref_v.append(np.array(bsdf.eval(bctx, si, mi.Vector3f(*b))))
        ref_p.append(float(bsdf.pdf(bctx, si, mi.Vector3f(*b))))
    ref_v, ref_p = np.array(ref_v), np.array(ref_p)
    rtol = RTOL.get(case, 2e-4)
    assert np.allclose(val, ref_v, rtol=rtol, atol=1e-6), np.max(np.abs(val - ref_v) / (ref_v + 1e-6))
    if case not in NO_PDF:  # smooth plastic: Mitsuba's pdf() covers the diffuse lobe only
        assert np.allclose(pdf, ref_p, rtol=max(rtol, 2e-4), atol=1e-6)


# }}}

# {{{ closed-form optics


def fresnel_dielectric_np(cos_i, eta):
    sin_t = np.sqrt(1 - cos_i**2) / eta
    if sin_t >= 1:
        return 1.0
    cos_t = np.sqrt(1 - sin_t**2)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (rs**2 + rp**2)


def fresnel_conductor_np(cos_i, eta, k):
    n = np.asarray(eta) + 1j * np.asarray(k)
    sin2 = 1 - cos_i**2
    cos_t = np.sqrt(1 - sin2 / n**2)
    rs = (cos_i - n * cos_t) / (cos_i + n * cos_t)
    rp = (n * cos_i - cos_t) / (n * cos_i + cos_t)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 85.0])
def test_dielectric_fresnel_and_snell(ctx, rng, theta):
    eta = 1.5
    mat = probe.material("dielectric", int_ior=1.5, ext_ior=1.0, specular=1.0, transmit=1.0)
    t = np.radians(theta)
    n = 40_000
    wi = np.tile([np.sin(t), 0.0, np.cos(t)], (n, 1))
    wo, p, w, lobe, crossed = probe.bsdf_sample(ctx, mat, wi, rng.random((n, 3)), LOBE_DELTA)
    R = fresnel_dielectric_np(np.cos(t), eta)
    refl = wo[:, 2] > 0
    assert abs(refl.mean() - R) < 4 * np.sqrt(R * (1 - R) / n) + 1e-6
    assert np.allclose(p[refl], R, rtol=1e-4) and np.allclose(p[~refl], 1 - R, rtol=1e-4)
    assert np.allclose(wo[refl], [-np.sin(t), 0, np.cos(t)], atol=1e-5)
    if (~refl).any():
        sin_t = np.sqrt(wo[~refl, 0] ** 2 + wo[~refl, 1] ** 2)
        assert np.allclose(sin_t, np.sin(t) / eta, atol=1e-5)  # Snell
        assert np.all(wo[~refl, 0] <= 0)  # continues forward
        assert np.allclose(w[~refl], 1 / eta**2, rtol=1e-5)  # radiance compression
        assert crossed[~refl].all()
    # from inside: total internal reflection beyond the critical angle
    wi_in = np.tile([np.sin(t), 0.0, -np.cos(t)], (100, 1))
    wo2, p2, _, _, _ = probe.bsdf_sample(ctx, mat, wi_in, rng.random((100, 3)), LOBE_DELTA)
    R_in = 1.0 if np.sin(t) * eta >= 1 else fresnel_dielectric_np(np.cos(np.arcsin(np.sin(t) * eta)), eta)
    if R_in == 1.0:
        assert np.all(wo2[:, 2] < 0)


@pytest.mark.parametrize("theta", [0.0, 45.0, 80.0])
def test_thindielectric_slab(ctx, rng, theta):
    mat = probe.material("thindielectric", int_ior=1.5, ext_ior=1.0)
    t = np.radians(theta)
    n = 40_000
    wi = np.tile([np.sin(t), 0.0, np.cos(t)], (n, 1))
    wo, p, w, _, _ = probe.bsdf_sample(ctx, mat, wi, rng.random((n, 3)), LOBE_DELTA)
    r = fresnel_dielectric_np(np.cos(t), 1.5)
    R = r + (1 - r) ** 2 * r / (1 - r * r)
    refl = wo[:, 2] > 0
    assert abs(refl.mean() - R) < 4 * np.sqrt(R * (1 - R) / n) + 1e-6
    assert np.allclose(wo[~refl], -wi[~refl], atol=1e-6)  # straight through


@pytest.mark.parametrize("theta", [0.0, 40.0, 75.0])
def test_conductor_mirror_fresnel(ctx, theta):
    t = np.radians(theta)
    wi = np.array([[np.sin(t), 0.0, np.cos(t)]])
    mat = probe.material("conductor", eta=GOLD_ETA, k=GOLD_K)
    wo, p, w, lobe, _ = probe.bsdf_sample(ctx, mat, wi, np.full((1, 3), 0.5), LOBE_ALL)
    assert np.allclose(wo[0], [-np.sin(t), 0, np.cos(t)], atol=1e-6) and lobe[0] == LOBE_DELTA
    assert np.allclose(w[0], fresnel_conductor_np(np.cos(t), GOLD_ETA, GOLD_K), rtol=1e-4)
    perfect = probe.material("conductor")  # Mitsuba's material "none": eta 0, k 1
    _, _, w1, _, _ = probe.bsdf_sample(ctx, perfect, wi, np.full((1, 3), 0.5), LOBE_ALL)
    assert np.allclose(w1[0], 1.0, atol=1e-6)


# }}}

# {{{ sampling against pdf


SAMPLED = {
    "diffuse": dict(type="diffuse", reflectance=0.7),
    "roughconductor_ggx": dict(type="roughconductor", ggx=True, alpha=0.25, eta=GOLD_ETA, k=GOLD_K),
    "roughconductor_beckmann": dict(type="roughconductor", ggx=False, alpha=0.4, eta=GOLD_ETA, k=GOLD_K),
    "roughplastic": dict(type="roughplastic", ggx=True, alpha=0.2, reflectance=0.5),
    "plastic_diffuse_lobe": dict(type="plastic", reflectance=0.5),
}


@pytest.mark.parametrize("case", list(SAMPLED))
@pytest.mark.parametrize("theta", [20.0, 70.0])
def test_sampling_matches_pdf(ctx, rng, case, theta):
    mat = probe.material(**SAMPLED[case])
    lobes = LOBE_DIFFUSE | LOBE_GLOSSY
    t = np.radians(theta)
    n = 100_000
    wi = np.tile([np.sin(t), 0.0, np.cos(t)], (n, 1))
    wo, pdf, w, lobe, _ = probe.bsdf_sample(ctx, mat, wi, rng.random((n, 3)), lobes)
    ok = (pdf > 0) & (w.max(1) > 0)
    # weight == eval / pdf at the sampled direction
    val, p2 = probe.bsdf_eval(ctx, mat, wi[ok][:2000], wo[ok][:2000], lobes)
    assert np.allclose(p2, pdf[ok][:2000], rtol=1e-3)
    assert np.allclose(w[ok][:2000], val / p2[:, None], rtol=2e-3, atol=1e-6)
    # histogram of valid samples against the pdf integrated over (cos theta, phi) bins
    nb_t, nb_p = 10, 20
    ct = np.clip(wo[ok, 2], 0, 1 - 1e-9)
    ph = (np.arctan2(wo[ok, 1], wo[ok, 0]) / (2 * np.pi)) % 1.0
    h, _, _ = np.histogram2d(ct, ph, bins=[nb_t, nb_p], range=[[0, 1], [0, 1]])
    q = 12  # quadrature points per bin and axis
    ci = (np.arange(nb_t * q) + 0.5) / (nb_t * q)
    pi_ = (np.arange(nb_p * q) + 0.5) / (nb_p * q) * 2 * np.pi
    C, P = np.meshgrid(ci, pi_, indexing="ij")
    S = np.sqrt(1 - C**2)
    dirs = np.stack([S * np.cos(P), S * np.sin(P), C], -1).reshape(-1, 3)
    _, pd = probe.bsdf_eval(ctx, mat, np.tile(wi[0], (len(dirs), 1)), dirs, lobes)
    dA = (1.0 / (nb_t * q)) * (2 * np.pi / (nb_p * q))
    expected = pd.reshape(nb_t, q, nb_p, q).sum(axis=(1, 3)) * dA * n
    lost = n - ok.sum()
    exp_lost = n - expected.sum()
    assert exp_lost > -0.002 * n  # pdf integrates to <= 1 (+ quadrature)
    obs = np.append(h.ravel(), lost).astype(np.float64)
    exp = np.append(expected.ravel(), max(exp_lost, 0)).astype(np.float64)
    keep = exp > 5
    obs_k = np.append(obs[keep], obs[~keep].sum())
    exp_k = np.append(exp[keep], exp[~keep].sum())
    exp_k *= obs_k.sum() / exp_k.sum()
    m = exp_k > 0
    assert stats.chisquare(obs_k[m], exp_k[m]).pvalue > 1e-4


# }}}


@pytest.mark.parametrize(
    "case", ["diffuse", "plastic", "plastic_nonlinear", "roughplastic_ggx", "roughplastic_beckmann"]
)
@pytest.mark.parametrize("theta", [10.0, 50.0, 80.0])
def test_diffuse_albedo_is_the_integral_of_the_diffuse_lobe(ctx, case, theta):
    """diffuse_albedo(wi) (what two-pass multiplies H / pi by) equals int f_diffuse cos dw_o,
    integrated here by a midpoint rule over (cos theta, phi) of bsdf_eval's diffuse lobe."""
    _, ours, rho = CASES[case]
    mat = probe.material(**ours)
    t = np.radians(theta)
    wi = np.array([[np.sin(t), 0.0, np.cos(t)]])
    a = probe.diffuse_albedo(ctx, mat, wi, rho)[0]
    nc, nphi = 256, 8  # the diffuse lobe does not depend on phi
    c = (np.arange(nc) + 0.5) / nc
    ph = (np.arange(nphi) + 0.5) / nphi * 2 * np.pi
    C, P = np.meshgrid(c, ph, indexing="ij")
    S = np.sqrt(1 - C**2)
    dirs = np.stack([S * np.cos(P), S * np.sin(P), C], -1).reshape(-1, 3)
    val, _ = probe.bsdf_eval(ctx, mat, np.tile(wi, (len(dirs), 1)), dirs, LOBE_DIFFUSE, rho)
    integral = val.sum(0) * (1.0 / nc) * (2 * np.pi / nphi)
    assert np.allclose(a, integral, rtol=2e-3), (a, integral)

"""The radiosity albedo of each material (``BSDF.diffuse_albedo``, what the radiosity pass
reflects of an element's irradiance) against Mitsuba 3.

Oracle: Mitsuba 3 (scalar_rgb) evaluates the same BSDF restricted to its diffuse lobe
(``BSDFFlags.DiffuseReflection``); the albedo is its hemispherical average
(1/pi) int int f cos_i cos_o dw_i dw_o, by a midpoint rule over (cos theta_i, cos theta_o) (the
diffuse lobe does not depend on the azimuths). A plastic's ``diffuse_reflectance`` is NOT that
albedo: the interface's Fresnel transmission in and out and its internal reflections change it.
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.scene.scene import BSDF, Texture

CASES = {
    # name: (Mitsuba dict without the reflectance, our BSDF fields, rtol)
    "plastic": (dict(type="plastic", int_ior=1.6), dict(type="plastic", int_ior=1.6, ext_ior=1.000277), 1e-3),
    "plastic_nonlinear": (
        dict(type="plastic", int_ior=1.5, nonlinear=True),
        dict(type="plastic", int_ior=1.5, ext_ior=1.000277, nonlinear=True),
        1e-3,
    ),
    # rough interfaces: our transmittance tables come from our own quadrature, Mitsuba's from its
    # own (the renderer's eval agrees with Mitsuba's to 0.2% GGX / 1% Beckmann, test_materials)
    "roughplastic_ggx": (
        dict(type="roughplastic", distribution="ggx", alpha=0.1, int_ior=1.5, nonlinear=True),
        dict(
            type="roughplastic", distribution="ggx", alpha=0.1, int_ior=1.5, ext_ior=1.000277, nonlinear=True
        ),
        3e-3,
    ),
    "roughplastic_beckmann": (
        dict(type="roughplastic", distribution="beckmann", alpha=0.3, int_ior=1.4),
        dict(type="roughplastic", distribution="beckmann", alpha=0.3, int_ior=1.4, ext_ior=1.000277),
        1e-2,
    ),
    "plastic_in_water": (
        dict(type="plastic", int_ior=1.5, ext_ior=1.333, nonlinear=True),
        dict(type="plastic", int_ior=1.5, ext_ior=1.333, nonlinear=True),
        1e-3,
    ),
    "diffuse": (dict(type="diffuse"), dict(type="diffuse"), 1e-3),
}
RHO = [0.2, 0.612, 0.893]


def mitsuba_albedo(mi, d, rho, n=96):
    key = "reflectance" if d["type"] == "diffuse" else "diffuse_reflectance"
    bsdf = mi.load_dict({**d, key: {"type": "rgb", "value": list(rho)}})
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.DiffuseReflection)
    mu = (np.arange(n) + 0.5) / n
    total = np.zeros(3)
    for mu_i in mu:
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(float(np.sqrt(1 - mu_i * mu_i)), 0.0, float(mu_i))
        si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
        row = sum(
            np.array(
                bsdf.eval(
                    ctx,
                    si,
                    mi.Vector3f(float(0.6 * np.sqrt(1 - m * m)), float(0.8 * np.sqrt(1 - m * m)), float(m)),
                )
            )
            for m in mu
        )
        total += mu_i * row / n  # eval = f cos_o; weighted by cos_i
    return total / n * (2 * np.pi) ** 2 / np.pi


@pytest.mark.parametrize("case", list(CASES))
def test_radiosity_albedo_matches_mitsubas_diffuse_lobe(case):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    mi_dict, ours, rtol = CASES[case]
    for r in RHO:
        rho = np.array([r, 0.5 * r, 0.9], np.float32)
        b = BSDF(reflectance=rho, **ours)
        ref = mitsuba_albedo(mi, mi_dict, rho)
        got = b.diffuse_albedo()
        assert np.allclose(got, ref, rtol=rtol), (r, got, ref)
        if case != "diffuse":
            assert np.all(got < rho)  # what the parameter alone would overstate


@pytest.mark.parametrize("nonlinear", [True, False])
def test_textured_plastic_albedo_is_the_texture_mean_of_it(nonlinear, monkeypatch):
    """A textured plastic: the mean over the texels of the albedo (a nonlinear plastic's albedo is
    not linear in the reflectance: not the albedo of the texels' mean), in chunks of texels
    smaller than the image; a linear one's is the albedo of the mean."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    img = np.array([[[0.1, 0.2, 0.3], [0.9, 0.8, 0.7], [0.5, 0.05, 0.6]]], np.float32)
    tex = Texture(path="t.png", image=img, mean=img.reshape(-1, 3).mean(0))
    mean_of = Texture.mean_of
    monkeypatch.setattr(Texture, "mean_of", lambda self, key, f: mean_of(self, key, f, chunk=2))
    b = BSDF(
        type="plastic",
        reflectance=np.zeros(3, np.float32),
        texture=0,
        int_ior=1.5,
        ext_ior=1.000277,
        nonlinear=nonlinear,
    )
    ref = np.mean(
        [mitsuba_albedo(mi, dict(type="plastic", int_ior=1.5, nonlinear=nonlinear), px) for px in img[0]], 0
    )
    assert np.allclose(b.diffuse_albedo([tex]), ref, rtol=1e-3)
    assert np.array_equal(b.diffuse_albedo([tex]), b.diffuse_albedo([tex]))  # cached: the same
    mean_only = BSDF(type="plastic", reflectance=tex.mean, int_ior=1.5, ext_ior=1.000277, nonlinear=nonlinear)
    assert np.allclose(mean_only.diffuse_albedo(), ref, rtol=1e-2) == (not nonlinear)


def test_element_mesh_carries_the_radiosity_albedo():
    """The element mesh's rho (what the solver multiplies by) is each material's radiosity
    albedo: a plastic quad's elements get its diffuse lobe's albedo, not its parameter."""
    sc = testscenes.quads_scene(
        [np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)], rho=0.612
    )
    sc.bsdfs[0] = BSDF(
        type="plastic",
        reflectance=np.full(3, 0.612, np.float32),
        int_ior=1.5,
        ext_ior=1.000277,
        nonlinear=True,
    )
    mesh = build_elements(sc, elements=4)
    assert np.allclose(mesh.rho, sc.bsdfs[0].diffuse_albedo()[None, :])
    assert np.all(mesh.rho < 0.4)  # 0.354 for this plastic (Mitsuba, the test above)

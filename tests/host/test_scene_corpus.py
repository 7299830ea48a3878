"""Real Mitsuba 3 scene files (tests/data/corpus, sources in its SOURCE.md): each loads and
renders at a tiny size, or is refused with one message that names the unsupported plugin.

Oracles: the plugin names are read off the files themselves (EXPECTED lists what the file
contains that the subset lacks); the Cornell box of Mitsuba's documentation is also rendered by
Mitsuba 3 (scalar_rgb) from the same file and the two images' means are compared within a
tolerance derived from the spread of independent renders of each; sampled spectra are converted
against ``mitsuba.spectrum_list_to_srgb``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from radiosity_cl.errors import SceneError
from radiosity_cl.scene import loader
from tests.conftest import DATA

CORPUS = DATA / "corpus" / "mitsuba-data" / "docs" / "scenes"

#: file -> (defines it needs, None if it renders here, else the plugin its refusal must name)
EXPECTED = {
    "variants_cbox_rgb.xml": ({}, None),
    "integrator_depth_2.xml": ({}, None),
    "integrator_direct_both.xml": ({}, None),
    "bsdf_twosided_cbox.xml": ({}, None),  # its constant environment is supported
    "shape_cylinder_onesided.xml": ({}, "cylinder"),
    "sensor_orthographic.xml": ({"spp": 1}, "orthographic"),  # $spp is set by Mitsuba's doc script
    "bsdf_roughdielectric_glass.xml": ({}, "roughdielectric"),
    "bsdf_diffuse_plain.xml": ({}, "serialized"),
}


def test_every_corpus_scene_is_listed():
    assert sorted(p.name for p in CORPUS.glob("*.xml")) == sorted(EXPECTED)


def _load(name):
    defines, _ = EXPECTED[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return loader.load_file(CORPUS / name, **defines)


#: path in the default suite; the other methods (a kernel variant each per file's features) with -m slow
_CORPUS_METHODS = [
    "path",
    pytest.param("direct", marks=pytest.mark.slow),
    pytest.param("two-pass", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("method", _CORPUS_METHODS)
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_corpus_scene_loads_and_renders_or_names_the_plugin(ctx, name, method):
    _, plugin = EXPECTED[name]
    try:
        scene = _load(name)
    except SceneError as exc:
        msg = str(exc)
        # the refusal may go away when the plugin is supported; while it stands it must name it
        assert plugin is not None, f"{name} should load: {msg}"
        assert f"'{plugin}'" in msg and "\n" not in msg, msg
        return
    img, _ = ctx.render(scene, method=method, width=6, height=6, spp=1, elements=64, seed=1)
    assert img.shape == (6, 6, 3) and np.isfinite(img).all(), method


def test_cbox_file_defaults_are_read():
    scene = _load("integrator_depth_2.xml")
    assert (scene.camera.spp, scene.camera.spp_given) == (256, True)
    assert scene.integrator["max_depth"] == 2
    assert scene.camera.fov_axis == "smaller"


def test_cbox_matches_mitsuba(ctx):
    """Mitsuba's own Cornell box (sampled spectra, shared area emitter, <path>) through our path
    tracer against Mitsuba 3 on the same file: the image means agree within 4 standard errors."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    path = CORPUS / "variants_cbox_rgb.xml"
    size, spp, runs = 12, 64, 4
    theirs_scene = mi.load_file(str(path), spp=spp)
    sensor = theirs_scene.sensors()[0]
    params = mi.traverse(sensor)
    params["film.size"] = [size, size]
    params.update()
    ours_scene = _load("variants_cbox_rgb.xml")
    ours = np.stack(
        [
            ctx.render(ours_scene, method="path", width=size, height=size, spp=spp, seed=s)[0]
            for s in range(runs)
        ]
    )
    theirs = np.stack([np.array(mi.render(theirs_scene, spp=spp, seed=s))[..., :3] for s in range(runs)])
    m_ours, m_theirs = ours.mean(axis=(1, 2)), theirs.mean(axis=(1, 2))  # (runs, 3)
    se = np.sqrt(m_ours.var(axis=0, ddof=1) / runs + m_theirs.var(axis=0, ddof=1) / runs)
    diff = np.abs(m_ours.mean(0) - m_theirs.mean(0))
    assert np.all(diff < 4 * se + 1e-3 * m_theirs.mean(0)), (m_ours.mean(0), m_theirs.mean(0), se)


SPECTRA = [
    ([400, 500, 600, 700], [0.343, 0.747, 0.74, 0.737]),
    ([400, 404, 408, 700], [0.04, 0.046, 0.048, 0.642]),
    ([360, 830], [1.0, 1.0]),
    ([450, 455], [0.9, 0.1]),
    ([300, 400, 800, 900], [1.8, 1.65, 0.18, 0.2]),
]


@pytest.mark.parametrize("wl, v", SPECTRA)
@pytest.mark.parametrize("reflectance", [True, False])
def test_sampled_spectrum_matches_mitsuba(wl, v, reflectance):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    from radiosity_cl.scene import spectra

    ours = spectra.to_srgb(wl, v, reflectance)
    theirs = np.array(
        mi.spectrum_list_to_srgb(
            [float(x) for x in wl], [float(x) for x in v], bounded=reflectance, d65=reflectance
        )
    )
    np.testing.assert_allclose(ours, theirs, rtol=2e-5, atol=1e-6)


def test_sampled_spectrum_in_xml_matches_mitsuba_loader():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    spec = "400:0.343, 500:0.747, 600:0.74, 700:0.737"
    text = (
        f'<scene version="3.0.0"><shape type="cube"><bsdf type="diffuse"><spectrum name="reflectance" '
        f'value="{spec}"/></bsdf><emitter type="area"><spectrum name="radiance" value="{spec}"/>'
        "</emitter></shape></scene>"
    )
    ours = loader.load_string(text)
    p = mi.traverse(mi.load_string(text))
    refl = next(np.array(p[k]) for k in p.keys() if k.endswith("reflectance.value"))
    rad = next(np.array(p[k]) for k in p.keys() if k.endswith("radiance.value"))
    np.testing.assert_allclose(ours.bsdfs[0].reflectance, refl, rtol=2e-5)
    np.testing.assert_allclose(ours.shapes[0].emission, rad, rtol=2e-5)


@pytest.mark.parametrize(
    "value, match",
    [
        ("400:0.5", "two wavelengths"),
        ("500:0.1, 400:0.2", "increasing"),
        ("400:0.1, 500", "wavelength:value"),
        ("400:a, 500:1", "wavelength:value"),
    ],
)
def test_bad_sampled_spectrum_is_one_line(value, match):
    text = (
        f'<scene version="3.0.0"><shape type="cube"><bsdf type="diffuse"><spectrum name="reflectance" '
        f'value="{value}"/></bsdf></shape></scene>'
    )
    with pytest.raises(SceneError, match=match):
        loader.load_string(text)

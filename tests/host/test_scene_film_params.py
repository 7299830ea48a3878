"""Mitsuba 3's film, sampler, sensor and integrator parameters as the loader reads them.

Oracles: Mitsuba 3 itself (scalar_rgb) for the rays of a crop window and of a principal point
offset (``Sensor.sample_ray`` with the same XML), and Mitsuba's documented defaults for the rest.
The crop-window camera must give, for output pixel (i, j), the ray of full-film pixel
(i + crop_offset_x, j + crop_offset_y).
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest

from radiosity_cl.errors import SceneError
from radiosity_cl.scene.loader import SceneWarning, load_string

HDR = '<scene version="3.0.0"><shape type="cube"/>'


def load(body, **defines):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_string(HDR + body + "</scene>", **defines)


def sensor(film="", extra="", sampler="", kind="perspective", w=40, h=30):
    return (
        f'<sensor type="{kind}"><float name="fov" value="50"/>{extra}'
        '<transform name="to_world"><lookat origin="1, 2, 7" target="0, 0, 0" up="0, 1, 0"/></transform>'
        f'{sampler}<film type="hdrfilm"><integer name="width" value="{w}"/>'
        f'<integer name="height" value="{h}"/>{film}</film></sensor>'
    )


CROP = (
    '<integer name="crop_offset_x" value="7"/><integer name="crop_offset_y" value="4"/>'
    '<integer name="crop_width" value="13"/><integer name="crop_height" value="21"/>'
)


def test_crop_window_is_the_image_of_the_sub_rectangle():
    full = load(sensor()).camera
    cam = load(sensor(CROP)).camera
    img = cam.for_image()
    assert (img.width, img.height) == (13, 21)
    rng = np.random.default_rng(5)
    px, py = rng.uniform(0, 13, 50), rng.uniform(0, 21, 50)
    _, d_crop = img.generate_ray(px, py)
    _, d_full = full.generate_ray(px + 7, py + 4)
    np.testing.assert_allclose(d_crop, d_full, atol=1e-12)


def test_crop_window_scales_with_an_overridden_film_size():
    cam = load(sensor(CROP)).camera
    img = cam.for_image(80, 60)  # twice the file's film: twice the crop
    assert (img.width, img.height) == (26, 42)
    full = load(sensor(w=80, h=60)).camera
    np.testing.assert_allclose(img.generate_ray(3.5, 9.25)[1], full.generate_ray(17.5, 17.25)[1], atol=1e-12)


def test_no_crop_is_the_same_camera():
    cam = load(sensor()).camera
    assert cam.for_image() is cam


@pytest.mark.parametrize(
    "kind, film, extra",
    [
        ("perspective", CROP, ""),
        (
            "perspective",
            "",
            '<float name="principal_point_offset_x" value="0.1"/>'
            '<float name="principal_point_offset_y" value="-0.05"/>',
        ),
        ("perspective", CROP, '<float name="principal_point_offset_x" value="-0.2"/>'),
        (
            "thinlens",
            CROP,
            '<float name="aperture_radius" value="0.2"/><float name="focus_distance" value="6"/>',
        ),
    ],
)
def test_crop_and_principal_point_rays_match_mitsuba(kind, film, extra):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    text = sensor(film, extra, kind=kind)
    ours = load(text)
    theirs = mi.load_string(HDR + text + "</scene>").sensors()[0]
    cam = ours.camera.for_image()
    assert tuple(theirs.film().crop_size()) == (cam.width, cam.height)
    rng = np.random.default_rng(2)
    pos = np.concatenate([[[0, 0], [1, 1], [0.5, 0.5]], rng.uniform(0, 1, (30, 2))])
    ap = rng.uniform(0, 1, (len(pos), 2)) if kind == "thinlens" else None
    o, d = cam.generate_ray(pos[:, 0] * cam.width, pos[:, 1] * cam.height, aperture_sample=ap)
    m = cam.to_world[:3, :3]
    for k in range(len(pos)):
        a = mi.Point2f(*ap[k]) if ap is not None else mi.Point2f(0.5, 0.5)
        ray, _ = theirs.sample_ray(0.0, 0.5, mi.Point2f(*pos[k]), a)
        np.testing.assert_allclose(d[k], np.array(ray.d), atol=3e-6)
        dz = (m.T @ d[k])[2]
        np.testing.assert_allclose(o[k] + ours.offset + d[k] * cam.near_clip / dz, np.array(ray.o), atol=3e-5)


def test_crop_window_outside_the_film_is_refused():
    bad = CROP.replace('"crop_width" value="13"', '"crop_width" value="34"')
    with pytest.raises(SceneError, match="crop window"):
        load(sensor(bad))


def test_hdrfilm_output_parameters_are_accepted_with_a_note(caplog):
    film = (
        '<string name="file_format" value="openexr"/><string name="pixel_format" value="rgba"/>'
        '<string name="component_format" value="float32"/><boolean name="sample_border" value="true"/>'
        '<boolean name="banner" value="false"/><boolean name="compensate" value="true"/>'
    )
    with caplog.at_level(logging.INFO, logger="radiosity_cl.scene.build"):
        cam = load(sensor(film)).camera
    assert (cam.width, cam.height) == (40, 30)
    notes = [r.getMessage() for r in caplog.records]
    for key in ("file_format", "pixel_format", "component_format", "sample_border", "banner", "compensate"):
        assert sum(f"'{key}'" in n for n in notes) == 1, (key, notes)
    assert all("\n" not in n for n in notes)


def test_hdrfilm_bad_file_format_is_refused():
    with pytest.raises(SceneError, match="file_format"):
        load(sensor('<string name="file_format" value="jpeg"/>'))


def test_sample_count_is_known_as_given():
    assert not load(sensor()).camera.spp_given
    cam = load(
        sensor(
            sampler='<sampler type="independent"><integer name="sample_count" value="9"/>'
            '<integer name="seed" value="3"/></sampler>'
        )
    ).camera
    assert (cam.spp_given, cam.spp, cam.seed) == (True, 9, 3)


@pytest.mark.parametrize(
    "kind, extra",
    [
        ("multijitter", '<boolean name="jitter" value="false"/>'),
        ("orthogonal", '<integer name="strength" value="2"/>'),
        ("ldsampler", ""),
    ],
)
def test_other_samplers_sample_independently(kind, extra, caplog):
    with caplog.at_level(logging.INFO, logger="radiosity_cl.scene.build"):
        cam = load(
            sensor(
                sampler=f'<sampler type="{kind}"><integer name="sample_count" value="16"/>{extra}</sampler>'
            )
        ).camera
    assert (cam.sampler, cam.spp) == ("independent", 16)
    assert any("independent sampler" in r.getMessage() for r in caplog.records)


def test_integrator_parameters():
    s = load(
        '<integrator type="path"><integer name="max_depth" value="3"/>'
        '<integer name="rr_depth" value="2"/></integrator>'
    )
    assert s.integrator["max_depth"] == 3 and s.integrator["rr_depth"] == 2
    with pytest.warns(SceneWarning, match="hide_emitters"):
        load_string(
            HDR + '<shape type="rectangle"><emitter type="area"/></shape><integrator type="direct">'
            '<boolean name="hide_emitters" value="true"/></integrator></scene>'
        )


def test_perspective_focus_distance_is_accepted():
    cam = load(sensor(extra='<float name="focus_distance" value="3"/>')).camera
    assert cam.kind == "perspective"


def test_isotropic_alpha_u_alpha_v_is_alpha_and_anisotropy_is_refused():
    b = load(
        '<bsdf type="roughconductor" id="m"><float name="alpha_u" value="0.3"/>'
        '<float name="alpha_v" value="0.3"/></bsdf>'
    ).bsdfs[-1]
    assert b.alpha == 0.3
    with pytest.raises(SceneError, match="anisotropic"):
        load(
            '<bsdf type="roughconductor" id="m"><float name="alpha_u" value="0.1"/>'
            '<float name="alpha_v" value="0.3"/></bsdf>'
        )


def test_shape_silhouette_weight_is_accepted():
    s = load_string(
        '<scene version="3.0.0"><shape type="rectangle">'
        '<float name="silhouette_sampling_weight" value="2"/>'
        '<emitter type="area"/></shape></scene>'
    )
    assert len(s.shapes) == 1


def test_bitmap_storage_parameters_are_accepted_and_to_uv_refused(tmp_path):
    from PIL import Image

    Image.new("RGB", (4, 4), (100, 120, 140)).save(tmp_path / "t.png")

    def scene(extra):
        return (
            f'<scene version="3.0.0"><shape type="rectangle"><bsdf type="diffuse"><texture type="bitmap" '
            f'name="reflectance"><string name="filename" value="t.png"/>{extra}</texture></bsdf>'
            "</shape></scene>"
        )

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        s = load_string(
            scene('<string name="format" value="fp16"/><boolean name="accel" value="false"/>'),
            base_dir=tmp_path,
        )
        assert len(s.textures) == 1
        with pytest.raises(SceneError, match="to_uv"):
            load_string(scene('<transform name="to_uv"><scale x="2" y="2"/></transform>'), base_dir=tmp_path)


@pytest.mark.parametrize("flip", [None, True, False])
def test_ply_flip_tex_coords_like_mitsuba(tmp_path, flip):
    """Mitsuba 3's ply reads flip_tex_coords (default false; obj's default is true)."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    ply = tmp_path / "t.ply"
    ply.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nproperty float u\nproperty float v\nelement face 1\n"
        "property list uchar int vertex_indices\nend_header\n"
        "0 0 0 0.1 0.2\n1 0 0 0.3 0.4\n0 1 0 0.5 0.9\n3 0 1 2\n"
    )
    extra = "" if flip is None else f'<boolean name="flip_tex_coords" value="{str(flip).lower()}"/>'
    text = (
        f'<scene version="3.0.0"><shape type="ply"><string name="filename" value="{ply}"/>{extra}'
        "</shape></scene>"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        ours = load_string(text)
    theirs = np.array(mi.traverse(mi.load_string(text).shapes()[0])["vertex_texcoords"]).reshape(-1, 2)
    np.testing.assert_allclose(ours.uvs, theirs, atol=1e-6)


@pytest.mark.parametrize("kind", ["perspective", "thinlens"])
def test_device_camera_of_a_crop_window_matches_the_reference(ctx, kind):
    """kernels/camera.h's off-axis shift (CameraData.clip.zw) against Camera.generate_ray of the
    crop camera, itself checked against Mitsuba above."""
    from radiosity_cl.render import api

    extra = (
        '<float name="aperture_radius" value="0.2"/><float name="focus_distance" value="6"/>'
        if kind == "thinlens"
        else '<float name="principal_point_offset_y" value="0.07"/>'
    )
    cam = load(sensor(CROP, extra, kind=kind)).camera.for_image()
    assert cam.shift_x != 0 and cam.shift_y != 0
    rng = np.random.default_rng(4)
    film = rng.random((300, 2))
    ap = rng.random((300, 2)) if kind == "thinlens" else None
    o, d, _ = api.camera_rays(ctx, cam, film, ap)
    ro, rd = cam.generate_ray(film[:, 0] * cam.width, film[:, 1] * cam.height, ap)
    assert np.allclose(d, rd, atol=3e-6)
    if ap is None:
        local_z = (rd @ np.asarray(cam.to_world)[:3, :3])[:, 2]
        assert np.allclose(o, ro + rd * (cam.near_clip / local_z)[:, None], atol=3e-6)

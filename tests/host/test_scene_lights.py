"""Loading point, spot, directional, constant and envmap emitters: Mitsuba 3's parameters and
defaults, the recentred frame, the kernel variant they select, and bad inputs (one line, exit 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DATA

from radiosity_cl import cli
from radiosity_cl.errors import SceneError
from radiosity_cl.scene.loader import load_string

GEOM = '<shape type="rectangle"><transform name="to_world"><translate x="100"/></transform></shape>'


def scene_with(emitters: str, base_dir=None):
    return load_string(f'<scene version="3.0.0">{GEOM}{emitters}</scene>', base_dir=base_dir)


def test_point_light_parameters_and_recentring():
    s = scene_with(
        '<emitter type="point"><point name="position" x="101" y="2" z="3"/>'
        '<rgb name="intensity" value="1, 2, 3"/></emitter>'
    )
    (lt,) = s.lights
    assert lt.type == "point" and np.allclose(lt.color, [1, 2, 3])
    # the loader's frame: stored + offset = the file's position
    assert np.allclose(lt.position + s.offset, [101, 2, 3])
    assert "lights" in s.features() and "envmap" not in s.features()


def test_point_light_from_to_world_and_defaults():
    s = scene_with(
        '<emitter type="point"><transform name="to_world"><translate x="100" y="1"/></transform></emitter>'
    )
    (lt,) = s.lights
    assert np.allclose(lt.position + s.offset, [100, 1, 0]) and np.allclose(lt.color, 1)


def test_spot_defaults_and_direction():
    s = scene_with(
        '<emitter type="spot"><transform name="to_world">'
        '<lookat origin="100, 2, 0" target="100, 0, 0" up="0, 0, 1"/></transform></emitter>'
    )
    (lt,) = s.lights
    # Mitsuba's defaults: cutoff_angle 20 degrees, beam_width 3/4 of it
    assert lt.cutoff_angle == 20.0 and lt.beam_width == 15.0
    assert np.allclose(lt.direction, [0, -1, 0])


def test_directional_direction_is_normalised():
    s = scene_with('<emitter type="directional"><vector name="direction" x="0" y="-2" z="0"/></emitter>')
    assert np.allclose(s.lights[0].direction, [0, -1, 0])


def test_envmap_loads_with_rotation():
    s = scene_with(
        f'<emitter type="envmap"><string name="filename" value="{DATA / "render" / "sky_small.exr"}"/>'
        '<float name="scale" value="2"/><transform name="to_world"><rotate y="1" angle="90"/></transform>'
        "</emitter>"
    )
    (lt,) = s.lights
    assert lt.image.shape == (16, 32, 3) and np.allclose(lt.color, 2)
    assert np.allclose(lt.to_local @ np.array([1.0, 0, 0]), [0, 0, 1], atol=1e-9)
    assert {"lights", "envmap"} <= s.features()


def test_many_emitters_select_the_light_tree():
    rects = "".join(
        f'<shape type="rectangle"><transform name="to_world"><translate x="{i * 3}"/></transform>'
        '<emitter type="area"/></shape>'
        for i in range(9)
    )
    s = load_string(f'<scene version="3.0.0">{rects}</scene>')
    assert s.n_finite_emitters() == 18 and "lighttree" in s.features()
    s = load_string(
        f'<scene version="3.0.0">{GEOM}<shape type="rectangle"><emitter type="area"/></shape></scene>'
    )
    assert "lighttree" not in s.features() and "lights" not in s.features()


BAD = [
    (
        '<emitter type="envmap"><string name="filename" value="nope.exr"/></emitter>',
        "file 'nope.exr' not found",
    ),
    ('<emitter type="point"><rgb name="intensity" value="-1, 1, 1"/></emitter>', "must be finite and >= 0"),
    (
        '<emitter type="directional"><float name="irradiance" value="-2"/></emitter>',
        "must be finite and >= 0",
    ),
    ('<emitter type="projector"/>', "unsupported emitter plugin 'projector'"),
    ('<emitter type="spot"><float name="beam_width" value="30"/></emitter>', "must not exceed cutoff_angle"),
    (
        '<emitter type="point"><point name="position" x="0" y="0" z="0"/>'
        '<transform name="to_world"><translate x="1"/></transform></emitter>',
        "either 'position' or 'to_world'",
    ),
    ('<emitter type="point"><float name="radius" value="1"/></emitter>', "unused parameter(s) 'radius'"),
    (
        '<shape type="rectangle"><emitter type="point"/></shape>',
        "a shape's emitter must be 'area', not 'point'",
    ),
    (
        f'<emitter type="envmap"><string name="filename" value="{DATA / "render" / "sky_small.exr"}"/>'
        '<transform name="to_world"><scale value="2"/></transform></emitter>',
        "must be a rotation",
    ),
]


@pytest.mark.parametrize("xml, reason", BAD, ids=[b[1][:30] for b in BAD])
def test_bad_light_is_refused(xml, reason):
    with pytest.raises(SceneError) as e:
        scene_with(xml)
    assert reason in str(e.value), str(e.value)


@pytest.mark.parametrize("xml, reason", BAD[:4], ids=[b[1][:30] for b in BAD[:4]])
def test_bad_light_through_the_cli(tmp_path, capsys, xml, reason):
    f = tmp_path / "bad.xml"
    f.write_text(f'<scene version="3.0.0">\n{GEOM}\n{xml}\n</scene>\n')
    rc = cli.main(["render", str(f), "-o", str(tmp_path / "out.exr")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and reason in lines[0] and "Traceback" not in err, err
    assert not (tmp_path / "out.exr").exists()


def test_spot_cutoff_radians_in_the_record():
    from radiosity_cl.render.lights import STRIDE, light_records

    s = scene_with(
        '<emitter type="spot"><float name="cutoff_angle" value="30"/>'
        '<float name="beam_width" value="10"/></emitter>'
    )
    recs, _, _, powers = light_records(s)
    r = recs[:STRIDE].astype(np.float64)
    assert math.isclose(r[1, 3], math.cos(math.radians(30)), rel_tol=1e-6)
    assert math.isclose(r[2, 3], math.cos(math.radians(10)), rel_tol=1e-6)
    assert math.isclose(r[4, 3], 1 / math.radians(20), rel_tol=1e-6)
    assert powers[0] > 0

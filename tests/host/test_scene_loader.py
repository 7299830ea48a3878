"""Scene loader: every supported plugin and parameter, transforms against hand-computed math,
defaults/overrides/refs/includes, motion, recentring, validation, XML == dict.

Oracles are independent of the loader: corners and normals worked out by hand, closed-form
areas, the sRGB curve written out here, and the same scene written as a dict.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import radiosity_cl
from radiosity_cl.errors import SceneError
from radiosity_cl.scene.loader import SceneWarning, load_dict, load_file, load_string
from tests.conftest import DATA

SCENES = DATA / "scenes"
LIGHT = (
    '<shape type="rectangle" id="light"><emitter type="area"><rgb name="radiance" value="1"/></emitter>'
    '<transform name="to_world"><translate z="10"/></transform></shape>'
)


def xml(body: str, light=True) -> str:
    return f'<scene version="3.0.0">{LIGHT if light else ""}{body}</scene>'


def load(body, light=True, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_string(xml(body, light), base_dir=SCENES, **kw)


def world(scene, shape_index):
    """float64 input-space vertices referenced by a shape's triangles, (T, 3, 3)."""
    s = scene.shapes[shape_index]
    t = scene.triangles[s.first_tri : s.first_tri + s.tri_count]
    return scene.vertices.astype(np.float64)[t] + scene.offset


def winding_normals(tris):
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# {{{ shapes and transforms against hand-computed geometry


def test_rectangle_default_geometry():
    s = load('<shape type="rectangle"/>', light=False)
    tris = world(s, 0)
    assert tris.shape == (2, 3, 3)
    np.testing.assert_allclose(
        np.sort(np.unique(tris.reshape(-1, 3), axis=0), axis=0),
        np.sort(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float), axis=0),
    )
    np.testing.assert_allclose(winding_normals(tris), [[0, 0, 1]] * 2)
    assert s.tri_areas().sum() == pytest.approx(4.0)
    q = s.shapes[0].quads
    assert q.shape == (1, 4)
    corners = s.vertices[q[0]].astype(np.float64) + s.offset
    np.testing.assert_allclose(corners, [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])  # CCW seen from +z


def test_rotated_rectangle_corners_by_hand():
    """scale(2,1,1), then rotate 90 deg about x, then translate z=5: (x,y,0) -> (2x, 0, 5 + y), normal -y."""
    s = load(
        '<shape type="rectangle"><transform name="to_world"><scale x="2"/><rotate x="1" angle="90"/>'
        '<translate z="5"/></transform></shape>'
    )
    i = 1
    q = s.shapes[i].quads[0]
    corners = s.vertices[q].astype(np.float64) + s.offset
    np.testing.assert_allclose(corners, [[-2, 0, 4], [2, 0, 4], [2, 0, 6], [-2, 0, 6]], atol=1e-6)
    np.testing.assert_allclose(winding_normals(world(s, i)), [[0, -1, 0]] * 2, atol=1e-7)
    np.testing.assert_allclose(s.normals[q], [[0, -1, 0]] * 4, atol=1e-7) if s.normals is not None else None
    assert s.tri_areas()[s.shapes[i].first_tri :][:2].sum() == pytest.approx(8.0)


def test_transform_order_is_mitsubas():
    """<translate/><rotate/> is R @ T: the translation is rotated too."""
    a = load(
        '<shape type="cube"><transform name="to_world"><translate x="3"/><rotate z="1" angle="90"/>'
        "</transform></shape>"
    )
    b = load(
        '<shape type="cube"><transform name="to_world"><rotate z="1" angle="90"/><translate x="3"/>'
        "</transform></shape>"
    )
    ca = world(a, 1).reshape(-1, 3).mean(0)
    cb = world(b, 1).reshape(-1, 3).mean(0)
    np.testing.assert_allclose(ca, [0, 3, 0], atol=1e-6)
    np.testing.assert_allclose(cb, [3, 0, 0], atol=1e-6)


@pytest.mark.parametrize(
    "op, point",
    [
        ('<translate value="1, 2, 3"/>', [2, 3, 4]),
        ('<translate x="1" y="2" z="3"/>', [2, 3, 4]),
        ('<translate y="-1"/>', [1, 0, 1]),
        ('<scale value="2"/>', [2, 2, 2]),
        ('<scale value="1 2 3"/>', [1, 2, 3]),
        ('<scale y="-2"/>', [1, -2, 1]),
        ('<rotate value="0,0,1" angle="90"/>', [-1, 1, 1]),
        ('<rotate y="1" angle="90"/>', [1, 1, -1]),
        ('<rotate x="1" angle="180"/>', [1, -1, -1]),
        ('<matrix value="1 0 0 5  0 1 0 0  0 0 1 0  0 0 0 1"/>', [6, 1, 1]),  # row-major
        ('<matrix value="0 -1 0  1 0 0  0 0 1"/>', [-1, 1, 1]),  # 3x3
    ],
)
def test_transform_ops_move_a_known_vertex(op, point):
    """The cube's corner (1, 1, 1) under each operation, computed by hand."""
    s = load(f'<shape type="cube"><transform name="to_world">{op}</transform></shape>', light=False)
    v = s.vertices.astype(np.float64) + s.offset
    d = np.linalg.norm(v - np.array(point, float), axis=1)
    assert d.min() < 1e-5


def test_lookat_matrix_by_hand():
    s = load(
        '<sensor type="perspective"><transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" '
        'up="0, 1, 0"/>'
        "</transform></sensor>"
    )
    m = s.camera.to_world.copy()
    m[:3, 3] += s.offset
    # dir = -z, left = up x dir = (0,1,0) x (0,0,-1) = (-1, 0, 0), up' = dir x left = (0, 1, 0)
    np.testing.assert_allclose(m, [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 5], [0, 0, 0, 1]], atol=1e-12)


def test_cube_is_closed_and_outward():
    s = load(
        '<shape type="cube"><transform name="to_world"><scale value="0.5"/><translate value="1, 2, 3"/>'
        "</transform></shape>"
    )
    tris = world(s, 1)
    assert len(tris) == 12
    assert s.tri_areas()[s.shapes[1].first_tri :].sum() == pytest.approx(6.0)
    c = tris.mean(1)
    n = winding_normals(tris)
    assert np.all(np.einsum("ij,ij->i", n, c - [1, 2, 3]) > 0)
    q = s.shapes[1].quads
    assert q.shape == (6, 4)
    # quad (a, b, c, d) is CCW around the outward normal: its triangles are the shape's triangles
    t = s.triangles[s.shapes[1].first_tri : s.shapes[1].first_tri + 12]
    np.testing.assert_array_equal(t[0::2], q[:, [0, 1, 2]])
    np.testing.assert_array_equal(t[1::2], q[:, [0, 2, 3]])


@pytest.mark.parametrize("kind", ["rectangle", "cube", "disk", "sphere"])
def test_flip_normals_reverses_winding_and_quads(kind):
    a = load(f'<shape type="{kind}"/>', light=False)
    b = load(f'<shape type="{kind}"><boolean name="flip_normals" value="true"/></shape>', light=False)
    np.testing.assert_allclose(winding_normals(world(b, 0)), -winding_normals(world(a, 0)), atol=1e-6)
    if a.normals is not None:
        np.testing.assert_allclose(b.normals, -a.normals, atol=1e-7)
    if a.shapes[0].quads is not None:
        q = b.shapes[0].quads
        np.testing.assert_array_equal(q, a.shapes[0].quads[:, [0, 3, 2, 1]])
        t = b.triangles[b.shapes[0].first_tri : b.shapes[0].first_tri + b.shapes[0].tri_count]
        np.testing.assert_array_equal(t[0::2], q[:, [0, 1, 2]])
        np.testing.assert_array_equal(t[1::2], q[:, [0, 2, 3]])


def test_sphere_center_radius_normals_and_area():
    from radiosity_cl.scene import meshes

    s = load(
        '<shape type="sphere"><point name="center" value="1, 2, 3"/><float name="radius" value="2"/></shape>'
    )
    tris = world(s, 1)
    v = tris.reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(v - [1, 2, 3], axis=1), 2.0, rtol=1e-6)
    c = tris.mean(1)
    assert np.all(np.einsum("ij,ij->i", winding_normals(tris), c - [1, 2, 3]) > 0)  # outward
    # smooth normals: radial
    sh = s.shapes[1]
    nv = s.normals[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64)
    p = s.vertices[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64) + s.offset
    np.testing.assert_allclose(nv, (p - [1, 2, 3]) / 2, atol=1e-6)
    # area of the inscribed polyhedron: below 4 pi r^2 by less than the tessellation's bound
    area = s.tri_areas()[sh.first_tri : sh.first_tri + sh.tri_count].sum()
    exact = 4 * math.pi * 4
    bound = 1 - math.cos(math.pi / meshes.SPHERE_RINGS) + 1 - math.cos(math.pi / meshes.SPHERE_SEGMENTS)
    assert exact * (1 - 2 * bound) < area < exact
    assert sh.tri_count == 2 * meshes.SPHERE_SEGMENTS * (meshes.SPHERE_RINGS - 1)
    assert s.dropped_triangles == 0


def test_disk_geometry():
    from radiosity_cl.scene import meshes

    s = load('<shape type="disk"><transform name="to_world"><scale value="3"/></transform></shape>')
    tris = world(s, 1)
    assert len(tris) == meshes.DISK_SEGMENTS
    np.testing.assert_allclose(winding_normals(tris), [[0, 0, 1]] * len(tris), atol=1e-7)
    n = meshes.DISK_SEGMENTS
    assert s.tri_areas()[2:].sum() == pytest.approx(0.5 * n * 9 * math.sin(2 * math.pi / n))


def test_mirroring_transform_keeps_winding_semantics():
    """A mirror flips the winding's normal (as Mitsuba's geometric normal does): scale z=-1 on a rectangle."""
    s = load(
        '<shape type="rectangle"><transform name="to_world"><scale x="-1"/></transform></shape>', light=False
    )
    np.testing.assert_allclose(winding_normals(world(s, 0)), [[0, 0, -1]] * 2)


# }}}

# {{{ mesh files


def test_obj_relative_indices_quads_uv_normals():
    s = load('<shape type="obj"><string name="filename" value="strip.obj"/></shape>')
    i = 1
    tris = world(s, i)
    assert len(tris) == 5  # two quads as fans + one triangle
    assert s.tri_areas()[s.shapes[i].first_tri :].sum() == pytest.approx(2.5)
    np.testing.assert_allclose(winding_normals(tris), [[0, 0, 1]] * 5)
    # first quad: v1 v2 v5 v6 = (0,0) (1,0) (1,1) (0,1)
    np.testing.assert_allclose(tris[0], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    np.testing.assert_allclose(tris[1], [[0, 0, 0], [1, 1, 0], [0, 1, 0]])
    sh = s.shapes[i]
    uv = s.uvs[sh.first_vertex : sh.first_vertex + sh.vertex_count]
    p = s.vertices[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64) + s.offset
    quad_rows = p[:, 2] == 0
    # vt = (x / 2, y), flipped by flip_tex_coords (Mitsuba's default): v = 1 - y
    np.testing.assert_allclose(
        uv[quad_rows], np.stack([p[quad_rows, 0] / 2, 1 - p[quad_rows, 1]], 1), atol=1e-7
    )
    np.testing.assert_allclose(
        s.normals[sh.first_vertex : sh.first_vertex + sh.vertex_count], [[0, 0, 1]] * sh.vertex_count
    )


def test_obj_flip_tex_coords_false_and_face_normals():
    s = load(
        '<shape type="obj"><string name="filename" value="strip.obj"/><boolean name="flip_tex_coords" '
        'value="false"/>'
        '<boolean name="face_normals" value="true"/></shape>'
    )
    sh = s.shapes[1]
    uv = s.uvs[sh.first_vertex : sh.first_vertex + 6]
    p = s.vertices[sh.first_vertex : sh.first_vertex + 6].astype(np.float64) + s.offset
    np.testing.assert_allclose(uv[:, 1], p[:, 1], atol=1e-7)
    assert s.normals is None or not np.any(s.normals[sh.first_vertex : sh.first_vertex + sh.vertex_count])


def test_obj_without_normals_gets_angle_weighted_normals():
    s = load('<shape type="obj"><string name="filename" value="parts/part.obj"/></shape>')
    sh = s.shapes[1]
    np.testing.assert_allclose(s.normals[sh.first_vertex : sh.first_vertex + 3], [[0, 0, 1]] * 3)


def test_ply_ascii_normals_uv_and_binary():
    s = load(
        '<shape type="ply"><string name="filename" value="square_ascii.ply"/>'
        '<transform name="to_world"><translate z="2"/></transform></shape>'
        '<shape type="ply"><string name="filename" value="tetra_binary.ply"/></shape>'
    )
    sq, te = s.shapes[1], s.shapes[2]
    assert sq.tri_count == 2 and te.tri_count == 4
    assert s.tri_areas()[sq.first_tri : sq.first_tri + 2].sum() == pytest.approx(1.0)
    np.testing.assert_allclose(s.normals[sq.first_vertex : sq.first_vertex + 4], [[0, 0, 1]] * 4)
    p = s.vertices[sq.first_vertex : sq.first_vertex + 4].astype(np.float64) + s.offset
    np.testing.assert_allclose(s.uvs[sq.first_vertex : sq.first_vertex + 4], p[:, :2], atol=1e-7)
    tet = world(s, 2)
    c = tet.mean(1)
    centre = np.array([0.25, 0.25, 0.25])
    assert np.all(np.einsum("ij,ij->i", winding_normals(tet), c - centre) > 0)  # the file is wound outwards
    area = s.tri_areas()[te.first_tri : te.first_tri + 4].sum()
    assert area == pytest.approx(1.5 + math.sqrt(3) / 2)


def test_degenerate_triangles_dropped_and_counted(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 3\n")
    (tmp_path / "s.xml").write_text(xml('<shape type="obj"><string name="filename" value="m.obj"/></shape>'))
    with pytest.warns(SceneWarning, match="dropped 2 zero-area"):
        s = load_file(tmp_path / "s.xml")
    assert s.dropped_triangles == 2
    assert s.shapes[1].tri_count == 1
    assert len(s.triangles) == 3 and len(s.tri_shape) == 3
    assert any("dropped 2" in w for w in s.warnings)


def test_all_triangles_degenerate_is_an_error():
    with pytest.raises(SceneError, match="no triangles left"):
        load(
            '<shape type="rectangle"><transform name="to_world"><scale x="0"/></transform></shape>',
            light=False,
        )


# }}}

# {{{ defaults, overrides, refs, includes


def test_default_and_override():
    body = (
        '<default name="spp" value="16"/><default name="w" value="32"/>'
        '<sensor type="perspective"><sampler type="independent"><integer name="sample_count" value="$spp"/>'
        "</sampler>"
        '<film type="hdrfilm"><integer name="width" value="$w"/><integer name="height" value="$w"/></film>'
        "</sensor>"
    )
    assert load(body).camera.spp == 16
    c = load(body, spp=3, w="8").camera
    assert (c.spp, c.width, c.height) == (3, 8, 8)


def test_define_without_default_and_unused_define():
    body = '<shape type="cube"><boolean name="flip_normals" value="$f"/></shape>'
    assert load(body, f="true").shapes[1].kind == "cube"
    with pytest.raises(SceneError, match=r"unused parameter\(s\).*\$nope=1"):
        load('<shape type="cube"/>', nope=1)
    with pytest.raises(SceneError, match=r"undefined parameter \$f"):
        load(body)


def test_positional_defines_mapping(tmp_path):
    p = tmp_path / "s.xml"
    p.write_text(
        xml(
            '<default name="r" value="0.5"/><shape type="cube"><bsdf type="diffuse"><float '
            'name="reflectance" value="$r"/></bsdf></shape>'
        )
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        assert load_file(p, {"r": "0.25"}).bsdfs[-1].reflectance[0] == pytest.approx(0.25)
        assert radiosity_cl.load_file(p, r=0.125).bsdfs[-1].reflectance[0] == pytest.approx(0.125)


def test_refs_share_one_bsdf():
    s = load(
        '<bsdf type="diffuse" id="w"><rgb name="reflectance" value="0.2, 0.4, 0.6"/></bsdf>'
        '<shape type="cube"><ref id="w"/></shape><shape type="cube"><ref name="bsdf" id="w"/></shape>'
    )
    assert s.shapes[1].bsdf == s.shapes[2].bsdf
    np.testing.assert_allclose(s.bsdfs[s.shapes[1].bsdf].reflectance, [0.2, 0.4, 0.6])
    assert s.bsdfs[s.shapes[1].bsdf].id == "w"
    # the light got the shared default diffuse 0.5
    np.testing.assert_allclose(s.bsdfs[s.shapes[0].bsdf].reflectance, 0.5)


@pytest.mark.parametrize(
    "body, match",
    [
        ('<shape type="cube"><ref id="nope"/></shape>', "unknown id 'nope'"),
        ('<bsdf type="diffuse" id="a"/><bsdf type="diffuse" id="a"/>', "duplicate"),
        ('<shape type="cube" id="c"/><shape type="cube"><ref id="c"/></shape>', "nested shape object"),
        ('<shape type="cube"><bsdf type="diffuse"/><bsdf type="diffuse"/></shape>', "only one BSDF"),
        ('<bsdf type="obj"/>', "'obj' is a shape plugin, not a bsdf"),
        ('<emitter type="projector"/>', "unsupported emitter plugin 'projector'"),
        ('<emitter type="area"/>', "must be nested"),
        ('<float name="x" value="1"/>', "cannot appear directly inside <scene>"),
        ('<path value="no_such_folder"/>', "<path> folder 'no_such_folder' not found"),
        (
            '<shape type="cube"><transform name="to_world"><skew value="1"/></transform></shape>',
            "unknown transform operation",
        ),
        ('<shape type="cube"><boolean name="flip_normals" value="1"/></shape>', 'must be "true" or "false"'),
        ('<shape type="cube"><integer name="flip_normals" value="1"/></shape>', "must be a boolean"),
        ('<shape type="cube" foo="1"/>', "unexpected attribute"),
        ('<shape type="cube"><emitter type="area"/><emitter type="area"/></shape>', "only one emitter"),
        (
            '<bsdf type="twosided"><bsdf type="diffuse"/><bsdf type="diffuse"/></bsdf>',
            "exactly one nested BSDF",
        ),
        (
            '<bsdf type="twosided"><bsdf type="twosided"><bsdf type="diffuse"/></bsdf></bsdf>',
            "cannot wrap another twosided",
        ),
        ('<shape type="sphere"><float name="radius" value="-1"/></shape>', "'radius' must be > 0"),
        (
            '<shape type="rectangle"><transform name="to_world"><rotate angle="30"/></transform></shape>',
            "non-zero vector",
        ),
        ('<integrator type="volpathmis"/>', "unsupported integrator plugin 'volpathmis'"),
        ('<integrator type="path"/><integrator type="path"/>', "only one integrator"),
        ('<integrator type="path"><integer name="max_dept" value="1"/></integrator>', "unused parameter"),
        ('<sensor type="perspective"/><sensor type="perspective"/>', "only one sensor"),
    ],
)
def test_structural_errors(body, match):
    with pytest.raises(SceneError, match=match) as info:
        load(body)
    assert "<string>" in str(info.value)


def test_error_names_line_and_plugin():
    text = xml(
        '\n\n<bsdf type="plastic">\n<float name="int_ior" value="1.5"/>\n<float name="bogus" value="1"/>\n'
        "</bsdf>"
    )
    with pytest.raises(SceneError) as info:
        load_string(text)
    e = info.value
    assert e.line == 5 and e.element == 'bsdf type="plastic"' and "'bogus'" in e.reason


def test_include_relative_paths_and_defaults():
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneWarning)
        s = load_file(SCENES / "include_main.xml")
    assert [sh.id for sh in s.shapes] == ["part_mesh", "light"]
    # the including file's <default> comes first and wins over the included file's
    np.testing.assert_allclose(s.bsdfs[s.shapes[0].bsdf].reflectance, 0.5)
    assert s.shapes[0].bsdf == s.shapes[1].bsdf
    np.testing.assert_allclose(s.shapes[1].emission, [2, 3, 4])
    s2 = load_file(SCENES / "include_main.xml", albedo=0.1)
    np.testing.assert_allclose(s2.bsdfs[0].reflectance, 0.1, rtol=1e-6)
    assert s.path == SCENES / "include_main.xml"


def test_include_missing():
    with pytest.raises(SceneError, match="included file 'nope.xml' not found"):
        load('<include filename="nope.xml"/>')


# }}}

# {{{ materials


def test_bsdf_types_and_defaults():
    s = load("""
      <bsdf type="diffuse" id="d"/>
      <bsdf type="plastic" id="p"/>
      <bsdf type="roughplastic" id="rp"/>
      <bsdf type="conductor" id="c"/>
      <bsdf type="roughconductor" id="rc"/>
      <bsdf type="dielectric" id="g"/>
      <bsdf type="thindielectric" id="tg"/>
      <bsdf type="twosided" id="ts"><bsdf type="diffuse"><rgb name="reflectance" value="0.1, 0.2, 0.3"/>\
</bsdf></bsdf>""")
    b = {x.id: x for x in s.bsdfs if x.id}
    assert b["d"].type == "diffuse" and np.allclose(b["d"].reflectance, 0.5) and not b["d"].twosided
    assert b["p"].int_ior == pytest.approx(1.49) and b["p"].ext_ior == pytest.approx(1.000277)
    assert (
        np.allclose(b["p"].reflectance, 0.5)
        and np.allclose(b["p"].specular_reflectance, 1)
        and not b["p"].nonlinear
    )
    assert b["rp"].alpha == pytest.approx(0.1) and b["rp"].distribution == "beckmann"
    assert np.allclose(b["c"].eta, 0) and np.allclose(b["c"].k, 1)
    assert b["rc"].alpha == pytest.approx(0.1)
    assert b["g"].int_ior == pytest.approx(1.5046) and b["tg"].type == "thindielectric"
    assert (
        b["ts"].type == "diffuse" and b["ts"].twosided and np.allclose(b["ts"].reflectance, [0.1, 0.2, 0.3])
    )
    for k in ("c", "rc", "g", "tg"):
        assert np.all(b[k].diffuse_albedo() == 0)
    assert s.features() >= {"glossy", "specular"}


def test_bsdf_parameters():
    s = load("""
      <bsdf type="plastic" id="p"><rgb name="diffuse_reflectance" value="0.1, 0.2, 0.3"/>
        <rgb name="specular_reflectance" value="0.9"/><float name="int_ior" value="1.6"/>
        <string name="ext_ior" value="water"/><boolean name="nonlinear" value="true"/></bsdf>
      <bsdf type="roughplastic" id="rp"><float name="alpha" value="0.3"/>\
<string name="distribution" value="ggx"/>
        <boolean name="sample_visible" value="false"/><string name="int_ior" value="bk7"/></bsdf>
      <bsdf type="conductor" id="c"><rgb name="eta" value="0.2, 0.9, 1.1"/>\
<rgb name="k" value="3.9, 2.4, 2.1"/>
        <rgb name="specular_reflectance" value="0.8"/></bsdf>
      <bsdf type="conductor" id="au"><string name="material" value="Au"/></bsdf>
      <bsdf type="roughconductor" id="rc"><float name="alpha" value="0.05"/>\
<string name="distribution" value="ggx"/>
        <string name="material" value="Cu"/></bsdf>
      <bsdf type="dielectric" id="g"><float name="int_ior" value="1.33"/><float name="ext_ior" value="1.0"/>
        <rgb name="specular_reflectance" value="0.5"/><rgb name="specular_transmittance" value="0.25"/></bsdf>
      <bsdf type="thindielectric" id="tg"><string name="int_ior" value="diamond"/></bsdf>
      <bsdf type="diffuse" id="f"><float name="reflectance" value="0.3"/></bsdf>
      <bsdf type="diffuse" id="sp"><spectrum name="reflectance" value="0.4"/></bsdf>""")
    b = {x.id: x for x in s.bsdfs if x.id}
    assert np.allclose(b["p"].reflectance, [0.1, 0.2, 0.3]) and np.allclose(b["p"].specular_reflectance, 0.9)
    assert (
        b["p"].int_ior == pytest.approx(1.6) and b["p"].ext_ior == pytest.approx(1.333) and b["p"].nonlinear
    )
    assert (
        b["rp"].alpha == pytest.approx(0.3)
        and b["rp"].distribution == "ggx"
        and b["rp"].int_ior == pytest.approx(1.5046)
    )
    assert np.allclose(b["c"].eta, [0.2, 0.9, 1.1]) and np.allclose(b["c"].k, [3.9, 2.4, 2.1])
    assert np.allclose(b["c"].specular_reflectance, 0.8)
    assert np.allclose(b["au"].eta, [0.143036, 0.375307, 1.44205], rtol=1e-5)
    assert b["rc"].alpha == pytest.approx(0.05) and b["rc"].distribution == "ggx"
    assert b["g"].int_ior == pytest.approx(1.33) and b["g"].ext_ior == pytest.approx(1.0)
    assert np.allclose(b["g"].specular_transmittance, 0.25) and np.allclose(b["g"].specular_reflectance, 0.5)
    assert b["tg"].int_ior == pytest.approx(2.419)
    assert np.allclose(b["f"].reflectance, 0.3) and np.allclose(b["sp"].reflectance, 0.4)


@pytest.mark.parametrize(
    "body, match",
    [
        ('<bsdf type="diffuse"><rgb name="reflectance" value="1"/></bsdf>', r"\[0, 1\)"),
        ('<bsdf type="diffuse"><rgb name="reflectance" value="0.5, -0.1, 0.5"/></bsdf>', r"\[0, 1\)"),
        ('<bsdf type="plastic"><rgb name="diffuse_reflectance" value="1.5"/></bsdf>', r"\[0, 1\)"),
        ('<bsdf type="diffuse"><float name="reflectance" value="nan"/></bsdf>', "non-finite"),
        ('<bsdf type="diffuse"><rgb name="reflectance" value="0.1, 0.2"/></bsdf>', "expected 1 or 3 numbers"),
        ('<bsdf type="conductor"><rgb name="specular_reflectance" value="1.2"/></bsdf>', r"\[0, 1\]"),
        (
            '<bsdf type="conductor"><string name="material" value="Au"/><rgb name="eta" value="1"/></bsdf>',
            "not both",
        ),
        ('<bsdf type="conductor"><string name="material" value="Unobtainium"/></bsdf>', "not in the table"),
        ('<bsdf type="conductor"><rgb name="k" value="-1"/></bsdf>', ">= 0"),
        ('<bsdf type="dielectric"><string name="int_ior" value="unobtainium"/></bsdf>', "unknown named IOR"),
        ('<bsdf type="dielectric"><float name="int_ior" value="-1"/></bsdf>', "must be > 0"),
        ('<bsdf type="roughplastic"><string name="distribution" value="phong"/></bsdf>', "beckmann, ggx"),
        (
            '<bsdf type="roughconductor"><float name="alpha_u" value="0.1"/></bsdf>',
            "missing required parameter 'alpha_v'",
        ),
        ('<bsdf type="roughplastic"><float name="alpha" value="0"/></bsdf>', "'alpha' must be > 0"),
        ('<bsdf type="diffuse"><spectrum name="reflectance" value="400:0.1"/></bsdf>', "two wavelengths"),
        ('<bsdf type="principled"/>', "unsupported bsdf plugin 'principled'"),
        (
            '<shape type="cube"><emitter type="area"><rgb name="radiance" value="inf"/></emitter></shape>',
            "non-finite",
        ),
        (
            '<shape type="cube"><emitter type="area"><float name="power" value="1"/></emitter></shape>',
            "unused parameter",
        ),
    ],
)
def test_material_errors(body, match):
    with pytest.raises(SceneError, match=match):
        load(body)


def _srgb(c):
    c = np.asarray(c, np.float64) / 255
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_bitmap_texture_png_srgb_and_mean():
    from PIL import Image

    s = load(
        '<shape type="cube"><bsdf type="diffuse"><texture type="bitmap" name="reflectance">'
        '<string name="filename" value="checker.png"/><string name="filter_type" value="nearest"/>'
        '<string name="wrap_mode" value="clamp"/></texture></bsdf></shape>'
    )
    b = s.bsdfs[s.shapes[1].bsdf]
    assert b.texture == 0 and len(s.textures) == 1
    t = s.textures[0]
    raw = np.asarray(Image.open(SCENES / "checker.png").convert("RGB"))
    np.testing.assert_allclose(t.image, _srgb(raw), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(t.mean, _srgb(raw).reshape(-1, 3).mean(0), rtol=1e-6)
    assert (t.filter_type, t.wrap_mode) == ("nearest", "clamp")
    np.testing.assert_allclose(b.diffuse_albedo(s.textures), t.mean)
    assert "textures" in s.features()


def test_bitmap_raw_exr_and_refs():
    s = load(
        '<texture type="bitmap" id="t"><string name="filename" value="checker.png"/><boolean name="raw" '
        'value="true"/></texture>'
        '<texture type="bitmap" id="e"><string name="filename" value="linear.exr"/></texture>'
        '<shape type="cube"><bsdf type="plastic"><ref name="diffuse_reflectance" id="t"/></bsdf></shape>'
        '<shape type="cube"><bsdf type="diffuse"><ref name="reflectance" id="e"/></bsdf></shape>'
        '<shape type="cube"><bsdf type="diffuse"><ref name="reflectance" id="e"/></bsdf></shape>'
    )
    assert len(s.textures) == 2
    from PIL import Image

    raw = np.asarray(Image.open(SCENES / "checker.png").convert("RGB")) / 255.0
    np.testing.assert_allclose(s.textures[0].image, raw, rtol=1e-6)
    np.testing.assert_allclose(s.textures[1].image[0, 1], [0.4, 0.5, 0.6], rtol=1e-6)
    assert s.bsdfs[s.shapes[2].bsdf].texture == s.bsdfs[s.shapes[3].bsdf].texture == 1
    assert s.bsdfs[s.shapes[1].bsdf].texture == 0 and s.bsdfs[s.shapes[1].bsdf].type == "plastic"


@pytest.mark.parametrize(
    "body, match",
    [
        (
            '<bsdf type="conductor"><texture type="bitmap" name="specular_reflectance"><string '
            'name="filename" value="checker.png"/></texture></bsdf>',
            "cannot be a texture",
        ),
        (
            '<bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" '
            'value="nope.png"/></texture></bsdf>',
            "'nope.png' not found",
        ),
        (
            '<bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" '
            'value="checker.png"/>'
            '<string name="wrap_mode" value="wrap"/></texture></bsdf>',
            "repeat, mirror, clamp",
        ),
        (
            '<bsdf type="diffuse"><texture type="checkerboard" name="reflectance"/></bsdf>',
            "unsupported texture plugin",
        ),
        (
            '<shape type="cube"><emitter type="area"><texture type="bitmap" name="radiance"><string '
            'name="filename" value="checker.png"/>'
            "</texture></emitter></shape>",
            "cannot be a texture",
        ),
    ],
)
def test_texture_errors(body, match):
    with pytest.raises(SceneError, match=match):
        load(body)


def test_white_texture_is_refused(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((2, 2, 3), 255, np.uint8)).save(tmp_path / "white.png")
    with pytest.raises(SceneError, match="mean reflectance"):
        load_string(
            xml(
                '<bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" '
                'value="white.png"/>'
                "</texture></bsdf>"
            ),
            base_dir=tmp_path,
        )


def test_emitters():
    s = load(
        '<shape type="cube"><emitter type="area"><float name="radiance" value="3"/></emitter></shape>'
        '<shape type="cube"><emitter type="area"><spectrum name="radiance" value="2"/></emitter></shape>'
        '<shape type="cube"><emitter type="area"/></shape>'
        '<shape type="cube"><emitter type="area"><rgb name="radiance" value="0"/></emitter></shape>'
    )
    np.testing.assert_allclose([sh.emission for sh in s.shapes[1:]], [[3] * 3, [2] * 3, [1] * 3, [0] * 3])
    assert s.emitter_shapes == [0, 1, 2, 3]
    em = s.tri_emission()
    assert em.shape == (len(s.triangles), 3)


# }}}

# {{{ sensor, film, sampler, integrator


def test_perspective_sensor_parameters():
    s = load("""<sensor type="perspective"><float name="fov" value="30"/><string name="fov_axis" value="y"/>
        <float name="near_clip" value="0.5"/><float name="far_clip" value="500"/>
        <float name="shutter_open" value="0.25"/><float name="shutter_open_time" value="0.5"/>
        <transform name="to_world"><translate value="1, 2, 3"/></transform>
        <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="20"/>
          <string name="pixel_format" value="rgba"/><string name="component_format" value="float32"/>
          <rfilter type="tent"><float name="radius" value="1.5"/></rfilter></film>
        <sampler type="stratified"><integer name="sample_count" value="16"/><integer name="seed" value="7"/>
          <boolean name="jitter" value="false"/></sampler></sensor>""")
    c = s.camera
    assert (c.kind, c.fov, c.fov_axis, c.near_clip, c.far_clip) == ("perspective", 30, "y", 0.5, 500)
    assert (c.shutter_open, c.shutter_close) == (0.25, 0.75)
    assert (c.width, c.height, c.rfilter, c.rfilter_radius) == (40, 20, "tent", 1.5)
    assert (c.sampler, c.spp, c.seed, c.jitter) == ("stratified", 16, 7, False)
    np.testing.assert_allclose(c.to_world[:3, 3] + s.offset, [1, 2, 3])
    assert c.fov_x_degrees() == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(15)) * 2)))


def test_sensor_defaults_match_mitsuba():
    c = load('<sensor type="perspective"/>').camera
    assert (c.width, c.height, c.rfilter, c.rfilter_stddev, c.rfilter_radius) == (
        768,
        576,
        "gaussian",
        0.5,
        2.0,
    )
    assert (c.sampler, c.spp, c.near_clip, c.far_clip) == ("independent", 4, 1e-2, 1e4)
    # no fov: Mitsuba's 50mm focal length on a 36 x 24 mm frame, along the diagonal -> 38.1848 deg at 4:3
    assert c.fov_x_degrees() == pytest.approx(38.18484, abs=1e-4)
    assert load('<shape type="cube"/>').camera is None


def test_thinlens_and_filters():
    s = load(
        '<sensor type="thinlens"><float name="aperture_radius" value="0.1"/><float name="focus_distance" '
        'value="4"/>'
        '<film type="hdrfilm"><rfilter type="box"/></film></sensor>'
    )
    c = s.camera
    assert (c.kind, c.aperture_radius, c.focus_distance, c.rfilter, c.rfilter_radius) == (
        "thinlens",
        0.1,
        4,
        "box",
        0.5,
    )
    assert "thinlens" in s.features()
    c = load(
        '<sensor type="perspective"><film type="hdrfilm"><rfilter type="gaussian"><float name="stddev" '
        'value="0.25"/>'
        "</rfilter></film></sensor>"
    ).camera
    assert (c.rfilter_stddev, c.rfilter_radius) == (0.25, 1.0)
    c = load('<sensor type="perspective"><string name="focal_length" value="35mm"/></sensor>').camera
    assert c.fov_axis == "diagonal"


def test_stratified_rounds_up_to_a_square():
    with pytest.warns(SceneWarning, match="rounded up to 9"):
        c = load_string(
            xml(
                '<sensor type="perspective"><sampler type="stratified"><integer name="sample_count" '
                'value="5"/>'
                "</sampler></sensor>"
            )
        ).camera
    assert c.spp == 9


@pytest.mark.parametrize(
    "body, match",
    [
        (
            '<sensor type="thinlens"><float name="focus_distance" value="1"/></sensor>',
            "missing required parameter 'aperture_radius'",
        ),
        ('<sensor type="perspective"><float name="aperture_radius" value="1"/></sensor>', "unused parameter"),
        (
            '<sensor type="perspective"><transform name="to_world"><scale value="2"/></transform></sensor>',
            "scale factors",
        ),
        ('<sensor type="perspective"><float name="fov" value="190"/></sensor>', "below 180"),
        (
            '<sensor type="perspective"><float name="far_clip" value="0.001"/></sensor>',
            "must exceed near_clip",
        ),
        (
            '<sensor type="perspective"><film type="hdrfilm"><integer name="height" value="0"/></film>'
            "</sensor>",
            "'height' must be >= 1",
        ),
        (
            '<sensor type="perspective"><film type="hdrfilm"><integer name="width" value="100000"/></film>'
            "</sensor>",
            "<= 32768",
        ),
        (
            '<sensor type="perspective"><film type="hdrfilm"><float name="width" value="10"/></film>'
            "</sensor>",
            "must be an integer",
        ),
        (
            '<sensor type="perspective"><film type="hdrfilm"><rfilter type="box"><float name="radius" '
            'value="1"/></rfilter></film></sensor>',
            "unused parameter",
        ),
        (
            '<sensor type="perspective"><film type="hdrfilm"><rfilter type="lanczos"/></film></sensor>',
            "unsupported rfilter",
        ),
        ('<sensor type="perspective"><film type="specfilm"/></sensor>', "unsupported film"),
        (
            '<sensor type="perspective"><sampler type="independent"><integer name="sample_count" value="0"/>'
            "</sampler></sensor>",
            ">= 1",
        ),
        ('<sensor type="perspective"><sampler type="sobol"/></sensor>', "unsupported sampler"),
        ('<sensor type="orthographic"/>', "unsupported sensor"),
        ('<sensor type="perspective"><float name="shutter_open_time" value="-1"/></sensor>', ">= 0"),
    ],
)
def test_sensor_errors(body, match):
    with pytest.raises(SceneError, match=match):
        load(body)


def test_integrators_are_recorded():
    s = load(
        '<integrator type="path"><integer name="max_depth" value="8"/><integer name="rr_depth" value="3"/>'
        '<boolean name="hide_emitters" value="true"/></integrator>'
    )
    assert s.integrator == {"type": "path", "max_depth": 8, "rr_depth": 3, "hide_emitters": True}
    s = load(
        '<integrator type="direct"><integer name="emitter_samples" value="4"/><integer name="bsdf_samples" '
        'value="2"/></integrator>'
    )
    assert s.integrator == {"type": "direct", "emitter_samples": 4, "bsdf_samples": 2, "hide_emitters": False}
    assert load('<integrator type="path"/>').integrator["max_depth"] == -1
    assert load("").integrator is None


# }}}

# {{{ motion, recentring, camera rays


def test_motion_blur_extension():
    s = load(
        '<shape type="cube" id="m"><transform name="to_world"><translate x="1"/></transform>'
        '<transform name="to_world_close"><translate x="3"/></transform></shape>'
        '<sensor type="perspective"><float name="shutter_open_time" value="1"/></sensor>'
    )
    light, cube = s.shapes
    assert cube.moving and not light.moving
    assert s.vertices_close is not None and s.vertices_close.shape == s.vertices.shape
    lv = slice(light.first_vertex, light.first_vertex + light.vertex_count)
    cv = slice(cube.first_vertex, cube.first_vertex + cube.vertex_count)
    np.testing.assert_array_equal(s.vertices_close[lv], s.vertices[lv])
    np.testing.assert_allclose(s.vertices_close[cv] - s.vertices[cv], [[2, 0, 0]] * 24, atol=1e-6)
    assert "motion" in s.features()
    assert s.camera.shutter_close == 1.0
    assert load('<shape type="cube"/>').vertices_close is None


def test_recentring_far_from_origin():
    s = load(
        '<shape type="cube"><transform name="to_world"><translate value="100000, -50000, 25000"/></transform>'
        "</shape>"
        '<sensor type="perspective"><transform name="to_world"><lookat origin="100000, -50000, 25010" '
        'target="100000, -50000, 25000" up="0, 1, 0"/>'
        "</transform></sensor>",
        light=False,
    )
    lo, hi = s.bounds()
    np.testing.assert_allclose(s.offset, [100000, -50000, 25000])
    assert s.offset.dtype == np.float64
    np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-6)
    np.testing.assert_allclose(hi - lo, 2, rtol=1e-6)
    np.testing.assert_allclose(s.camera.to_world[:3, 3], [0, 0, 10])
    assert s.vertices.dtype == np.float32 and s.triangles.dtype == np.int32 and s.tri_shape.dtype == np.int32


def test_generate_ray_by_hand():
    s = load(
        '<sensor type="perspective"><float name="fov" value="90"/>'
        '<transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>'
        '<film type="hdrfilm"><integer name="width" value="200"/><integer name="height" value="100"/></film>'
        "</sensor>"
    )
    c = s.camera
    o, d = c.generate_ray(100, 50)
    np.testing.assert_allclose(o + s.offset, [0, 0, 5], atol=1e-12)
    np.testing.assert_allclose(d, [0, 0, -1], atol=1e-12)
    # left edge, middle row: fov 90 -> x/z = 1 at the edge; image left is world -x when looking down -z
    # with +y up
    o, d = c.generate_ray(0, 50)
    np.testing.assert_allclose(d, np.array([-1, 0, -1]) / math.sqrt(2), atol=1e-12)
    # top edge: tan(fov_y / 2) = 0.5 for a 2:1 film
    o, d = c.generate_ray(100, 0)
    np.testing.assert_allclose(d, np.array([0, 0.5, -1]) / math.sqrt(1.25), atol=1e-12)
    # arrays broadcast
    o, d = c.generate_ray(np.array([0.5, 1.5]), np.array([[0.5], [2.5]]))
    assert o.shape == d.shape == (2, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1)


def test_project_known_point_with_generate_ray():
    """A point on the optical axis's right appears right of the image centre."""
    s = load(
        '<sensor type="perspective"><float name="fov" value="60"/>'
        '<transform name="to_world"><lookat origin="0, 0, 0" target="0, 0, -1" up="0, 1, 0"/></transform>'
        '<film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="64"/></film>'
        "</sensor>"
    )
    c = s.camera
    target = np.array([1.0, 0.5, -4.0]) - s.offset  # right and up of the axis
    px, py = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)
    o, d = c.generate_ray(px, py)
    v = target - o
    cosang = np.einsum("...i,...i->...", d, v / np.linalg.norm(v, axis=-1, keepdims=True))
    j, i = np.unravel_index(np.argmax(cosang), cosang.shape)
    assert i > 32 and j < 32
    t = math.tan(math.radians(30))
    assert i + 0.5 == pytest.approx(32 * (1 + 1 / 4 / t), abs=1)
    assert j + 0.5 == pytest.approx(32 * (1 - 0.5 / 4 / t), abs=1)


# }}}

# {{{ XML == dict


def _scene_dict():
    from radiosity_cl.scene import transforms as tf

    return {
        "type": "scene",
        "white": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.6, 0.5]}},
        "floor": {
            "type": "rectangle",
            "to_world": tf.rotate([1, 0, 0], -90) @ tf.scale([3, 3, 1]),
            "bsdf": {"type": "ref", "id": "white"},
        },
        "ball": {
            "type": "sphere",
            "center": [0, 1, 0],
            "radius": 0.5,
            "bsdf": {
                "type": "twosided",
                "inner": {
                    "type": "roughplastic",
                    "alpha": 0.2,
                    "diffuse_reflectance": {"type": "bitmap", "filename": "checker.png"},
                },
            },
        },
        "mesh": {
            "type": "obj",
            "filename": "strip.obj",
            "to_world": np.eye(4).tolist(),
            "to_world_close": tf.translate([0, 0.5, 0]),
            "bsdf": {"type": "ref", "id": "white"},
        },
        "lamp": {
            "type": "cube",
            "to_world": tf.translate([0, 3, 0]) @ tf.scale(0.2),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [5, 5, 4]}},
        },
        "cam": {
            "type": "thinlens",
            "fov": 45.0,
            "aperture_radius": 0.05,
            "focus_distance": 5.0,
            "to_world": tf.look_at([0, 1, 6], [0, 1, 0], [0, 1, 0]),
            "shutter_open_time": 1.0,
            "film": {"type": "hdrfilm", "width": 64, "height": 48, "rfilter": {"type": "tent"}},
            "sampler": {"type": "stratified", "sample_count": 16},
        },
        "integrator": {"type": "path", "max_depth": 5},
    }


_SCENE_XML = """<scene version="3.0.0">
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.7, 0.6, 0.5"/></bsdf>
  <shape type="rectangle" id="floor"><transform name="to_world"><scale x="3" y="3"/>\
<rotate x="1" angle="-90"/></transform><ref id="white"/></shape>
  <shape type="sphere" id="ball"><point name="center" value="0, 1, 0"/><float name="radius" value="0.5"/>
    <bsdf type="twosided"><bsdf type="roughplastic"><float name="alpha" value="0.2"/>
      <texture type="bitmap" name="diffuse_reflectance"><string name="filename" value="checker.png"/>\
</texture></bsdf></bsdf></shape>
  <shape type="obj" id="mesh"><string name="filename" value="strip.obj"/><ref id="white"/>
    <transform name="to_world_close"><translate y="0.5"/></transform></shape>
  <shape type="cube" id="lamp"><transform name="to_world"><scale value="0.2"/><translate y="3"/></transform>
    <emitter type="area"><rgb name="radiance" value="5, 5, 4"/></emitter></shape>
  <sensor type="thinlens"><float name="fov" value="45"/><float name="aperture_radius" value="0.05"/>\
<float name="focus_distance" value="5"/>
    <float name="shutter_open_time" value="1"/>
    <transform name="to_world"><lookat origin="0, 1, 6" target="0, 1, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>\
<rfilter type="tent"/></film>
    <sampler type="stratified"><integer name="sample_count" value="16"/></sampler></sensor>
  <integrator type="path"><integer name="max_depth" value="5"/></integrator>
</scene>"""


def test_xml_and_dict_give_the_same_scene():
    a = load_string(_SCENE_XML, base_dir=SCENES)
    b = load_dict(_scene_dict(), base_dir=SCENES)
    for f in ("vertices", "triangles", "tri_shape", "normals", "uvs", "vertices_close", "offset"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.content_hash() == b.content_hash()
    assert [(s.id, s.kind, s.bsdf, s.first_tri, s.tri_count, s.moving) for s in a.shapes] == [
        (s.id, s.kind, s.bsdf, s.first_tri, s.tri_count, s.moving) for s in b.shapes
    ]
    for s, t in zip(a.shapes, b.shapes):
        np.testing.assert_array_equal(s.emission, t.emission)
        assert (s.quads is None) == (t.quads is None)
        if s.quads is not None:
            np.testing.assert_array_equal(s.quads, t.quads)
    assert len(a.bsdfs) == len(b.bsdfs)
    for x, y in zip(a.bsdfs, b.bsdfs):
        assert repr(x) == repr(y)
    ca, cb = a.camera, b.camera
    assert repr(ca) == repr(cb)
    assert a.integrator == b.integrator
    assert len(a.textures) == len(b.textures) == 1
    np.testing.assert_array_equal(a.textures[0].image, b.textures[0].image)


def test_dict_accepts_mitsuba_transform_objects():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    T = mi.ScalarTransform4f
    d = {
        "type": "scene",
        "c": {
            "type": "cube",
            "to_world": T().translate([1, 2, 3]).scale(0.5),
            "emitter": {"type": "area", "radiance": 1.0},
        },
    }
    s = load_dict(d)
    np.testing.assert_allclose(s.offset, [1, 2, 3])
    np.testing.assert_allclose(s.bounds()[1], 0.5, rtol=1e-6)


@pytest.mark.parametrize(
    "d, match",
    [
        ({"type": "shape"}, "'type': 'scene'"),
        ({"type": "scene", "x": 3}, "not a plugin object"),
        ({"type": "scene", "c": {"type": "cube", "flip_normals": 1}}, "must be a boolean"),
        ({"type": "scene", "c": {"type": "cube", "to_world": [[1, 2], [3, 4]]}}, "16 \\(or 9\\) numbers"),
        (
            {
                "type": "scene",
                "c": {
                    "type": "cube",
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [2, 0, 0]}},
                },
            },
            r"\[0, 1\)",
        ),
        ({"type": "scene", "c": {"type": "cube", "bsdf": {"type": "ref", "id": "x"}}}, "unknown id 'x'"),
        ({"type": "scene", "c": {"type": "cube", "extra": 1}}, "unused parameter"),
    ],
)
def test_dict_errors(d, match):
    with pytest.raises(SceneError, match=match) as info:
        load_dict(d)
    assert "<dict>" in str(info.value)


# }}}


def test_relative_and_absolute_obj_indices_agree():
    a = load('<shape type="obj"><string name="filename" value="strip.obj"/></shape>')
    b = load('<shape type="obj"><string name="filename" value="strip_abs.obj"/></shape>')
    for f in ("vertices", "triangles", "normals", "uvs"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_file_names_fall_back_to_the_included_files_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "sub" / "part.xml").write_text(
        xml('<shape type="obj"><string name="filename" value="m.obj"/></shape>', light=False)
    )
    (tmp_path / "main.xml").write_text(xml('<include filename="sub/part.xml"/>'))
    s = load_file(tmp_path / "main.xml")
    assert s.shapes[1].tri_count == 1
    # the main scene's folder comes first (Mitsuba's rule)
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 2 0 0\nv 0 2 0\nf 1 2 3\n")
    s = load_file(tmp_path / "main.xml")
    assert s.tri_areas()[-1] == pytest.approx(2.0)


@pytest.mark.parametrize(
    "text, expect",
    [
        (
            "v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 0\nv 3 0 0\nv 3 1 0\nf 1 2 3 4\nf 2 5 6 3\n",
            [[0, 1, 2, 3], [1, 4, 5, 2]],
        ),
        (
            "v 0 0 0\nv 2 0 0\nv 2.5 1 0\nv 0 1 0\nf 1 2 3 4\n",
            [[0, 1, 2, 3]],
        ),  # planar, convex, not a parallelogram
        ("v 0 0 0\nv 2 0 0\nv 2.5 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n", None),  # two triangles stay triangles
        ("v 0 0 0\nv 2 0 0\nv 2 1 0.5\nv 0 1 0\nf 1 2 3 4\n", None),  # not planar
        ("v 0 0 0\nv 2 0 0\nv 0.5 0.5 0\nv 0 2 0\nf 1 2 3 4\n", None),  # not convex
        ("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n", None),  # not a fan pair
        ("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 0\nv 3 0 0\nf 1 2 3 4\nf 2 5 3\n", None),  # mixed
    ],
)
def test_obj_quads_are_recovered_when_exact(tmp_path, text, expect):
    (tmp_path / "m.obj").write_text(text)
    s = load_string(
        xml('<shape type="obj"><string name="filename" value="m.obj"/></shape>'), base_dir=tmp_path
    )
    sh = s.shapes[1]
    if expect is None:
        assert sh.quads is None
        return
    np.testing.assert_array_equal(sh.quads, np.array(expect) + sh.first_vertex)
    t = s.triangles[sh.first_tri : sh.first_tri + sh.tri_count]
    np.testing.assert_array_equal(t[0::2], sh.quads[:, [0, 1, 2]])
    np.testing.assert_array_equal(t[1::2], sh.quads[:, [0, 2, 3]])
    f = load_string(
        xml(
            '<shape type="obj"><string name="filename" value="m.obj"/><boolean name="flip_normals" '
            'value="true"/>'
            "</shape>"
        ),
        base_dir=tmp_path,
    ).shapes[1]
    np.testing.assert_array_equal(f.quads, sh.quads[:, [0, 3, 2, 1]])


_PLY_HDR = (
    "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
)
_PLY_V = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)])


@pytest.mark.parametrize(
    "body, match",
    [
        (_PLY_HDR + _PLY_V + "3 0 1 2\n", "header claims 2 faces but 1 were read"),
        (_PLY_HDR + "0 0 0\n1 0 0\n", "truncated PLY"),
        (_PLY_HDR + _PLY_V + "3 0 1 2\n3 0 -1 2\n", "refers to vertex -1"),
        (
            _PLY_HDR.replace("element face 2", "element face 1")
            + _PLY_V.replace("1.000000 0.000000", "inf 0")
            + "3 0 1 2\n",
            "non-finite coordinate",
        ),
        ("hello\n", "not a PLY file"),
        (_PLY_HDR.replace("format ascii", "format binary_middle_endian"), "unknown PLY format"),
        (_PLY_HDR.replace("property float z", "property quaternion z"), "bad property line"),
    ],
)
def test_ply_rejections(tmp_path, body, match):
    (tmp_path / "m.ply").write_text(body)
    with pytest.raises(SceneError, match=match) as info:
        load_string(
            xml('<shape type="ply"><string name="filename" value="m.ply"/></shape>'), base_dir=tmp_path
        )
    assert "m.ply" in str(info.value)


def test_ply_big_endian_and_quads(tmp_path):
    v = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], ">f4")
    hdr = (
        b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty "
        b"float z\n"
        b"element face 1\nproperty list uchar uint vertex_index\nend_header\n"
    )
    (tmp_path / "q.ply").write_bytes(hdr + v.tobytes() + bytes([4]) + np.array([0, 1, 2, 3], ">u4").tobytes())
    s = load_string(
        xml('<shape type="ply"><string name="filename" value="q.ply"/></shape>'), base_dir=tmp_path
    )
    sh = s.shapes[1]
    assert sh.tri_count == 2
    assert s.tri_areas()[sh.first_tri :].sum() == pytest.approx(2.0)
    np.testing.assert_allclose(winding_normals(world(s, 1)), [[0, 0, 1]] * 2)


def test_obj_non_finite_normal_is_refused(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 nan\nf 1//1 2//1 3//1\n")
    with pytest.raises(SceneError, match="non-finite normals"):
        load_string(
            xml('<shape type="obj"><string name="filename" value="m.obj"/></shape>'), base_dir=tmp_path
        )


def test_bare_mesh_files_load_as_one_shape_scenes():
    with pytest.warns(SceneWarning, match="no emitter"):
        s = load_file(SCENES / "tetra_binary.ply")
    assert len(s.shapes) == 1 and s.shapes[0].kind == "ply" and s.shapes[0].id == "tetra_binary"
    with pytest.warns(SceneWarning):
        assert load_file(SCENES / "strip.obj").shapes[0].tri_count == 5
    with pytest.raises(SceneError, match="nothing to override"):
        load_file(SCENES / "strip.obj", spp=4)


def test_remaining_parameters():
    s = load("""
      <shape type="ply" id="p"><string name="filename" value="square_ascii.ply"/>\
<boolean name="face_normals" value="true"/></shape>
      <shape type="sphere" id="ball"/>
      <bsdf type="roughconductor" id="rc"><boolean name="sample_visible" value="false"/>\
<rgb name="eta" value="1.5"/>
        <rgb name="k" value="2.5"/><rgb name="specular_reflectance" value="0.5"/></bsdf>
      <bsdf type="thindielectric" id="tg"><float name="ext_ior" value="1.1"/>\
<rgb name="specular_reflectance" value="0.7"/>
        <rgb name="specular_transmittance" value="0.6"/></bsdf>
      <sensor type="perspective"><sampler type="independent"><integer name="seed" value="42"/>
        <integer name="sample_count" value="3"/></sampler></sensor>
      <integrator type="direct"><integer name="shading_samples" value="5"/></integrator>""")
    p = s.shapes[1]
    assert not np.any(s.normals[p.first_vertex : p.first_vertex + p.vertex_count])  # face normals: zero rows
    b = {x.id: x for x in s.bsdfs if x.id}
    assert (
        np.allclose(b["rc"].eta, 1.5)
        and np.allclose(b["rc"].k, 2.5)
        and np.allclose(b["rc"].specular_reflectance, 0.5)
    )
    assert b["tg"].ext_ior == pytest.approx(1.1) and np.allclose(b["tg"].specular_reflectance, 0.7)
    assert np.allclose(b["tg"].specular_transmittance, 0.6) and b["tg"].int_ior == pytest.approx(1.5046)
    assert (s.camera.seed, s.camera.spp, s.camera.sampler) == (42, 3, "independent")
    assert s.integrator == {
        "type": "direct",
        "emitter_samples": 1,
        "bsdf_samples": 1,
        "shading_samples": 5,
        "hide_emitters": False,
    }


_OBJ_VARIANTS = {
    "tris": "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n",
    "quads_w": "v 0 0 0 1\nv 1 0 0 1\nv 1 1 0 1\nv 0 1 0 1\nv 2 0 0\nv 2 1 0\nf 1 2 3 4\nf 2 5 6 3\n",
    "colors": "v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nf 1 2 3\n",
    "vt": "v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\nf 1/3 2/2 3/1\n",
    "vn": "v 0 0 0\nv 1 0 0\nv 1 1 0\nvn 0 0 1\nvn 0 1 0\nf 1//1 2//1 3//2\n",
    "vtvn_rel": "o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nf -3/-3/-1 -2/-2/-1 "
    "-1/-1/-1\n"
    "g b\nv 0 0 1\nv 1 0 1\nv 1 1 1\nvn 0 0 -1\nf -1/-1/-1 -2/-2/-1 -3/-3/-1\nf 4/1/1 5/2/1 6/3/2\n",
    "pentagon_mixed": "v 0 0 0\nv 2 0 0\nv 3 1 0\nv 1 2 0\nv -1 1 0\nf 1 2 3 4 5\nf 1 2 3\n",
    "crlf": "v 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nf 1 2 3\r\n",
    "indented": "  v 0 0 0\n  v 1 0 0\n\tv 1 1 0\nf 1 2 3\n",
    "tabs": "v\t0 0 0\nv\t1 0 0\nv\t1 1 0\nf\t1 2 3\n",
    "unused_vertices": "v 5 5 5\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 2 3 4\n",
}


@pytest.mark.parametrize("name", sorted(_OBJ_VARIANTS))
def test_obj_fast_and_careful_readers_agree(tmp_path, name, monkeypatch):
    from radiosity_cl.scene import meshes

    path = tmp_path / "m.obj"
    path.write_bytes(_OBJ_VARIANTS[name].encode())
    assert (meshes._obj_fast(_OBJ_VARIANTS[name]) is None) == (name == "indented")  # the fast path is taken
    fast = meshes.load_obj(path)
    monkeypatch.setattr(meshes, "_obj_fast", lambda text: None)
    slow = meshes.load_obj(path)
    for f in ("vertices", "triangles", "normals", "uvs", "quads"):
        a, b = getattr(fast, f), getattr(slow, f)
        assert (a is None) == (b is None), f
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=f)
    assert len(fast.triangles) >= 1


def test_obj_fast_reader_defers_errors_to_the_careful_reader(tmp_path):
    """Errors found by the vectorised reader are reported with the careful reader's line numbers."""
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 2 9\n")
    with pytest.raises(SceneError, match=r"m.obj:5: face refers to vertex 9"):
        from radiosity_cl.scene import meshes

        meshes.load_obj(tmp_path / "m.obj")


# {{{ real-file features: <path>, 2.x versions, shared area emitters, moment


def test_path_element_adds_a_search_folder(tmp_path):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "common" / "meshes").mkdir(parents=True)
    (tmp_path / "common" / "meshes" / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "common" / "inc.xml").write_text(
        '<scene version="3.0.0"><shape type="obj">'
        '<string name="filename" value="meshes/tri.obj"/></shape></scene>'
    )
    main = tmp_path / "scenes" / "s.xml"
    main.write_text(
        '<scene version="3.0.0"><path value="../common"/><include filename="inc.xml"/>'
        '<shape type="obj"><string name="filename" value="meshes/tri.obj"/></shape></scene>'
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        scene = load_file(main)
    assert len(scene.shapes) == 2 and len(scene.triangles) == 2


def test_path_element_must_exist_and_be_top_level():
    with pytest.raises(SceneError, match="folder 'nowhere' not found"):
        load('<path value="nowhere"/>')
    with pytest.raises(SceneError, match="only allowed directly inside"):
        load('<shape type="cube"><path value="."/></shape>')


@pytest.mark.parametrize(
    "version, ok",
    [("2.0.0", True), ("2.1.0", True), ("3.5", True), ("0.6.0", False), ("1.0", False), ("4.0.0", False)],
)
def test_mitsuba_2_and_3_versions_are_read(version, ok):
    text = f'<scene version="{version}"><shape type="cube"/></scene>'
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        if ok:
            assert len(load_string(text).shapes) == 1
        else:
            with pytest.raises(SceneError, match="unsupported scene version"):
                load_string(text)


def test_area_emitter_declared_by_id_and_referenced():
    s = load(
        '<emitter type="area" id="lamp"><rgb name="radiance" value="2, 3, 4"/></emitter>'
        '<shape type="rectangle"><ref id="lamp"/></shape><shape type="cube"><ref id="lamp"/></shape>',
        light=False,
    )
    assert [list(sh.emission) for sh in s.shapes] == [[2, 3, 4], [2, 3, 4]]


def test_moment_integrator_is_its_inner_integrator():
    s = load(
        '<integrator type="moment"><integrator type="path"><integer name="max_depth" value="3"/>'
        '</integrator></integrator><shape type="cube"/>'
    )
    assert s.integrator["type"] == "path" and s.integrator["max_depth"] == 3
    with pytest.raises(SceneError, match="exactly one"):
        load('<integrator type="moment"/><shape type="cube"/>')


# }}}


def test_volpath_without_media_is_path():
    s = load(
        '<integrator type="volpath"><integer name="max_depth" value="4"/></integrator><shape type="cube"/>'
    )
    assert s.integrator == {"type": "path", "max_depth": 4, "rr_depth": 5, "hide_emitters": False}

"""The loader against Mitsuba 3 itself (scalar_rgb): geometry, normals, camera rays, tables.

Mitsuba is the oracle the format promises to match: the same XML is loaded by both and the
triangles (bounding boxes, areas, centroids, normals), the camera rays
(``Sensor.sample_ray``), the fov conversions, named IORs, conductor tables and textures are
compared. Skipped when mitsuba is not installed.
"""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

from radiosity_cl.scene import meshes
from radiosity_cl.scene.loader import SceneWarning, load_string
from tests.conftest import DATA

mi = pytest.importorskip("mitsuba")
mi.set_variant("scalar_rgb")

SCENES = DATA / "scenes"
HDR = '<scene version="3.0.0">'
TRANSFORMS = [
    "",
    '<transform name="to_world"><scale x="2" y="0.5" z="3"/><rotate value="1, 1, 0" angle="33"/><translate '
    'value="4, -5, 6"/></transform>',
    '<transform name="to_world"><rotate y="1" angle="-70"/><scale value="1.5"/><translate y="2"/>'
    "</transform>",
    '<transform name="to_world"><lookat origin="1, 2, 3" target="-2, 0, 1" up="0, 0, 1"/></transform>',
    '<transform name="to_world"><matrix value="0.5 0.1 0 1  0 1 0.2 -2  0.3 0 2 0  0 0 0 1"/></transform>',
    '<transform name="to_world"><scale x="-1"/><translate x="2"/></transform>',  # mirror
]


def both(body):
    text = HDR + body + "</scene>"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        ours = load_string(text, base_dir=SCENES)
    absolute = re.sub(
        r'name="filename" value="([^"]+)"', lambda m: f'name="filename" value="{SCENES / m.group(1)}"', text
    )
    theirs = mi.load_string(absolute)
    return ours, theirs


def our_triangles(scene, i=0):
    s = scene.shapes[i]
    t = scene.triangles[s.first_tri : s.first_tri + s.tri_count]
    return scene.vertices.astype(np.float64)[t] + scene.offset


def their_triangles(shape):
    p = mi.traverse(shape)
    v = np.array(p["vertex_positions"], np.float64).reshape(-1, 3)
    f = np.array(p["faces"], np.int64).reshape(-1, 3)
    return v[f]


def summary(tris):
    """Order-free description: per triangle centroid and winding normal, sorted by centroid."""
    c = tris.mean(1)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    order = np.lexsort(np.round(c, 4).T[::-1])
    return c[order], n[order]


@pytest.mark.parametrize("transform", TRANSFORMS)
@pytest.mark.parametrize(
    "shape",
    [
        '<shape type="cube" id="s">{t}</shape>',
        '<shape type="cube" id="s"><boolean name="flip_normals" value="true"/>{t}</shape>',
        '<shape type="obj" id="s"><string name="filename" value="strip_abs.obj"/>{t}</shape>',
        '<shape type="ply" id="s"><string name="filename" value="tetra_binary.ply"/>{t}</shape>',
        '<shape type="ply" id="s"><string name="filename" value="square_ascii.ply"/>{t}</shape>',
    ],
)
def test_mesh_triangles_match_mitsuba(shape, transform):
    ours, theirs = both(shape.format(t=transform))
    (mshape,) = theirs.shapes()
    a, b = our_triangles(ours), their_triangles(mshape)
    assert a.shape == b.shape
    ca, na = summary(a)
    cb, nb = summary(b)
    np.testing.assert_allclose(ca, cb, atol=2e-5)
    np.testing.assert_allclose(ours.tri_areas().sum(), mshape.surface_area(), rtol=1e-5)
    bb = mshape.bbox()
    lo, hi = ours.bounds()
    np.testing.assert_allclose(lo + ours.offset, np.array(bb.min), atol=2e-5)
    np.testing.assert_allclose(hi + ours.offset, np.array(bb.max), atol=2e-5)
    # winding (geometric normal): Mitsuba keeps the faces and negates the normal for flip_normals
    flip = -1.0 if "flip_normals" in shape else 1.0
    unit = lambda n: n / np.linalg.norm(n, axis=1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(unit(na), flip * unit(nb), atol=1e-4)


def _hit_normals(theirs, points, dirs):
    out = []
    for p, d in zip(points, dirs):
        si = theirs.ray_intersect(mi.Ray3f(mi.Point3f(*p), mi.Vector3f(*d)))
        assert si.is_valid()
        out.append(np.array(si.n))
    return np.array(out)


@pytest.mark.parametrize("transform", TRANSFORMS)
@pytest.mark.parametrize("flip", ["false", "true"])
@pytest.mark.parametrize("kind", ["rectangle", "disk", "sphere"])
def test_analytic_shapes_match_mitsuba(kind, flip, transform):
    """Our tessellation has Mitsuba's bbox, (nearly) its area and its geometric normal everywhere."""
    extra = (
        '<point name="center" value="0.5, -1, 2"/><float name="radius" value="1.5"/>'
        if kind == "sphere"
        else ""
    )
    if kind == "sphere" and transform and ('scale x="2"' in transform or "matrix" in transform):
        pytest.skip(
            "non-uniform scale: Mitsuba keeps an analytic sphere, we tessellate an ellipsoid (warned)"
        )
    ours, theirs = both(
        f'<shape type="{kind}" id="s">{extra}<boolean name="flip_normals" value="{flip}"/>{transform}</shape>'
    )
    (mshape,) = theirs.shapes()
    tris = our_triangles(ours)
    area = ours.tri_areas().sum()
    if kind == "rectangle":
        assert area == pytest.approx(mshape.surface_area(), rel=1e-5)
    else:
        n = meshes.DISK_SEGMENTS if kind == "disk" else meshes.SPHERE_SEGMENTS
        bound = 2 * (1 - math.cos(math.pi / n)) + (
            0 if kind == "disk" else 2 * (1 - math.cos(math.pi / meshes.SPHERE_RINGS))
        )
        assert mshape.surface_area() * (1 - bound) < area <= mshape.surface_area() * (1 + 1e-6)
    bb = mshape.bbox()
    lo, hi = ours.bounds()
    tol = 1e-5 * (1 + np.abs(np.array(bb.max)).max())
    assert np.all(lo + ours.offset >= np.array(bb.min) - tol) and np.all(
        hi + ours.offset <= np.array(bb.max) + tol
    )
    ext = np.array(bb.max) - np.array(bb.min)
    slack = 0 if kind == "rectangle" else 0.01 * ext.max()
    np.testing.assert_allclose(lo + ours.offset, np.array(bb.min), atol=slack + tol)
    np.testing.assert_allclose(hi + ours.offset, np.array(bb.max), atol=slack + tol)
    # geometric normals: aim rays at a sample of triangle centroids from outside; Mitsuba's si.n agrees
    rng = np.random.default_rng(5)
    idx = rng.choice(len(tris), size=min(24, len(tris)), replace=False)
    c = tris[idx].mean(1)
    n = np.cross(tris[idx, 1] - tris[idx, 0], tris[idx, 2] - tris[idx, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    if kind == "sphere":
        centre = np.array(bb.min + bb.max) / 2
        radial = (c - centre) / np.linalg.norm(c - centre, axis=1, keepdims=True)
        origins, dirs = centre + 10 * radial, -radial
    else:
        origins, dirs = c + 5 * n, -n
    mn = _hit_normals(theirs, origins, dirs)
    assert np.all(np.einsum("ij,ij->i", mn, n) > 0.98), np.einsum("ij,ij->i", mn, n)


@pytest.mark.parametrize("w, h", [(64, 48), (48, 64), (50, 50)])
@pytest.mark.parametrize(
    "fov",
    [
        '<float name="fov" value="40"/>',
        '<float name="fov" value="70"/><string name="fov_axis" value="y"/>',
        '<float name="fov" value="55"/><string name="fov_axis" value="diagonal"/>',
        '<float name="fov" value="30"/><string name="fov_axis" value="smaller"/>',
        '<float name="fov" value="30"/><string name="fov_axis" value="larger"/>',
        "",
        '<string name="focal_length" value="28mm"/>',
    ],
)
def test_camera_rays_match_mitsuba(fov, w, h):
    body = (
        '<shape type="cube"><transform name="to_world"><translate value="300, -200, 50"/></transform>'
        "</shape>"
        f'<sensor type="perspective" id="cam">{fov}<float name="near_clip" value="0.3"/>'
        '<transform name="to_world"><lookat origin="305, -198, 54" target="300, -200, 50" up="0.2, 1, 0"/>'
        "</transform>"
        f'<film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/></film>'
        "</sensor>"
    )
    ours, theirs = both(body)
    sensor = theirs.sensors()[0]
    cam = ours.camera
    assert cam.fov_x_degrees() == pytest.approx(float(mi.traverse(sensor)["x_fov"]), abs=1e-4)
    rng = np.random.default_rng(11)
    px = np.concatenate([[0, w, w / 2, 0.5], rng.uniform(0, w, 40)])
    py = np.concatenate([[0, h, h / 2, h - 0.5], rng.uniform(0, h, 40)])
    o, d = cam.generate_ray(px, py)
    dl = cam.local_directions(px, py)
    dl /= np.linalg.norm(dl, axis=1, keepdims=True)
    for k in range(len(px)):
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(px[k] / w, py[k] / h), mi.Point2f(0.5, 0.5))
        np.testing.assert_allclose(d[k], np.array(ray.d), atol=2e-6)
        start = o[k] + ours.offset + d[k] * cam.near_clip / dl[k, 2]
        np.testing.assert_allclose(start, np.array(ray.o), atol=5e-4)  # float32 at |x| ~ 300


def test_thinlens_rays_match_mitsuba():
    body = (
        '<shape type="cube"/><sensor type="thinlens"><float name="fov" value="50"/>'
        '<float name="aperture_radius" value="0.25"/><float name="focus_distance" value="6"/>'
        '<transform name="to_world"><lookat origin="1, 2, 7" target="0, 0, 0" up="0, 1, 0"/></transform>'
        '<film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="30"/></film>'
        "</sensor>"
    )
    ours, theirs = both(body)
    sensor = theirs.sensors()[0]
    cam = ours.camera
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 1, (30, 2))
    ap = np.concatenate([[[0.5, 0.5], [0.5, 0.9], [0.1, 0.5], [0, 0]], rng.uniform(0, 1, (26, 2))])
    o, d = cam.generate_ray(pos[:, 0] * 40, pos[:, 1] * 30, aperture_sample=ap)
    m = cam.to_world[:3, :3]
    for k in range(len(pos)):
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(*pos[k]), mi.Point2f(*ap[k]))
        np.testing.assert_allclose(d[k], np.array(ray.d), atol=2e-6)
        dz = (m.T @ d[k])[2]
        np.testing.assert_allclose(o[k] + ours.offset + d[k] * cam.near_clip / dz, np.array(ray.o), atol=2e-5)


def test_project_known_point_like_mitsuba():
    """A 3D point projects to the pixel whose Mitsuba ray passes through it (image-space check)."""
    body = (
        '<shape type="cube"/><sensor type="perspective"><float name="fov" value="45"/>'
        '<transform name="to_world"><lookat origin="3, 1, 4" target="0, 0, 0" up="0, 1, 0"/></transform>'
        '<film type="hdrfilm"><integer name="width" value="80"/><integer name="height" value="60"/></film>'
        "</sensor>"
    )
    ours, theirs = both(body)
    sensor = theirs.sensors()[0]
    point = np.array([0.7, -0.4, 0.2])
    # Mitsuba's own projection of the point through its sensor API
    it = mi.Interaction3f()
    it.p = mi.Point3f(*point)
    ds, _ = sensor.sample_direction(it, mi.Point2f(0.5, 0.5))
    uv = np.array(ds.uv)  # pixel coordinates of the point in Mitsuba's film
    o, d = ours.camera.generate_ray(uv[0], uv[1])
    v = point - ours.offset - o
    assert np.dot(d, v / np.linalg.norm(v)) > 1 - 1e-9


@pytest.mark.parametrize("n", [1, 2, 4, 5, 10, 16, 17])
def test_stratified_sample_count_like_mitsuba(n):
    body = (
        '<sensor type="perspective"><sampler type="stratified">'
        f'<integer name="sample_count" value="{n}"/></sampler></sensor>'
    )
    ours, theirs = both('<shape type="cube"/>' + body)
    assert ours.camera.spp == theirs.sensors()[0].sampler().sample_count()


def test_named_iors_and_conductors_like_mitsuba():
    from radiosity_cl.scene.build import CONDUCTOR_TABLE, IOR_TABLE

    parts = "".join(
        f'<bsdf type="dielectric" id="i{k}"><string name="int_ior" value="{name}"/><float name="ext_ior" '
        'value="1"/></bsdf>'
        for k, name in enumerate(IOR_TABLE)
    )
    parts += "".join(
        f'<bsdf type="conductor" id="m{m}"><string name="material" value="{m}"/></bsdf>'
        for m in CONDUCTOR_TABLE
        if m != "none"
    )
    ours, theirs = both('<shape type="cube"/>' + parts)
    p = mi.traverse(theirs)
    b = {x.id: x for x in ours.bsdfs}
    for k, name in enumerate(IOR_TABLE):
        assert b[f"i{k}"].int_ior == pytest.approx(p[f"i{k}.eta"], rel=1e-6), name
    for m in CONDUCTOR_TABLE:
        if m != "none":
            np.testing.assert_allclose(b[f"m{m}"].eta, np.array(p[f"m{m}.eta.value"]), rtol=1e-5)
            np.testing.assert_allclose(b[f"m{m}"].k, np.array(p[f"m{m}.k.value"]), rtol=1e-5)


@pytest.mark.parametrize("raw", [False, True])
def test_texture_values_like_mitsuba(raw):
    from radiosity_cl import load_dict

    tex = mi.load_dict(
        {"type": "bitmap", "filename": str(SCENES / "checker.png"), "filter_type": "nearest", "raw": raw}
    )
    s = load_dict(
        {
            "type": "scene",
            "c": {
                "type": "cube",
                "bsdf": {
                    "type": "diffuse",
                    "reflectance": {"type": "bitmap", "filename": "checker.png", "raw": raw},
                },
                "emitter": {"type": "area"},
            },
        },
        base_dir=SCENES,
    )
    img = s.textures[0].image
    h, w, _ = img.shape
    si = mi.SurfaceInteraction3f()
    for j in range(h):
        for i in range(w):
            si.uv = mi.Point2f((i + 0.5) / w, (j + 0.5) / h)
            np.testing.assert_allclose(img[j, i], np.array(tex.eval(si)), rtol=2e-3, atol=1e-5)
    # Mitsuba's scalar mean() is the luminance (Rec. 709) of the per-channel mean we keep
    lum = float(np.dot(s.textures[0].mean, [0.212671, 0.715160, 0.072169]))
    assert lum == pytest.approx(float(tex.mean()), rel=2e-3)


def test_mitsuba_rejects_the_motion_extension_and_we_accept_it():
    body = '<shape type="cube"><transform name="to_world_close"><translate x="1"/></transform></shape>'
    with pytest.raises(Exception, match="to_world_close"):
        mi.load_string(HDR + body + "</scene>")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        assert load_string(HDR + body + "</scene>").shapes[0].moving


def test_lookat_without_up_like_mitsuba():
    ours, theirs = both(
        '<shape type="cube" id="s"><transform name="to_world"><lookat origin="1, 2, 3" target="0, 0, 0"/>'
        "</transform></shape>"
    )
    ca, _ = summary(our_triangles(ours))
    cb, _ = summary(their_triangles(theirs.shapes()[0]))
    np.testing.assert_allclose(ca, cb, atol=2e-5)


def test_test_scenes_load_in_mitsuba():
    """Our own test scenes are valid Mitsuba (so the format claim is tested on real files)."""
    scene = mi.load_file(str(SCENES / "include_main.xml"))
    assert len(scene.shapes()) == 2


@pytest.mark.parametrize("transform", [TRANSFORMS[0], TRANSFORMS[1], TRANSFORMS[5]])
@pytest.mark.parametrize(
    "shape",
    [
        '<shape type="cube" id="s">{t}</shape>',
        '<shape type="cube" id="s"><boolean name="flip_normals" value="true"/>{t}</shape>',
        # no normals: computed
        '<shape type="ply" id="s"><string name="filename" value="tetra_binary.ply"/>{t}</shape>',
        # normals from the file
        '<shape type="ply" id="s"><string name="filename" value="square_ascii.ply"/>{t}</shape>',
        '<shape type="obj" id="s"><string name="filename" value="strip_abs.obj"/>{t}</shape>',
    ],
)
def test_mesh_shading_normals_match_mitsuba(shape, transform):
    """Per-vertex shading normals: from the file, or angle-weighted when it has none, as Mitsuba's."""
    ours, theirs = both(shape.format(t=transform))
    (mshape,) = theirs.shapes()
    p = mi.traverse(mshape)
    mv = np.array(p["vertex_positions"], np.float64).reshape(-1, 3)
    mn = np.array(p["vertex_normals"], np.float64).reshape(-1, 3)
    sh = ours.shapes[0]
    if ours.normals is None:
        assert sh.kind == "cube"  # flat: the geometric normals, compared in test_mesh_triangles_match_mitsuba
        return
    ov = ours.vertices[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64) + ours.offset
    on = ours.normals[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64)
    if "flip_normals" in shape:
        mn = -mn  # Mitsuba stores the unflipped normals and negates them at intersection time
    for v, n in zip(ov, on):
        same = np.linalg.norm(mv - v, axis=1) < 1e-4
        assert same.any()
        assert np.max(mn[same] @ n) > 1 - 1e-5, (v, n, mn[same])


def test_sphere_shading_normals_match_mitsuba():
    ours, theirs = both(
        '<shape type="sphere" id="s"><point name="center" value="1, 0, -1"/><float name="radius" value="2"/>'
        '<transform name="to_world"><scale x="-1"/></transform></shape>'
    )
    sh = ours.shapes[0]
    v = ours.vertices[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64) + ours.offset
    n = ours.normals[sh.first_vertex : sh.first_vertex + sh.vertex_count].astype(np.float64)
    centre = np.array([-1.0, 0, -1])
    for k in range(0, len(v), 97):
        radial = (v[k] - centre) / 2
        si = theirs.ray_intersect(mi.Ray3f(mi.Point3f(*(centre + 5 * radial)), mi.Vector3f(*(-radial))))
        assert np.dot(np.array(si.sh_frame.n), n[k]) > 1 - 1e-4


def _random_ops(rng, n):
    ops = []
    for _ in range(n):
        k = rng.integers(5)
        v = rng.uniform(-3, 3, 3)
        if k == 0:
            ops.append(f'<translate value="{v[0]:.6f}, {v[1]:.6f}, {v[2]:.6f}"/>')
        elif k == 1:
            a = v / np.linalg.norm(v)
            ops.append(
                f'<rotate value="{a[0]:.9f}, {a[1]:.9f}, {a[2]:.9f}" angle="{rng.uniform(-180, 180):.6f}"/>'
            )
        elif k == 2:
            s = rng.uniform(0.3, 2, 3) * rng.choice([-1, 1], 3)
            ops.append(f'<scale x="{s[0]:.6f}" y="{s[1]:.6f}" z="{s[2]:.6f}"/>')
        elif k == 3:
            ops.append(
                f'<lookat origin="{v[0]:.6f}, {v[1]:.6f}, {v[2]:.6f}" target="0.1, 0.2, 0.3" up="0, 1, 0"/>'
            )
        else:
            m = rng.uniform(-1, 1, 12)
            ops.append('<matrix value="' + " ".join(f"{x:.6f}" for x in m) + ' 0 0 0 1"/>')
    return "".join(ops)


@pytest.mark.parametrize("seed", range(12))
def test_random_transform_chains_match_mitsuba(seed):
    rng = np.random.default_rng(1000 + seed)
    t = f'<transform name="to_world">{_random_ops(rng, 4)}</transform>'
    ours, theirs = both(f'<shape type="cube" id="s">{t}</shape>')
    a, b = our_triangles(ours), their_triangles(theirs.shapes()[0])
    if ours.dropped_triangles:
        pytest.skip("a random matrix was (nearly) singular")
    ca, na = summary(a)
    cb, nb = summary(b)
    scale = 1 + np.abs(cb).max()
    np.testing.assert_allclose(ca, cb, atol=1e-5 * scale)
    np.testing.assert_allclose(na, nb, atol=1e-4 * scale**2)

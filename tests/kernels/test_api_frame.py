"""``Context.intersect`` / ``occluded`` in the scene file's coordinates, and the recentring.

Oracles
- embreex on the same geometry, written by the test in float64 in the scene file's frame (so the
  loader's float32 rounding is not part of the reference), rounded to float32 about the frame's
  origin, where a mesh near the origin keeps its precision: a mesh near the origin plus an emitter
  quad 1e6 away. Our t and hit position p agree within 1e-4 relative, given float64 rays in the
  scene file's coordinates, from the camera too.
- Closed form: a unit cube loaded at (1e5, -5e4, 2.5e4) and float64 rays from inside it, in the
  file's coordinates and not representable in float32 there: every ray hits, at the t of the
  nearest face plane, and ``occluded`` brackets that t; the recentred frame gives the same t.
"""

import numpy as np
import pytest

from radiosity_cl.errors import RadiosityError
from radiosity_cl.scene import loader
from radiosity_cl.scene.recentre import recentring_offset

DIRECTION = np.array([0.6, -0.64, 0.48])  # unit vector: where the far light is
CENTRE = np.array([0.3, -0.2, 0.15])  # the mesh's centre, near the scene frame's origin
LIGHT_DISTANCE = 1e6
LIGHT_HALF = 1e3  # the light quad's half side
REL = 1e-4


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def icosphere(level):
    """Unit icosphere (float64 vertices, int faces, outward winding)."""
    g = (1 + 5**0.5) / 2
    v = [
        (-1, g, 0),
        (1, g, 0),
        (-1, -g, 0),
        (1, -g, 0),
        (0, -1, g),
        (0, 1, g),
        (0, -1, -g),
        (0, 1, -g),
        (g, 0, -1),
        (g, 0, 1),
        (-g, 0, -1),
        (-g, 0, 1),
    ]
    f = [
        (0, 11, 5),
        (0, 5, 1),
        (0, 1, 7),
        (0, 7, 10),
        (0, 10, 11),
        (1, 5, 9),
        (5, 11, 4),
        (11, 10, 2),
        (10, 7, 6),
        (7, 1, 8),
        (3, 9, 4),
        (3, 4, 2),
        (3, 2, 6),
        (3, 6, 8),
        (3, 8, 9),
        (4, 9, 5),
        (2, 4, 11),
        (6, 2, 10),
        (8, 6, 7),
        (9, 8, 1),
    ]
    v = [np.array(p, np.float64) / np.linalg.norm(p) for p in v]
    mid = {}

    def m(a, b):
        k = (min(a, b), max(a, b))
        if k not in mid:
            mid[k] = len(v)
            v.append(unit(v[a] + v[b]))
        return mid[k]

    for _ in range(level):
        mid.clear()
        nf = []
        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return np.array(v), np.array(f, np.int64)


def write_obj(path, v, f):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]  # repr: every float64 digit
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def far_light_scene(tmp_path):
    """(scene, float64 vertices, faces) in the scene file's frame: a bumpy icosphere (radius ~0.5,
    1280 triangles) about CENTRE and an emitter quad LIGHT_DISTANCE away, facing the mesh."""
    sv, sf = icosphere(3)
    bump = 1 + 0.08 * np.sin(5 * sv[:, 0]) * np.cos(4 * sv[:, 1] + 3 * sv[:, 2])
    sv = CENTRE + 0.5 * sv * bump[:, None]
    e1 = unit(np.cross(DIRECTION, [0, 0, 1.0]))
    e2 = np.cross(DIRECTION, e1)
    lc = LIGHT_DISTANCE * DIRECTION
    lv = np.array([lc + LIGHT_HALF * (a * e1 + b * e2) for a, b in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    lf = np.array([[0, 2, 1], [0, 3, 2]])  # facing -DIRECTION (the mesh)
    write_obj(tmp_path / "mesh.obj", sv, sf)
    write_obj(tmp_path / "light.obj", lv, lf)
    cam = CENTRE + np.array([0, 0, 3.0])
    d = {
        "type": "scene",
        "mesh": {"type": "obj", "filename": str(tmp_path / "mesh.obj")},
        "light": {
            "type": "obj",
            "filename": str(tmp_path / "light.obj"),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [1e6, 1e6, 1e6]}},
        },
        "sensor": {
            "type": "perspective",
            "fov": 40,
            "to_world": _lookat(cam, CENTRE, np.array([0, 1.0, 0])),
            "film": {"type": "hdrfilm", "width": 32, "height": 32},
        },
    }
    scene = loader.load_dict(d)
    return scene, np.concatenate([sv, lv]), np.concatenate([sf, lf + len(sv)])


def _lookat(o, t, up):
    """Mitsuba's look_at matrix (camera looks down its +z)."""
    z = unit(t - o)
    x = unit(np.cross(up, z))
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, o
    return m


def embree_hits(v, f, o, d):
    """embreex closest hits on float32 geometry in the scene frame: (t (inf on miss), prim)."""
    from embreex import mesh_construction, rtcore_scene

    es = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(es, v.astype(np.float32), f.astype(np.int32))
    ref = es.run(np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32), output=True)
    prim = np.where(ref["geomID"] >= 0, ref["primID"], -1)
    return np.where(prim >= 0, ref["tfar"].astype(np.float64), np.inf), prim


def assert_like_embree(hit, o, d, t_ref, prim_ref, what):
    """Hit/miss as embreex (but for at most 1e-3 of the rays: grazing silhouettes, where embreex
    is not watertight), and where both hit: t and p within REL relative (p relative to the larger
    of |p| and the ray's length)."""
    both = (hit["prim"] >= 0) & (prim_ref >= 0)
    mismatch = (hit["prim"] >= 0) != (prim_ref >= 0)
    assert mismatch.sum() <= 1e-3 * len(o), f"{what}: {mismatch.sum()} hit/miss disagreements"
    t = hit["t"][both].astype(np.float64)
    tr = t_ref[both]
    terr = np.abs(t - tr) / tr
    assert terr.max() <= REL, f"{what}: t off by {terr.max():.2e} relative ({(terr > REL).sum()} rays)"
    p_ref = o[both] + tr[:, None] * d[both]
    scale = np.maximum(np.linalg.norm(p_ref, axis=1), tr * np.linalg.norm(d[both], axis=1))
    perr = np.linalg.norm(hit["p"][both] - p_ref, axis=1) / scale
    assert perr.max() <= REL, f"{what}: p off by {perr.max():.2e} relative ({(perr > REL).sum()} rays)"
    assert hit["p"].dtype == np.float64 and np.isnan(hit["p"][hit["prim"] < 0]).all()
    return both


def test_far_light_does_not_cost_the_mesh_its_precision(ctx, rng, tmp_path):
    pytest.importorskip("embreex")
    scene, v, f = far_light_scene(tmp_path)
    # rays at the mesh: from a shell of radius 2-3 about it, at points of its bounding box
    m = 20_000
    o = CENTRE + unit(rng.normal(size=(m, 3))) * rng.uniform(2, 3, (m, 1))
    d = unit(CENTRE + rng.uniform(-0.5, 0.5, (m, 3)) - o)
    hit = ctx.intersect(scene, o, d)
    t_ref, prim_ref = embree_hits(v, f, o, d)
    n_mesh = len(f) - 2  # triangles of the mesh (then the light's two)
    both = assert_like_embree(hit, o, d, t_ref, prim_ref, "mesh rays")
    assert both.sum() > m // 2 and (prim_ref[both] < n_mesh).all()
    # shadow rays at the light, from points near the mesh, and the any-hit test bracketing them
    k = 2_000
    o = CENTRE + rng.uniform(-1, 1, (k, 3)) + np.array([0, 0, 1.0])
    e1 = unit(np.cross(DIRECTION, [0, 0, 1.0]))
    e2 = np.cross(DIRECTION, e1)
    target = LIGHT_DISTANCE * DIRECTION + 0.9 * LIGHT_HALF * (
        rng.uniform(-1, 1, (k, 1)) * e1 + rng.uniform(-1, 1, (k, 1)) * e2
    )
    d = unit(target - o)
    hit = ctx.intersect(scene, o, d)
    t_ref, prim_ref = embree_hits(v, f, o, d)
    to_light = prim_ref >= n_mesh  # rays the mesh does not shadow
    assert to_light.sum() > k // 2
    sel = to_light & assert_like_embree(hit, o, d, t_ref, prim_ref, "light rays")
    assert not ctx.occluded(scene, o[sel], d[sel], t_ref[sel] * (1 - REL)).any()
    assert ctx.occluded(scene, o[sel], d[sel], t_ref[sel] * (1 + REL)).all()
    # the camera (moved with the recentring) sees the mesh where embreex does
    px, py = np.meshgrid(np.arange(32) + 0.5, np.arange(32) + 0.5)
    o_r, d_r = scene.camera.generate_ray(px.ravel(), py.ravel())
    o_r = np.broadcast_to(o_r, d_r.shape)
    hit = ctx.intersect(scene, o_r, d_r, frame="render")
    o_s = o_r + scene.offset
    t_ref, prim_ref = embree_hits(v, f, o_s, d_r)
    hit["p"] = hit["p"] + scene.offset  # the render frame's p, moved to the scene's
    assert assert_like_embree(hit, o_s, d_r, t_ref, prim_ref, "camera rays").sum() > 100


def test_scene_frame_rays_hit_a_far_closed_cube(ctx, rng):
    c = np.array([1e5, -5e4, 2.5e4])
    scene = loader.load_dict(
        {
            "type": "scene",
            "cube": {
                "type": "cube",
                "to_world": np.array([[1, 0, 0, c[0]], [0, 1, 0, c[1]], [0, 0, 1, c[2]], [0, 0, 0, 1.0]]),
                "emitter": {"type": "area", "radiance": 1.0},
            },
        }
    )
    m = 5_000
    # float64 origins inside the cube: float32 spacing there is 2^-7, the digits below it matter
    o = c + rng.uniform(-0.9, 0.9, (m, 3))
    d = unit(rng.normal(size=(m, 3)))
    assert np.abs(o.astype(np.float32) - o).max() > 1e-3
    with np.errstate(divide="ignore"):
        t_exact = np.min((np.sign(d) - (o - c)) / d, axis=1)  # nearest face plane (x = +-1 ...)
    hit = ctx.intersect(scene, o, d)
    assert (hit["prim"] >= 0).all(), f"{(hit['prim'] < 0).sum()} of {m} rays from inside missed"
    np.testing.assert_allclose(hit["t"], t_exact, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.abs(hit["p"] - c).max(axis=1), 1, atol=1e-5)
    assert not ctx.occluded(scene, o, d, t_exact * 0.999).any()
    assert ctx.occluded(scene, o, d, t_exact * 1.001).all()
    # the same rays in the recentred frame: bit-identical t, p moved by the offset
    hr = ctx.intersect(scene, o - scene.offset, d, frame="render")
    np.testing.assert_array_equal(hr["t"], hit["t"])
    np.testing.assert_allclose(hr["p"] + scene.offset, hit["p"], atol=1e-9 * 1e5)


def test_unknown_frame_is_refused(ctx):
    scene = loader.load_dict({"type": "scene", "cube": {"type": "cube", "emitter": {"type": "area"}}})
    with pytest.raises(RadiosityError, match="frame must be one of 'scene', 'render'"):
        ctx.intersect(scene, np.zeros((1, 3)), np.ones((1, 3)), frame="world")


def test_recentring_offset_rule(rng):
    # compact: the bounding-box centre, exactly (bundled scenes keep their float32 geometry)
    p = rng.uniform(-1, 1, (500, 3)) * [3, 1, 2] + [1e5, 2, -7]
    np.testing.assert_array_equal(recentring_offset(p), (p.min(0) + p.max(0)) / 2)
    # a large, coarse ground far beyond the detail but centred on it: no bits to win, box centre kept
    ground = np.array([[-50, -1, -50], [50, -1, -50], [50, -1, 50], [-50, -1, 50.0]])
    q = np.concatenate([p - [1e5, 2, -7], ground])
    np.testing.assert_array_equal(recentring_offset(q), (q.min(0) + q.max(0)) / 2)
    # one far quad: the bulk's box centre
    far = 1e6 * DIRECTION + rng.uniform(-1e3, 1e3, (4, 3))
    q = np.concatenate([p, far])
    np.testing.assert_array_equal(recentring_offset(q), (p.min(0) + p.max(0)) / 2)
    # two equal clusters far apart: no bulk, the box centre
    q = np.concatenate([p, p + 1e6])
    np.testing.assert_array_equal(recentring_offset(q), (q.min(0) + q.max(0)) / 2)

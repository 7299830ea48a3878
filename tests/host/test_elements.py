"""The element mesh (geometry/elements.py): counts, areas, orientation, sharing, no T-junctions.

Oracles: exact areas of the source geometry (subdivision of planar pieces preserves area),
closed surfaces stay closed (every edge, by position, bounds exactly two triangles: a T-junction
or a crack would leave an edge with one), interpolation of uv/normal attributes along the grid.
"""

from pathlib import Path

import numpy as np
import pytest

from radiosity_cl.errors import RadiosityError
from radiosity_cl.geometry.elements import KIND_CLUSTER, KIND_QUAD, KIND_TRIANGLE, build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.scene import loader
from radiosity_cl.scene import scene as scene_mod
from radiosity_cl.scene.scene import BSDF, Scene, Shape, Texture


def _edge_multiplicity_by_position(scene):
    """How many triangles bound each geometric edge (vertices matched by position)."""
    v = np.round(scene.vertices.astype(np.float64), 5)
    _, vid = np.unique(v, axis=0, return_inverse=True)
    vid = vid.ravel()
    t = vid[scene.triangles]
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), 1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return counts


def test_rectangle_grid():
    v = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], np.float32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    sc = Scene(
        v,
        np.array([[0, 1, 2], [0, 2, 3]], np.int32),
        np.zeros(2, np.int32),
        [
            Shape(
                "r",
                "rectangle",
                0,
                0,
                2,
                emission=np.array([1, 2, 3], np.float32),
                quads=np.array([[0, 1, 2, 3]], np.int32),
            )
        ],
        [BSDF("diffuse", reflectance=np.array([0.1, 0.2, 0.3], np.float32))],
        uvs=uv,
    )
    m = build_elements(sc, element_size=0.25)
    assert m.n_elements == 8 * 4
    assert np.all(m.kind == KIND_QUAD)
    assert len(m.scene.vertices) == 9 * 5  # grid vertices shared inside the surface
    assert len(m.scene.triangles) == 2 * m.n_elements
    assert np.allclose(m.area, 0.0625)
    assert np.allclose(m.normal, [0, 0, 1])
    assert np.allclose(m.scene.tri_normals(), [0, 0, 1])  # winding kept
    assert np.allclose(m.emission, np.pi * np.array([1, 2, 3]))
    assert np.allclose(m.rho, [0.1, 0.2, 0.3])
    # uv interpolated bilinearly: u = x / 2, v = y
    assert np.allclose(m.scene.uvs[:, 0], m.scene.vertices[:, 0] / 2, atol=1e-6)
    assert np.allclose(m.scene.uvs[:, 1], m.scene.vertices[:, 1], atol=1e-6)
    # corners CCW around the element, and centroid = their mean
    c = m.scene.vertices[m.corners]
    n = np.cross(c[:, 1] - c[:, 0], c[:, 3] - c[:, 0])
    assert np.all(n[:, 2] > 0)
    assert np.allclose(c.mean(1), m.centroid, atol=1e-6)
    # triangles map to their element; the element's triangles cover its corners
    for e in (0, 17, 31):
        tris = m.scene.triangles[m.tri_element == e]
        assert set(tris.ravel()) == set(m.corners[e])
    sh = m.scene.shapes[0]
    assert (sh.first_tri, sh.tri_count) == (0, 64) and sh.quads.shape == (32, 4)


def test_element_count_target():
    scene = testscenes.cornell_like()
    for n in (100, 1000, 4000):
        m = build_elements(scene, elements=n)
        assert 0.9 * n <= m.n_elements <= 1.1 * n, (n, m.n_elements)
        assert np.isclose(m.area.sum(), scene.tri_areas().sum(), rtol=1e-5)
        assert np.array_equal(
            np.bincount(m.tri_element, minlength=m.n_elements) > 0, np.ones(m.n_elements, bool)
        )
    with pytest.raises(RadiosityError):
        build_elements(scene, elements=0)
    with pytest.raises(RadiosityError):
        build_elements(scene, elements=10, element_size=0.1)


@pytest.mark.parametrize(
    "make",
    [lambda: testscenes.closed_box(rotation=None), lambda: testscenes.cube_shape_box()],
    ids=["six rectangles", "cube shape"],
)
def test_closed_box_stays_closed(make):
    scene = make()
    m = build_elements(scene, element_size=0.3)  # 1 / 0.3 -> 4 x 4 per face
    assert m.n_elements == 6 * 16
    counts = _edge_multiplicity_by_position(m.scene)
    assert set(counts.tolist()) == {2}  # no cracks, no T-junctions
    assert np.isclose(m.area.sum(), 6.0, rtol=1e-6)
    assert np.all(np.einsum("ij,ij->i", m.normal, m.centroid) < 0)


def test_sphere_triangles_subdivided_closed():
    scene = testscenes.sphere_inside(subdivisions=1)  # 80 triangles
    m = build_elements(scene, elements=80 * 9)
    assert m.n_elements == 720 and np.all(m.kind == KIND_TRIANGLE)
    tri = m.scene.triangles
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), 1)
    _, c = np.unique(e, axis=0, return_counts=True)
    assert set(c.tolist()) == {2}  # shared by index: a closed 2-manifold
    assert np.isclose(m.area.sum(), scene.tri_areas().sum(), rtol=1e-5)
    assert np.all(np.einsum("ij,ij->i", m.normal, m.centroid) < 0)  # inward, as the source
    assert np.all(m.corners[:, 3] == -1)


def test_fine_mesh_clustered():
    scene = testscenes.sphere_inside(subdivisions=4)  # 5120 triangles
    m = build_elements(scene, elements=100)
    assert 70 <= m.n_elements <= 140 and np.all(m.kind == KIND_CLUSTER)
    assert np.array_equal(m.scene.triangles.shape, scene.triangles.shape)  # not subdivided
    sizes = np.bincount(m.tri_element)
    assert sizes.min() > 1
    assert m.area.max() / m.area.min() < 3
    # each cluster has a planar proxy rectangle: its area, its normal, its centroid, CCW
    c = m.scene.vertices[m.corners].astype(np.float64)
    assert np.all(m.corners >= len(scene.vertices))  # appended, used by no triangle
    assert not np.isin(m.corners, m.scene.triangles).any()
    n2 = np.cross(c[:, 1] - c[:, 0], c[:, 3] - c[:, 0])
    assert np.allclose(np.linalg.norm(n2, axis=1), m.area, rtol=1e-4)
    assert np.allclose(n2 / np.linalg.norm(n2, axis=1, keepdims=True), m.normal, atol=1e-5)
    assert np.allclose(c.mean(1), m.centroid, atol=1e-5)
    assert np.allclose(c[:, 2] - c[:, 1], c[:, 3] - c[:, 0], atol=1e-6)  # a parallelogram
    # every cluster's triangles face the same way as the cluster normal
    tn = m.scene.tri_normals()
    assert np.all(np.einsum("ij,ij->i", tn, m.normal[m.tri_element]) > 0.3)
    assert np.isclose(m.area.sum(), scene.tri_areas().sum(), rtol=1e-5)


def test_texture_mean_albedo_and_shading_normals():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    nrm = np.array([[0, 0, 1], [0, 0.6, 0.8], [0.6, 0, 0.8]], np.float32)
    img = np.zeros((2, 2, 3), np.float32)
    img[0, 0] = [0.8, 0.4, 0.0]
    tex = Texture("t.png", img, img.reshape(-1, 3).mean(0))
    sc = Scene(
        v,
        np.array([[0, 1, 2]], np.int32),
        np.zeros(1, np.int32),
        [Shape("m", "obj", 0, 0, 1)],
        [BSDF("diffuse", texture=0)],
        textures=[tex],
        normals=nrm,
    )
    m = build_elements(sc, elements=16)
    assert m.n_elements == 16
    assert np.allclose(m.rho, [0.2, 0.1, 0.0])
    assert np.allclose(np.linalg.norm(m.scene.normals, axis=1), 1, atol=1e-6)
    # the source vertices keep their normals exactly
    for p, n in zip(v, nrm):
        k = np.flatnonzero(np.all(np.isclose(m.scene.vertices, p), axis=1))
        assert len(k) == 1 and np.allclose(m.scene.normals[k[0]], n, atol=1e-6)


def test_shapes_do_not_share_vertices():
    scene = testscenes.cornell_like()
    m = build_elements(scene, elements=300)
    owner = np.full(len(m.scene.vertices), -1)
    for si, sh in enumerate(m.scene.shapes):
        vs = np.unique(m.scene.triangles[sh.first_tri : sh.first_tri + sh.tri_count])
        assert np.all(owner[vs] == -1)
        owner[vs] = si
        assert np.all(m.scene.tri_shape[sh.first_tri : sh.first_tri + sh.tri_count] == si)
        assert np.all(m.shape[m.tri_element[sh.first_tri : sh.first_tri + sh.tri_count]] == si)


def test_twosided_surface_gets_back_elements():
    """One element per side of a two-sided surface: back elements appended after all front ones,
    same triangles, area and centroid, flipped normal, reversed corners (their cross product is the
    flipped normal), no emission; tri_element_back names them; one-sided surfaces have none."""
    sc = testscenes.quads_scene(
        [[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]]],
        emission=[[0, 0, 0], [2, 2, 2]],
    )
    sc.bsdfs[0].twosided = True
    sc.bsdfs[1].twosided = True  # an emitter: its back reflects but does not emit
    m = build_elements(sc, element_size=0.5)
    assert m.n_elements == 16 and m.n_back == 8
    fronts, backs = np.arange(8), np.arange(8, 16)
    assert np.array_equal(m.back_element[fronts], backs) and np.array_equal(m.front_element[backs], fronts)
    assert np.all(m.back_element[backs] == -1) and np.all(m.front_element[fronts] == -1)
    assert np.array_equal(m.area[backs], m.area[fronts]) and np.array_equal(
        m.centroid[backs], m.centroid[fronts]
    )
    assert np.array_equal(m.normal[backs], -m.normal[fronts])
    v = m.scene.vertices.astype(np.float64)
    c = m.corners[backs]
    cross = np.cross(v[c[:, 1]] - v[c[:, 0]], v[c[:, 3]] - v[c[:, 0]])
    assert np.allclose(cross / np.linalg.norm(cross, axis=1, keepdims=True), m.normal[backs], atol=1e-6)
    assert np.all(m.emission[backs] == 0) and np.all(m.emission[fronts][m.shape[fronts] == 1] > 0)
    for f, b in zip(fronts, backs):
        tf = m.elem_tris[m.elem_tri_start[f] : m.elem_tri_start[f + 1]]
        tb = m.elem_tris[m.elem_tri_start[b] : m.elem_tri_start[b + 1]]
        assert np.array_equal(tf, tb) and np.all(m.tri_element_back[tf] == b)
    one = build_elements(testscenes.opposed_squares(), element_size=0.5)
    assert one.n_back == 0 and np.all(one.tri_element_back == -1)


def test_element_estimate_before_building():
    """The up-front element estimate (memory checks) is area / target area; what is built differs by
    the rounding of the grid: per-edge ceilings for quads (within 30% here) and n^2 sub-triangles
    per triangle, n rounded in log space (a factor of at most 2 either way: r in [n^2, n(n+1)])."""
    from radiosity_cl.geometry.elements import estimate_element_count

    for make, kw, f in (
        (testscenes.cornell_like, dict(elements=500), 1.3),
        (testscenes.closed_box, dict(element_size=0.1), 1.3),
        (lambda: testscenes.sphere_inside(subdivisions=3), dict(elements=2000), 2.0),
    ):
        sc = make()
        est = estimate_element_count(sc, **kw)
        n = build_elements(sc, **kw).n_elements
        assert n / f <= est <= f * n, (est, n, kw)


REPO = Path(__file__).resolve().parents[2]


def _load(name):
    import radiosity_cl  # noqa: PLC0415

    if name.endswith(".xml"):
        return radiosity_cl.load_file(str(REPO / "tests" / "data" / "scenes" / name))
    return radiosity_cl.load_file(str(REPO / "scenes" / name / "scene.xml"))


def _check_budget(scene, n):
    m = build_elements(scene, elements=n)
    # every element counts: back sides of two-sided surfaces and the contact cut's pieces too
    assert 0.9 * n <= m.n_elements <= 1.1 * n, (n, m.n_elements, m.element_rules)
    r = m.element_rules
    assert r["subdivision"] + r["contact_cuts"] + r["back_sides"] + r["adaptive_refinement"] == m.n_elements
    assert r["back_sides"] == m.n_back
    A0 = np.bincount(scene.tri_shape, scene.tri_areas().astype(np.float64), len(scene.shapes))
    A1 = np.bincount(m.scene.tri_shape, m.scene.tri_areas().astype(np.float64), len(scene.shapes))
    assert np.allclose(A0, A1, rtol=1e-5)


@pytest.mark.parametrize("name", ["cornell_box", "cornell_glossy", "two_rooms.xml"])
@pytest.mark.parametrize("n", [64, 100, 256, 1000, 4000])
def test_element_budget_is_honoured(name, n):
    """``elements=N`` gives N elements within 10% on the bundled scenes."""
    _check_budget(_load(name), n)


# the bathroom's contact cut makes cells thinner than its tolerance (under fixtures of
# millimetre triangles), and the fan of such a cell can fold: ~2300 of 617k pieces turn over,
# and its smallest shapes gain up to 2e-4 of their area
_FOLDS = pytest.mark.xfail(strict=True, reason="contact cut folds cells thinner than its tolerance")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["office", pytest.param("bathroom", marks=_FOLDS)])
@pytest.mark.parametrize("n", [1000, 2500])
def test_element_budget_is_honoured_on_interiors(name, n):
    _check_budget(_load(name), n)


@pytest.mark.parametrize("name", ["cornell_box", "cornell_glossy", "two_rooms.xml"])
def test_element_to_source_triangle_map(name):
    """``tri_origin`` / ``tri_origin_bary`` place every refined vertex on its source triangle:
    the source corners weighted by the barycentric coordinates give the refined corners (up to
    the bilinear-vs-affine difference of non-parallelogram quads), the refined centroid lies in
    the source triangle, on the same shape."""
    s = _load(name)
    m = build_elements(s)
    S = s.vertices[s.triangles[m.tri_origin]].astype(np.float64)
    rec = np.einsum("tck,tkj->tcj", m.tri_origin_bary.astype(np.float64), S)
    P = m.scene.vertices[m.scene.triangles].astype(np.float64)
    diag = np.linalg.norm(s.vertices.max(0) - s.vertices.min(0))
    assert np.abs(rec - P).max() < 1e-4 * diag
    assert (m.tri_origin_bary.mean(1) > -1e-5).all()
    assert (s.tri_shape[m.tri_origin] == m.scene.tri_shape).all()


def _lamps_scene(n_lamps):
    """A floor under *n_lamps* small square emitters (2 triangles each) in a row."""
    lamps = "".join(
        f"""<shape type="rectangle"><transform name="to_world"><scale value="{0.4 / n_lamps:.4f}"/>
        <rotate x="1" angle="180"/><translate x="{-1 + 2 * (i + 0.5) / n_lamps:.4f}" z="1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5"/></emitter></shape>"""
        for i in range(n_lamps)
    )
    return loader.load_string(
        f"""<scene version="3.0.0"><shape type="rectangle"><bsdf type="diffuse"/></shape>{lamps}</scene>"""
    )


@pytest.mark.parametrize("n_lamps", [1, 12])
def test_mesh_asks_its_source_whether_to_build_a_light_tree(n_lamps):
    """The radiosity mesh cuts each emitter into pieces a light tree cannot tell apart; whether the
    renderer builds one is decided by the source scene's emitters (2 or 24 triangles here), not by
    the pieces (which pass the tree's threshold at a few hundred elements)."""
    s = _lamps_scene(n_lamps)
    m = build_elements(s, elements=400)
    pieces = int((m.scene.tri_emission().max(1) > 0).sum())
    assert pieces > scene_mod.LIGHT_TREE_MIN_EMITTERS  # the pieces alone would ask for a tree
    assert ("lighttree" in m.scene.features()) == ("lighttree" in s.features()) == (n_lamps == 12)

"""The renderer reads the radiosity solution through the element lookup (kernels/element_lookup.h)
on hits on the SCENE's triangles, and builds no BVH but the scene's.

Oracles: (1) the refined triangle and its barycentrics that a ray cast over the REFINED triangles
(a BVH over ``mesh.scene``, built here for the test only) finds for the same ray: the values
interpolated there by numpy must equal the kernel's (vertex_values_at, element_values_probe) but
where the point lies on an edge between two refined triangles; (2) a count of the host BVH builds
of a render with its radiosity pass; (3) the same render from a solution saved and loaded (whose
mesh does not record its source triangles) is the same image.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

import radiosity_cl
from radiosity_cl.device.launch import LOCAL_SIZE, padded
from radiosity_cl.geometry import bvh as _bvh
from radiosity_cl.geometry import element_lookup
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity.solution import Solution
from radiosity_cl.render import api, buffers
from tests.kernels.test_element_hit import hits_on_scene_and_mesh

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
DATA = Path(__file__).resolve().parents[1] / "data"


def _probe(ctx, scene, elements, prim, u, v, back):
    sb = buffers.scene_buffers(ctx, scene, elements=elements)
    prog = ctx.program("render.cl", defines={"RCL_METHOD_TWOPASS": 1})
    q = np.zeros((len(prim), 4), np.float32)
    q.view(np.int32)[:, 0] = prim
    q[:, 1], q[:, 2] = u, v
    q.view(np.int32)[:, 3] = back
    mf = cl.mem_flags
    bq = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=q)
    out = np.empty((len(prim), 4), np.float32)
    bo = cl.Buffer(ctx.cl, mf.WRITE_ONLY, out.nbytes)
    k = ctx.kernel(prog, "element_values_probe")
    ctx.launch("probe", k, (padded(len(prim)),), (LOCAL_SIZE,), *sb.args, bq, np.int32(len(prim)), bo)
    cl.enqueue_copy(ctx.queue, out, bo)
    ctx.queue.finish()
    return out


def _edge_distance(V, p):
    """Distance of points p (n, 3) to the nearest edge of triangles V (n, 3, 3) over the edge's length."""
    d = np.full(len(p), np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        e = V[:, b] - V[:, a]
        t = np.clip(np.einsum("ij,ij->i", p - V[:, a], e) / np.einsum("ij,ij->i", e, e), 0, 1)
        d = np.minimum(d, np.linalg.norm(p - (V[:, a] + t[:, None] * e), axis=1) / np.linalg.norm(e, axis=1))
    return d


@pytest.mark.parametrize("scene_name, elements", [("cornell_box", 3000), ("cornell_glossy", 1500)])
def test_values_at_a_scene_hit_are_the_refined_triangles(ctx, scene_name, elements):
    scene = radiosity_cl.load_file(str(SCENES_DIR / scene_name / "scene.xml"))
    mesh = build_elements(scene, elements=elements)
    assert mesh.split_stats is not None  # the boxes' contacts cut the floor's elements
    rng = np.random.default_rng(7)
    Vn = len(mesh.scene.vertices)
    front, back = rng.uniform(1, 2, (Vn, 3)), rng.uniform(3, 4, (Vn, 3))
    el = buffers.RenderElements(
        triangles=mesh.scene.triangles,
        tri_element=mesh.tri_element,
        vertex_values=front,
        vertex_values_back=back,
        lookup=element_lookup.cached(mesh),
        n_vertices=Vn,
    )
    org, d, hs, hr = hits_on_scene_and_mesh(ctx, scene, mesh, rng)
    n = len(org)
    hit = (hs["prim"] >= 0) & (hr["prim"] >= 0) & np.isclose(hs["t"], hr["t"], rtol=1e-4, atol=1e-5)
    assert hit.mean() > 0.5
    side = rng.integers(0, 2, n).astype(np.int32)
    got = _probe(ctx, scene, el, hs["prim"][hit], hs["u"][hit], hs["v"][hit], side[hit])
    # numpy: the refined hit's own barycentrics, on the side asked for
    rt = hr["prim"][hit]
    tv = mesh.scene.triangles[rt].astype(np.int64)
    b1, b2 = hr["u"][hit].astype(np.float64), hr["v"][hit].astype(np.float64)
    vals = np.where(side[hit][:, None, None] == 1, back[tv], front[tv])
    want = (1 - b1 - b2)[:, None] * vals[:, 0] + b1[:, None] * vals[:, 1] + b2[:, None] * vals[:, 2]
    err = np.abs(got[:, :3] - want).max(1)
    elem_ok = got[:, 3] == mesh.tri_element[rt]
    # a refined edge: either triangle may be found; the values agree there where the vertices are
    # shared, not across a contact cut's T-junction
    V = mesh.scene.vertices.astype(np.float64)[tv]
    p = org[hit].astype(np.float64) + hs["t"][hit][:, None] * d[hit]
    on_edge = _edge_distance(V, p) < 1e-3
    bad = ~on_edge & ((err > 2e-5 * 4) | ~elem_ok)
    assert not bad.any(), (int(bad.sum()), float(err[~on_edge].max()))
    assert (~on_edge).mean() > 0.9
    assert (on_edge & ~elem_ok).sum() <= 2e-3 * hit.sum()


def _count_builds(monkeypatch):
    calls = []
    real = _bvh.build

    def counting(*a, **k):
        calls.append(len(a[1]))
        return real(*a, **k)

    monkeypatch.setattr(_bvh, "build", counting)
    return calls


@pytest.mark.parametrize(
    "method, kw",
    [
        ("two-pass", {}),
        ("rushmeier", {}),
        ("reichert", {}),
        ("reichert", {"lightcut_threshold": None}),
        ("irradiance-cache", {}),
    ],
)
def test_render_with_its_radiosity_pass_builds_one_bvh(ctx, monkeypatch, method, kw):
    """On-the-fly solve and render: the first pass, the render kernels, the gather's visibility
    rays and the irradiance cache all trace the scene's one BVH (no build over refined triangles)."""
    calls = _count_builds(monkeypatch)
    tables = []
    real_table = element_lookup.build
    monkeypatch.setattr(element_lookup, "build", lambda *a, **k: tables.append(1) or real_table(*a, **k))
    s = radiosity_cl.load_file(str(SCENES_DIR / "cornell_box" / "scene.xml"))
    img, aovs = api.render(
        ctx,
        s,
        method=method,
        spp=1,
        width=12,
        height=12,
        elements=300,
        seed=2,
        aovs=("element",),
        info=True,
        **kw,
    )
    assert np.isfinite(img).all() and img.max() > 0
    assert calls == [len(s.triangles)], calls
    assert len(tables) == 1  # the first pass's element lookup is the renderer's
    assert aovs["element"].max() >= 0


def test_loaded_solution_renders_the_same(ctx, tmp_path, monkeypatch):
    """``render --solution``: a saved and loaded solution (no tri_source: the lookup finds its
    source triangles again) gives the image and element ids of the solution it was saved from."""
    s = radiosity_cl.load_file(str(SCENES_DIR / "cornell_box" / "scene.xml"))
    sol = ctx.solve(s, elements=400, seed=3, solver="jacobi")
    assert sol.mesh.split_stats is not None
    path = tmp_path / "sol.npz"
    sol.save(path)
    loaded = Solution.load(path, s)
    assert loaded.mesh.tri_source is None
    # the source triangles found again are the builder's (but on the rectangles' and cubes' grids,
    # -1 for both: build() finds those geometrically)
    rec = element_lookup.recover_tri_source(ctx, loaded.mesh)
    np.testing.assert_array_equal(rec, sol.mesh.tri_source)
    kw = dict(method="two-pass", spp=2, width=16, height=16, seed=4, aovs=("element", "indirect"))
    a, aa = api.render(ctx, s, solution=sol, **kw)
    calls = _count_builds(monkeypatch)
    b, ab = api.render(ctx, s, solution=loaded, **kw)
    assert calls == []  # the scene's BVH is the first pass's
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(aa["element"], ab["element"])
    np.testing.assert_array_equal(aa["indirect"], ab["indirect"])


def test_render_cli_with_a_saved_solution(tmp_path):
    from radiosity_cl import cli

    scene = str(DATA / "render" / "cornell_small.xml")
    sol = tmp_path / "s.npz"
    assert cli.main(["solve", scene, "-o", str(sol), "--elements", "60"]) in (0, None)
    out = tmp_path / "x.exr"
    rc = cli.main(
        [
            "render",
            scene,
            "--solution",
            str(sol),
            "-o",
            str(out),
            "--width",
            "8",
            "--height",
            "8",
            "--spp",
            "1",
        ]
    )
    assert rc in (0, None) and out.is_file()


def test_values_inside_every_child_office(ctx):
    """A point well inside every (child, parent) pair of the office's table: the kernel's values are
    numpy's interpolation at the barycentrics of the same 3D point in the refined triangle."""
    scene = radiosity_cl.load_file(str(SCENES_DIR / "office" / "scene.xml"))
    mesh = build_elements(scene, elements=1500)
    lk = element_lookup.cached(mesh)
    # each pair's parent: the source triangle whose cell lists it
    parent = np.repeat(np.arange(len(lk.tri_info)), 0)
    cells = np.repeat(np.arange(len(lk.cell_start) - 1), np.diff(lk.cell_start))
    first_cell = lk.tri_info[:, 0]
    has = lk.tri_info[:, 1] > 0
    tri_of_cell = np.searchsorted(first_cell[has], cells, side="right") - 1
    parent = np.full(len(lk.child), -1)
    parent[lk.cand] = np.flatnonzero(has)[tri_of_cell]
    assert (parent >= 0).all()
    rng = np.random.default_rng(3)
    w = rng.dirichlet((4, 4, 4), len(parent))
    c = lk.child.astype(np.float64)
    cx = np.stack([c[:, 0, 0], c[:, 0, 2], c[:, 1, 0]], 1)
    cy = np.stack([c[:, 0, 1], c[:, 0, 3], c[:, 1, 1]], 1)
    u, v = (w * cx).sum(1), (w * cy).sum(1)
    Vn = len(mesh.scene.vertices)
    vals = rng.uniform(1, 2, (Vn, 3))
    el = buffers.RenderElements(
        triangles=mesh.scene.triangles,
        tri_element=mesh.tri_element,
        vertex_values=vals,
        vertex_values_back=None,
        lookup=lk,
        n_vertices=Vn,
    )
    got = _probe(ctx, scene, el, parent, u, v, np.zeros(len(u), np.int32))
    S = scene.vertices.astype(np.float64)[scene.triangles[parent].astype(np.int64)]
    p = (1 - u - v)[:, None] * S[:, 0] + u[:, None] * S[:, 1] + v[:, None] * S[:, 2]
    rt = lk.child.view(np.int32)[:, 1, 2]
    R = mesh.scene.vertices.astype(np.float64)[mesh.scene.triangles[rt].astype(np.int64)]
    e1, e2, q = R[:, 1] - R[:, 0], R[:, 2] - R[:, 0], p - R[:, 0]
    d00, d01, d11 = (np.einsum("ij,ij->i", a, b) for a, b in ((e1, e1), (e1, e2), (e2, e2)))
    d20, d21 = np.einsum("ij,ij->i", q, e1), np.einsum("ij,ij->i", q, e2)
    den = d00 * d11 - d01 * d01
    b1, b2 = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    tv = mesh.scene.triangles[rt].astype(np.int64)
    want = (
        (1 - b1 - b2)[:, None] * vals[tv[:, 0]] + b1[:, None] * vals[tv[:, 1]] + b2[:, None] * vals[tv[:, 2]]
    )
    # children that overlap (a quad grid's cell in two source triangles) may be found for each
    # other: compare where the kernel names this pair's element
    same = got[:, 3] == mesh.tri_element[rt]
    assert same.mean() > 0.99
    # the point's barycentrics in the child come from float32 (u, v) and corners in the source
    # triangle's barycentrics (~6e-8 absolute): a sliver child narrower than ~1e-4 there (a few of
    # the office's large floor triangles' contact cuts) cannot resolve them, as the hit itself
    # (float32 u, v) cannot: those are left out
    ex = np.stack([cx[:, 1] - cx[:, 0], cx[:, 2] - cx[:, 1], cx[:, 0] - cx[:, 2]], 1)
    ey = np.stack([cy[:, 1] - cy[:, 0], cy[:, 2] - cy[:, 1], cy[:, 0] - cy[:, 2]], 1)
    det = np.abs(ex[:, 0] * -ey[:, 2] - ey[:, 0] * -ex[:, 2])
    width = det / np.sqrt(ex**2 + ey**2).max(1)
    # (their error grows as ~1e-8 / width): children wider than 1e-3 must all agree, those wider
    # than 1e-4 but for a few
    wide = width > 1e-3
    assert wide.mean() > 0.95
    err = np.abs(got[:, :3] - want).max(1)
    assert err[same & wide].max() < 1e-4, err[same & wide].max()
    assert np.mean(err[same & (width > 1e-4)] > 1e-4) < 1e-3


def test_flipped_children_read_their_vertices_in_order(ctx):
    """The table stores a child's corners counter-clockwise, with flip = 1 where that is its
    vertices 0, 2, 1. Reversing the winding of some refined triangles (and flagging their children)
    must not change the values anywhere (the real meshes' flipped children are a few slivers)."""
    scene = radiosity_cl.load_file(str(SCENES_DIR / "cornell_box" / "scene.xml"))
    mesh = build_elements(scene, elements=800)
    lk = element_lookup.cached(mesh)
    rng = np.random.default_rng(11)
    Vn = len(mesh.scene.vertices)
    vals = rng.uniform(1, 2, (Vn, 3))
    tris = mesh.scene.triangles.copy()
    rev = rng.random(len(tris)) < 0.5
    tris[rev] = tris[rev][:, [0, 2, 1]]
    child = lk.child.copy()
    child.view(np.int32)[:, 1, 3] = rev[child.view(np.int32)[:, 1, 2]]
    flipped = dataclasses.replace(lk, child=child)

    def elements(t, table):
        return buffers.RenderElements(t, mesh.tri_element, vals, None, table, Vn)

    T = len(scene.triangles)
    prim = rng.integers(0, T, 20_000)
    u, v = rng.random(len(prim)), rng.random(len(prim))
    out = u + v > 1
    u[out], v[out] = 1 - u[out], 1 - v[out]
    side = np.zeros(len(prim), np.int32)
    a = _probe(ctx, scene, elements(mesh.scene.triangles, lk), prim, u, v, side)
    b = _probe(ctx, scene, elements(tris, flipped), prim, u, v, side)
    assert np.all(a[:, 3] == b[:, 3])
    np.testing.assert_allclose(b[:, :3], a[:, :3], rtol=0, atol=2e-6)


def test_recovered_table_reads_like_the_builders_office(ctx):
    """The office's contact cuts leave slivers whose normals are poor: the recovery's second rays
    place all but a few, and a table from the recovered source triangles reads the values the
    builder's table reads at random points of the scene's triangles (but at those few)."""
    scene = radiosity_cl.load_file(str(SCENES_DIR / "office" / "scene.xml"))
    mesh = build_elements(scene, elements=1500)
    loaded = dataclasses.replace(mesh, tri_source=None)
    rec = element_lookup.recover_tri_source(ctx, loaded)
    assert np.mean(rec == mesh.tri_source) > 0.995
    assert np.mean(rec == element_lookup.UNPLACED) < 5e-3
    rng = np.random.default_rng(5)
    Vn = len(mesh.scene.vertices)
    vals = rng.uniform(1, 2, (Vn, 3))

    def elements(m):
        return buffers.RenderElements(
            mesh.scene.triangles, mesh.tri_element, vals, None, element_lookup.build(m, ctx), Vn
        )

    prim = rng.integers(0, len(scene.triangles), 30_000)
    u, v = rng.random(len(prim)), rng.random(len(prim))
    out = u + v > 1
    u[out], v[out] = 1 - u[out], 1 - v[out]
    side = np.zeros(len(prim), np.int32)
    a = _probe(ctx, scene, elements(mesh), prim, u, v, side)
    b = _probe(ctx, scene, elements(loaded), prim, u, v, side)
    same = a[:, 3] == b[:, 3]
    # a heuristic's regression bound, not a statistical one: 0.99877 with the HLBVH builder (the
    # recovery's rays decide ties between coplanar neighbours by the tree: 30 of the 42 source
    # triangles it misplaces are coplanar with the right one), above 0.999 with the SAH builder
    assert same.mean() > 0.998
    assert np.mean(np.abs(a[same, :3] - b[same, :3]).max(1) > 1e-5) < 1e-3

"""The first pass's element lookup (kernels/element_hit.h, geometry/element_lookup.py).

Oracle: the refined triangle that contains a point, found by tracing the same ray against a BVH
over the REFINED triangles (the engine's ray cast over ``mesh.scene``, which names refined
triangles directly), compared with the lookup from the hit on the SOURCE scene's BVH. Rays from
the interior of the scene in uniform directions; the two may disagree only where the point lies
on an edge shared by two refined triangles (within float rounding of it), which the test measures
as the distance to the refined triangle's nearest edge.
"""

from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

from radiosity_cl.device.launch import LOCAL_SIZE, padded
from radiosity_cl.geometry import raycast
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity.formfactors import DeviceMesh

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"


def _locate(ctx, dm, prim, u, v):
    mf = cl.mem_flags
    n = len(prim)
    bp = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=prim.astype(np.int32))
    uv = np.stack([u, v], 1).astype(np.float32)
    bu = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=uv)
    bo = cl.Buffer(ctx.cl, mf.WRITE_ONLY, 4 * n)
    k = cl.Kernel(dm.program, "element_hit_locate")
    ctx.launch("element_hit_locate", k, (padded(n),), (LOCAL_SIZE,), *dm.eh_args, bp, bu, np.int32(n), bo)
    out = np.empty(n, np.int32)
    cl.enqueue_copy(ctx.queue, out, bo)
    return out


def _edge_distance(mesh, tri, p):
    """Distance of points p (n, 3) to the nearest edge of refined triangles tri (n,), relative to
    the triangle's size."""
    V = mesh.scene.vertices.astype(np.float64)[mesh.scene.triangles[tri].astype(np.int64)]
    d = np.full(len(p), np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        e = V[:, b] - V[:, a]
        t = np.clip(np.einsum("ij,ij->i", p - V[:, a], e) / np.einsum("ij,ij->i", e, e), 0, 1)
        q = V[:, a] + t[:, None] * e
        d = np.minimum(d, np.linalg.norm(p - q, axis=1))
    size = np.linalg.norm(V[:, 1] - V[:, 0], axis=1)
    return d / np.maximum(size, 1e-30)


def _outside(mesh, tri, p):
    """How far p (n, 3) is outside refined triangle tri (n,) in barycentric units (0 inside)."""
    V = mesh.scene.vertices.astype(np.float64)[mesh.scene.triangles[tri].astype(np.int64)]
    e1, e2, q = V[:, 1] - V[:, 0], V[:, 2] - V[:, 0], p - V[:, 0]
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    d20, d21 = np.einsum("ij,ij->i", q, e1), np.einsum("ij,ij->i", q, e2)
    den = d00 * d11 - d01 * d01
    b1 = (d11 * d20 - d01 * d21) / den
    b2 = (d00 * d21 - d01 * d20) / den
    return np.maximum(0.0, -np.minimum(np.minimum(b1, b2), 1 - b1 - b2))


@pytest.mark.parametrize(
    "scene_name, elements",
    [("cornell_box", 4000), ("cornell_glossy", 1500), ("office", 1500)],
)
def test_lookup_finds_the_refined_triangle(ctx, scene_name, elements):
    import radiosity_cl

    scene = radiosity_cl.load_file(str(SCENES_DIR / scene_name / "scene.xml"))
    mesh = build_elements(scene, elements=elements)
    dm = DeviceMesh(ctx, mesh)
    rng = np.random.default_rng(5)
    org, d, hs, hr = hits_on_scene_and_mesh(ctx, scene, mesh, rng)
    hit = (hs["prim"] >= 0) & (hr["prim"] >= 0)
    assert hit.mean() > 0.5
    # the same surface point from both BVHs (the refined triangles lie in the source ones)
    assert np.allclose(hs["t"][hit], hr["t"][hit], rtol=1e-4, atol=1e-5)
    found = _locate(ctx, dm, hs["prim"][hit], hs["u"][hit], hs["v"][hit])
    want = hr["prim"][hit]
    assert np.all(found >= 0)
    p = org[hit].astype(np.float64) + hs["t"][hit][:, None] * d[hit]
    # the refined triangle found contains the point (within rounding of the hit)
    assert np.all(_outside(mesh, found, p) < 1e-4)
    # and names the element the refined BVH found, but on the edge between two refined triangles
    # or where the scene has coincident triangles (the two BVHs may pick either; the office has some)
    src = mesh.tri_source[want]
    same = (src < 0) | (src == hs["prim"][hit])
    assert same.mean() > 0.99
    bad = np.flatnonzero(same & (mesh.tri_element[found] != mesh.tri_element[want]))
    near = np.minimum(_edge_distance(mesh, found[bad], p[bad]), _edge_distance(mesh, want[bad], p[bad]))
    assert np.all(near < 1e-3), (len(bad), near.max() if len(bad) else 0)
    assert len(bad) <= 2e-3 * hit.sum(), len(bad)


def hits_on_scene_and_mesh(ctx, scene, mesh, rng, n=20_000):
    """n random rays from the middle of *scene*'s box, in every direction (origins, directions), and
    their closest hits on the scene's own triangles and on the element mesh's refined ones."""
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    org = (lo + (hi - lo) * rng.uniform(0.2, 0.8, (n, 3))).astype(np.float32)
    d = rng.normal(size=(n, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    return (
        org,
        d,
        raycast.intersect(ctx, scene, org, d, frame="render"),
        raycast.intersect(ctx, mesh.scene, org, d, frame="render"),
    )

"""The solution object and file (radiosity/solution.py): per-vertex averaging, save/load round
trip, and refusal of files made for another scene, of another version, or corrupted."""

import json

import numpy as np
import pytest

from radiosity_cl.errors import SolutionError
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import solution as solmod
from radiosity_cl.radiosity import testscenes
from radiosity_cl.radiosity.solution import Solution, vertex_average


def _solution(scene, rng):
    mesh = build_elements(scene, elements=120)
    N = mesh.n_elements
    E = mesh.emission
    H_d = rng.random((N, 3)).astype(np.float32)
    H_i = rng.random((N, 3)).astype(np.float32)
    B = (E + mesh.rho * (H_d + H_i)).astype(np.float32)
    stats = dict(iterations=3, residuals=[1.0, 0.1, 0.01], timings=dict(total=0.5), error_bound=float("inf"))
    return Solution.from_arrays(mesh, E, B, H_d, H_i, stats)


def test_vertex_average_area_weighted():
    mesh = build_elements(testscenes.opposed_squares(), element_size=0.5)  # 2x2 per square
    vals = np.arange(mesh.n_elements * 3, dtype=np.float64).reshape(-1, 3)
    out = vertex_average(mesh, vals)
    v = mesh.scene.vertices
    # centre vertex of the bottom square touches its 4 equal elements: the plain mean
    k = np.flatnonzero(np.all(np.isclose(v, [0.5, 0.5, 0]), axis=1))
    assert len(k) == 1
    bottom = mesh.shape == 0
    assert np.allclose(out[k[0]], vals[bottom].mean(0))
    # a corner vertex touches one element only
    k = np.flatnonzero(np.all(np.isclose(v, [0, 0, 0]), axis=1))[0]
    e = mesh.tri_element[np.any(mesh.scene.triangles == k, axis=1)][0]
    assert np.allclose(out[k], vals[e])
    # unequal areas: weights are areas
    mesh.area[:] = 1.0
    mesh.area[0] = 3.0
    out = vertex_average(mesh, vals)
    nb = np.unique(mesh.tri_element[np.any(mesh.scene.triangles == mesh.corners[0][2], axis=1)])
    w = mesh.area[nb]
    assert np.allclose(out[mesh.corners[0][2]], (w[:, None] * vals[nb]).sum(0) / w.sum())


def test_round_trip(tmp_path, rng):
    scene = testscenes.cornell_like()
    sol = _solution(scene, rng)
    path = tmp_path / "s.npz"
    sol.save(path)
    back = Solution.load(path, testscenes.cornell_like())  # an equal scene built afresh
    for name in ("E", "B", "H_direct", "H_indirect", "vertex_H_indirect", "vertex_B_reflected"):
        assert np.array_equal(getattr(back, name), getattr(sol, name)), name
    m, mb = sol.mesh, back.mesh
    for name in (
        "tri_element",
        "area",
        "normal",
        "centroid",
        "shape",
        "bsdf",
        "rho",
        "emission",
        "corners",
        "elem_tri_start",
        "elem_tris",
    ):
        assert np.array_equal(getattr(mb, name), getattr(m, name)), name
    assert np.array_equal(mb.scene.vertices, m.scene.vertices)
    assert np.array_equal(mb.scene.triangles, m.scene.triangles)
    assert [(s.first_tri, s.tri_count) for s in mb.scene.shapes] == [
        (s.first_tri, s.tri_count) for s in m.scene.shapes
    ]
    assert all(np.array_equal(a.quads, b.quads) for a, b in zip(mb.scene.shapes, m.scene.shapes))
    assert back.stats["residuals"] == [1.0, 0.1, 0.01] and back.stats["error_bound"] == float("inf")
    assert back.scene_hash == scene.content_hash()
    assert not list(tmp_path.glob(".*tmp*"))  # atomic write left nothing behind


def test_refuses_foreign_scene(tmp_path, rng):
    sol = _solution(testscenes.cornell_like(), rng)
    path = tmp_path / "s.npz"
    sol.save(path)
    with pytest.raises(SolutionError, match="another scene"):
        Solution.load(path, testscenes.cornell_like(rho_white=0.6))
    with pytest.raises(SolutionError, match="another scene"):
        Solution.load(path, testscenes.cornell_like(light=11.0))


def test_refuses_other_version_corrupt_and_missing(tmp_path, rng, monkeypatch):
    scene = testscenes.cornell_like()
    sol = _solution(scene, rng)
    path = tmp_path / "s.npz"
    current = solmod.FORMAT_VERSION
    monkeypatch.setattr(solmod, "FORMAT_VERSION", 99)
    sol.save(path)
    monkeypatch.setattr(solmod, "FORMAT_VERSION", current)
    with pytest.raises(SolutionError, match="version 99"):
        Solution.load(path, scene)
    # modified array -> checksum mismatch
    sol.save(path)
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["B"] = d["B"] * 1.01
    np.savez(path, **d)
    with pytest.raises(SolutionError, match="checksum"):
        Solution.load(path, scene)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(SolutionError, match="not a valid"):
        Solution.load(tmp_path / "junk.npz", scene)
    with pytest.raises(SolutionError, match="not found"):
        Solution.load(tmp_path / "nope.npz", scene)
    np.savez(tmp_path / "other.npz", header=np.array(json.dumps(dict(magic="x"))))
    with pytest.raises(SolutionError, match="not a radiosity-cl"):
        Solution.load(tmp_path / "other.npz", scene)


def _twosided_wall_scene():
    """A light square below (z = 0, facing +z) and a two-sided unit wall at z = 1 (front facing -z)."""
    sc = testscenes.quads_scene(
        [[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]]],
        emission=[[1, 1, 1], [0, 0, 0]],
    )
    sc.bsdfs[1].twosided = True
    return sc


def test_back_side_vertex_arrays(tmp_path, rng):
    """The per-vertex back-side arrays average the BACK elements of a two-sided surface (here set to
    known values) and equal the front arrays on one-sided surfaces; they survive the file."""
    scene = _twosided_wall_scene()
    mesh = build_elements(scene, element_size=0.5)  # 4 + 4 front elements, 4 back elements
    assert mesh.n_elements == 12 and mesh.n_back == 4
    N = mesh.n_elements
    E = mesh.emission
    H_i = rng.random((N, 3)).astype(np.float32)
    H_i[mesh.is_back] = 7.0  # every back element: 7
    sol = Solution.from_arrays(mesh, E, E + mesh.rho * H_i, np.zeros((N, 3), np.float32), H_i, {})
    wall_vertices = np.unique(mesh.scene.triangles[mesh.tri_element_back >= 0])
    light_vertices = np.unique(mesh.scene.triangles[mesh.tri_element_back < 0])
    assert np.allclose(sol.vertex_H_indirect_back[wall_vertices], 7.0)
    assert not np.allclose(sol.vertex_H_indirect[wall_vertices], 7.0)
    assert np.array_equal(sol.vertex_H_indirect_back[light_vertices], sol.vertex_H_indirect[light_vertices])
    assert np.array_equal(sol.vertex_B_reflected_back[light_vertices], sol.vertex_B_reflected[light_vertices])
    assert np.allclose(sol.vertex_B_reflected_back[wall_vertices], 0.5 * 7.0)
    path = tmp_path / "s.npz"
    sol.save(path)
    back = Solution.load(path, _twosided_wall_scene())
    for name in ("vertex_H_indirect_back", "vertex_B_reflected_back"):
        assert np.array_equal(getattr(back, name), getattr(sol, name)), name
    for name in ("tri_element_back", "back_element", "front_element"):
        assert np.array_equal(getattr(back.mesh, name), getattr(mesh, name)), name


def test_one_sided_back_arrays_are_the_front_arrays(rng):
    sol = _solution(testscenes.cornell_like(), rng)
    assert sol.mesh.n_back == 0 and np.all(sol.mesh.tri_element_back == -1)
    assert np.array_equal(sol.vertex_H_indirect_back, sol.vertex_H_indirect)
    assert np.array_equal(sol.vertex_B_reflected_back, sol.vertex_B_reflected)

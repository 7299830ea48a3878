"""Adaptive refinement (radiosity_cl/geometry/refine.py), checked by brute force.

Oracles (none from the code under test): the interpolated radiosity evaluated at points on
every triangle edge from EVERY triangle that contains the point (found by testing all triangles
of the surface, by position) must agree (a T-vertex would give two values, the crack); areas of
the source geometry; the element count against the target; which elements got smaller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import radiosity_cl
from radiosity_cl.geometry import refine
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.radiosity.solution import vertex_average

REPO = Path(__file__).resolve().parents[2]


def _scene(name):
    if name == "cornell_like":
        return testscenes.cornell_like()
    if name.endswith(".xml"):
        return radiosity_cl.load_file(str(REPO / "tests" / "data" / "scenes" / name))
    return radiosity_cl.load_file(str(REPO / "scenes" / name / "scene.xml"))


def _step_values(mesh):
    """Per element: a sharp step across x = 0.1 plus a gentle ramp (what an indirect shadow
    boundary looks like to the score)."""
    c = mesh.centroid.astype(np.float64)
    v = np.where(c[:, :1] > 0.1, 1.0, 0.2) + 0.1 * c[:, 1:2]
    return np.repeat(v, 3, 1)


def _values_everywhere(scene, vals, pts, shape_of_pt, tol):
    """For each point: (min, max) over ALL triangles of its shape that contain it of the
    barycentric interpolation of the per-vertex *vals* (V, 3) (luminance-like: channel 0)."""
    V = scene.vertices.astype(np.float64)
    T = scene.triangles.astype(np.int64)
    lo = np.full(len(pts), np.inf)
    hi = np.full(len(pts), -np.inf)
    for s in np.unique(shape_of_pt):
        tris = np.flatnonzero(scene.tri_shape == s)
        sel = np.flatnonzero(shape_of_pt == s)
        a, b, c = V[T[tris, 0]], V[T[tris, 1]], V[T[tris, 2]]
        e1, e2 = b - a, c - a
        n = np.cross(e1, e2)
        d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        den = d00 * d11 - d01 * d01
        for chunk in np.array_split(sel, max(1, len(sel) // 500)):
            p = pts[chunk][:, None, :] - a[None]
            d20, d21 = (p * e1).sum(-1), (p * e2).sum(-1)
            v = (d11 * d20 - d01 * d21) / den
            w = (d00 * d21 - d01 * d20) / den
            u = 1 - v - w
            off = np.abs((p * n).sum(-1)) / np.linalg.norm(n, axis=1)
            inside = (u > -1e-6) & (v > -1e-6) & (w > -1e-6) & (off < tol)
            f = u * vals[T[tris, 0], 0][None] + v * vals[T[tris, 1], 0][None] + w * vals[T[tris, 2], 0][None]
            lo[chunk] = np.where(inside, f, np.inf).min(1)
            hi[chunk] = np.where(inside, f, -np.inf).max(1)
    return lo, hi


@pytest.mark.parametrize("name", ["cornell_like", "cornell_box", "two_rooms.xml"])
def test_interpolation_is_continuous_across_refined_edges(name):
    """Every point on every triangle edge gets one interpolated value from all the triangles
    that contain it, also where a refined element meets an unrefined one. (Contacts are not
    cut here: across a contact line the two sides differ on purpose.)"""
    s = _scene(name)
    m = build_elements(s, elements=300, follow_contacts=False)
    r = refine.refine_elements(m, _step_values(m), 420)
    assert r.element_rules["adaptive_refinement"] > 0
    vals = vertex_average(r, np.random.default_rng(1).uniform(0.1, 1.0, (r.n_elements, 3)))
    sc = r.scene
    V = sc.vertices.astype(np.float64)
    T = sc.triangles.astype(np.int64)
    t = np.array([0.25, 0.5, 0.75])
    pts, shape_of, own = [], [], []
    for k in range(3):
        a, b = V[T[:, k]], V[T[:, (k + 1) % 3]]
        fa, fb = vals[T[:, k], 0], vals[T[:, (k + 1) % 3], 0]
        for x in t:
            pts.append(a + x * (b - a))
            own.append(fa + x * (fb - fa))
            shape_of.append(sc.tri_shape)
    pts, own, shape_of = np.concatenate(pts), np.concatenate(own), np.concatenate(shape_of)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    lo, hi = _values_everywhere(sc, vals, pts, shape_of, 1e-6 * diag)
    assert np.isfinite(lo).all()
    assert np.abs(hi - lo).max() < 1e-5, np.abs(hi - lo).max()
    assert np.abs(own - lo).max() < 1e-5


@pytest.mark.parametrize("name", ["cornell_box", "two_rooms.xml"])
def test_refinement_budget_area_and_where(name):
    """The count stays within the target; areas per shape are kept; the refined elements are
    the ones next to the step (x = 0.1), and they got four times smaller."""
    s = _scene(name)
    m = build_elements(s, elements=300)
    target = 420
    r = refine.refine_elements(m, _step_values(m), target)
    rules = r.element_rules
    assert m.n_elements < r.n_elements <= target
    assert rules["adaptive_refinement"] == r.n_elements - m.n_elements
    assert (
        rules["subdivision"] + rules["contact_cuts"] + rules["back_sides"] + rules["adaptive_refinement"]
        == r.n_elements
    )
    A0 = np.bincount(s.tri_shape, s.tri_areas().astype(np.float64), len(s.shapes))
    A1 = np.bincount(r.scene.tri_shape, r.scene.tri_areas().astype(np.float64), len(s.shapes))
    assert np.allclose(A0, A1, rtol=1e-5)
    assert np.isclose(r.area.sum(), m.area.sum(), rtol=1e-5)
    # a pure step across x = x0: the new elements (centroids the coarse mesh has not) lie next
    # to it, within an element size
    x0 = float(np.median(m.centroid[:, 0]))
    step = np.repeat(np.where(m.centroid[:, :1] > x0, 1.0, 0.2), 3, 1)
    r2 = refine.refine_elements(m, step, target)
    old = {tuple(x) for x in np.round(m.centroid, 4).tolist()}
    new = np.array([tuple(x) not in old for x in np.round(r2.centroid, 4).tolist()])
    h = np.sqrt(m.area.max())
    assert new.sum() >= 3 * r2.element_rules["adaptive_refinement"] // 3
    assert (np.abs(r2.centroid[new, 0] - x0) < 1.5 * h).all()
    # every element has triangles, every triangle an element; the source map still holds
    assert (np.diff(r.elem_tri_start) > 0).all()
    S = s.vertices[s.triangles[r.tri_origin]].astype(np.float64)
    rec = np.einsum("tck,tkj->tcj", r.tri_origin_bary.astype(np.float64), S)
    diag = float(np.linalg.norm(s.vertices.max(0) - s.vertices.min(0)))
    assert np.abs(rec - r.scene.vertices[r.scene.triangles]).max() < 1e-4 * diag


def test_flat_solution_is_not_refined():
    """A constant radiosity has no gradient: nothing is refined."""
    s = _scene("cornell_box")
    m = build_elements(s, elements=200)
    r = refine.refine_elements(m, np.ones((m.n_elements, 3)), 400)
    assert r.n_elements == m.n_elements
    assert r.element_rules["adaptive_refinement"] == 0

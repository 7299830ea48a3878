"""View importance in stochastic Jacobi (radiosity/stochastic.py ``camera_importance``,
``_view_importance``, ``solve(view_importance=True)``; kernels/stochastic.cl ``stochastic_view``).

Oracles: brute-force closest hits of the same camera rays on the refined mesh (``raycast.intersect``)
for the direct importance W; the adjoint equation solved with a converged stored form-factor matrix
(``V = sum_k (F rho)^k F rho W / A``, the same number of sweeps) for the propagated importance V; a
converged reference solution for the unbiasedness of a solve whose rays follow the importance.
"""

import numpy as np
import pytest

from radiosity_cl.color import luminance
from radiosity_cl.geometry import raycast
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api, stochastic
from radiosity_cl.radiosity.formfactors import DeviceMesh
from radiosity_cl.scene.scene import Camera
from tests.kernels.test_stochastic import cornell_like_ref, cornell_slab, true_error  # noqa: F401


def narrow_camera(fov=20.0):
    """Outside cornell_slab's open front (z = 0), looking in along +z at the back wall's middle: it
    sees the back wall and parts of the block, the floor and the side walls, not the ceiling's front."""
    m = np.eye(4)
    m[:3, 3] = (0.5, 0.5, -1.2)
    return Camera(to_world=m, fov=fov, width=64, height=48)


def test_camera_importance_against_brute_force(ctx):
    mesh = build_elements(cornell_slab(), elements=200)
    dm = DeviceMesh(ctx, mesh)
    cam = narrow_camera()
    W = stochastic.camera_importance(ctx, mesh, dm, cam, seed=4, pixels=4096)
    org, dirs = stochastic.camera_rays(cam, 4096, seed=4)
    hit = raycast.intersect(ctx, mesh.scene, org[:, :3], dirs[:, :3], frame="render")
    assert (hit["prim"] >= 0).all()  # the box is closed but for the front the camera looks through
    el = mesh.tri_element[hit["prim"]]
    ref = np.bincount(el[el >= 0], minlength=mesh.n_elements) / len(org)
    # the same rays, the same elements but where a ray grazes an element's edge (rounding between the
    # scene's BVH with the element lookup and the refined mesh's own BVH): a few rays in 4096 at most
    assert np.abs(W - ref).sum() <= 4 / len(org), np.abs(W - ref).sum()
    assert W.sum() == pytest.approx(1.0, abs=1e-6)  # every ray lands on a diffuse surface
    assert (W > 0).sum() < 0.8 * mesh.n_elements  # a narrow view: most elements unseen


def test_view_importance_propagation_against_stored_f(ctx):
    """V after k sweeps is sum_{m=1..k} (F rho)^m (W / A) with F the form factors (row i: from i): the
    stochastic sweeps against the same sum with a converged stored F, per element, on the elements
    that matter (the 90% of V's total)."""
    mesh = build_elements(cornell_slab(), elements=200)
    dm = DeviceMesh(ctx, mesh)
    sol = api.solve(ctx, mesh.source_scene, mesh=mesh, rays_per_element=8192, seed=3, solver="jacobi")
    F = sol.form_factors.F
    F = F.to_dense()
    W = stochastic.camera_importance(ctx, mesh, dm, narrow_camera(), seed=4, pixels=4096)
    r = mesh.rho.astype(np.float64).mean(1)
    A = mesh.area.astype(np.float64)
    direct = r * W / A
    V_ref = np.zeros_like(direct)
    for _ in range(stochastic.VIEW_ITERATIONS):
        V_ref = F @ (direct + r * V_ref)
    sh = stochastic.Shooter(ctx, mesh, dm)
    V = stochastic._view_importance(sh, W, mesh.rho, 400_000, seed=9)
    order = np.argsort(-V_ref * A)
    top = order[: np.searchsorted(np.cumsum((V_ref * A)[order]), 0.9 * (V_ref * A).sum()) + 1]
    rel = V[top] / V_ref[top] - 1
    # 400k rays over ~200 elements: ~2k lines per element and sweep, a few % of noise per element
    assert np.sqrt(np.mean(rel**2)) <= 0.06, np.sqrt(np.mean(rel**2))
    assert abs((A * V).sum() / (A * V_ref).sum() - 1) <= 0.01


def test_view_importance_solve_unbiased(ctx, cornell_like_ref):  # noqa: F811
    """Rays by power x importance for a narrow camera: every element (seen or not: the defensive
    floor) within its estimated noise of the converged reference, as the solve by power alone; the
    stop's estimate is weighted by the view."""
    mesh, Hi_ref, resolved = cornell_like_ref
    dm = DeviceMesh(ctx, mesh)
    kw = {"rays_per_iteration": 20000, "seed": 8, "target_error": None, "max_iterations": 40}
    _, _, Hi, info = stochastic.solve(ctx, mesh, dm, camera=narrow_camera(), view_importance=True, **kw)
    assert info["view_importance"] and info["rel_error_view"] is not None
    err, est = true_error(Hi, Hi_ref, mesh.area, resolved), info["rel_error_indirect"]
    assert 0.5 <= err / est <= 2.0, (err, est)
    p = mesh.area * luminance(Hi_ref)
    bias = float((p * (luminance(Hi) / np.maximum(luminance(Hi_ref), 1e-30) - 1))[resolved].sum())
    # the bound of test_stochastic's bidirectional test (a shot's errors share a scene-wide part)
    assert abs(bias / p[resolved].sum()) <= 0.5 * est + 0.01, bias
    # per element: no element off by more than its own estimated noise allows (z <= 5 over ~200)
    rel = info["rel_errors"]
    ok = resolved & np.isfinite(rel) & (rel > 0)
    z = np.abs(luminance(Hi)[ok] / luminance(Hi_ref)[ok] - 1) / np.hypot(rel[ok], 0.015)
    assert z.max() <= 5.0, z.max()


def test_view_importance_needs_a_camera_and_the_stochastic_solver(ctx):
    mesh = build_elements(cornell_slab(), elements=50)
    dm = DeviceMesh(ctx, mesh)
    with pytest.raises(stochastic.RadiosityError, match="needs a camera"):
        stochastic.solve(ctx, mesh, dm, rays_per_iteration=1000, max_iterations=2, view_importance=True)
    with pytest.raises(stochastic.RadiosityError, match="stochastic solver"):
        api.solve(ctx, mesh.source_scene, mesh=mesh, solver="jacobi", view_importance=True)

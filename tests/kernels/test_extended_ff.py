"""Extended form factors (kernels/element_hit.h): first-pass light by way of non-diffuse surfaces.

Oracle: a diffuse unit square R lit only through a perfect mirror. R (z = 0, facing +z) and the
emitter L (z = 0, x in [2, 3], facing +z) are coplanar, so R never sees L directly; a one-sided
ideal conductor (eta 0, k 1: reflectance 1) at z = 1 facing -z shows R the mirror image of L
(z = 2, facing -z) and its own image (R', z = 2). The extended form factors are those to the images,
from Lambert's polygon formula (tests/lambert_oracle.py) averaged over R by a midpoint rule:
F_RL = F(R -> L'), F_RR = F(R -> R') (Howell C-11 at distance 2). Then B_R = rho F_RL E_L /
(1 - rho F_RR), all of it indirect for the renderer (no direct path L D exists: H_direct_R = 0),
for the stored-F and the stochastic pass alike.
Tolerances: 5 sigma of the binomial estimator for F, the quadrature's error is < 1e-6.
"""

import numpy as np
import pytest

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api, testscenes
from radiosity_cl.radiosity.formfactors import compute_form_factors
from radiosity_cl.scene.scene import BSDF
from tests.lambert_oracle import lambert_ff

RHO = 0.5
E_L = 3.0


def mirror_scene():
    R = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    L = [[2, 0, 0], [3, 0, 0], [3, 1, 0], [2, 1, 0]]
    M = [[-3, -3, 1], [-3, 4, 1], [4, 4, 1], [4, -3, 1]]  # facing -z
    sc = testscenes.quads_scene(
        [R, L, M], rho=[[RHO] * 3, [0.0] * 3, [0.0] * 3], emission=[[0] * 3, [E_L / np.pi] * 3, [0] * 3]
    )
    sc.bsdfs[2] = BSDF("conductor", id="mirror")  # eta 0, k 1: an ideal mirror
    return sc


def _image_ff(poly_img, n_quad=48):
    """F(R -> polygon) averaged over the unit square R (midpoint rule)."""
    s = (np.arange(n_quad) + 0.5) / n_quad
    return float(np.mean([lambert_ff([x, y, 0.0], [0, 0, 1.0], poly_img) for x in s for y in s]))


F_RL = _image_ff(
    np.array([[2, 0, 2], [2, 1, 2], [3, 1, 2], [3, 0, 2]], float)
)  # L' facing -z: CCW from below
F_RR = _image_ff(np.array([[0, 0, 2], [0, 1, 2], [1, 1, 2], [1, 0, 2]], float))


def test_oracle_values():
    # Howell C-11, unit squares 2 apart: 0.0686
    assert abs(F_RR - 0.06859) < 2e-4, F_RR
    assert 0.01 < F_RL < F_RR


def _elements(mesh):
    c = mesh.centroid
    r = int(np.flatnonzero((np.abs(c[:, 2]) < 1e-6) & (c[:, 0] < 1.0))[0])
    em = int(np.flatnonzero(mesh.emission[:, 0] > 0)[0])
    return r, em


def test_stored_F_through_a_mirror(ctx):
    mesh = build_elements(mirror_scene(), element_size=7.0)
    r, em = _elements(mesh)
    K = 1_000_000
    ff = compute_form_factors(ctx, mesh, K, seed=11)
    F = ff.F.to_dense()
    for got, want in ((F[r, em], F_RL), (F[r, r], F_RR)):
        sigma = np.sqrt(want * (1 - want) / K)
        assert abs(got - want) < 5 * sigma, (got, want, sigma)
    # the emitter's light reached R by way of the mirror: none of it is direct
    assert ff.emitted_ext[r, 0] == pytest.approx(F[r, em] * E_L, rel=1e-6)


@pytest.mark.parametrize("solver", ["jacobi", "stochastic"])
def test_radiosity_through_a_mirror(ctx, solver):
    mesh = build_elements(mirror_scene(), element_size=7.0)
    r, em = _elements(mesh)
    kw = (
        dict(rays_per_element=400_000)
        if solver == "jacobi"
        else dict(rays_per_element=100_000, target_error=0.01)
    )
    sol = api.solve(ctx, mesh.source_scene, mesh=mesh, solver=solver, seed=3, **kw)
    B_want = RHO * F_RL * E_L / (1 - RHO * F_RR)
    # sigma of F_RL's estimate from K rays, relative: sqrt((1 - F) / (F K)); the stochastic solver's
    # own estimate of its error where it is larger
    K = kw["rays_per_element"]
    rel = max(np.sqrt((1 - F_RL) / (F_RL * K)), float(sol.stats["rel_error_indirect"]))
    assert abs(sol.B[r, 0] / B_want - 1) < 5 * rel + 1e-3, (sol.B[r, 0], B_want, rel)
    # both passes split H_direct / H_indirect by the chains' flags: R's light all came by way of the
    # mirror, which the renderer's shadow rays do not recompute
    assert abs(sol.H_direct[r, 0]) < 1e-5 * sol.H_indirect[r, 0]
    assert sol.H_indirect[r, 0] == pytest.approx(sol.B[r, 0] / RHO, rel=1e-4)


def test_jacobi_converges_where_extended_rows_sum_past_one(ctx):
    """Chains make rows of F sum past 1 (a ray deposits on a plastic and again where its coat
    sends it) although the transport contracts: the solve must not refuse it, and its error bound
    must hold against the exact solution (numpy.linalg.solve)."""
    from radiosity_cl.radiosity import solvers
    from radiosity_cl.radiosity.sparse import SparseRows

    Fd = np.array([[0.0, 0.9, 0.25], [0.5, 0.0, 0.4], [0.6, 0.45, 0.0]])  # row sums 1.15, 0.9, 1.05
    rho = np.array([[0.9] * 3, [0.6] * 3, [0.8] * 3], np.float32)
    E = np.array([[1.0, 0.5, 0.2], [0, 0, 0], [0, 0, 0]], np.float32)
    rows, cols = np.nonzero(Fd)
    F = SparseRows(
        np.r_[0, np.cumsum(np.bincount(rows, minlength=3))].astype(np.int32),
        cols.astype(np.int32),
        Fd[rows, cols].astype(np.float32),
    )
    assert (rho[:, 0] * Fd.sum(1)).max() > 1
    B, info = solvers.jacobi(ctx, F, E, rho, tol=1e-5)
    exact = np.linalg.solve(np.eye(3) - rho[:, :1] * Fd, E.astype(np.float64))
    assert info["converged"] and info["q"] < 1
    assert np.abs(B - exact).max() <= max(info["error_bound"], 1e-6 * exact.max()) + 1e-6


# A glass slab between a receiver and an emitter: R (z = 0, facing +z) sees L (z = 2, facing -z)
# only through two faces of a dielectric (ior 1.5, z = 1 and 1 + H_SLAB, normals outward, far wider
# than the scene). Parallel faces keep a ray's direction, so the extended form factor is Lambert's
# integrand weighted by the slab's transmittance, all internal reflections summed:
# T(theta) = (1 - r)^2 / (1 - r^2) = (1 - r) / (1 + r), r the unpolarised Fresnel reflectance at
# theta (the same inside, at the refracted angle). The slab reflects R's image back to R with
# 2 r / (1 + r). The lateral shift through a slab H_SLAB thick is below 1e-3, far inside the
# tolerance. Why this case: a refraction's weight is (eta_i / eta_t)^2, 1/2.25 into the glass and
# 2.25 out (element_hit.h), and a chain weighted grey must carry their product, 1.
H_SLAB = 1e-3
IOR = 1.5


def _fresnel(c, eta=IOR):
    s_t = np.sqrt(np.maximum(0, 1 - c * c)) / eta
    c_t = np.sqrt(1 - s_t * s_t)
    rs = (c - eta * c_t) / (c + eta * c_t)
    rp = (eta * c - c_t) / (eta * c + c_t)
    return 0.5 * (rs * rs + rp * rp)


def _weighted_ff(weight, n=40):
    """(1/A_R) int_R int_S weight(cos) cos cos / (pi r^2) for S the unit square 2 above R, facing it
    (midpoint rule in both squares)."""
    s = (np.arange(n) + 0.5) / n
    x = np.stack(np.meshgrid(s, s), -1).reshape(-1, 2)
    d = x[:, None, :] - x[None, :, :]
    r2 = (d * d).sum(-1) + 4.0
    c = 2.0 / np.sqrt(r2)
    return float(np.mean(weight(c) * c * c / (np.pi * r2)))


def glass_slab_scene():
    R = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    L = [[0, 0, 2], [0, 1, 2], [1, 1, 2], [1, 0, 2]]  # facing -z
    lo, hi = -30.0, 31.0
    bottom = [[lo, lo, 1], [lo, hi, 1], [hi, hi, 1], [hi, lo, 1]]  # facing -z
    top = [[lo, lo, 1 + H_SLAB], [hi, lo, 1 + H_SLAB], [hi, hi, 1 + H_SLAB], [lo, hi, 1 + H_SLAB]]  # +z
    sc = testscenes.quads_scene(
        [R, L, bottom, top],
        rho=[[RHO] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3],
        emission=[[0] * 3, [E_L / np.pi] * 3, [0] * 3, [0] * 3],
    )
    glass = BSDF("dielectric", id="glass", int_ior=IOR, ext_ior=1.0)
    sc.bsdfs[2] = sc.bsdfs[3] = glass
    return sc


def test_stored_F_through_a_glass_slab(ctx):
    mesh = build_elements(glass_slab_scene(), element_size=100.0)
    r, em = _elements(mesh)
    F_through = _weighted_ff(lambda c: (1 - _fresnel(c)) / (1 + _fresnel(c)))
    F_back = _weighted_ff(lambda c: 2 * _fresnel(c) / (1 + _fresnel(c)))
    assert 0.9 * _weighted_ff(lambda c: 1.0) < F_through  # most of the light gets through
    K = 1_000_000
    ff = compute_form_factors(ctx, mesh, K, seed=5)
    F = ff.F.to_dense()
    for got, want in ((F[r, em], F_through), (F[r, r], F_back)):
        sigma = np.sqrt(want * (1 - want) / K)
        assert abs(got - want) < 5 * sigma + 1e-3 * want, (got, want, sigma)
    assert ff.emitted_ext[r, 0] == pytest.approx(F[r, em] * E_L, rel=1e-6)

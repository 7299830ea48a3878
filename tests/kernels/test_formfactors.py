"""Monte Carlo form factors (kernels/formfactor.cl) against closed forms and exact invariants.

Oracles: Howell's catalogue (C-11 opposed squares 0.199825, C-14 perpendicular squares 0.200044,
C-41 coaxial disks 0.1339), the sphere-interior identity F_ij = A_j / A_total, and for a closed
cube: no ray escapes, every row of counts sums to K exactly, and reciprocity A_i F_ij = A_j F_ji.
Tolerances are 5 sigma of the binomial estimator, sigma = sqrt(F (1 - F) / K).
"""
import numpy as np
import pytest

from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import testscenes
from radiosity_cl.radiosity.formfactors import compute_form_factors, generate_rays


def _z(F, exact, K):
    return (F - exact) / np.sqrt(exact * (1 - exact) / K)


@pytest.mark.parametrize("scene_fn, exact", [(testscenes.opposed_squares, 0.199825),
                                             (testscenes.perpendicular_squares, 0.200044)],
                         ids=["C-11 opposed", "C-14 perpendicular"])
def test_unit_squares_closed_form(ctx, scene_fn, exact):
    mesh = build_elements(scene_fn(), element_size=1.0)
    assert mesh.n_elements == 2
    K = 200_000
    ff = compute_form_factors(ctx, mesh, K, seed=3)
    F = ff.F.to_dense()
    assert abs(_z(F[0, 1], exact, K)) < 5, F
    assert abs(_z(F[1, 0], exact, K)) < 5, F
    assert F[0, 0] == 0 and F[1, 1] == 0          # planar elements never see themselves
    assert np.all(ff.counts.sum() + ff.escaped.sum() + ff.absorbed.sum() == 2 * K)


def test_coaxial_disks_closed_form(ctx):
    """Howell C-41, r1 = 0.1, r2 = 0.2, h = 0.5: F_12 = (X - sqrt(X^2 - 4 (R2/R1)^2)) / 2 = 0.1339.
    Each 256-triangle disk is one cluster element (the cluster path of the kernel)."""
    R1, R2 = 0.1 / 0.5, 0.2 / 0.5
    X = 1 + (1 + R2 ** 2) / R1 ** 2
    exact = 0.5 * (X - np.sqrt(X * X - 4 * (R2 / R1) ** 2))
    assert abs(exact - 0.1339) < 5e-5
    mesh = build_elements(testscenes.coaxial_disks(), element_size=10.0)
    assert mesh.n_elements == 2
    K = 200_000
    ff = compute_form_factors(ctx, mesh, K, seed=5)
    F = ff.F.to_dense()
    # the inscribed 256-gon has (1 - 1e-4) of the disk's area: negligible against sigma ~ 8e-4
    assert abs(_z(F[0, 1], exact, K)) < 5, F[0, 1]


def test_sphere_interior(ctx):
    """Inside a sphere every element sees every other in proportion to its area (any origin)."""
    scene = testscenes.sphere_inside(subdivisions=4)
    mesh = build_elements(scene, elements=24)
    N = mesh.n_elements
    assert 12 <= N <= 48
    K = 20_000
    ff = compute_form_factors(ctx, mesh, K, seed=7)
    assert ff.escaped.sum() == 0
    exact = np.broadcast_to(mesh.area / mesh.area.sum(), (N, N))
    z = _z(ff.F.to_dense(), exact, K)
    assert np.abs(z).max() < 5, np.abs(z).max()


@pytest.mark.parametrize("rotated", [False, True], ids=["axis-aligned", "rotated"])
def test_closed_cube_rows_and_reciprocity(ctx, rotated):
    R = None
    if rotated:
        a, b = 0.7, 0.4
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
        R = Rz @ Rx
    mesh = build_elements(testscenes.closed_box(size=2.0, rotation=R), elements=6 * 9)
    N = mesh.n_elements
    assert N == 54
    assert np.all(np.einsum("ij,ij->i", mesh.normal, mesh.centroid) < 0)  # normals point inward
    K = 4096
    ff = compute_form_factors(ctx, mesh, K, seed=11)
    assert ff.escaped.sum() == 0
    assert ff.absorbed.sum() == 0
    assert np.all(ff.row_sums() == K)
    F = ff.F.to_dense()
    A = mesh.area.astype(np.float64)
    lhs, rhs = A[:, None] * F, A[None, :] * F.T
    sig = np.sqrt(A[:, None] ** 2 * F * (1 - F) / K + A[None, :] ** 2 * F.T * (1 - F.T) / K)
    m = sig > 0
    assert np.abs((lhs - rhs)[m] / sig[m]).max() < 5
    # elements on the same face never see each other, in either direction
    same_face = mesh.shape[:, None] == mesh.shape[None, :]
    assert np.all(F[same_face] == 0)


def test_same_seed_bit_identical_any_batch(ctx):
    mesh = build_elements(testscenes.cornell_like(), elements=150)
    a = compute_form_factors(ctx, mesh, 256, seed=42)
    b = compute_form_factors(ctx, mesh, 256, seed=42, batch_rays=256 * 7)   # other launch sizes
    c = compute_form_factors(ctx, mesh, 256, seed=43)
    for x in ("row_ptr", "cols"):
        assert np.array_equal(getattr(a.F, x), getattr(b.F, x))
    assert np.array_equal(a.counts, b.counts)
    assert np.array_equal(a.escaped, b.escaped)
    assert not (np.array_equal(a.F.row_ptr, c.F.row_ptr) and np.array_equal(a.counts, c.counts))
    assert a.escaped.sum() > 0                       # the open front lets rays out, and they are counted
    assert np.all(a.row_sums() + a.escaped + a.absorbed == 256)


def test_rays_stratified_over_element_and_cosine(ctx):
    """K = m^2 rays of a quad element put exactly one origin in each of the m x m cells, and the
    directions are cosine-distributed: E[cos] = 2/3, Var[cos] = 1/18."""
    mesh = build_elements(testscenes.opposed_squares(), element_size=1.0)
    m = 32
    org, d = generate_rays(ctx, mesh, m * m, seed=1, first_element=0, n_elements=1)
    cell = np.floor(np.clip(org[:, :2], 0, 1 - 1e-7) * m).astype(int)
    ids = cell[:, 0] * m + cell[:, 1]
    assert np.array_equal(np.sort(ids), np.arange(m * m))
    assert np.all(org[:, 2] > 0) and np.all(org[:, 2] < 1e-4)     # spawned just above the surface
    org, d = generate_rays(ctx, mesh, 100_000, seed=2, first_element=0, n_elements=1)
    cos = d[:, 2]
    assert np.all(cos > 0)
    assert np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-5)
    assert abs(cos.mean() - 2 / 3) < 5 * np.sqrt(1 / 18 / len(cos))
    # azimuth uniform: mean of x and y directions is 0
    assert abs(d[:, 0].mean()) < 5 * np.sqrt(0.25 / len(cos))


def test_split_device_gives_identical_counts(ctx, split_ctx):
    """Rays are keyed by (seed, element, ray), so batches traced side by side on two sub-devices
    give exactly the counts of one device."""
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    a = compute_form_factors(ctx, mesh, 128, seed=5)
    b = compute_form_factors(split_ctx, mesh, 128, seed=5, batch_rays=128 * 17)
    assert len(split_ctx.queues) == 2
    assert np.array_equal(a.F.row_ptr, b.F.row_ptr) and np.array_equal(a.F.cols, b.F.cols)
    assert np.array_equal(a.counts, b.counts) and np.array_equal(a.escaped, b.escaped)


@pytest.mark.parametrize("twosided", [False, True], ids=["one-sided", "twosided"])
def test_back_face_hits(ctx, twosided):
    """The upper square faces away (+z): rays from below hit its back. One-sided: absorbed (not in
    F, counted); twosided diffuse: counted as a hit on it. Either way F_01 + absorbed = C-11."""
    sc = testscenes.quads_scene([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
                                 [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]], twosided=twosided)
    mesh = build_elements(sc, element_size=1.0)
    K = 100_000
    ff = compute_form_factors(ctx, mesh, K, seed=3)
    F = ff.F.to_dense()
    hits = F[0, 1] * K + ff.absorbed[0]
    assert abs(_z(hits / K, 0.199825, K)) < 5
    if twosided:
        assert ff.absorbed[0] == 0 and F[0, 1] > 0
    else:
        assert F[0, 1] == 0 and ff.absorbed[0] > 0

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


@pytest.mark.parametrize(
    "scene_fn, exact",
    [(testscenes.opposed_squares, 0.199825), (testscenes.perpendicular_squares, 0.200044)],
    ids=["C-11 opposed", "C-14 perpendicular"],
)
def test_unit_squares_closed_form(ctx, scene_fn, exact):
    mesh = build_elements(scene_fn(), element_size=1.0)
    assert mesh.n_elements == 2
    K = 200_000
    ff = compute_form_factors(ctx, mesh, K, seed=3)
    F = ff.F.to_dense()
    assert abs(_z(F[0, 1], exact, K)) < 5, F
    assert abs(_z(F[1, 0], exact, K)) < 5, F
    assert F[0, 0] == 0 and F[1, 1] == 0  # planar elements never see themselves
    assert np.all(ff.counts.sum() + ff.escaped.sum() + ff.absorbed.sum() == 2 * K)


def test_coaxial_disks_closed_form(ctx):
    """Howell C-41, r1 = 0.1, r2 = 0.2, h = 0.5: F_12 = (X - sqrt(X^2 - 4 (R2/R1)^2)) / 2 = 0.1339.
    Each 256-triangle disk is one cluster element (the cluster path of the kernel)."""
    R1, R2 = 0.1 / 0.5, 0.2 / 0.5
    X = 1 + (1 + R2**2) / R1**2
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
    b = compute_form_factors(ctx, mesh, 256, seed=42, batch_rays=256 * 7)  # other launch sizes
    c = compute_form_factors(ctx, mesh, 256, seed=43)
    for x in ("row_ptr", "cols"):
        assert np.array_equal(getattr(a.F, x), getattr(b.F, x))
    assert np.array_equal(a.counts, b.counts)
    assert np.array_equal(a.escaped, b.escaped)
    assert not (np.array_equal(a.F.row_ptr, c.F.row_ptr) and np.array_equal(a.counts, c.counts))
    assert a.escaped.sum() > 0  # the open front lets rays out, and they are counted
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
    assert np.all(org[:, 2] > 0) and np.all(org[:, 2] < 1e-4)  # spawned just above the surface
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
    F, counted); twosided: a hit on the upper square's BACK element (one element per side).
    Either way the hits on the upper square's back = C-11."""
    sc = testscenes.quads_scene(
        [[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]],
        twosided=twosided,
    )
    mesh = build_elements(sc, element_size=1.0)
    K = 100_000
    ff = compute_form_factors(ctx, mesh, K, seed=3)
    F = ff.F.to_dense()
    if twosided:
        assert mesh.n_elements == 4 and list(mesh.back_element[:2]) == [2, 3]
        hits = F[0, 3] * K
        assert ff.absorbed.sum() == 0 and F[0, 1] == 0
        # the lower square's back faces away from everything; the upper one's back sees the lower front
        assert ff.escaped[2] == K
        assert abs(_z(F[3, 0], 0.199825, K)) < 5
    else:
        assert mesh.n_elements == 2
        hits = F[0, 1] * K + ff.absorbed[0]
        assert F[0, 1] == 0 and ff.absorbed[0] > 0
    assert abs(_z(hits / K, 0.199825, K)) < 5


def _rotation(axis, degrees):
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    t = np.radians(degrees)
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * Kx + (1 - np.cos(t)) * Kx @ Kx


def _howell_c14(l, w, h):
    """Howell C-14: plate l x w to perpendicular plate l x h sharing the edge of length l."""
    W, H = w / l, h / l
    r = np.hypot(W, H)
    W2, H2, R2 = W * W, H * H, W * W + H * H
    log_arg = (
        (1 + W2)
        * (1 + H2)
        / (1 + R2)
        * (W2 * (1 + R2) / ((1 + W2) * R2)) ** W2
        * (H2 * (1 + R2) / ((1 + H2) * R2)) ** H2
    )
    return (W * np.arctan(1 / W) + H * np.arctan(1 / H) - r * np.arctan(1 / r) + 0.25 * np.log(log_arg)) / (
        np.pi * W
    )


def test_spawn_along_normal_on_rotated_thin_strip(ctx):
    """A 1 x 1e-4 strip standing on the edge of a 1 x 1 plate, rotated (no axis-aligned axis) and
    moved off the origin: every ray origin projects onto the strip (the spawn offset is along the
    normal only: Waechter-Binder's per-coordinate ulp steps slid origins ~1e-5 sideways, under
    the plate), lies off the surface by a positive distance <= 1e-3, and F(strip -> plate) matches
    Howell C-14 within 5 sigma (a 9% bias before)."""
    R = _rotation([-0.44, 0.27, 0.86], 71.9)
    t = np.array([3.0, -2.0, 1.5])
    h = 1e-4
    big = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    strip = np.array([[0, 0, 0], [0, 1, 0], [0, 1, h], [0, 0, h]], np.float64)
    sc = testscenes.quads_scene([big @ R.T + t, strip @ R.T + t])
    mesh = build_elements(sc, element_size=10.0)
    assert mesh.n_elements == 2
    org, d = generate_rays(ctx, mesh, 4096, seed=8, first_element=1, n_elements=1)
    local = (org.astype(np.float64) - t) @ R  # strip: x = 0 (normal +x), y in [0,1], z in [0, h]
    tol = 2e-6  # float32 rounding of rotated coordinates ~ 4 ulp(5)
    assert local[:, 2].min() >= -tol and local[:, 2].max() <= h + tol
    assert local[:, 1].min() >= -tol and local[:, 1].max() <= 1 + tol
    assert local[:, 0].min() > 0 and local[:, 0].max() < 1e-3
    K = 16384
    ff = compute_form_factors(ctx, mesh, K, seed=9)
    exact = _howell_c14(1, h, 1)
    assert abs(exact - 0.49985) < 1e-4
    F = ff.F.to_dense()
    assert abs(_z(F[1, 0], exact, K)) < 5, (F[1, 0], exact)


def _three_slabs(twosided_middle=True):
    """Unit squares at z = 0 (facing +z), z = 1 (the middle one, front facing -z) and z = 2
    (facing -z): the middle one blocks every ray between the outer two."""
    sc = testscenes.quads_scene(
        [
            [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
            [[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]],
            [[0, 0, 2], [0, 1, 2], [1, 1, 2], [1, 0, 2]],
        ]
    )
    sc.bsdfs[1].twosided = twosided_middle
    return sc


def test_twosided_surface_has_an_element_per_side(ctx):
    """Each side of a two-sided square is its own element: the square below sees the middle's
    front, the square above its back, each with Howell C-11 (0.199825), and the outer squares never
    see each other; the back element's rays leave from the back side (towards z = 2)."""
    mesh = build_elements(_three_slabs(), element_size=1.0)
    assert mesh.n_elements == 4 and mesh.back_element[1] == 3 and mesh.front_element[3] == 1
    assert np.allclose(mesh.normal[3], -mesh.normal[1]) and mesh.area[3] == mesh.area[1]
    K = 100_000
    ff = compute_form_factors(ctx, mesh, K, seed=4)
    F = ff.F.to_dense()
    for i, j in ((0, 1), (1, 0), (2, 3), (3, 2)):
        assert abs(_z(F[i, j], 0.199825, K)) < 5, (i, j, F[i, j])
    assert F[0, 2] == F[2, 0] == F[0, 3] == F[2, 1] == F[1, 2] == F[3, 0] == 0
    assert ff.absorbed.sum() == 0


def _point_to_parallel_square_centre(half, c):
    A = half / c
    one = 2 * A / np.sqrt(1 + A * A) * np.arctan(A / np.sqrt(1 + A * A)) / (2 * np.pi)
    return 4 * one


def test_small_next_to_large_reciprocity_within_stated_error(ctx):
    """A 0.01 x 0.01 square facing the centre of a 1 x 1 square at distance 0.5 (area ratio 1e-4).
    Oracle: F(small -> large) ~ the point-to-square closed form (the finite size changes it by
    O((0.005/0.5)^2) = 1e-4 relative, far under sigma), F(large -> small) = 1e-4 of that
    (reciprocity). The same K rays per element give the large element ~0.2 hits on the small
    one; reciprocity gives it the small one's accuracy: over 8 seeds the estimate is within 5
    stated errors, the stated error is finite and matches the estimator's true standard
    deviation (from the closed form: w sqrt(F_sl (1 - F_sl) / K), w = A_s / (A_l + A_s)) within 15%,
    and the z-scores' sum of squares stays under the chi^2(8) 1e-4 quantile (31.8)."""
    from radiosity_cl.radiosity.api import relative_errors

    big = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], np.float64)
    s = 0.005
    small = np.array([[-s, -s, 0.5], [-s, s, 0.5], [s, s, 0.5], [s, -s, 0.5]], np.float64)
    mesh = build_elements(testscenes.quads_scene([big, small]), element_size=10.0)
    assert mesh.n_elements == 2
    f_sl = _point_to_parallel_square_centre(0.5, 0.5)
    ratio = float(mesh.area[1] / mesh.area[0])
    f_ls = ratio * f_sl
    K = 4096
    w = ratio / (1 + ratio)
    sigma_true = w * np.sqrt(f_sl * (1 - f_sl) / K)
    z2 = []
    for seed in range(40, 48):
        ff = compute_form_factors(ctx, mesh, K, seed=seed)
        D = ff.F.to_dense()
        rel, _ = relative_errors(ff.F, np.array([0.0, 1.0]), K, mesh.area)
        stated = rel[0] * D[0, 1]
        assert np.isfinite(stated) and stated > 0
        assert abs(stated / sigma_true - 1) < 0.15, (seed, stated, sigma_true)
        assert abs(D[0, 1] - f_ls) <= 5 * stated, (seed, D[0, 1], f_ls, stated)
        z2.append(((D[0, 1] - f_ls) / stated) ** 2)
        # the small element's own row is as measured, and its counts are unchanged
        assert ff.row_sums()[1] + ff.escaped[1] + ff.absorbed[1] == K
    assert sum(z2) < 31.8, z2


def test_reciprocity_keeps_closed_rows_summing_to_one(ctx):
    """A closed box whose floor is cut much finer than its walls (area ratio >= 16 between some
    neighbours): rows combined by reciprocity are rescaled to their measured sums, so every row
    of F still sums to 1 (up to float32) and a furnace stays exact."""
    from radiosity_cl.radiosity import solvers

    quads = testscenes.box_quads(1.0)
    fine = []
    for k, q in enumerate(quads):
        q = np.asarray(q, np.float64)
        if k == 0:
            for a in range(8):
                for b in range(8):
                    s0, s1, t0, t1 = a / 8, (a + 1) / 8, b / 8, (b + 1) / 8

                    def P(s, t, q=q):  # called inside this iteration only
                        return q[0] + s * (q[1] - q[0]) + t * (q[3] - q[0])

                    fine.append([P(s0, t0), P(s1, t0), P(s1, t1), P(s0, t1)])
        else:
            fine.append(q)
    sc = testscenes.quads_scene(fine, rho=0.9, emission=1.0)
    mesh = build_elements(sc, element_size=2.0)
    assert mesh.n_elements == 69 and mesh.area.max() / mesh.area.min() >= 16
    K = 1024
    ff = compute_form_factors(ctx, mesh, K, seed=2)
    assert ff.F.estimator is not None
    assert ff.escaped.sum() == 0
    rows = np.add.reduceat(ff.F.vals.astype(np.float64), ff.F.row_ptr[:-1])
    assert np.allclose(rows, 1.0, atol=1e-5), rows.min()
    B, info = solvers.jacobi(ctx, ff.F, mesh.emission, mesh.rho, tol=1e-5)
    assert np.allclose(B, mesh.emission / (1 - 0.9), rtol=1e-3)  # E = pi x radiance 1

"""Radiosity solvers (kernels/solve.cl; radiosity/sparse.py, sell.py, solvers.py) and the whole
pass (radiosity/api.py).

Oracles: the furnace (closed box, uniform rho and E => B = E / (1 - rho) exactly, whatever the
Monte Carlo F, because every row of counts sums to K); a float64 numpy solve of the same F;
exact energy conservation of shooting with the ambient term in a closed box of uniform rho;
energy balance of the Jacobi solution within 5 sigma of its Monte Carlo error.
"""

import numpy as np
import pytest

from radiosity_cl.color import luminance
from radiosity_cl.device.launch import LOCAL_SIZE, padded
from radiosity_cl.errors import RadiosityError
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api, sell, solvers, sparse, testscenes
from radiosity_cl.radiosity.formfactors import compute_form_factors
from tests.conftest import ROOT


@pytest.fixture(scope="module")
def box_ff():
    from tests.conftest import DEVICE_SPECS, get_context

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device available")
    ctx = get_context(DEVICE_SPECS[0])
    mesh = build_elements(testscenes.closed_box(size=2.0), elements=6 * 16)
    return mesh, compute_form_factors(ctx, mesh, 1000, seed=1)


def _solve64(F, E, rho):
    n = F.shape[0]
    return np.stack([np.linalg.solve(np.eye(n) - rho[:, c : c + 1] * F, E[:, c]) for c in range(3)], 1)


@pytest.mark.parametrize("rho", [0.5, 0.9, 0.99])
def test_furnace(ctx, box_ff, rho):
    mesh, ff = box_ff
    assert np.all(ff.row_sums() == 1000)
    N = mesh.n_elements
    E = np.full((N, 3), [1.0, 2.0, 0.5], np.float32)
    B, info = solvers.jacobi(ctx, ff.F, E, np.full((N, 3), rho, np.float32))
    assert info["converged"]
    assert np.abs(B / (E / (1 - rho)) - 1).max() <= 1e-4
    assert info["relative_error_bound"] <= 1e-4
    assert len(info["residuals"]) == info["iterations"]
    # residuals of a furnace from B0 = E shrink geometrically by rho
    r = np.array(info["residuals"][:5])
    assert np.allclose(r[1:] / r[:-1], rho, rtol=1e-3)


@pytest.mark.parametrize("block_columns, window", [(None, None), (64, 32), (29, 8)])
def test_jacobi_equals_float64_solve(ctx, block_columns, window):
    """Against a float64 dense solve of the same F, in one column block (300 elements) and in 5 and
    11 blocks with small sort windows (the partials of every block reach jacobi_finish)."""
    mesh = build_elements(testscenes.cornell_like(), elements=300)
    ff = compute_form_factors(ctx, mesh, 512, seed=2)
    assert ff.escaped.sum() > 0
    E, rho = mesh.emission, mesh.rho
    tol = 1e-5
    dm = sell.DeviceMatrix(ctx, ff.F, block_columns=block_columns, window=window)
    assert int(dm.blocks) == sell.block_geometry(ff.F.n, block_columns)[0]
    B, info = solvers.jacobi(ctx, ff.F, E, rho, tol=tol, device_matrix=dm)
    ref = _solve64(ff.F.to_dense(), E.astype(np.float64), rho.astype(np.float64))
    # the a-posteriori bound guarantees tol x max|B| (plus float32 rounding, ~1e-6 relative)
    assert np.abs(B - ref).max() <= (tol + 2e-6) * np.abs(ref).max()


def test_jacobi_iteration_cap_warns(ctx, box_ff):
    mesh, ff = box_ff
    N = mesh.n_elements
    with pytest.warns(RuntimeWarning, match="iteration cap"):
        B, info = solvers.jacobi(ctx, ff.F, np.ones((N, 3)), np.full((N, 3), 0.99), max_iterations=10)
    assert not info["converged"] and info["iterations"] == 10 and len(info["residuals"]) == 10


@pytest.mark.parametrize("bad", [1.0, 1.02, np.nan])
def test_reflectance_one_or_more_rejected(ctx, box_ff, bad):
    mesh, ff = box_ff
    N = mesh.n_elements
    rho = np.full((N, 3), 0.5)
    rho[7, 2] = bad
    with pytest.raises(RadiosityError, match="reflectance"):
        solvers.jacobi(ctx, ff.F, np.ones((N, 3)), rho)
    with pytest.raises(RadiosityError, match="reflectance"):
        solvers.shooting(ff.F, np.ones((N, 3)), rho, mesh.area)
    scene = testscenes.cornell_like()
    scene.bsdfs[2].reflectance = np.array([0.5, bad, 0.5], np.float32)
    with pytest.raises(RadiosityError, match="m2"):
        api.solve(ctx, scene, elements=50, rays_per_element=16, solver="jacobi")


def test_shooting_matches_its_float64_system(ctx):
    """Shooting spreads A_i dB_i over row i, so it converges to B = E + rho (A^-1 F^T A) B."""
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    ff = compute_form_factors(ctx, mesh, 256, seed=4)
    A = mesh.area.astype(np.float64)
    Ft = (ff.F.to_dense().T * A[None, :]) / A[:, None]
    ref = _solve64(Ft, mesh.emission.astype(np.float64), mesh.rho.astype(np.float64))
    B, info = solvers.shooting(ff.F, mesh.emission, mesh.rho, mesh.area, fraction=1 - 1e-9, ambient=False)
    assert info["converged"]
    assert np.abs(B - ref).max() <= 1e-6 * np.abs(ref).max()


def test_shooting_stops_at_fraction_and_ambient_conserves_energy(ctx, box_ff):
    """Closed box, uniform rho, emission on one face: emitted power Phi satisfies
    sum_i A_i B_i = Phi / (1 - rho) exactly for the converged answer; after shooting 80 % plus the
    ambient term the same total holds exactly (the ambient term adds rho/(1-rho) x unshot power)."""
    mesh, ff = box_ff
    N = mesh.n_elements
    A = mesh.area.astype(np.float64)
    E = np.zeros((N, 3))
    E[mesh.shape == 0] = [3.0, 1.0, 2.0]
    rho = 0.8
    B, info = solvers.shooting(ff.F, E, np.full((N, 3), rho), A, fraction=0.8)
    assert 0.8 <= info["distributed"] < 0.95
    phi = (A[:, None] * E).sum(0)
    total = (A[:, None] * B).sum(0)
    assert np.allclose(total, phi / (1 - rho), rtol=1e-5)
    B0, info0 = solvers.shooting(ff.F, E, np.full((N, 3), rho), A, fraction=0.8, ambient=False)
    assert np.all((A[:, None] * B0).sum(0) < 0.99 * phi / (1 - rho))  # without it, energy is missing


def test_jacobi_energy_balance(ctx, box_ff):
    """Closed box: emitted = absorbed, i.e. sum A B = sum A H, up to the Monte Carlo error of F
    (sigma from the per-row sample variance of the gathered values)."""
    mesh, ff = box_ff
    N = mesh.n_elements
    A = mesh.area.astype(np.float64)
    E = np.zeros((N, 3), np.float32)
    E[mesh.shape == 2] = 1.0
    rho = np.full((N, 3), 0.6, np.float32)
    B, _ = solvers.jacobi(ctx, ff.F, E, rho, tol=1e-6)
    H = sell.DeviceMatrix(ctx, ff.F).gather(B)
    emitted = (A * E[:, 0]).sum()  # channel 0 (all channels are equal here)
    absorbed = (A * (1 - rho[:, 0]) * H[:, 0]).sum()
    # emitted - absorbed = sum A B - sum A H; the K-ray estimate of H_i has variance (m2 - m1^2)/K
    m1, m2 = api._row_moments(ff.F, B[:, 0], ff.rays_per_element)
    sigma = np.sqrt((A**2 * np.maximum(m2 - m1**2, 0) / ff.rays_per_element).sum())
    assert abs(emitted - absorbed) < 5 * sigma + 1e-5 * emitted
    assert sigma < 0.05 * emitted  # the test is not vacuous


def test_solve_api_deterministic_and_stats(ctx):
    scene = testscenes.cornell_like()
    a = api.solve(ctx, scene, elements=200, rays_per_element=128, seed=9, solver="jacobi")
    b = api.solve(ctx, scene, elements=200, rays_per_element=128, seed=9, solver="jacobi")
    for name in ("B", "H_direct", "H_indirect", "vertex_H_indirect"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.form_factors.counts, b.form_factors.counts)
    s = a.stats
    assert s["rays"] == 128 * a.n_elements and s["escaped_rays"] > 0
    assert s["converged"] and s["iterations"] == len(s["residuals"])
    assert 0 < s["rel_error_indirect"] < 1 and s["memory"]["bytes_per_element"] > 0
    # the solution's parts are consistent: B = E + rho (H_direct + H_indirect)
    assert np.allclose(
        a.B, a.E + a.mesh.rho * (a.H_direct + a.H_indirect), rtol=0, atol=2e-4 * a.B.max()
    )  # bound: tol x max B
    sh = api.solve(ctx, scene, elements=200, rays_per_element=128, seed=9, solver="shooting")
    assert sh.stats["distributed"] >= 0.8
    # shooting (80 % + ambient) is near the Jacobi answer in total reflected power: at most 20 % of
    # the power is left unshot, and the ambient term (Cohen et al. 1988) puts between none and twice
    # of it back, so the total is within that share (how close inside it depends on the mesh:
    # 0.9995 at 257 elements, 1.155 at 192, 1.19 at 202 on this scene)
    A = a.mesh.area[:, None]
    ratio = (A * (sh.B - sh.E)).sum() / (A * (a.B - a.E)).sum()
    assert 1 - (1 - sh.stats["distributed"]) <= ratio <= 1 + (1 - sh.stats["distributed"]), ratio


def test_default_rays_from_target_error(ctx):
    scene = testscenes.cornell_like()
    loose = api.solve(ctx, scene, elements=100, target_error=0.2, seed=1, solver="jacobi")
    tight = api.solve(ctx, scene, elements=100, target_error=0.05, seed=1, solver="jacobi")
    assert api.MIN_RAYS <= loose.stats["rays_per_element"] <= tight.stats["rays_per_element"] <= api.MAX_RAYS
    assert tight.stats["rel_error_indirect"] < loose.stats["rel_error_indirect"]


def test_solve_cli(tmp_path):
    pytest.importorskip("radiosity_cl.scene.loader")
    from radiosity_cl import load_file
    from radiosity_cl.cli import main
    from radiosity_cl.radiosity.solution import Solution

    scene_path = ROOT / "scenes" / "cornell_box" / "scene.xml"
    if not scene_path.is_file():
        pytest.skip("Cornell box scene missing")
    out = tmp_path / "sol.npz"
    rc = main(
        [
            "solve",
            str(scene_path),
            "-o",
            str(out),
            "--elements",
            "200",
            "--rays-per-element",
            "64",
            "--seed",
            "3",
        ]
    )
    assert rc == 0 and out.is_file()
    sol = Solution.load(out, load_file(scene_path))
    assert sol.n_elements > 100 and sol.stats["rays_per_element"] == 64
    assert main(["solve", str(scene_path), "-o", str(tmp_path / "x.npz"), "--rays-per-element", "0"]) == 2
    assert main(["solve", str(tmp_path / "missing.xml"), "-o", str(tmp_path / "y.npz")]) == 2
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "y.npz").exists()


@pytest.mark.parametrize(
    "flag, value", [("--elements", "0"), ("--element-size", "-1"), ("--rays-per-element", "0")]
)
def test_solve_cli_names_the_flag_the_library_its_parameter(ctx, tmp_path, capsys, flag, value):
    """An out-of-range flag is one error line naming the flag (exit 2); the library, called with
    the same value, names no CLI flag."""
    from radiosity_cl.cli import main

    scene_path = ROOT / "scenes" / "cornell_box" / "scene.xml"
    assert main(["solve", str(scene_path), "-o", str(tmp_path / "x.npz"), flag, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{flag} must be" in err[0], err
    key = flag[2:].replace("-", "_")
    kw = {key: float(value) if key == "element_size" else int(value)}
    if key == "rays_per_element":
        kw["elements"] = 20
    with pytest.raises(RadiosityError) as exc:
        api.solve(ctx, testscenes.cornell_like(), **kw, solver="jacobi")
    assert "--" not in str(exc.value) and "must be" in str(exc.value), str(exc.value)


def test_sphere_interior_closed_form(ctx):
    """Inside a sphere F_ij = A_j / A, so with uniform rho and any E: B_i = E_i + rho Ebar / (1 - rho)
    (Ebar = area-weighted mean E). The Monte Carlo F gives B within 5 sigma per element, sigma the
    K-ray standard error of the gathered term rho * sum_j F_ij B_j (the solver's own error estimate,
    so this also checks that estimate is not optimistic)."""
    mesh = build_elements(testscenes.sphere_inside(3), elements=100)
    K = 4096
    ff = compute_form_factors(ctx, mesh, K, seed=13)
    N = mesh.n_elements
    E = (np.random.default_rng(1).random((N, 3)) * 2).astype(np.float32)
    rho = 0.7
    B, _ = solvers.jacobi(ctx, ff.F, E, np.full((N, 3), rho, np.float32), tol=1e-6)
    A = mesh.area.astype(np.float64)
    exact = E + rho * (A[:, None] * E).sum(0) / A.sum() / (1 - rho)
    for c in range(3):
        m1, m2 = api._row_moments(ff.F, B[:, c], K)
        sigma = rho * np.sqrt(np.maximum(m2 - m1**2, 0) / K)
        z = (B[:, c] - exact[:, c]) / sigma
        assert np.abs(z).max() < 5
        assert 0.5 < z.std() < 1.5  # the error estimate is calibrated, neither loose nor tight


def test_request_beyond_memory_refused_before_allocating(ctx, monkeypatch):
    """Too many elements is refused with a RadiosityError naming the request, before meshing: by
    the ray count (N K >= 2^31), and by memory when the device (or host) is made small."""
    from radiosity_cl.radiosity import memory

    scene = testscenes.cornell_like()
    built = []
    monkeypatch.setattr(api, "build_elements", lambda *a, **k: built.append(1))
    with pytest.raises(RadiosityError, match=r"elements=1000000000: .*too many rays"):
        api.solve(ctx, scene, elements=1_000_000_000, rays_per_element=64, solver="jacobi")
    monkeypatch.setattr(memory, "device_memory_bytes", lambda ctx: (64 << 20, 16 << 20))
    with pytest.raises(RadiosityError, match=r"elements=200000: .*device memory"):
        api.solve(ctx, scene, elements=200_000, rays_per_element=8, solver="jacobi")
    monkeypatch.setattr(memory, "host_memory_bytes", lambda: 32 << 20)
    with pytest.raises(RadiosityError, match=r"element_size=0.001: .*host memory"):
        api.solve(ctx, scene, element_size=0.001, rays_per_element=8, solver="jacobi")
    assert not built


def test_form_factor_nonzeros_checked_while_tracing(ctx, monkeypatch):
    """F's nonzeros, extrapolated from the batches traced so far, are checked against the device's
    memory before F is complete (here a device of 1 MiB whose budget F's ~1e5 entries exceed)."""
    from radiosity_cl.radiosity import memory

    mesh = build_elements(testscenes.cornell_like(), elements=1000)
    monkeypatch.setattr(memory, "device_memory_bytes", lambda ctx: (1 << 20, 1 << 20))
    with pytest.raises(RadiosityError, match="form-factor entries"):
        compute_form_factors(ctx, mesh, 256, seed=1, batch_rays=256 * 100, memory_check="test")


def test_twosided_wall_keeps_the_rooms_apart(ctx):
    """Two boxes sharing one two-sided wall, light in box A only: box B (and the wall's B side)
    get exactly no energy (the oracle: no light path joins them); the wall's A side is lit."""
    lo = testscenes.box_quads(1.0)
    quads, names = [], []
    for k, q in enumerate(lo):
        q = np.asarray(q, np.float64)
        if k == 1:  # A's +x face is the shared wall (two-sided), facing A (-x)
            quads.append(q + [1.0, 0, 0])
            names.append("B")
            continue
        quads.append(q)
        names.append("A")
        quads.append(q + [1.0, 0, 0])
        names.append("B")
    wall = np.asarray(lo[1], np.float64)  # inward-facing +x face of A: normal -x
    quads.append(wall)
    names.append("wall")
    # B's -x face would coincide with the wall: drop it (the wall's back side is B's -x side)
    keep = [
        i for i, (q, nme) in enumerate(zip(quads, names)) if not (nme == "B" and np.allclose(q[:, 0], 0.5))
    ]
    quads = [quads[i] for i in keep]
    names = [names[i] for i in keep]
    em = np.zeros((len(quads), 3))
    em[0] = 1.0  # A's -x face emits
    sc = testscenes.quads_scene(quads, rho=0.7, emission=em)
    sc.bsdfs[names.index("wall")].twosided = True
    sol = api.solve(ctx, sc, element_size=0.25, rays_per_element=256, seed=3, solver="jacobi")
    m = sol.mesh
    shape_name = np.array(names)[m.shape]
    in_b = (shape_name == "B") | m.is_back
    assert m.n_back == 16 and in_b.sum() == 5 * 16 + 16
    assert sol.B[in_b].max() == 0.0 and sol.H_direct[in_b].max() == 0.0 and sol.H_indirect[in_b].max() == 0.0
    wall_a = (shape_name == "wall") & ~m.is_back
    assert sol.B[wall_a].min() > 0


def test_jacobi_with_empty_trailing_rows(ctx):
    """Rows with no entries (elements whose rays all escape) at the end of F are fine."""
    F = sparse.SparseRows.from_dense(np.array([[0, 0.5, 0], [0.5, 0, 0], [0, 0, 0]]))
    E = np.array([[1, 1, 1], [0, 0, 0], [2, 2, 2]], np.float32)
    rho = np.full((3, 3), 0.5, np.float32)
    B, info = solvers.jacobi(ctx, F, E, rho, tol=1e-6)
    exact = np.linalg.solve(np.eye(3) - 0.5 * F.to_dense(), E.astype(np.float64))
    assert info["converged"] and np.allclose(B, exact, rtol=1e-5)


def _assert_same_layout(dev, host):
    """Two SellRows equal bit for bit (floats compared as bits: the sign of a zero counts)."""
    assert dev.blocks == host.blocks and dev.width == host.width
    for k in ("chunk", "chunk_vals", "chunk_rows", "chunk_scale", "cols", "vals"):
        a, b = getattr(dev, k), getattr(host, k)
        assert a.dtype == b.dtype and a.shape == b.shape, k
        assert np.array_equal(a.view(np.uint8), b.view(np.uint8)), k


def test_error_estimates_of_a_solve(ctx, rng):
    """api.relative_errors over m quantities at once equals one call per quantity (whose
    "> 0" masks differ here: X zero on different elements), with and without estimator terms; and
    a solve's rel_error_indirect / rel_error_total are api.solution_errors' (tested against a
    converged solve in test_pilot.py)."""
    F = _monte_carlo_like(rng, 300, 40)
    nz = F.nnz
    est = sparse.EstimatorTerms(
        rng.random(nz).astype(np.float32), (F.vals * rng.random(nz)).astype(np.float32), rng.random(nz) * 1e-6
    )
    area = rng.random(F.n) + 0.5
    X = rng.random((F.n, 3))
    X[:100, 0] = 0
    X[100:250, 2] = 0
    for G in (F, sparse.SparseRows(F.row_ptr, F.cols, F.vals, estimator=est)):
        rel, rms = api.relative_errors(G, X, 256, area)
        for c in range(3):
            r1, s1 = api.relative_errors(G, X[:, c], 256, area)
            assert np.array_equal(rel[:, c], r1, equal_nan=True) and rms[c] == s1
        assert len(set(np.round(rms, 12))) == 3
    sol = api.solve(
        ctx, testscenes.cornell_like(), elements=300, rays_per_element=128, seed=5, solver="jacobi"
    )
    ff, st = sol.form_factors, sol.stats
    e_ind, e_tot, e_own = api.solution_errors(ff.F, sol.B, sol.E, st["rays_per_element"], sol.mesh.area)
    assert st["rel_error_indirect"] == e_ind and st["rel_error_total"] == e_tot and e_ind != e_tot
    # the own-rays part is relative_errors of the luminance of B - E without x_var
    _, own = api.relative_errors(ff.F, luminance(sol.B - sol.E), st["rays_per_element"], sol.mesh.area)
    assert (
        st["rel_error_indirect_own_rays"] == e_own
        and own == pytest.approx(e_own, rel=1e-12)
        and e_own < e_ind
    )


@pytest.mark.parametrize("chunk_entries", [1, 5, 64, 1 << 20])
def test_relative_errors_against_the_formula_per_row(rng, chunk_entries, monkeypatch):
    """api.relative_errors (row sums as sparse products, rows in runs of chunk_entries entries)
    against its docstring's formula evaluated row by row in plain Python (math.fsum of each
    term's entries), with and without estimator terms and x_var, for m = 2 quantities; and
    solution_errors' two calls sharing their own-rays sums give the errors of two separate calls."""
    import math

    matvecs = sparse.row_matvecs
    monkeypatch.setattr(api, "row_matvecs", lambda F, p: matvecs(F, p, chunk_entries=chunk_entries))
    F = _monte_carlo_like(rng, 120, 30)
    nz = F.nnz
    est = sparse.EstimatorTerms(
        rng.random(nz).astype(np.float32), (F.vals * rng.random(nz)).astype(np.float32), rng.random(nz) * 1e-6
    )
    area = rng.random(F.n) + 0.5
    X = rng.random((F.n, 2))
    X[:30, 0] = 0
    xv = rng.random(F.n) * 1e-3
    K = 200
    for G in (F, sparse.SparseRows(F.row_ptr, F.cols, F.vals, estimator=est)):
        for x_var in (None, xv):
            rel, rms = api.relative_errors(G, X, K, area, x_var=x_var)
            want = np.full((F.n, 2), np.nan)
            num, den = np.zeros(2), np.zeros(2)
            for i in range(F.n):
                a, e = int(F.row_ptr[i]), int(F.row_ptr[i + 1])
                f = [float(v) for v in F.vals[a:e]]
                js = [int(j) for j in F.cols[a:e]]
                w = [1.0] * len(f) if G.estimator is None else [float(v) for v in est.direct_weight[a:e]]
                p = f if G.estimator is None else [float(v) for v in est.hit_prob[a:e]]
                for c in range(2):
                    x = [float(X[j, c]) for j in js]
                    m1 = math.fsum(fk * xk for fk, xk in zip(f, x))
                    e1 = math.fsum(wk * xk * pk for wk, xk, pk in zip(w, x, p))
                    e2 = math.fsum(wk * wk * xk * xk * pk for wk, xk, pk in zip(w, x, p))
                    spread = e2 - e1 * e1
                    var = 0.0
                    if G.estimator is not None:
                        var += math.fsum(float(est.other_var[a + k]) * x[k] ** 2 for k in range(len(x)))
                    if x_var is not None:
                        spread -= math.fsum(wk * wk * pk * xv[j] for wk, pk, j in zip(w, p, js))
                        var += math.fsum(fk * fk * xv[j] for fk, j in zip(f, js))
                    var += max(spread, 0.0) / K
                    if m1 > 0:
                        want[i, c] = math.sqrt(var) / m1
                        num[c] += area[i] * var / m1
                        den[c] += area[i] * m1
            np.testing.assert_allclose(rel, want, rtol=1e-9, equal_nan=True)
            np.testing.assert_allclose(rms, np.sqrt(num / den), rtol=1e-9)
    B = rng.random((F.n, 3)) + 0.1
    E = np.zeros((F.n, 3))
    E[:5] = 0.05
    got = api.solution_errors(G, B, E, K, area)
    Xs = np.stack([luminance(B - E), luminance(B)], 1)
    own_rel, (own_ind, _) = api.relative_errors(G, Xs, K, area)
    x_var = (Xs[:, 0] * np.nan_to_num(own_rel[:, 1])) ** 2
    _, (e_ind, e_tot) = api.relative_errors(G, Xs, K, area, x_var=x_var)
    assert got == (e_ind, e_tot, own_ind)


@pytest.mark.parametrize("chunk_entries", [1, 7, 64, 1 << 20])
def test_row_sums_in_chunks(rng, chunk_entries, monkeypatch):
    """sparse.row_sums (float64 row sums, rows in runs of chunk_entries entries: runs of one row,
    rows longer than a run, empty rows first, last and in between) against math.fsum of each row
    (the correctly rounded sum), to float64 rounding."""
    reduce = sparse.row_reduce
    monkeypatch.setattr(sparse, "row_reduce", lambda F, f, k: reduce(F, f, k, chunk_entries=chunk_entries))
    import math

    n = 300
    lengths = rng.integers(0, 40, n)
    lengths[rng.random(n) < 0.3] = 0
    lengths[0] = lengths[-1] = 0
    lengths[5] = 150  # longer than most runs
    row_ptr = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    vals = (rng.random(int(row_ptr[-1])) * 10.0 ** rng.integers(-6, 3, int(row_ptr[-1]))).astype(np.float32)
    F = sparse.SparseRows(row_ptr, np.zeros(len(vals), np.int32), vals)
    got = sparse.row_sums(F)
    exact = np.array([math.fsum(vals[row_ptr[i] : row_ptr[i + 1]].astype(float)) for i in range(n)])
    assert np.all(np.abs(got - exact) <= 1e-13 * np.abs(exact))
    assert np.all(got[lengths == 0] == 0)


def test_layout_of_zeros_and_negative_zeros(ctx):
    """Rows holding 0.0 and -0.0 (F.check accepts both): the device's row classes treat -0.0 as
    +0.0 as the host reference does, so the layouts are equal bit for bit; the sums are exact."""
    dense = np.zeros((12, 12), np.float32)
    dense[0, [1, 2, 3, 4]] = [-0.0, 0.0, 0.0, 0.5]
    dense[1, [0, 2, 5]] = [0.0, -0.0, 0.25]
    dense[2, [3, 4, 6, 7]] = [0.125, 0.125, 0.0, 0.0]
    rows, cols = np.nonzero(np.ones_like(dense) * (np.arange(12)[None, :] != np.arange(12)[:, None]))
    keep = [
        (i, j)
        for i, j in zip(rows, cols)
        if (i, j) in {(0, 1), (0, 2), (0, 3), (0, 4), (1, 0), (1, 2), (1, 5), (2, 3), (2, 4), (2, 6), (2, 7)}
    ]
    r = np.array([i for i, _ in keep])
    c = np.array([j for _, j in keep], np.int32)
    F = sparse.SparseRows(
        np.r_[0, np.cumsum(np.bincount(r, minlength=12))].astype(np.int32), c, dense[r, c].astype(np.float32)
    )
    assert np.signbit(F.vals).sum() == 2
    dm = sell.DeviceMatrix(ctx, F)
    _assert_same_layout(dm.layout(), sell.SellRows.from_rows(F))
    q = sell.row_classes(F)
    assert q[0, 0] == 0 and not np.signbit(q[0, 0]) and np.isnan(q[0, 1])  # 0 (x3), 0.5 once
    assert q[2, 0] == 0 and q[2, 1] == np.float32(0.125)
    X = np.arange(36, dtype=np.float32).reshape(12, 3) + 1
    assert np.array_equal(dm.gather(X), F.matvec(X).astype(np.float32))


def test_layout_too_large_for_the_device_is_refused(ctx, monkeypatch, rng):
    """The planned layout's buffers are checked against the device before any is allocated: a
    device whose largest buffer is smaller than the layout's columns gets a RadiosityError that
    names the buffer and both sizes."""
    F = _monte_carlo_like(rng, 2000, 50)
    monkeypatch.setattr(sell, "device_limits", lambda ctx: (1 << 40, 4096))
    with pytest.raises(
        RadiosityError, match=r"2000 elements\): the device layout's columns need .* MiB in one buffer"
    ):
        sell.DeviceMatrix(ctx, F)
    monkeypatch.setattr(sell, "device_limits", lambda ctx: (65536, 1 << 40))
    with pytest.raises(RadiosityError, match="more than the device's memory"):
        sell.DeviceMatrix(ctx, F)


@pytest.mark.parametrize(
    "n, block_columns, window, wide, values",
    [
        (5003, None, None, False, "random"),
        (5003, 700, 64, False, "random"),
        (5003, 97, 8, False, "random"),
        (12007, 7000, 1024, True, "random"),
        (10238, 5119, 1024, False, "random"),
        (10248, 5124, 1024, True, "random"),
        (5003, None, None, False, "monte-carlo"),
        (5003, 700, 64, False, "monte-carlo"),
        (12007, 7000, 1024, True, "monte-carlo"),
    ],
)
def test_row_gather_every_row_length(ctx, rng, n, block_columns, window, wide, values):
    """The device row sum F X against a float64 product, for rows of every length 0..41, columns over
    several column blocks of the device layout (1, 8 and 16 blocks: the default geometry, and narrow
    blocks that leave many rows empty in a block), n not a multiple of the chunk or the work-group,
    small and large sort windows; and blocks too wide for 16-bit column offsets (2 blocks of 6004 columns
    span 75 KiB of packed X each: the 32-bit variant), with both sides of the limit (5119 columns span
    exactly 64 KiB: 16 bits; 5124 span 64 KiB + 64: 32 bits). Values random (no value classes) or
    c / K_i as in a Monte Carlo F (most entries in the two class segments: sums of X scaled once).
    Bound: Higham's gamma_m = m u / (1 - m u) times sum_j |F_ij| |X_j|, m = row length + blocks + 3
    (one rounding per entry with FMA contraction, two for the class scales, then the block partials
    added), u = 2^-24; and the same F and X give bit-identical sums twice (repeatability; the order
    itself is fixed by construction, not checked here)."""
    lengths = np.tile(np.arange(42), n // 42 + 1)[:n]
    rng.shuffle(lengths)
    row_ptr = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    cols = np.concatenate([np.sort(rng.choice(n, k, replace=False)) for k in lengths]).astype(np.int32)
    if values == "random":
        vals = rng.random(len(cols)).astype(np.float32)
    else:
        vals = (rng.geometric(0.8, len(cols)) / np.repeat(rng.integers(64, 1024, n), lengths)).astype(
            np.float32
        )
    F = sparse.SparseRows(row_ptr, cols, vals)
    X = rng.random((n, 3)).astype(np.float32) * np.array([1.0, 10.0, 0.1], np.float32)
    dm = sell.DeviceMatrix(ctx, F, block_columns=block_columns, window=window)
    # the device builds its layout itself: it must be the host reference layout, exactly
    host, dev = sell.SellRows.from_rows(F, block_columns=block_columns, window=window), dm.layout()
    assert dev.blocks == host.blocks == sell.block_geometry(n, block_columns)[0]
    # 16-bit columns exactly while a block's packed X (12 bytes per slot, 5 slots per 64-byte line,
    # width + 1 slots) spans at most 64 KiB
    assert dm.column_dtype == (np.uint16 if (dm.width + 1) // 5 * 64 <= 65536 else np.uint32)
    assert (dm.column_dtype == np.uint32) == wide
    if block_columns in (5119, 5124):
        assert dm.width == block_columns  # the limit itself is what is tested
    _assert_same_layout(dev, host)
    class_entries = int((host.chunk[:, 2] - host.chunk[:, 0]).sum())
    assert (class_entries > F.nnz // 2) if values == "monte-carlo" else class_entries == 0
    Y = dm.gather(X)
    assert np.array_equal(Y, dm.gather(X))
    exact = F.matvec(X)
    rows = np.repeat(np.arange(n), lengths)
    absum = np.zeros((n, 3))
    np.add.at(absum, rows, np.abs(vals.astype(np.float64))[:, None] * np.abs(X[cols].astype(np.float64)))
    m = (lengths + int(dm.blocks) + 3)[:, None]
    u = 2.0**-24
    bound = m * u / (1 - m * u) * absum
    assert np.all(np.abs(Y - exact) <= bound + 1e-30)
    assert np.all(Y[lengths == 0] == 0)


def _monte_carlo_like(rng, n, max_len, p_one=0.8):
    """A CSR like a Monte Carlo F: row i's entries are c / K_i (K_i rays, c >= 1 of them hit that
    element, c = 1 with probability p_one), columns random and ascending; some rows empty."""
    lengths = rng.integers(0, max_len, n)
    lengths[-5:] = 0
    lengths[0] = max(lengths[0], 2)
    row_ptr = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    cols = np.concatenate([np.sort(rng.choice(n, k, replace=False)) for k in lengths]).astype(np.int32)
    K = rng.integers(64, 1024, n)
    c = rng.geometric(p_one, len(cols))
    c[:2] = 1  # row 0 has a class (the rows that pad a chunk must not get it)
    vals = (c / np.repeat(K, lengths)).astype(np.float32)
    return sparse.SparseRows(row_ptr, cols, vals)


def test_row_classes_against_counting(rng):
    """sell.row_classes (the host reference of the device's row_classes, whose equality the layout
    tests check) against counting each row's distinct values in Python: class 0 is the smallest value,
    class 1 the second smallest, each only where it occurs at least twice in the row."""
    F = _monte_carlo_like(rng, 400, 30, p_one=0.6)
    # rows that exercise the rules: smallest value once (class 0 unused, class 1 used), all equal
    # (class 1 unused), all distinct (both unused)
    vals = F.vals.copy()
    r3, r4, r5 = np.flatnonzero(np.diff(F.row_ptr) == 4)[:3]
    for i, pattern in ((r3, [0.1, 0.2, 0.2, 0.3]), (r4, [0.5] * 4), (r5, [0.4, 0.3, 0.2, 0.1])):
        vals[F.row_ptr[i] : F.row_ptr[i] + 4] = pattern
    F = sparse.SparseRows(F.row_ptr, F.cols, vals)
    q = sell.row_classes(F)
    for i in range(F.n):
        v = [float(x) for x in F.vals[F.row_ptr[i] : F.row_ptr[i + 1]]]
        distinct = sorted(set(v))
        for c in range(2):
            if c < len(distinct) and v.count(distinct[c]) >= 2:
                assert q[i, c] == np.float32(distinct[c]), (i, c)
            else:
                assert np.isnan(q[i, c]), (i, c)
    assert np.isnan(q[r3, 0]) and q[r3, 1] == np.float32(0.2)
    assert q[r4, 0] == np.float32(0.5) and np.isnan(q[r4, 1]) and np.isnan(q[r5]).all()
    assert np.isfinite(q[:, 0]).mean() > 0.5 and np.isfinite(q[:, 1]).mean() > 0.3  # both classes are common


@pytest.mark.parametrize("values", ["monte-carlo", "distinct"])
def test_sell_layout_holds_exactly_f(rng, values):
    """SellRows (the device layout) against the CSR it came from, on the host: chunks of one block
    lie together, blocks in order, each chunk's three segments in order; every real row of every
    block appears in exactly one chunk slot; slot r of a chunk holds exactly that row's entries of
    that block, in column order, at stride 8, as byte offsets from the block's start in the packed X
    (12-byte slots, 5 per 64-byte line, slot 0 of a block zero): in class segment c those whose value
    is the row's class value c (that value in chunk_scale), in the valued segment the others (with
    their values); the rest of each segment is padding (offset 0, the zero slot; value 0); a
    segment is as long as its longest row there; rows are sorted by length inside each window, and
    by length outside class 0 inside each group (so padding stays small); the spare P slot is
    used only by the rows that pad n to a multiple of 8. Values all distinct: no class is used."""
    n, W, S = 301, 37, 64
    if values == "monte-carlo":
        F = _monte_carlo_like(rng, n, 60)
    else:
        lengths = rng.integers(0, 60, n)
        lengths[-5:] = 0
        row_ptr = np.r_[0, np.cumsum(lengths)].astype(np.int32)
        cols = np.concatenate([np.sort(rng.choice(n, k, replace=False)) for k in lengths]).astype(np.int32)
        F = sparse.SparseRows(row_ptr, cols, (rng.permutation(len(cols)) + 1.0).astype(np.float32))
    row_ptr, cols, vals = F.row_ptr, F.cols, F.vals
    L = sell.SellRows.from_rows(F, block_columns=W, window=S)
    nb, width = L.blocks, L.width
    # about W columns per block, at most MAX_BLOCKS blocks, width + 1 a multiple of 5, none empty
    assert (width + 1) % 5 == 0 and width >= -(-n // min(-(-n // W), sell.MAX_BLOCKS)) and width < W + 5
    assert nb == -(-n // width) and nb <= sell.MAX_BLOCKS
    ch = L.chunk
    assert ch[0, 0] == 0 and np.array_equal(ch[1:, 0], ch[:-1, 3]) and np.all(np.diff(ch, axis=1) >= 0)
    assert np.all(np.diff(ch, axis=1) % 8 == 0)
    assert L.chunk_vals[0] == 0 and np.array_equal(
        L.chunk_vals[1:], L.chunk_vals[:-1] + (ch[:-1, 3] - ch[:-1, 2])
    )
    classes = [None] * n
    for i in range(n):
        v = [float(x) for x in vals[row_ptr[i] : row_ptr[i + 1]]]
        distinct = sorted(set(v))
        classes[i] = [
            distinct[c] if c < len(distinct) and v.count(distinct[c]) >= 2 else None for c in range(2)
        ]
    seen = np.zeros((n, nb), int)
    used = np.zeros(len(L.cols), int)
    class_entries = 0
    chunks_per_block = -(-n // 8)
    for w, (bounds, dest) in enumerate(zip(L.chunk, L.chunk_rows)):
        b = w // chunks_per_block
        v0 = L.chunk_vals[w]
        lens = [[] for _ in range(3)]
        for r, d in enumerate(dest):
            if d == nb * n:  # the rows that pad n to 8 (none real)
                assert np.all(L.cols[bounds[0] + r : bounds[3] : 8] == 0)
                assert np.all(L.vals[v0 + r : v0 + bounds[3] - bounds[2] : 8] == 0) and np.all(
                    L.chunk_scale[w, :, r] == 0
                )
                continue
            assert d // n == b
            i = d % n
            seen[i, b] += 1
            rc, rv = cols[row_ptr[i] : row_ptr[i + 1]], vals[row_ptr[i] : row_ptr[i + 1]]
            m = (rc >= b * L.width) & (rc < (b + 1) * L.width)
            in_class = [np.zeros(len(rc), bool) for _ in range(2)]
            for c in range(2):
                if classes[i][c] is None:
                    assert L.chunk_scale[w, c, r] == 0
                else:
                    assert L.chunk_scale[w, c, r] == np.float32(classes[i][c])
                    in_class[c] = rv == np.float32(classes[i][c])
            member = [m & in_class[0], m & in_class[1], m & ~in_class[0] & ~in_class[1]]
            for sgm in range(3):
                k = int(member[sgm].sum())
                lens[sgm].append(k)
                s0, e0 = bounds[sgm], bounds[sgm + 1]
                slot = rc[member[sgm]] - b * L.width + 1
                assert np.array_equal(L.cols[s0 + r : s0 + r + 8 * k : 8], (slot // 5) * 64 + (slot % 5) * 12)
                assert np.all(L.cols[s0 + r + 8 * k : e0 : 8] == 0)  # padding: the zero slot
                used[s0 + r : e0 : 8] += 1
                if sgm == 2:
                    assert np.array_equal(L.vals[v0 + r : v0 + r + 8 * k : 8], rv[member[2]])
                    assert np.all(L.vals[v0 + r + 8 * k : v0 + e0 - s0 : 8] == 0)
                else:
                    class_entries += k
        for sgm in range(3):
            assert (bounds[sgm + 1] - bounds[sgm]) // 8 == max(lens[sgm], default=0)
    assert np.all(seen == 1) and used.max() <= 1
    if values == "distinct":
        assert class_entries == 0
    else:
        assert class_entries > F.nnz // 2
    # inside every window of S rows the rows come longest first, and inside each group of
    # SORT_GROUP of them (in that order) longest outside class 0 first
    counts = sell.segment_counts(F, nb, L.width)
    G = sell.SORT_GROUP
    for b in range(nb):
        dest = L.chunk_rows[b * chunks_per_block : (b + 1) * chunks_per_block].ravel()
        rows_b = np.where(dest != nb * n, dest % n, -1)
        total = np.where(rows_b >= 0, counts[rows_b, b].sum(-1), 0)
        outside = np.where(rows_b >= 0, counts[rows_b, b, 1:].sum(-1), 0)
        for start in range(0, len(dest), S):
            win = slice(start, start + S)
            for g in range(start, min(start + S, len(dest)), G):
                grp = slice(g, min(g + G, start + S))
                assert np.all(np.diff(outside[grp]) <= 0)
                # ties keep the window's order (both sorts are stable): by total length, then row
                o, t = outside[grp], total[grp]
                r = np.where(
                    rows_b[grp] >= 0, rows_b[grp], n + np.arange(len(o))
                )  # padding rows last, in order
                tie = o[1:] == o[:-1]
                assert np.all((t[:-1] > t[1:]) | ((t[:-1] == t[1:]) & (r[:-1] < r[1:])) | ~tie)
            # as a set, each group is the next G rows of the window sorted by total length
            t = total[win]
            ref = np.sort(t)[::-1]
            for g in range(0, len(t), G):
                assert np.array_equal(np.sort(t[g : g + G]), np.sort(ref[g : g + G]))


def test_packed_x_on_the_device(ctx, rng):
    """pack_x (host) and the pack_x kernel (which shares x_store with jacobi_finish) agree with
    x_offsets: 5 elements per 64-byte line, none straddling a line, distinct; every column block
    starts a line with its zero slot (what padding reads), which stays zero."""
    n = 23
    X = rng.random((n, 3)).astype(np.float32) + 1
    F = sparse.SparseRows(np.zeros(n + 1, np.int32), np.zeros(0, np.int32), np.zeros(0, np.float32))
    dm = sell.DeviceMatrix(ctx, F, block_columns=9)
    W, nb = dm.width, int(dm.blocks)
    assert nb == 3 and W == 9
    off = sell.x_offsets(np.arange(n), W)
    assert np.all(off % 64 + 12 <= 64) and np.all(np.diff(off) >= 12)
    host = sell.pack_x(X, W)
    assert np.array_equal(
        host.view(np.uint8).reshape(-1)[off[:, None] + np.arange(12)].view(np.float32).reshape(n, 3), X
    )
    line = 64 // 4
    starts = np.arange(nb) * ((W + 1) // 5) * line
    assert np.all(host[starts[:, None] + np.arange(3)] == 0)  # each block's slot 0
    assert np.all(off[np.arange(nb) * W] // 4 == starts + 3)  # its first element right after
    xb, pb = dm.buffer(X), dm.packed()
    ctx.launch("pack_x", dm.k_pack, (padded(n),), (LOCAL_SIZE,), xb, pb, np.int32(n), np.int32(W))
    dev = np.zeros_like(host)
    import pyopencl as cl

    cl.enqueue_copy(ctx.queue, dev, pb)
    assert np.array_equal(dev, host)


def test_gather_writes_nothing_past_its_buffers(ctx, rng):
    """The partial sums P (packed RGB, the spare slot last) and the packed X written by
    jacobi_finish are placed at the start of NaN-filled buffers twice their size: after a gather and a
    sweep (padding rows present: n not a multiple of 8) every byte past them is still the canary."""
    import pyopencl as cl

    n = 1203
    lengths = rng.integers(0, 30, n)
    row_ptr = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    cols = np.concatenate([np.sort(rng.choice(n, k, replace=False)) for k in lengths]).astype(np.int32)
    F = sparse.SparseRows(row_ptr, cols, rng.random(len(cols)).astype(np.float32) * 0.1)
    dm = sell.DeviceMatrix(ctx, F, block_columns=200)
    assert int(dm.blocks) > 1 and dm.entries > F.nnz
    mf = cl.mem_flags
    canary = np.full(2 * dm.partial_bytes() // 4, np.nan, np.float32)
    big_p = cl.Buffer(ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=canary)
    dm.partials = big_p.get_sub_region(0, dm.partial_bytes())
    xbytes = 4 * sell.packed_x_floats(n, dm.width)
    big_x = cl.Buffer(
        ctx.cl, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.full(2 * xbytes // 4, np.nan, np.float32)
    )
    X = rng.random((n, 3)).astype(np.float32)
    assert np.allclose(dm.gather(X), F.matvec(X), rtol=1e-5, atol=1e-6)
    ones = np.ones((n, 3), np.float32)
    change = cl.Buffer(ctx.cl, mf.READ_WRITE, 8 * n)
    _, fin = dm.launch_sweep(
        dm.buffer(ones),
        dm.buffer(ones * 0.5),
        dm.buffer(ones),
        dm.buffer(),
        dm.packed(X),
        big_x.get_sub_region(0, xbytes),
        change,
    )
    fin.wait()
    for big, size in ((big_p, dm.partial_bytes()), (big_x, xbytes)):
        host = np.empty(2 * size // 4, np.float32)
        cl.enqueue_copy(ctx.queue, host, big)
        assert np.all(np.isnan(host[size // 4 :])), "written past the end"


def test_memory_estimate_bounds_the_solver_buffers(ctx, rng):
    """memory.check_request_fits' device figures are upper bounds of what DeviceMatrix allocates:
    its largest single buffer (F's values, its columns, the partial sums) and the total (the staged
    CSR, the layout, the partial sums, the solver's vectors), for a matrix whose partial sums dominate
    (many elements, one entry per row: 16 column blocks), a dense-ish one with one value (all in
    class 0), the same with distinct values (no class: every entry valued, 6 bytes), and a Monte
    Carlo-like one with 32-bit columns (2 blocks of ~6000 columns)."""
    from radiosity_cl.radiosity import memory

    for n, per_row, values, block_columns in (
        (20000, 1, "one", None),
        (3000, 200, "one", None),
        (3000, 200, "distinct", None),
        (12007, 60, "monte-carlo", 7000),
    ):
        cols = np.concatenate([np.sort(rng.choice(n, per_row, replace=False)) for _ in range(n)]).astype(
            np.int32
        )
        row_ptr = (np.arange(n + 1) * per_row).astype(np.int32)
        if values == "one":
            vals = np.full(len(cols), 0.5 / per_row, np.float32)
        elif values == "distinct":
            vals = ((rng.permutation(len(cols)) + 1.0) / (2.0 * len(cols) * per_row)).astype(np.float32)
        else:
            vals = (rng.geometric(0.8, len(cols)) / 1024.0).astype(np.float32)
        F = sparse.SparseRows(row_ptr, cols, vals)
        dm = sell.DeviceMatrix(ctx, F, block_columns=block_columns)
        assert (dm.column_dtype == np.uint32) == (block_columns is not None)
        if values == "distinct" or per_row == 1:
            assert dm.val_entries >= F.nnz and dm.class_entries == 0  # no value repeats in a row
        elif values == "one":
            assert dm.val_entries == 0 and dm.class_entries == F.nnz
        col_bytes = np.dtype(dm.column_dtype).itemsize
        largest = max(4 * dm.val_entries, col_bytes * dm.entries, dm.partial_bytes())
        assert largest <= memory.largest_device_buffer(n, F.nnz)
        staged = (
            F.nbytes() + 8 * n + 4 * n * int(dm.blocks) * 4
        )  # CSR + row classes + slots (3 + 1 per segment)
        vectors = n * (16 * 4 + 8) + 2 * 4 * sell.packed_x_floats(n, dm.width)
        total = staged + dm.nbytes() + dm.partial_bytes() + vectors
        assert total <= n * memory.DEVICE_BYTES_PER_ELEMENT + F.nnz * memory.F_BYTES_PER_NONZERO


def test_no_elements_device_matrix(ctx):
    F = sparse.SparseRows(np.zeros(1, np.int32), np.zeros(0, np.int32), np.zeros(0, np.float32))
    dm = sell.DeviceMatrix(ctx, F)
    assert dm.gather(np.zeros((0, 3), np.float32)).shape == (0, 3)


def test_padding_never_reads_a_real_element(ctx):
    """An infinite X[0] reaches only the rows that have element 0 (padding reads its block's zero
    slot, so 0 * inf cannot poison other rows of its chunk)."""
    n = 40
    dense = np.zeros((n, n), np.float32)
    dense[0, 0] = 0.5  # only row 0 reads element 0
    for i in range(1, n):
        dense[i, 1 : 1 + (i % 7)] = 0.1  # rows of different lengths: chunks get padding
    F = sparse.SparseRows.from_dense(dense)
    dm = sell.DeviceMatrix(ctx, F)
    assert dm.entries > F.nnz  # there is padding
    X = np.ones((n, 3), np.float32)
    X[0] = np.inf
    Y = dm.gather(X)
    assert np.all(np.isinf(Y[0]))
    assert np.all(np.isfinite(Y[1:])) and np.allclose(
        Y[1:], dense[1:].sum(1, keepdims=True) * np.ones((1, 3))
    )


def test_jacobi_finish_reports_nan_in_any_channel(ctx):
    """OpenCL max() may drop a NaN: jacobi_finish must report a NaN of any single channel as a NaN
    change (the solver then raises), not only one in x."""
    import pyopencl as cl

    n = 3
    F = sparse.SparseRows.from_dense(np.eye(n, dtype=np.float32) * 0.5)
    dm = sell.DeviceMatrix(ctx, F)
    P = np.zeros(sell.partial_floats(n, int(dm.blocks)), np.float32)  # packed RGB per (block, row)
    P[3 * 1 + 1] = np.nan  # row 1: NaN in y only
    P[3 * 2 + 2] = np.nan  # row 2: NaN in z only
    cl.enqueue_copy(ctx.queue, dm.partials, P)
    ones = np.ones((n, 3), np.float32)
    eb, rb, bi, bo, xo = dm.buffer(ones), dm.buffer(ones * 0.5), dm.buffer(ones), dm.buffer(), dm.packed()
    ch = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, 8 * n)
    ctx.launch(
        "jacobi_finish",
        dm.k_jacobi_finish,
        (padded(n),),
        (LOCAL_SIZE,),
        dm.partials,
        eb,
        rb,
        bi,
        bo,
        xo,
        ch,
        np.int32(n),
        dm.blocks,
        np.int32(dm.width),
    )
    change = np.empty((n, 2), np.float32)
    cl.enqueue_copy(ctx.queue, change, ch)
    assert np.all(np.isfinite(change[0])) and np.all(np.isnan(change[1:]))


def test_jacobi_with_no_elements(ctx):
    B, info = solvers.jacobi(
        ctx,
        sparse.SparseRows(np.zeros(1, np.int32), np.zeros(0, np.int32), np.zeros(0, np.float32)),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
    )
    assert B.shape == (0, 3) and info["converged"] and info["iterations"] == 0


def test_split_context_gives_the_same_bits(ctx, split_ctx, rng):
    """Jacobi and F X on a context of two sub-devices (the chunks split between them) give exactly
    the bits of the one-device run: every chunk's sums are computed the same way wherever they run."""
    n = 3001
    lengths = rng.integers(0, 60, n)
    row_ptr = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    cols = np.concatenate([np.sort(rng.choice(n, k, replace=False)) for k in lengths]).astype(np.int32)
    vals = (rng.random(len(cols)) / 60).astype(np.float32)
    F = sparse.SparseRows(row_ptr, cols, vals)
    E = rng.random((n, 3)).astype(np.float32)
    rho = np.full((n, 3), 0.8, np.float32)
    X = rng.random((n, 3)).astype(np.float32)
    assert len(split_ctx.queues) == 2
    one, two = (
        sell.DeviceMatrix(ctx, F, block_columns=512),
        sell.DeviceMatrix(split_ctx, F, block_columns=512),
    )
    assert np.array_equal(one.gather(X), two.gather(X))
    B1, i1 = solvers.jacobi(ctx, F, E, rho, device_matrix=one)
    n0 = len(split_ctx.launcher.records)
    B2, i2 = solvers.jacobi(split_ctx, F, E, rho, device_matrix=two)
    assert np.array_equal(B1, B2) and i1["iterations"] == i2["iterations"] > 1
    # both sub-devices did gathers in every sweep
    per_sweep = [
        r.name for r in split_ctx.launcher.records[n0:] if r.name in ("sell_gather", "jacobi_finish")
    ]
    assert per_sweep[:3] == ["sell_gather", "sell_gather", "jacobi_finish"]


def _csr(rows):
    """CSR from a list of (columns, values) per row, unchecked."""
    row_ptr = np.r_[0, np.cumsum([len(c) for c, _ in rows])].astype(np.int32)
    cols = np.array([c for cs, _ in rows for c in cs], np.int32)
    vals = np.array([v for _, vs in rows for v in vs], np.float32)
    return sparse.SparseRows(row_ptr, cols, vals)


GOOD = [([1, 2], [0.25, 0.25]), ([0], [0.5]), ([], [])]


@pytest.mark.parametrize(
    "rows, message",
    [
        (
            [([1, 2], [0.25, 0.25]), ([0, 0], [0.2, 0.2]), ([], [])],
            r"element 1: columns not strictly ascending \(0 then 0\)",
        ),
        (
            [([1, 2], [0.25, 0.25]), ([2, 0], [0.2, 0.2]), ([], [])],
            r"element 1: columns not strictly ascending \(2 then 0\)",
        ),
        ([([1, 3], [0.25, 0.25]), ([0], [0.5]), ([], [])], r"element 0: column 3 outside \[0, 3\)"),
        ([([1, 2], [0.25, 0.25]), ([0], [0.5]), ([-1], [0.1])], r"element 2: column -1 outside"),
        ([([1, 2], [0.25, np.nan]), ([0], [0.5]), ([], [])], r"element 0: entry nan at column 2"),
        ([([1, 2], [0.25, 0.25]), ([0], [-0.5]), ([], [])], r"element 1: entry -0.5 at column 0"),
        (
            [([], []), ([2], [0.2]), ([1, 1], [0.2, 0.2])],
            r"element 2: columns not strictly ascending \(1 then 1\)",
        ),
    ],
)
def test_invalid_form_factor_matrix_is_refused_naming_the_element(ctx, rows, message):
    """A CSR the device layout cannot hold (its segments and fixed summation order assume ascending
    columns in range) or that is not a form-factor matrix is refused by both solvers, and by the
    device layout itself, with the element and the reason; the same rows, well formed, solve."""
    E = np.ones((3, 3), np.float32)
    rho = np.full((3, 3), 0.5, np.float32)
    area = np.ones(3)
    solvers.jacobi(ctx, _csr(GOOD), E, rho)
    solvers.shooting(_csr(GOOD), E, rho, area)
    F = _csr(rows)
    for call in (
        lambda: solvers.jacobi(ctx, F, E, rho),
        lambda: solvers.shooting(F, E, rho, area),
        lambda: sell.DeviceMatrix(ctx, F),
    ):
        with pytest.raises(RadiosityError, match=message):
            call()


def test_malformed_row_pointers_and_mismatched_sizes_are_refused(ctx):
    E = np.ones((3, 3), np.float32)
    rho = np.full((3, 3), 0.5, np.float32)
    F = _csr(GOOD)
    bad = sparse.SparseRows(np.array([0, 2, 1, 3], np.int32), F.cols, F.vals)
    with pytest.raises(RadiosityError, match=r"element 1: row pointers decrease \(2 -> 1\)"):
        solvers.jacobi(ctx, bad, E, rho)
    with pytest.raises(RadiosityError, match="start at 0"):
        sparse.SparseRows(np.array([1, 2, 3, 3], np.int32), F.cols, F.vals).check()
    with pytest.raises(RadiosityError, match="3 columns and 3 values for row pointers ending at 2"):
        sparse.SparseRows(np.array([0, 1, 2, 2], np.int32), F.cols, F.vals).check()
    with pytest.raises(RadiosityError, match="element counts disagree: F has 3, E has 2, rho has 3"):
        solvers.jacobi(ctx, F, E[:2], rho)
    with pytest.raises(RadiosityError, match="area has 4"):
        solvers.shooting(F, E, rho, np.ones(4))
    with pytest.raises(RadiosityError, match="row pointers must start at 0"):
        solvers.jacobi(ctx, sparse.SparseRows(np.zeros(0, np.int32), F.cols[:0], F.vals[:0]), E, rho)
    with pytest.raises(RadiosityError, match="device_matrix was built from another"):
        solvers.jacobi(ctx, F, E, rho, device_matrix=sell.DeviceMatrix(ctx, _csr(GOOD)))

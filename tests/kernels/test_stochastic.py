"""Stochastic Jacobi radiosity (radiosity/stochastic.py, kernels/stochastic.cl).

Oracles: the furnace (closed box, uniform rho and E: H_direct = E, H_indirect = rho E / (1 - rho)
exactly); a converged solve of the same element mesh (the stored-F pass with many rays per element,
or this solver with ~100x the rays and another key) for a scene with occlusion, escaped rays and
colour. The estimated error (spread of the iterations) must match the error measured against
these within a factor of 2; bit-identical results for any batching, atomics and device split.
"""

import numpy as np
import pytest

from radiosity_cl.color import luminance
from radiosity_cl.errors import RadiosityError
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api, stochastic, testscenes
from radiosity_cl.radiosity.formfactors import DeviceMesh
from tests.conftest import ROOT

E_RGB = [1.0, 2.0, 0.5]


def true_error(H, ref, area, resolved=None):
    """Power-weighted RMS (weights area x ref, the measure the solvers report) over elements (ref > 0,
    and *resolved* by the reference where given) of the relative error of the luminance of H."""
    h, r = luminance(H).astype(np.float64), luminance(ref).astype(np.float64)
    ok = (r > 0) if resolved is None else (r > 0) & resolved
    p = np.asarray(area, np.float64)[ok] * r[ok]
    rel = h[ok] / r[ok] - 1.0
    return float(np.sqrt((p * rel * rel).sum() / p.sum()))


def furnace(rho):
    mesh = build_elements(testscenes.closed_box(size=2.0, rho=rho, emission=E_RGB), elements=6 * 16)
    return mesh


@pytest.mark.parametrize("rho", [0.5, 0.8])
def test_furnace_error_estimate(ctx, rho):
    mesh = furnace(rho)
    dm = DeviceMesh(ctx, mesh)
    B, Hd, Hi, info = stochastic.solve(
        ctx, mesh, dm, rays_per_iteration=16384, seed=5, target_error=0.02, max_iterations=300
    )
    E = mesh.emission.astype(np.float64)
    ref = rho * E / (1 - rho)
    est, err = info["rel_error_indirect"], true_error(Hi, ref, mesh.area)
    assert info["stop"] == "target_error" and est <= 0.02
    assert 0.5 <= err / est <= 2.0, (err, est)
    # no bias beyond the noise: the area-weighted mean relative error is ~ err / sqrt(N)
    a = mesh.area.astype(np.float64)
    bias = float((a * (luminance(Hi) / luminance(ref) - 1)).sum() / a.sum())
    assert abs(bias) <= 4 * err / np.sqrt(mesh.n_elements) + 1e-3, bias
    # H_direct and B of a furnace, each channel
    assert np.abs((a[:, None] * (Hd / E - 1)).sum(0) / a.sum()).max() <= 5e-3
    assert np.abs((a[:, None] * (B / (E / (1 - rho)) - 1)).sum(0) / a.sum()).max() <= 5e-3
    assert info["device_bytes_per_element"] <= 64


@pytest.mark.parametrize("phi", [0.0, 0.6])
def test_error_tracker_against_ar1(phi):
    """The spread of M iterates with AR(1) correlation phi: the standard error of their mean is
    sigma / sqrt(M) x sqrt((1 + phi) / (1 - phi)) to O(1 / M) (the integrated autocorrelation time of
    AR(1)); the tracker's per-element estimate, pooled, against the measured spread of the means of
    many independent elements, and its tau against (1 + phi) / (1 - phi)."""
    rng = np.random.default_rng(7)
    n, M, sigma = 20000, 60, 0.2
    area = rng.uniform(0.5, 2.0, n)
    level = rng.uniform(1.0, 3.0, n)
    tr = stochastic.ErrorTracker(area)
    e = rng.normal(0, sigma, n)
    means = np.zeros(n)
    for _ in range(M):
        x = level * (1 + e)
        tr.add(x)
        means += x / M
        e = phi * e + np.sqrt(1 - phi * phi) * rng.normal(0, sigma, n)
    rel, rms, tau = tr.estimate()
    true_rel = means / level - 1
    measured = np.sqrt((area * level * true_rel**2).sum() / (area * level).sum())
    assert 0.85 <= rms / measured <= 1.15, (rms, measured, tau)
    t_ar1 = (1 + phi) / (1 - phi)
    assert 0.75 * t_ar1 <= tau <= 1.1 * t_ar1 + 0.05, tau
    assert rms == pytest.approx(stochastic.power_rms(rel, means, area), rel=1e-12)


def test_bidirectional_unbiased_and_better(ctx, cornell_like_ref):
    """Bidirectional lines and one-way shots from the same rays: both within their noise of the
    converged reference, and the bidirectional error the lower (at equal rays)."""
    mesh, Hi_ref, resolved = cornell_like_ref
    dm = DeviceMesh(ctx, mesh)
    kw = {"rays_per_iteration": 20000, "seed": 8, "target_error": None, "max_iterations": 40}
    errs = {}
    for bidir in (False, True):
        _, _, Hi, info = stochastic.solve(ctx, mesh, dm, bidirectional=bidir, **kw)
        err, est = true_error(Hi, Hi_ref, mesh.area, resolved), info["rel_error_indirect"]
        assert 0.5 <= err / est <= 2.0, (bidir, err, est)
        p = mesh.area * luminance(Hi_ref)
        bias = float((p * (luminance(Hi) / np.maximum(luminance(Hi_ref), 1e-30) - 1))[resolved].sum())
        # the power-weighted mean error: its noise is not est / sqrt(N) (a shot's errors share a
        # scene-wide part, and so do the reference's: both modes measured -0.9% against it, seeds 8
        # and 21), so a loose bound (a wrong line weight is off by tens of percent)
        assert abs(bias / p[resolved].sum()) <= 0.5 * est + 0.01, (bidir, bias)
        errs[bidir] = est  # the estimates: the reference's own ~1.5% would blur the true errors
    assert errs[True] < 0.85 * errs[False], errs


def test_control_variate_shot(ctx):
    """The control variate's shot (signed deposits, the environment's -beta gathered by the lines
    that leave): in a closed box with B = beta everywhere nothing is deposited and H = beta exactly;
    in the open Cornell-like scene its total received power agrees with the plain shot's (both
    unbiased; the totals' noise is ~0.1% at 2M rays), and the signed sums are the same bit for bit
    on the 64-bit atomics and on the 32-bit pairs with carry and sign extension."""
    mesh = furnace(0.5)
    dm = DeviceMesh(ctx, mesh)
    sh = stochastic.Shooter(ctx, mesh, dm)
    beta = np.array([0.3, 0.6, 0.9])
    got = sh.shoot(np.tile(beta, (mesh.n_elements, 1)), 100000, 1, 1, 1, True, beta=beta)
    assert np.allclose(got / mesh.area[:, None], beta, rtol=1e-12)
    mesh = build_elements(cornell_slab(), elements=200)
    dm = DeviceMesh(ctx, mesh)
    rng = np.random.default_rng(3)
    B = rng.uniform(0.2, 1.0, (mesh.n_elements, 3))
    beta = np.median(B, 0)
    totals = {}
    for bidir in (False, True):
        plain = sh_total = None
        for int64 in (True, False):
            sh = stochastic.Shooter(ctx, mesh, DeviceMesh(ctx, mesh), int64=int64)
            cv = sh.shoot(B, 2_000_000, 5, 1, 1, bidir, beta=beta)
            if sh_total is None:
                sh_total = cv
            else:
                assert np.array_equal(cv, sh_total)
        plain = sh.shoot(B, 2_000_000, 5, 2, 1, bidir)
        totals[bidir] = cv.sum(0) / plain.sum(0)
        assert np.abs(totals[bidir] - 1).max() <= 0.006, totals
    # (a -beta landing on the wrong element would move the totals by ~beta x the escaping share: 15%)


def test_bit_identical_any_batching_and_atomics(ctx):
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    dm = DeviceMesh(ctx, mesh)
    kw = {"rays_per_iteration": 20000, "seed": 11, "target_error": None, "max_iterations": 4}
    a = stochastic.solve(ctx, mesh, dm, **kw)
    b = stochastic.solve(ctx, mesh, dm, **kw, batch_rays=3001, int64=False)
    c = stochastic.solve(ctx, mesh, dm, **dict(kw, seed=12))
    for x, y in zip(a[:3], b[:3]):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[2], c[2])  # the key matters
    assert a[3]["iterations"] == 4 and a[3]["stop"] == "max_iterations"


def test_bit_identical_on_a_split_device(ctx, split_ctx):
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    kw = {
        "rays_per_iteration": 20000,
        "seed": 3,
        "target_error": None,
        "max_iterations": 3,
        "batch_rays": 4096,
    }
    a = stochastic.solve(ctx, mesh, DeviceMesh(ctx, mesh), **kw)
    b = stochastic.solve(split_ctx, mesh, DeviceMesh(split_ctx, mesh), **kw)
    for x, y in zip(a[:3], b[:3]):
        assert np.array_equal(x, y)


def cornell_slab():
    """testscenes.cornell_like with its floating block's bottom 0.02 below its top. (cornell_like's
    block is a zero-thickness pair of one-sided quads: a ray reaching it hits both at the same t and
    the BVH's tie decides which, so a shooting method delivers ~20% of the power the bottom gathers.)"""
    w = [
        [[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]],
        [[0, 1, 0], [1, 1, 0], [1, 1, 1], [0, 1, 1]],
        [[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]],
        [[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]],
        [[1, 0, 0], [1, 0, 1], [1, 1, 1], [1, 1, 0]],
        [[0.4, 0.999, 0.4], [0.6, 0.999, 0.4], [0.6, 0.999, 0.6], [0.4, 0.999, 0.6]],
        [[0.3, 0.3, 0.3], [0.3, 0.3, 0.6], [0.6, 0.3, 0.6], [0.6, 0.3, 0.3]],
        [[0.3, 0.28, 0.3], [0.6, 0.28, 0.3], [0.6, 0.28, 0.6], [0.3, 0.28, 0.6]],
    ]
    wt = [0.7] * 3
    rho = [wt, wt, wt, [0.6, 0.1, 0.1], [0.1, 0.6, 0.1], [0.0, 0.0, 0.0], wt, wt]
    em = [[0, 0, 0]] * 5 + [[10.0] * 3] + [[0, 0, 0]] * 2
    return testscenes.quads_scene(w, rho=rho, emission=em)


@pytest.fixture(scope="module")
def cornell_like_ref():
    """A converged reference for cornell_like at 200 elements: the stored-F pass with 8192 rays per
    element. Its own estimated indirect error is ~1.5% per element except on the one ceiling element
    above the light (which sees almost only the light's back: H_indirect ~0, relative error ~100%);
    the comparison is over the elements the reference resolves (its estimate <= 3%)."""
    from tests.conftest import DEVICE_SPECS, get_context

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device available")
    c = get_context(DEVICE_SPECS[0])
    mesh = build_elements(cornell_slab(), elements=200)
    sol = api.solve(c, mesh.source_scene, mesh=mesh, rays_per_element=8192, seed=99, solver="jacobi")
    rel, _ = api.relative_errors(sol.form_factors.F, luminance(sol.B - mesh.emission), 8192, mesh.area)
    resolved = np.isfinite(rel) & (rel <= 0.03)
    assert resolved.sum() >= mesh.n_elements - 2
    return mesh, sol.H_indirect, resolved


@pytest.mark.parametrize("target", [0.12, 0.06])
def test_cornell_like_error_estimate_against_stored_f(ctx, cornell_like_ref, target):
    mesh, Hi_ref, resolved = cornell_like_ref
    dm = DeviceMesh(ctx, mesh)
    _, _, Hi, info = stochastic.solve(
        ctx, mesh, dm, rays_per_iteration=20000, seed=21, target_error=target, max_iterations=300
    )
    est, err = info["rel_error_indirect"], true_error(Hi, Hi_ref, mesh.area, resolved)
    assert info["stop"] == "target_error" and est <= target
    assert 0.5 <= err / est <= 2.0, (err, est, info["iterations"])


@pytest.mark.slow
def test_cornell_box_error_estimate_against_100x_rays(ctx):
    """The bundled Cornell box at ~1000 elements against this solver with 100x the rays (another key)."""
    from radiosity_cl import load_file

    scene = load_file(str(ROOT / "scenes" / "cornell_box" / "scene.xml"))
    mesh = build_elements(scene, elements=1000)
    dm = DeviceMesh(ctx, mesh)
    R = 64 * mesh.n_elements
    _, _, Hi, info = stochastic.solve(
        ctx, mesh, dm, rays_per_iteration=R, seed=1, target_error=None, max_iterations=12
    )
    _, _, Hi_ref, info_ref = stochastic.solve(
        ctx, mesh, dm, rays_per_iteration=10 * R, seed=2, target_error=None, max_iterations=120
    )
    est, err = info["rel_error_indirect"], true_error(Hi, Hi_ref, mesh.area)
    assert info_ref["rel_error_indirect"] < 0.15 * est
    assert 0.5 <= err / est <= 2.0, (err, est)


def test_stops(ctx):
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    dm = DeviceMesh(ctx, mesh)
    _, _, _, info = stochastic.solve(
        ctx, mesh, dm, rays_per_iteration=20000, seed=1, target_error=1e-6, time_budget=1.5
    )
    assert info["stop"] == "time_budget" and info["seconds"] <= 1.5 + 0.5 and info["iterations"] >= 2
    _, _, _, info = stochastic.solve(ctx, mesh, dm, rays_per_iteration=20000, seed=1, target_error=0.1)
    assert info["stop"] == "target_error" and info["rel_error_indirect"] <= 0.1
    assert info["iterations"] >= stochastic.MIN_ITERATIONS
    with pytest.raises(RadiosityError, match="time budget"):
        stochastic.solve(ctx, mesh, dm, time_budget=0)
    with pytest.raises(RadiosityError, match="needs the stochastic solver"):
        api.solve(ctx, mesh.source_scene, mesh=mesh, rays_per_element=16, time_budget=1.0, solver="jacobi")


def test_default_solver_and_memory_refusal(ctx, monkeypatch):
    """The default solver is the stochastic one (benchmarks/README.md: the lower error at equal time),
    and it refuses a request beyond memory before meshing, as the stored-F pass does."""
    from radiosity_cl.radiosity import DEFAULT_SOLVER

    assert DEFAULT_SOLVER == "stochastic"
    built = []
    monkeypatch.setattr(stochastic, "build_elements", lambda *a, **k: built.append(1))
    with pytest.raises(RadiosityError, match=r"elements=1000000000: .*memory"):
        api.solve(ctx, testscenes.cornell_like(), elements=1_000_000_000)
    assert not built


def test_api_and_cli(ctx, tmp_path, capsys):
    pytest.importorskip("radiosity_cl.scene.loader")
    from radiosity_cl import load_file
    from radiosity_cl.cli import main
    from radiosity_cl.radiosity.solution import Solution

    scene_path = ROOT / "scenes" / "cornell_box" / "scene.xml"
    out = tmp_path / "sol.npz"
    assert (
        main(
            [
                "solve",
                str(scene_path),
                "-o",
                str(out),
                "--elements",
                "200",
                "--solver",
                "stochastic",
                "--target-error",
                "0.2",
                "--time",
                "20",
                "--json",
            ]
        )
        == 0
    )
    sol = Solution.load(out, load_file(scene_path))
    assert sol.stats["solver"] == "stochastic" and sol.stats["device_bytes_per_element"] <= 64
    assert sol.stats["rel_error_indirect"] <= 0.2 and sol.stats["stop"] == "target_error"
    # the Solution's invariant: B = E + rho (H_direct + H_indirect)
    m = sol.mesh
    assert np.allclose(sol.B, m.emission + m.rho * (sol.H_direct + sol.H_indirect), rtol=1e-5, atol=1e-6)
    capsys.readouterr()
    for flags in (["--time", "0"], ["--target-error", "-1"], ["--solver", "jacobi", "--time", "3"]):
        assert (
            main(["solve", str(scene_path), "-o", str(tmp_path / "x.npz"), "--solver", "stochastic", *flags])
            == 2
        )
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
    assert not (tmp_path / "x.npz").exists()

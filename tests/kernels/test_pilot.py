"""The radiosity pass's error estimate and the pilot that picks the default rays per element
(radiosity/api.py: relative_errors, solution_errors, choose_rays_per_element, capped_message).

Oracles: a converged solve (16384 rays per element) of the same mesh, against which the true
power-weighted error of several independent solves is measured; the weighted mean written out
in numpy; the warning's advice, followed, against the error it promises.
"""

import logging
import re

import numpy as np
import pytest

from radiosity_cl.color import luminance
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api, sparse, testscenes

REF_RAYS = 16384


def _power_weighted(A, H, err2):
    """sqrt(sum A H (err / H)^2 / sum A H) over H > 0: the module docstring's e."""
    ok = H > 0
    return float(np.sqrt((A[ok] * err2[ok] / H[ok]).sum() / (A[ok] * H[ok]).sum()))


@pytest.fixture(scope="module")
def converged():
    from tests.conftest import DEVICE_SPECS, get_context

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device available")
    ctx = get_context(DEVICE_SPECS[0])
    scene = testscenes.cornell_like()
    mesh = build_elements(scene, elements=150)
    ref = api.solve(ctx, scene, rays_per_element=REF_RAYS, mesh=mesh, seed=1000, solver="jacobi")
    return scene, mesh, ref


def test_estimated_error_matches_the_measured_error(ctx, converged):
    """rel_error_indirect of eight independent 256-ray solves against their true error, measured
    against a converged solve of the same mesh (its own estimated error, 1.3%, taken out in
    quadrature): the ratio is within [0.65, 1.5]. Measured 0.89; the own-rays part alone (what
    the estimate was without the error the targets carry in) gives 0.51, and must fail here."""
    scene, mesh, ref = converged
    A = mesh.area.astype(np.float64)
    Hr = luminance(ref.H_indirect).astype(np.float64)
    est, own, true2 = [], [], []
    for seed in range(8):
        sol = api.solve(ctx, scene, rays_per_element=256, mesh=mesh, seed=seed, solver="jacobi")
        est.append(sol.stats["rel_error_indirect"])
        own.append(sol.stats["rel_error_indirect_own_rays"])
        true2.append(_power_weighted(A, Hr, (luminance(sol.H_indirect) - Hr) ** 2) ** 2)
    true = np.sqrt(np.mean(true2) - ref.stats["rel_error_indirect"] ** 2)
    ratio = np.mean(est) / true
    assert 0.65 <= ratio <= 1.5, (ratio, est, np.sqrt(true2))
    assert np.mean(own) < np.mean(est)  # the carried-in part is not empty here
    # and 1 / sqrt(K): the converged solve's estimate, scaled to 256 rays, matches the 256-ray ones
    scaled = ref.stats["rel_error_indirect"] * np.sqrt(REF_RAYS / 256)
    assert abs(scaled / np.mean(est) - 1) < 0.15, (scaled, est)


def _csr(dense, estimator=None):
    rp = np.r_[0, np.cumsum((dense > 0).sum(1))].astype(np.int32)
    return sparse.SparseRows(
        rp, np.nonzero(dense)[1].astype(np.int32), dense[dense > 0].astype(np.float32), estimator=estimator
    )


def test_power_weighted_rms_written_out(rng):
    """relative_errors' RMS is sum A H rel^2 / sum A H over H > 0 (numpy oracle), on an F with
    reciprocity terms and an x_var; an element that receives almost no light (its one target at
    1e-9, relative error ~2, the largest area) leaves it unchanged, where the area-weighted RMS
    of the relative errors more than doubles."""
    n = 200
    dense = rng.random((n, n)) * (rng.random((n, n)) < 0.2) / (0.2 * n)
    nz = int((dense > 0).sum())
    vals = dense[dense > 0]
    est = sparse.EstimatorTerms(
        rng.random(nz).astype(np.float32), (vals * rng.random(nz)).astype(np.float32), rng.random(nz) * 1e-6
    )
    F = _csr(dense, est)
    area = rng.random(n) + 0.5
    X = rng.random(n)
    xv = (0.1 * X) ** 2
    rel, rms = api.relative_errors(F, X, 256, area, x_var=xv)
    H = F.to_dense().astype(np.float64) @ X
    assert rms == pytest.approx(_power_weighted(area, H, (rel * H) ** 2), rel=1e-12)
    # elements n (dark, area 50) -> n + 1 (X = 1e-9, sees nothing: H = 0, left out)
    dense2 = np.zeros((n + 2, n + 2))
    dense2[:n, :n] = dense
    dense2[n, n + 1] = 1e-3
    area2, X2 = np.r_[area, 50.0, 1.0], np.r_[X, 0.0, 1e-9]
    rel0, base = api.relative_errors(_csr(dense), X, 256, area)
    rel2, with_dark = api.relative_errors(_csr(dense2), X2, 256, area2)
    assert rel2[n] > 1.5 and np.isnan(rel2[n + 1])
    assert abs(with_dark - base) < 1e-6 * base
    ok = np.isfinite(rel2)
    area_weighted = np.sqrt((area2[ok] * rel2[ok] ** 2).sum() / area2[ok].sum())
    assert area_weighted > 2 * np.sqrt((area * rel0**2).sum() / area.sum())


def test_pilot_reaches_the_target(ctx):
    """The pilot's K* brings the full pass's estimate to the target (within 20%: the pilot's own
    256 rays), and its numbers are in the stats: K* = K_p (e_p / t)^2, predicted = e_p sqrt(K_p / K)."""
    scene = testscenes.cornell_like()
    mesh = build_elements(scene, elements=300)
    for target in (0.1, 0.05):
        sol = api.solve(ctx, scene, mesh=mesh, target_error=target, seed=4, solver="jacobi")
        s, p = sol.stats, sol.stats["pilot"]
        assert p["pilot_rays"] == api.PILOT_RAYS and not p["capped"]
        assert p["rays_needed"] == int(np.ceil(api.PILOT_RAYS * (p["pilot_error"] / target) ** 2))
        assert s["rays_per_element"] == p["rays_per_element"] == max(p["rays_needed"], api.MIN_RAYS)
        K = s["rays_per_element"]
        assert p["predicted_error"] == pytest.approx(p["pilot_error"] * np.sqrt(api.PILOT_RAYS / K))
        assert abs(s["rel_error_indirect"] / target - 1) < 0.2, (target, s["rel_error_indirect"], p)


def _number(pattern, msg):
    m = re.search(pattern, msg)
    assert m, (pattern, msg)
    return float(m.group(1))


def test_capped_warning_says_what_reaches_the_target(ctx, monkeypatch, caplog):
    """Past the cap, the warning's numbers, followed, reach the target: its K* (at the same
    elements) to within +20% (and not below 0.6 of it: the 1 / sqrt(K) scaling from 96 rays is a
    little pessimistic), and its elements-and-rays at this pass's cost to within +25%; the rays
    and seconds it names are N K* and N K* / (the pass's ray rate)."""
    scene = testscenes.cornell_like()
    monkeypatch.setattr(api, "MAX_RAYS", 96)
    target = 0.08
    with caplog.at_level(logging.WARNING, logger="radiosity_cl.radiosity.api"):
        sol = api.solve(ctx, scene, elements=1500, target_error=target, seed=2, solver="jacobi")
    s, p = sol.stats, sol.stats["pilot"]
    N = s["n_elements"]
    assert p["capped"] and p["rays_needed"] > 96 and s["rays_per_element"] == p["rays_per_element"] == 96
    assert s["rel_error_indirect"] > target
    msgs = [r.getMessage() for r in caplog.records if "not reached" in r.getMessage()]
    assert len(msgs) == 1, msgs
    msg = msgs[0]
    k_star = int(_number(r"needs about (\d+) rays per element", msg))
    assert k_star == s["rays_needed"] == int(np.ceil(96 * (s["rel_error_indirect"] / target) ** 2))
    assert _number(r"\(([\d.e+]+) rays for", msg) == pytest.approx(N * k_star, rel=1e-2)
    assert _number(r"about ([\d.e+]+) s of tracing", msg) == pytest.approx(
        N * k_star / s["rays_per_second"], rel=1e-2
    )
    n2 = int(_number(r"about (\d+) elements with", msg))
    k2 = int(_number(r"elements with (\d+) rays per element", msg))
    assert n2 * k2 <= N * 96 and n2 < N and k2 > 96
    mesh = sol.mesh
    again = api.solve(ctx, scene, mesh=mesh, rays_per_element=k_star, seed=3, solver="jacobi").stats[
        "rel_error_indirect"
    ]
    assert 0.6 * target <= again <= 1.2 * target, (again, k_star)  # measured 0.85
    fewer = api.solve(ctx, scene, elements=n2, rays_per_element=k2, seed=3, solver="jacobi").stats[
        "rel_error_indirect"
    ]
    assert fewer <= 1.25 * target, (fewer, n2, k2)  # measured 0.62 (192 elements)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="radiosity_cl.radiosity.api"):
        ok = api.solve(ctx, scene, elements=100, target_error=0.5, seed=2, solver="jacobi")
    assert not ok.stats["pilot"]["capped"] and ok.stats["target_reached"]
    assert not any("not reached" in r.getMessage() for r in caplog.records)


def test_missed_target_without_the_cap_warns(ctx, monkeypatch, caplog):
    """Where the full pass misses the target by more than TARGET_SLACK although K was not capped
    (a pilot made optimistic here: it traces a quarter of its K*), the warning names the pilot's
    prediction and the K* scaled from the full pass, and stats target_reached is False."""
    real = api.choose_rays_per_element

    def optimistic(*args, **kw):
        K, info = real(*args, **kw)
        K = max(api.MIN_RAYS, K // 4)
        info.update(rays_per_element=K, predicted_error=kw.get("target_error", args[4]))
        return K, info

    monkeypatch.setattr(api, "choose_rays_per_element", optimistic)
    scene = testscenes.cornell_like()
    with caplog.at_level(logging.WARNING, logger="radiosity_cl.radiosity.api"):
        sol = api.solve(ctx, scene, elements=300, target_error=0.1, seed=4, solver="jacobi")
    s = sol.stats
    assert not s["pilot"]["capped"] and not s["target_reached"] and s["rel_error_indirect"] > 1.5 * 0.1
    msgs = [r.getMessage() for r in caplog.records if "not reached" in r.getMessage()]
    assert len(msgs) == 1 and "the pilot's 256 rays per element predicted 10.0%" in msgs[0], msgs
    assert f"needs about {s['rays_needed']} rays per element" in msgs[0]

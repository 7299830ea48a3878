"""Albedo near 1 (issue 7 §1): a closed furnace at rho = 0.99 and 0.999 through the whole pass.

Oracle: in a closed box where every element emits E and reflects rho, B = E / (1 - rho) exactly
for any Monte Carlo F whose rows sum to 1 (every ray of a closed box hits a wall). Jacobi from
B_0 = E gives B_k = E (1 - rho^(k+1)) / (1 - rho) and ||B_k - B_(k-1)|| = rho^k E, so the
engine's stopping rule (q/(1-q) ||B_k - B_(k-1)|| <= tol ||B_k||, q = rho) fires at the first k
with rho^(k+1) (1 + tol) <= tol. In float32 the measured change is known only to a few ulps of
max B (at rho = 0.999 the stopping threshold is under 2 ulps of B = 2000), so the reported
iteration count is checked against the window of stopping sweeps that a +-4 ulp error in
||B_k - B_(k-1)|| allows (K = 256 is a power of two, so every F_ij = count/K and every row sum
is exact in float32).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from radiosity_cl.errors import RadiosityError
from radiosity_cl.radiosity import api as rapi
from radiosity_cl.radiosity import testscenes
from radiosity_cl.radiosity.solvers import DEFAULT_MAX_ITERATIONS, DEFAULT_TOLERANCE


def predicted_iterations(rho, tol):
    return math.ceil(math.log(tol / (1 + tol)) / math.log(rho)) - 1


def iteration_window(rho, tol, e_max, ulps=4):
    """First sweeps k at which rho^k e_max -/+ ulps * ulp(B_max) falls under the stop threshold."""
    b_max = e_max / (1 - rho)
    slack = ulps * float(np.spacing(np.float32(b_max)))
    thr = tol * b_max * (1 - rho) / rho  # ||B_k - B_(k-1)|| at which the rule fires (B_k ~ b_max)

    def first(shift):
        if shift >= thr:  # rounding alone decides: any sweep up to the cap
            return DEFAULT_MAX_ITERATIONS
        k = 1
        while rho**k * e_max + shift > thr:
            k += 1
        return k

    return first(-slack), first(+slack)


# rho = 0.999 takes ~7000 sweeps (seconds of per-sweep launches): -m slow
@pytest.mark.parametrize("rho", [0.99, pytest.param(0.999, marks=pytest.mark.slow)])
def test_furnace_converges_and_reports_iterations(ctx, rho):
    scene = testscenes.closed_box(size=2.0, rho=rho, emission=[1.0, 0.5, 2.0], rotation=None)
    sol = rapi.solve(ctx, scene, elements=24, rays_per_element=256, seed=3, solver="jacobi")
    s = sol.stats
    assert s["escaped_rays"] == 0 and s["absorbed_rays"] == 0
    exact = sol.E.astype(np.float64) / (1 - rho)
    rel = np.abs(sol.B / exact - 1).max()
    print(
        f"furnace rho={rho}: {s['iterations']} Jacobi iterations (predicted "
        f"{predicted_iterations(rho, DEFAULT_TOLERANCE)}, float32 window "
        f"{iteration_window(rho, DEFAULT_TOLERANCE, float(sol.E.max()))}), max relative error {rel:.2e}, "
        f"converged={s['converged']}"
    )
    assert s["converged"], s["relative_error_bound"]
    assert rel <= 1e-3
    lo, hi = iteration_window(rho, DEFAULT_TOLERANCE, float(sol.E.max()))
    assert lo <= s["iterations"] <= hi, (lo, s["iterations"], hi)
    assert s["relative_error_bound"] <= DEFAULT_TOLERANCE


@pytest.mark.parametrize("rho", [1.0, 1.001, 1.5])
def test_albedo_one_or_more_refused_by_the_pass(ctx, rho):
    scene = testscenes.closed_box(size=2.0, rho=[0.5, rho, 0.5], emission=1.0)
    with pytest.raises(RadiosityError, match=r"reflectance.*\[0, 1\)"):
        rapi.solve(ctx, scene, elements=6, rays_per_element=16, solver="jacobi")

"""The solve's adaptive refinement hook (radiosity/api.py ``solve(adaptive=True)``).

Oracles: the element count asked for; the rules' counts add up to the element count; the
refined mesh conserves the source area; the light reflected in all (area x (B - E) summed)
matches the solution on the uniform mesh the refinement started from (refinement moves light
between elements, it does not make or lose any: measured 1%; between uniform meshes of 210 and
300 elements this scene's total differs by 15%, so that is not the comparison).
"""

from __future__ import annotations

import numpy as np

from radiosity_cl.radiosity import testscenes


def test_adaptive_solve_refines_within_the_count(ctx):
    s = testscenes.cornell_like()
    n = 300
    sol = ctx.solve(s, elements=n, seed=2, rays_per_element=256, adaptive=True)
    r = sol.stats["element_rules"]
    assert r["adaptive_refinement"] > 0
    assert sol.mesh.n_elements <= n
    assert sum(r[k] for k in ("subdivision", "contact_cuts", "back_sides", "adaptive_refinement")) == (
        sol.mesh.n_elements
    )
    assert np.isclose(sol.mesh.area.sum(), s.tri_areas().sum(), rtol=1e-5)
    from radiosity_cl.radiosity.api import ADAPTIVE_SHARE  # noqa: PLC0415

    uni = ctx.solve(s, elements=round(n * (1 - ADAPTIVE_SHARE)), seed=2, rays_per_element=256)
    assert uni.stats["element_rules"]["adaptive_refinement"] == 0
    # the same light reflected in all: area-weighted reflected radiosity within 5%
    p_a = float((sol.mesh.area[:, None] * (sol.B - sol.E)).sum())
    p_u = float((uni.mesh.area[:, None] * (uni.B - uni.E)).sum())
    assert abs(p_a / p_u - 1) < 0.03, (p_a, p_u)

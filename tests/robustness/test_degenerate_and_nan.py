"""Degenerate and sliver triangles, and NaN/Inf in kernel outputs (issue 7 §1).

- tests/data/robustness/degenerate.xml: an OBJ with 2 good triangles, 3 degenerate ones (a
  repeated index, three collinear points, a point 1e-8 off the line) and 2 slivers of aspect 1e4.
  Oracle (by construction): exactly 3 dropped and counted (``Scene.dropped_triangles``, one
  warning), the slivers kept, and every number of the radiosity pass and of every render finite.
- A NaN or Inf that appears in a kernel's output must be detected and reported, never silently
  spread (or silently hidden). Jacobi checks every sweep (``radiosity/solvers.py``); the render
  pass is checked here with a NaN planted in a solution and with an emitter whose radiance is
  finite but overflows float32 in the film sums.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest

import radiosity_cl
from radiosity_cl.errors import RadiosityError
from radiosity_cl.radiosity import api as rapi
from radiosity_cl.radiosity import solvers, testscenes
from radiosity_cl.radiosity.sparse import SparseRows
from radiosity_cl.render import api as render_api
from radiosity_cl.scene.loader import SceneWarning
from tests.conftest import DATA
from tests.render.scenes import cornell

SCENE = DATA / "robustness" / "degenerate.xml"


def test_degenerate_triangles_dropped_counted_and_slivers_kept():
    with pytest.warns(SceneWarning, match="dropped 3 zero-area"):
        s = radiosity_cl.load_file(SCENE)
    assert s.dropped_triangles == 3
    names = [sh.id for sh in s.shapes]
    junk = s.shapes[names.index("junk")]
    assert junk.tri_count == 4  # 2 good + 2 slivers
    areas = s.tri_areas()[junk.first_tri : junk.first_tri + junk.tri_count]
    assert np.allclose(sorted(areas), [2e-4, 2e-4, 2.0, 2.0], rtol=2e-2)
    n = s.tri_normals()
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-5)


def test_slivers_give_finite_radiosity_and_images(ctx):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        s = radiosity_cl.load_file(SCENE)
    sol = rapi.solve(ctx, s, elements=60, rays_per_element=256, seed=1, solver="jacobi")
    for name in ("E", "B", "H_direct", "H_indirect", "vertex_H_indirect", "vertex_B_reflected"):
        assert np.all(np.isfinite(getattr(sol, name))), name
    assert np.all(sol.mesh.area > 0) and np.all(np.isfinite(sol.mesh.normal))
    assert sol.H_direct.max() > 0
    for method in ("normals", "direct", "two-pass", "rushmeier", "path"):
        img, _ = render_api.render(ctx, s, method=method, spp=4, solution=sol, seed=1)
        assert np.all(np.isfinite(img)), method
        assert img.max() > 0, method


def test_jacobi_detects_a_nan_in_the_matrix(ctx):
    """A NaN entry of F is refused before any sweep, naming its element (row 1, column 0)."""
    F = SparseRows.from_dense(np.array([[0, 0.5, 0.5], [0.5, 0, 0.5], [0.5, 0.5, 0]], np.float32))
    F.vals[2] = np.nan
    with pytest.raises(RadiosityError, match="element 1: entry nan at column 0"):
        solvers.jacobi(ctx, F, np.ones((3, 3)), np.full((3, 3), 0.5))


def test_jacobi_detects_radiosity_overflowing_during_the_sweeps(ctx):
    """Finite inputs whose solution B = E / (1 - rho) = 3e39 exceeds float32: the sweeps' own
    non-finite check stops the iteration with an error instead of returning inf."""
    F = SparseRows.from_dense(np.array([[0, 0.5, 0.5], [0.5, 0, 0.5], [0.5, 0.5, 0]], np.float32))
    with pytest.raises(RadiosityError, match="non-finite radiosity at sweep"):
        solvers.jacobi(ctx, F, np.full((3, 3), 3e38), np.full((3, 3), 0.9))


def test_solve_refuses_emission_that_overflows():
    """Radiance 3e38 is a finite float32 but its exitance pi L is not: refused before any kernel."""
    scene = testscenes.cornell_like(light=3e38)
    from tests.conftest import DEVICE_SPECS, get_context

    if not DEVICE_SPECS:
        pytest.skip("no OpenCL device")
    with pytest.raises(RadiosityError, match="finite"):
        rapi.solve(get_context(DEVICE_SPECS[0]), scene, elements=20, rays_per_element=16, solver="jacobi")


def _render_reports_non_finite(ctx, caplog, **kw):
    """True when the render raises RadiosityError or warns/logs about non-finite values."""
    with warnings.catch_warnings(record=True) as got, caplog.at_level(logging.WARNING):
        warnings.simplefilter("always")
        try:
            img, _ = render_api.render(ctx, **kw)
        except RadiosityError as exc:
            return "finite" in str(exc) or "NaN" in str(exc) or "Inf" in str(exc).title()
    text = " ".join(str(w.message) for w in got) + " " + caplog.text
    return any(k in text for k in ("non-finite", "NaN", "Inf"))


@pytest.mark.parametrize("method", ["two-pass", "rushmeier"])
def test_render_reports_a_nan_in_the_solution(ctx, caplog, method):
    scene = cornell(width=8, height=8)
    sol = rapi.solve(ctx, scene, elements=50, rays_per_element=64, seed=1, solver="jacobi")
    sol.vertex_H_indirect[:] = np.nan
    sol.vertex_B_reflected[:] = np.nan
    assert _render_reports_non_finite(ctx, caplog, scene=scene, method=method, spp=2, solution=sol, seed=1)


def test_render_reports_overflow_to_inf(ctx, caplog):
    scene = cornell(width=8, height=8, light=(3e38, 3e38, 3e38))
    img, _ = render_api.render(ctx, scene, method="direct", spp=4, seed=1)
    assert not np.all(np.isfinite(img))  # the overflow is real: some pixels are inf
    assert _render_reports_non_finite(ctx, caplog, scene=scene, method="direct", spp=4, seed=1)

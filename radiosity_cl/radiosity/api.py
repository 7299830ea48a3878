"""The radiosity pass end to end: mesh -> form factors -> solve -> Solution.

Why: one function (also ``Context.solve``) that the CLI, the renderer and the benchmarks call,
which also decides the default number of rays per element from a target relative error and
reports the estimated error of what it computed.

Default rays per element: a pilot pass (``PILOT_RAYS`` rays per element) is solved, and the
coefficient of variation of the reflected exitance (B - E) seen by each element's rays gives
the K for which the area-weighted RMS over elements of the relative standard error of the
gathered indirect irradiance, ``sqrt(CV^2 / K)``, meets *target_error* (clamped to
[``MIN_RAYS``, ``MAX_RAYS``]; a logged warning says so when the pilot asks for more than
``MAX_RAYS``, and stats ``pilot`` records ``rays_needed`` and ``capped``). The indirect part is what
the two-pass renderer uses; the direct part it recomputes with shadow rays.

Estimated relative error (stats ``rel_error_indirect``, ``rel_error_total``): per element the
standard error of the K-ray estimate of H_indirect (or of H_direct + H_indirect), from the
sample variance of the hit targets' values, divided by the estimate; the area-weighted RMS over
elements is reported (first order: the propagation through later bounces is not included).
"""
from __future__ import annotations

import logging
import math
import time

import numpy as np

from ..color import luminance
from ..errors import RadiosityError
from ..geometry.elements import build_elements, estimate_element_count
from . import solvers
from .formfactors import DeviceMesh, compute_form_factors
from .memory import check_request_fits
from .sell import DeviceMatrix
from .solution import Solution
from .sparse import row_reduce

log = logging.getLogger(__name__)

DEFAULT_TARGET_ERROR = 0.05
PILOT_RAYS = 64
MIN_RAYS = 64
MAX_RAYS = 4096
FALLBACK_RAYS = 256


def check_scene_reflectance(scene):
    for i, b in enumerate(scene.bsdfs):
        rho = np.asarray(b.diffuse_albedo(scene.textures), np.float64)
        if not np.all(np.isfinite(rho)) or np.any(rho >= 1.0) or np.any(rho < 0):
            name = f"bsdf {b.id!r}" if b.id else f"bsdf #{i}"
            raise RadiosityError(f"{scene.path or '<scene>'}: {name}: radiosity albedo {rho.tolist()} (from its diffuse "
                                 f"reflectance) must be in [0, 1) in every channel for the radiosity pass (rho >= 1 does "
                                 f"not converge)")


def _row_moments(F, X, K):
    """Per row i: (sum_j c_ij X_j / K, sum_j c_ij X_j^2 / K) for per-element scalars X."""
    x_all = np.asarray(X, np.float64)

    def terms(a, e):
        w = F.vals[a:e].astype(np.float64)
        x = x_all[F.cols[a:e]]
        wx = w * x
        return np.stack([wx, wx * x])
    m = row_reduce(F, terms, 2)
    return m[:, 0], m[:, 1]


def relative_errors(F, X, K, area):
    """Per-element relative standard error of the estimate of sum_j F_ij X_j (X scalar per element),
    and its area-weighted RMS over the elements where the estimate is > 0. X may also be (n, m):
    m quantities at once, then (n, m) errors and m RMS values.

    Row i's K rays each contribute ``w_ij X_j`` when they hit j (probability p_ij), so their part
    has variance ``(sum_j w_ij^2 X_j^2 p_ij - (sum_j w_ij X_j p_ij)^2) / K``; entries combined by
    reciprocity (``F.estimator``, see ``formfactors``) add the independent variance of the other
    row's counts, ``sum_j other_var_ij X_j^2``. Without ``F.estimator``, w = 1 and p = F."""
    X = np.asarray(X, np.float64)
    one = X.ndim == 1
    X2 = X[:, None] if one else X
    m = X2.shape[1]
    est = getattr(F, "estimator", None)

    def terms(a, e):
        x = X2[F.cols[a:e]].T                                   # (m, entries)
        f = F.vals[a:e].astype(np.float64)
        if est is None:
            w, p, ov = 1.0, f, None
        else:
            w, p = est.direct_weight[a:e].astype(np.float64), est.hit_prob[a:e].astype(np.float64)
            ov = np.asarray(est.other_var[a:e], np.float64)
        wxp = w * x * p
        parts = [f * x, wxp, wxp * w * x]
        if ov is not None:
            parts.append(ov * x * x)
        return np.concatenate(parts)
    k = 3 * m + (0 if est is None else m)
    s = row_reduce(F, terms, k)
    m1, e1, e2 = s[:, :m], s[:, m:2 * m], s[:, 2 * m:3 * m]
    var = np.maximum(e2 - e1 * e1, 0.0) / K + (s[:, 3 * m:] if est is not None else 0.0)
    ok = m1 > 0
    rel = np.full((F.n, m), np.nan)
    rel[ok] = np.sqrt(var[ok]) / m1[ok]
    a = np.asarray(area, np.float64)
    rms = np.array([float(np.sqrt((a[ok[:, c]] * rel[ok[:, c], c] ** 2).sum() / a[ok[:, c]].sum()))
                    if ok[:, c].any() else 0.0 for c in range(m)])
    return (rel[:, 0], float(rms[0])) if one else (rel, rms)


def choose_rays_per_element(ctx, mesh, dm, seed, target_error, tol):
    """The default K (see the module docstring) and the pilot's numbers."""
    ff = compute_form_factors(ctx, mesh, PILOT_RAYS, seed=seed ^ 0x5EED, device_mesh=dm)
    B, _ = solvers.jacobi(ctx, ff.F, mesh.emission, mesh.rho, tol=max(tol, 1e-3))
    X = luminance(B - mesh.emission)
    m1, m2 = _row_moments(ff.F, X, PILOT_RAYS)
    ok = m1 > 0
    if not ok.any():
        return FALLBACK_RAYS, dict(pilot_rays=PILOT_RAYS, pilot_cv_rms=None)
    cv2 = np.maximum(m2[ok] - m1[ok] ** 2, 0) / m1[ok] ** 2
    a = mesh.area[ok].astype(np.float64)
    cv2_mean = float((a * cv2).sum() / a.sum())          # the reported error is the area-weighted RMS
    needed = int(min(math.ceil(cv2_mean / target_error ** 2), 2 ** 62))
    K = int(np.clip(needed, MIN_RAYS, MAX_RAYS))
    return K, dict(pilot_rays=PILOT_RAYS, pilot_cv_rms=math.sqrt(cv2_mean), rays_needed=needed,
                   capped=needed > MAX_RAYS)


def solve(ctx, scene, elements=None, element_size=None, rays_per_element=None, solver="jacobi", seed=0,
          tol=solvers.DEFAULT_TOLERANCE, max_iterations=solvers.DEFAULT_MAX_ITERATIONS,
          shoot_fraction=solvers.DEFAULT_SHOOT_FRACTION, target_error=DEFAULT_TARGET_ERROR,
          mesh=None, time_budget=None) -> Solution:
    """Run the radiosity pass on *scene* and return a :class:`Solution`.

    *elements* / *element_size*: the element target (see ``geometry.elements``); *rays_per_element*:
    K (default from *target_error*); *solver*: ``"jacobi"`` (device, to relative tolerance *tol*)
    or ``"shooting"`` (Southwell, until *shoot_fraction* of the energy is distributed, plus the
    ambient term), both on a stored F, or ``"stochastic"`` (``stochastic``: stochastic Jacobi, no F
    and no pilot; *rays_per_element* x elements rays per iteration, stops at *target_error*,
    *time_budget* seconds or *max_iterations*); *seed* keys the Philox streams (same seed, same
    device => identical result).
    """
    if solver not in ("jacobi", "shooting", "stochastic"):
        raise RadiosityError(f"unknown solver {solver!r} (choose jacobi, shooting or stochastic)")
    check_scene_reflectance(scene)
    if solver == "stochastic":
        from . import stochastic
        return stochastic.solve_scene(ctx, scene, elements=elements, element_size=element_size, mesh=mesh,
                                      rays_per_element=rays_per_element, seed=seed, target_error=target_error,
                                      time_budget=time_budget, max_iterations=max_iterations)
    if time_budget is not None:
        raise RadiosityError(f"a time budget needs the stochastic solver (solver {solver!r} has none)")
    t_all = time.perf_counter()
    timings = {}
    launcher = ctx.launcher
    if elements is not None:
        what = f"elements={elements}"
    elif element_size is not None:
        what = f"element_size={element_size}"
    else:
        what = "the radiosity pass"
    K_check = MIN_RAYS if rays_per_element is None else max(int(rays_per_element), 1)
    if mesh is None:
        check_request_fits(ctx, what, estimate_element_count(scene, elements, element_size), K_check)
    t0 = time.perf_counter()
    with launcher.host_phase("radiosity: meshing"):
        if mesh is None:
            mesh = build_elements(scene, elements=elements, element_size=element_size)
    check_request_fits(ctx, what, mesh.n_elements, K_check)
    timings["meshing"] = time.perf_counter() - t0
    N = mesh.n_elements
    t0 = time.perf_counter()
    with launcher.host_phase("radiosity: BVH + upload"):
        dm = DeviceMesh(ctx, mesh)
    timings["bvh_upload"] = time.perf_counter() - t0
    pilot = {}
    if rays_per_element is None:
        t0 = time.perf_counter()
        with launcher.host_phase("radiosity: pilot"):
            K, pilot = choose_rays_per_element(ctx, mesh, dm, seed, target_error, tol)
        timings["pilot"] = time.perf_counter() - t0
    else:
        K = int(rays_per_element)
    check_request_fits(ctx, what, N, K)
    ff = compute_form_factors(ctx, mesh, K, seed=seed, device_mesh=dm, memory_check=what)
    timings["form_factor_trace"] = ff.seconds_trace
    timings["form_factor_assembly"] = ff.seconds_assemble
    E = mesh.emission
    check_request_fits(ctx, what, N, K, nnz=ff.F.nnz)
    t0 = time.perf_counter()
    dmat = DeviceMatrix(ctx, ff.F)
    if solver == "jacobi":
        B, info = solvers.jacobi(ctx, ff.F, E, mesh.rho, tol=tol, max_iterations=max_iterations, device_matrix=dmat)
    else:
        B, info = solvers.shooting(ff.F, E, mesh.rho, mesh.area, fraction=shoot_fraction)
    timings["solve"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    H_direct = dmat.gather(E)
    H_indirect = dmat.gather(B - E)
    timings["gather"] = time.perf_counter() - t0
    _, (err_ind, err_tot) = relative_errors(ff.F, np.stack([luminance(B - E), luminance(B)], 1), K, mesh.area)
    err_ind, err_tot = float(err_ind), float(err_tot)
    if pilot.get("capped"):
        msg = (f"target error {target_error:.1%} not reached: the pilot asks for about {pilot['rays_needed']} rays per "
               f"element, more than the default's cap of {MAX_RAYS}; traced {K}, estimated indirect error "
               f"{err_ind:.1%} (ask for more rays per element, or use fewer elements)")
        log.warning(msg)          # (logging's last-resort handler prints it where nothing is configured)
    timings["total"] = time.perf_counter() - t_all
    rays = ff.rays
    stats = dict(
        solver=solver, seed=int(seed), n_elements=N, n_triangles=int(len(mesh.scene.triangles)),
        rays_per_element=K, rays=int(rays), escaped_rays=int(ff.escaped.sum()),
        absorbed_rays=int(ff.absorbed.sum()), escaped_fraction=float(ff.escaped.sum() / max(rays, 1)),
        nnz=ff.F.nnz, timings=timings,
        rays_per_second=float(rays / ff.seconds_trace) if ff.seconds_trace > 0 else None,
        rel_error_indirect=err_ind, rel_error_total=err_tot, target_error=target_error,
        pilot=pilot,
    )
    if solver == "jacobi":
        stats.update(iterations=info["iterations"], residuals=[float(r) for r in info["residuals"]],
                     error_bound=float(info["error_bound"]), relative_error_bound=float(info["relative_error_bound"]),
                     converged=bool(info["converged"]), tolerance=tol)
    else:
        stats.update(iterations=info["shots"], residuals=[float(r) for r in info["residuals"]],
                     distributed=float(info["distributed"]), ambient=info["ambient"],
                     converged=bool(info["converged"]), shoot_fraction=shoot_fraction)
    sol = Solution.from_arrays(mesh, E, B, H_direct, H_indirect, stats, form_factors=ff)
    solution_bytes = sum(a.nbytes for a in (sol.E, sol.B, sol.H_direct, sol.H_indirect,
                                             sol.vertex_H_indirect, sol.vertex_B_reflected)) + \
        (sum(a.nbytes for a in (sol.vertex_H_indirect_back, sol.vertex_B_reflected_back)) if mesh.n_back else 0)
    total = ff.F.nbytes() + ff.counts.nbytes + mesh.nbytes() + solution_bytes
    stats["memory"] = dict(bytes_per_element=total / max(N, 1), total_bytes=int(total),
                           form_factor_bytes=int(ff.F.nbytes()), mesh_bytes=int(mesh.nbytes()),
                           solution_bytes=int(solution_bytes))
    return sol

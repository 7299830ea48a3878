"""The radiosity pass end to end: mesh -> form factors -> solve -> Solution.

Why: one function (also ``Context.solve``) that the CLI, the renderer and the benchmarks call,
which also decides the default number of rays per element from a target relative error and
reports the estimated error of what it computed. The indirect part is what the two-pass renderer
uses; the direct part it recomputes with shadow rays.

Estimated relative error (stats ``rel_error_indirect``, ``rel_error_total``): per element i the
standard error sigma_i of the K-ray estimate H_i = sum_j F_ij X_j of H_indirect (X = B - E; or of
H_direct + H_indirect, X = B), luminance, as two independent parts:
- o_i, from i's own rays: the sample spread of the values w_ij X_j its rays hit, over K (with the
  reciprocity terms, see ``relative_errors``), less the widening of that spread by the noise of X;
- q_i, carried in: X_j = rho_j H_j is itself an estimate from j's rays, with variance
  v_j = (X_j r_j)^2 (r_j: the relative error of j's gather of B from its own rays), which adds
  sum_j F_ij^2 v_j (one bounce of the propagation; the next is of order rho^2 of it).
On the 192-element Cornell-like test scene at 256 rays q was 1.4x o (a small light makes every
direct estimate noisy); against a converged solve, o alone was 0.51 of the measured error, o and q
together 0.89 (``tests/kernels/test_pilot.py``).
Over the elements, the POWER-WEIGHTED RMS of the relative error,

    e = sqrt( sum_i A_i H_i (sigma_i / H_i)^2 / sum_i A_i H_i )      (elements with H_i > 0)

i.e. each element's relative error weighted by the power it receives (stats
``rel_error_indirect_own_rays``: the same with o alone). Why not the plain area-weighted RMS of
sigma_i / H_i: on interiors it is carried by elements that receive almost no light and are never
seen (the outward back sides of two-sided walls, whose rays all escape, and back faces closed
inside furniture: H_i ~ 1e-3 .. 1e-13 of the mean, relative errors near 100%): on the office one
such element carried 55% of the sum and twelve (8% of the area) 90%, and no number of rays a user
would trace brought it to 5%. Weighting by A_i H_i leaves out what is dark and keeps dim but lit
regions: their weight falls only in proportion to their irradiance (a displayed error after a
gamma ~2.2 tone map grows about as H^0.45 times the relative error, whose square is then
weighted by about H^0.9).

Default rays per element: a pilot pass (``PILOT_RAYS`` rays per element, its own Jacobi solve)
gives the same estimate e_p at K_p = ``PILOT_RAYS``. Both parts of every sigma_i^2 are variances of
K-ray means (o: of i's rays; q: of its targets'), and the weights do not depend on K, so
e(K) = e_p sqrt(K_p / K), and the target *target_error* needs K* = K_p (e_p / target)^2, traced
clamped to [``MIN_RAYS``, ``MAX_RAYS``]. With the element count N: o does not change to first
order (o_i^2 K is the variance of what one ray from element i sees: a property of the place, not
of the element's size), q^2 falls as 1 / N (F_ij ~ 1 / N over as many targets), so
e^2 = (a + b / N) / K and a target's cost is N K* rays. (Cornell box, 256 rays: o 0.0695, 0.0691,
0.0682 and q sqrt(N K) 23.7, 26.8, 31.6 at N = 352, 1045, 4142: q falls a little slower than
sqrt(1 / N), so an N' < N predicted from it errs on the safe side.)

Stats ``pilot`` records the pilot's estimate, K*, the K traced, the error predicted there and
whether K was capped; stats ``target_reached``: whether the full pass's estimate is within
``TARGET_SLACK`` of the target. Where a default K is not (capped, or the pilot's prediction
off), a logged warning says what reaches the target (``missed_message``: K*, its rays and seconds
at the ray rate the full pass measured, and the elements and rays that reach it at this pass's
cost), scaled from the full pass's own estimate.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from ..color import luminance
from ..device import pool as _pool
from ..errors import RadiosityError
from ..geometry import refine
from ..geometry.elements import DEFAULT_ELEMENTS, build_elements, estimate_element_count
from . import DEFAULT_SOLVER, SOLVERS, light_deposit, solvers, stochastic
from .formfactors import DeviceMesh, compute_form_factors
from .memory import check_request_fits
from .sell import DeviceMatrix
from .solution import Solution
from .sparse import row_matvecs, row_reduce

log = logging.getLogger(__name__)

DEFAULT_TARGET_ERROR = 0.05
#: 256, not fewer: e sqrt(K) at 64 rays per element was 15% above its value at 4096 on the Cornell box
#: (the noise of the pilot's own B widens the spread of the targets' values) and 14% below on the
#: bathroom (rare bright targets missed); at 256, +5% and -1% (office: -4%, -2%)
PILOT_RAYS = 256
MIN_RAYS = 64
MAX_RAYS = 4096
FALLBACK_RAYS = 256

#: adaptive solves (``solve(adaptive=True)``): the share of the element count left to the
#: refinement (the first solve meshes the rest uniformly)
ADAPTIVE_SHARE = 0.3
#: the full pass's estimate may exceed the target by this factor before the default warns: the
#: pilot's 1 / sqrt(K) prediction from 256 rays was within 5% on the bundled scenes
TARGET_SLACK = 1.1


def check_scene_reflectance(scene):
    for i, b in enumerate(scene.bsdfs):
        rho = np.asarray(b.diffuse_albedo(scene.textures), np.float64)
        if not np.all(np.isfinite(rho)) or np.any(rho >= 1.0) or np.any(rho < 0):
            name = f"bsdf {b.id!r}" if b.id else f"bsdf #{i}"
            raise RadiosityError(
                f"{scene.path or '<scene>'}: {name}: radiosity albedo {rho.tolist()} (from its diffuse "
                f"reflectance) must be in [0, 1) in every channel for the radiosity pass (rho >= 1 does "
                f"not converge)"
            )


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


def _error_sums(F, X2, xv=None, own=True):
    """The row sums :func:`relative_errors` needs (float64 (n, m) each, or (n, 1) for the *xv*
    terms): with *own*, ``m1 = sum F X``, ``e1 = sum w p X``, ``e2 = sum w^2 p X^2`` and (with
    ``F.estimator``) ``ov = sum other_var X^2``; with *xv*, ``sum w^2 p xv`` and ``sum F^2 xv``.
    Without ``F.estimator`` (w = 1, p = F) e1 is m1."""
    est = getattr(F, "estimator", None)
    vals = F.vals
    cache = {}  # the current run's float64 weights, shared by the sums that need them

    def weight(name):
        def get(a, e):
            hit = cache.get(name)
            if hit is not None and hit[0] == (a, e):
                return hit[1]
            if name == "f":
                w = vals[a:e].astype(np.float64)
            elif name == "ff":
                w = weight("f")(a, e) ** 2
            elif name == "wp":
                w = est.direct_weight[a:e].astype(np.float64) * est.hit_prob[a:e].astype(np.float64)
            elif name == "wwp":
                w = weight("wp")(a, e) * est.direct_weight[a:e].astype(np.float64)
            else:  # "ov"
                w = np.asarray(est.other_var[a:e], np.float64)
            cache[name] = ((a, e), w)
            return w

        return get

    products, names = [], []
    if own:
        X2sq = X2 * X2
        if est is None:
            products += [(weight("f"), X2), (weight("f"), X2sq)]
            names += ["m1", "e2"]
        else:
            products += [(weight("f"), X2), (weight("wp"), X2), (weight("wwp"), X2sq), (weight("ov"), X2sq)]
            names += ["m1", "e1", "e2", "ov"]
    if xv is not None:
        v = xv[:, None]
        products += [(weight("f" if est is None else "wwp"), v), (weight("ff"), v)]
        names += ["spread_v", "carried_v"]
    out = dict(zip(names, row_matvecs(F, products)))
    if own and est is None:
        out["e1"] = out["m1"]
    return out


def relative_errors(F, X, K, area, x_var=None, sums=None):
    """Per-element relative standard error of the estimate of sum_j F_ij X_j (X scalar per element),
    and its power-weighted RMS over the elements where the estimate is > 0 (weights area x estimate,
    see the module docstring). X may also be (n, m): m quantities at once, then (n, m) errors and
    m RMS values.

    Row i's K rays each contribute ``w_ij X_j`` when they hit j (probability p_ij), so their part
    has variance ``(sum_j w_ij^2 X_j^2 p_ij - (sum_j w_ij X_j p_ij)^2) / K``; entries combined by
    reciprocity (``F.estimator``, see ``formfactors``) add the independent variance of the other
    row's counts, ``sum_j other_var_ij X_j^2``. Without ``F.estimator``, w = 1 and p = F.

    *x_var* (n,): the variance of each X_j itself (X estimated from other rows' rays, independent
    of row i's), the same for all m quantities. It adds ``sum_j F_ij^2 x_var_j`` (the error X
    carries in) and is taken out of the sample spread above, which it widens by
    ``sum_j w_ij^2 p_ij x_var_j`` on average.

    *sums*: the row sums of an earlier call with the same F and X (:func:`_error_sums`, the
    ``sums`` this call fills when given an empty dict): then only the *x_var* terms are summed."""
    X = np.asarray(X, np.float64)
    one = X.ndim == 1
    X2 = X[:, None] if one else X
    m = X2.shape[1]
    xv = None if x_var is None else np.asarray(x_var, np.float64)
    if sums:
        s = dict(sums)
        if xv is not None:
            s.update(_error_sums(F, X2, xv, own=False))
    else:
        s = _error_sums(F, X2, xv)
        if sums is not None:
            sums.update((k, v) for k, v in s.items() if k in ("m1", "e1", "e2", "ov"))
    m1, e1, e2 = s["m1"], s["e1"], s["e2"]
    spread = e2 - e1 * e1
    if xv is not None:
        spread = spread - s["spread_v"]
    var = np.maximum(spread, 0.0) / K + s.get("ov", 0.0)
    if xv is not None:
        var = var + s["carried_v"]
    ok = m1 > 0
    rel = np.full((F.n, m), np.nan)
    rel[ok] = np.sqrt(var[ok]) / m1[ok]
    a = np.asarray(area, np.float64)
    rms = np.zeros(m)
    for c in range(m):
        o = ok[:, c]
        if o.any():
            # sum A H rel^2 / sum A H, written as sum A var / H: no rel^2 of a tiny H is formed
            p = a[o] * m1[o, c]
            rms[c] = math.sqrt(float((a[o] * var[o, c] / m1[o, c]).sum() / p.sum()))
    return (rel[:, 0], float(rms[0])) if one else (rel, rms)


def solution_errors(F, B, E, K, area):
    """The estimated errors of a solve (module docstring): power-weighted RMS relative errors of
    the gathered luminance of B - E (indirect) and of B (total), each with the error that the
    targets' own estimates carry in. X_j = B_j - E_j = rho_j H_j, so its relative error is that of
    j's gather of B (from j's rays alone: the next bounce back, of order rho^2 of it, is left out).
    Returns ``(indirect, total, indirect from the rows' own rays alone)``."""
    Xi, Xt = luminance(B - E), luminance(B)
    X = np.stack([Xi, Xt], 1)
    sums = {}  # the rows' own terms, summed once for both calls
    rel_own, (own_ind, _) = relative_errors(F, X, K, area, sums=sums)
    x_var = (Xi * np.nan_to_num(rel_own[:, 1])) ** 2
    _, (err_ind, err_tot) = relative_errors(F, X, K, area, x_var=x_var, sums=sums)
    return float(err_ind), float(err_tot), float(own_ind)


def choose_rays_per_element(ctx, mesh, dm, seed, target_error, tol, source=None):
    """The default K (see the module docstring) and the pilot's numbers (stats ``pilot``);
    *source*: the solve's source term (default: the emission)."""
    ff = compute_form_factors(ctx, mesh, PILOT_RAYS, seed=seed ^ 0x5EED, device_mesh=dm)
    source = mesh.emission if source is None else source
    B, _ = solvers.jacobi(ctx, ff.F, source, mesh.rho, tol=max(tol, 1e-3))
    e_p, _, own_p = solution_errors(ff.F, B, mesh.emission, PILOT_RAYS, mesh.area)
    rate = ff.rays / ff.seconds_trace if ff.seconds_trace > 0 else None
    info = {
        "pilot_rays": PILOT_RAYS,
        "pilot_error": e_p,
        "pilot_error_own_rays": own_p,
        "max_rays": MAX_RAYS,
        "pilot_rays_per_second": rate,
    }
    if not e_p > 0:
        # no indirect light reached any element in the pilot (or it is exact): no estimate to scale
        info.update(rays_needed=None, rays_per_element=FALLBACK_RAYS, predicted_error=None, capped=False)
        return FALLBACK_RAYS, info
    needed = rays_for_target(e_p, PILOT_RAYS, target_error)
    K = int(np.clip(needed, MIN_RAYS, MAX_RAYS))
    info.update(
        rays_needed=needed,
        rays_per_element=K,
        capped=needed > MAX_RAYS,
        predicted_error=float(e_p * math.sqrt(PILOT_RAYS / K)),
    )
    return K, info


def rays_for_target(err, K, target_error):
    """The K that brings an estimated error *err* at *K* rays per element to *target_error*
    (e ~ 1 / sqrt(K), see the module docstring)."""
    return int(min(math.ceil(K * (err / target_error) ** 2), 2**62))


def missed_message(target_error, err, err_own, K, N, rays_per_second, why):
    """The warning for a default K that missed the target (*why*: capped, or the pilot's
    prediction): what reaches the target, in rays per element, rays, seconds and elements, from
    this pass's own estimates. With e^2 = o^2 + q^2
    (o: from the rows' own rays, ~ 1 / K; q: carried in from the targets' errors, ~ 1 / (N K),
    see the module docstring): at N elements the target needs K* = K e^2 / t^2; at this pass's
    cost (N' K' = N K, so q stays) it needs K' = K o^2 / (t^2 - q^2), when t > q."""
    needed = rays_for_target(err, K, target_error)
    rays = N * needed
    secs = (
        (
            f", about {rays / rays_per_second:.3g} s of tracing at this pass's "
            f"{rays_per_second / 1e6:.2g} Mrays/s"
        )
        if rays_per_second
        else ""
    )
    q2 = max(err * err - err_own * err_own, 0.0)
    same = ""
    if target_error**2 > q2:
        k2 = int(min(math.ceil(K * err_own**2 / (target_error**2 - q2)), 2**62))
        if k2 > 0 and N * K // k2 >= 1:
            same = f"; for this pass's time, about {N * K // k2} elements with {k2} rays per element"
    return (
        f"target error {target_error:.1%} not reached: estimated indirect error {err:.1%} at {K} rays "
        f"per element ({why}); {target_error:.1%} needs about {needed} rays per element "
        f"({rays:.3g} rays for {N} elements{secs}){same}; or accept a target error of {err:.3g}"
    )


def default_solver(scene) -> str:
    """The solver a solve of *scene* gets when none is named: ``DEFAULT_SOLVER`` for every scene
    (the one place where a scene the stochastic pass could not carry would get ``"jacobi"``; there
    is none). Glossy and specular materials: both passes book emitter light that reached a diffuse
    surface by way of a mirror or a glossy lobe as indirect light, which the renderer's shadow rays
    do not recompute (radiosity/stochastic.py; tests/render/test_glossy_room.py). Point, spot,
    directional and environment lights: their first-pass deposit, radiosity/light_deposit.py, is
    the stored-F pass's source term and the stochastic pass's unshot power."""
    del scene  # every scene gets the same
    return DEFAULT_SOLVER


def solve(
    ctx,
    scene,
    elements=None,
    element_size=None,
    rays_per_element=None,
    solver=None,
    seed=0,
    tol=solvers.DEFAULT_TOLERANCE,
    max_iterations=solvers.DEFAULT_MAX_ITERATIONS,
    shoot_fraction=solvers.DEFAULT_SHOOT_FRACTION,
    target_error=DEFAULT_TARGET_ERROR,
    mesh=None,
    time_budget=None,
    adaptive=False,
    view_importance=False,
) -> Solution:
    """Run the radiosity pass on *scene* and return a :class:`Solution`.

    *elements* / *element_size*: the element target (see ``geometry.elements``); *rays_per_element*:
    K (default from *target_error*); *solver* (default :func:`default_solver`):
    ``"jacobi"`` (device, to relative tolerance *tol*)
    or ``"shooting"`` (Southwell, until *shoot_fraction* of the energy is distributed, plus the
    ambient term), both on a stored F, or ``"stochastic"`` (``stochastic``: stochastic Jacobi, no F
    and no pilot; *rays_per_element* x elements rays per iteration, stops at *target_error*,
    *time_budget* seconds or *max_iterations*); *seed* keys the Philox streams (same seed, same
    device => identical result). *adaptive*: solve first on a mesh of ``1 - ADAPTIVE_SHARE`` of
    the element count, refine where that solution varies most between neighbours
    (its reflected indirect light, ``geometry.refine``) up to the count, and solve on the
    refined mesh. *view_importance* (stochastic): rays where the scene's camera looks (Bekaert's
    view importance, ``stochastic`` module doc).
    """
    solver = default_solver(scene) if solver is None else solver
    if solver not in SOLVERS:
        raise RadiosityError(f"unknown solver {solver!r} (choose jacobi, shooting or stochastic)")
    check_scene_reflectance(scene)
    if adaptive and mesh is None and element_size is None:
        n = DEFAULT_ELEMENTS if elements is None else int(elements)
        kw = dict(rays_per_element=rays_per_element, solver=solver, seed=seed, tol=tol)
        kw.update(max_iterations=max_iterations, shoot_fraction=shoot_fraction, target_error=target_error)
        coarse = solve(ctx, scene, elements=max(1, round(n * (1 - ADAPTIVE_SHARE))), **kw)
        # what the renders interpolate from the mesh: the indirect light (two-pass, Rushmeier
        # and Reichert recompute the direct light per pixel), reflected: rho x H_indirect
        mesh = refine.refine_elements(coarse.mesh, coarse.mesh.rho * coarse.H_indirect, n)
    if solver == "stochastic":
        return stochastic.solve_scene(
            ctx,
            scene,
            elements=elements,
            element_size=element_size,
            mesh=mesh,
            rays_per_element=rays_per_element,
            seed=seed,
            target_error=target_error,
            time_budget=time_budget,
            max_iterations=max_iterations,
            view_importance=view_importance,
        )
    if view_importance:
        raise RadiosityError(f"view importance needs the stochastic solver (solver {solver!r})")
    if time_budget is not None:
        raise RadiosityError(f"a time budget needs the stochastic solver (solver {solver!r} has none)")
    t_all = time.perf_counter()
    pool_mark = _pool.mark(ctx)  # several devices: what each did of this pass (stats "devices")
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
        # several devices: the pool's members trace, each with its own copy (radiosity/pooled.py)
        dm = None if _pool.of(ctx) is not None else DeviceMesh(ctx, mesh)
    timings["bvh_upload"] = time.perf_counter() - t0
    # the non-area lights' direct light on the elements enters as a source term (light_deposit.py)
    t0 = time.perf_counter()
    H_lights = light_deposit.irradiance(ctx, mesh, seed=seed)
    source = mesh.emission if H_lights is None else (mesh.emission + mesh.rho * H_lights).astype(np.float32)
    if H_lights is not None:
        timings["light_deposit"] = time.perf_counter() - t0
    pilot = {}
    if rays_per_element is None:
        t0 = time.perf_counter()
        with launcher.host_phase("radiosity: pilot"):
            K, pilot = choose_rays_per_element(ctx, mesh, dm, seed, target_error, tol, source=source)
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
        B, info = solvers.jacobi(
            ctx, ff.F, source, mesh.rho, tol=tol, max_iterations=max_iterations, device_matrix=dmat
        )
    else:
        B, info = solvers.shooting(ff.F, source, mesh.rho, mesh.area, fraction=shoot_fraction)
    timings["solve"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # emitter light that came by way of a non-diffuse surface (L S+ D) is not what the renderer's
    # shadow rays recompute: it belongs with the indirect light the render methods take from here
    H_ext = ff.emitted_ext.astype(np.float32) if ff.emitted_ext is not None else 0.0
    H_direct = dmat.gather(E) - H_ext
    if H_lights is not None:
        H_direct = H_direct + H_lights.astype(H_direct.dtype)
    H_indirect = dmat.gather(B - E) + H_ext
    timings["gather"] = time.perf_counter() - t0
    err_ind, err_tot, err_own = solution_errors(ff.F, B, E, K, mesh.area)
    rays_per_second = float(ff.rays / ff.seconds_trace) if ff.seconds_trace > 0 else None
    reached = err_ind <= TARGET_SLACK * target_error
    if rays_per_element is None and not reached:
        why = (
            "the default's cap"
            if pilot.get("capped")
            else f"for which the pilot's {PILOT_RAYS} rays per element predicted "
            f"{pilot['predicted_error']:.1%}"
        )
        log.warning(missed_message(target_error, err_ind, err_own, K, N, rays_per_second, why))
        # (logging's last-resort handler prints it where nothing is configured)
    timings["total"] = time.perf_counter() - t_all
    rays = ff.rays
    stats = dict(
        solver=solver,
        seed=int(seed),
        n_elements=N,
        n_triangles=int(len(mesh.scene.triangles)),
        rays_per_element=K,
        rays=int(rays),
        escaped_rays=int(ff.escaped.sum()),
        absorbed_rays=int(ff.absorbed.sum()),
        escaped_fraction=float(ff.escaped.sum() / max(rays, 1)),
        nnz=ff.F.nnz,
        timings=timings,
        rays_per_second=rays_per_second,
        rel_error_indirect=err_ind,
        rel_error_total=err_tot,
        rel_error_indirect_own_rays=err_own,
        target_error=target_error,
        target_reached=bool(reached),
        rays_needed=rays_for_target(err_ind, K, target_error) if err_ind > 0 else None,
        pilot=pilot,
        # what the cut along contact lines made (geometry.split; None when nothing touches or
        # pierces another surface)
        split=getattr(mesh, "split_stats", None),
        devices=_pool.since(ctx, pool_mark),
        # how many elements each meshing rule made (geometry.elements.build_elements)
        element_rules=getattr(mesh, "element_rules", None),
    )
    if solver == "jacobi":
        stats.update(
            iterations=info["iterations"],
            residuals=[float(r) for r in info["residuals"]],
            error_bound=float(info["error_bound"]),
            relative_error_bound=float(info["relative_error_bound"]),
            converged=bool(info["converged"]),
            tolerance=tol,
        )
    else:
        stats.update(
            iterations=info["shots"],
            residuals=[float(r) for r in info["residuals"]],
            distributed=float(info["distributed"]),
            ambient=info["ambient"],
            converged=bool(info["converged"]),
            shoot_fraction=shoot_fraction,
        )
    sol = Solution.from_arrays(mesh, E, B, H_direct, H_indirect, stats, form_factors=ff)
    solution_bytes = sum(
        a.nbytes
        for a in (sol.E, sol.B, sol.H_direct, sol.H_indirect, sol.vertex_H_indirect, sol.vertex_B_reflected)
    ) + (
        sum(a.nbytes for a in (sol.vertex_H_indirect_back, sol.vertex_B_reflected_back)) if mesh.n_back else 0
    )
    total = ff.F.nbytes() + ff.counts.nbytes + mesh.nbytes() + solution_bytes
    stats["memory"] = dict(
        bytes_per_element=total / max(N, 1),
        total_bytes=int(total),
        form_factor_bytes=int(ff.F.nbytes()),
        mesh_bytes=int(mesh.nbytes()),
        solution_bytes=int(solution_bytes),
    )
    return sol

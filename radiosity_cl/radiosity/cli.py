"""``radiosity-cl solve SCENE -o solution.npz``: run the radiosity pass and save the solution.

Why: the first pass is view-independent and reusable; ``radiosity-cl render SCENE --solution
solution.npz`` picks the file up (and refuses one made for another scene).
"""

from __future__ import annotations

import json

from ..cli import add_define_argument, add_device_argument, parse_defines
from ..errors import RadiosityError
from . import DEFAULT_SOLVER, SOLVERS


def add_arguments(p):
    p.add_argument("scene", help="scene file (Mitsuba XML subset)")
    p.add_argument("-o", "--output", required=True, help="solution file to write (its name must end in .npz)")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--elements", type=int, default=None, help="approximate total number of elements (default 1000)"
    )
    g.add_argument(
        "--element-size", type=float, default=None, help="target element edge length (scene units)"
    )
    p.add_argument(
        "--rays-per-element",
        type=int,
        default=None,
        help="form-factor rays per element (default: chosen by a pilot pass for --target-error); "
        "stochastic: rays per iteration / elements (default 64)",
    )
    p.add_argument(
        "--target-error",
        type=float,
        default=None,
        help="relative error of the indirect irradiance (RMS over elements weighted by received "
        "power) that picks the default rays per element (0.05); stochastic: the estimated "
        "error at which the iterations stop",
    )
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default=None,
        help="jacobi / shooting on a stored form-factor matrix, or stochastic Jacobi (no matrix; "
        f"default {DEFAULT_SOLVER}; jacobi for a scene with point, spot, directional or "
        "environment lights, which only the stored-F pass deposits)",
    )
    p.add_argument(
        "--time",
        type=float,
        default=None,
        dest="time_budget",
        metavar="SECONDS",
        help="stochastic: stop the iterations before this many seconds of solve",
    )
    p.add_argument(
        "--view-importance",
        action="store_true",
        help="stochastic: shoot rays by power x view importance, where the scene's camera looks "
        "(Bekaert); the stop's estimated error is then weighted by the image",
    )
    p.add_argument(
        "--tolerance", type=float, default=None, help="Jacobi relative error bound to stop at (1e-4)"
    )
    p.add_argument(
        "--shoot-fraction",
        type=float,
        default=None,
        help="shooting: stop when this fraction of the energy is distributed (0.8)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the stats as JSON")
    add_device_argument(p)
    add_define_argument(p)


def check_arguments(args):
    """The numeric flags' ranges, named as flags (the library names its parameters instead)."""
    if args.elements is not None and args.elements < 1:
        raise RadiosityError(f"--elements must be >= 1 (got {args.elements})")
    if args.element_size is not None and not args.element_size > 0:
        raise RadiosityError(f"--element-size must be > 0 (got {args.element_size})")
    if args.rays_per_element is not None and args.rays_per_element < 1:
        raise RadiosityError(f"--rays-per-element must be >= 1 (got {args.rays_per_element})")
    if args.target_error is not None and not args.target_error > 0:
        raise RadiosityError(f"--target-error must be > 0 (got {args.target_error})")
    if args.time_budget is not None:
        if not args.time_budget > 0:
            raise RadiosityError(f"--time must be > 0 seconds (got {args.time_budget})")
        if args.solver not in (None, "stochastic"):
            raise RadiosityError("--time needs --solver stochastic")
    if getattr(args, "view_importance", False) and args.solver not in (None, "stochastic"):
        raise RadiosityError("--view-importance needs --solver stochastic")


def run(args) -> int:
    # imported when the command runs, not when its parser is built: `solve --help` stays free of
    # pyopencl and the scene loader (start-up time)
    from pathlib import Path

    import radiosity_cl

    from ..context import Context
    from ..errors import RadiosityError
    from ..output import check_writable
    from . import api

    check_arguments(args)
    # the file is an .npz archive whatever its name: a name that says otherwise is refused
    # rather than silently renamed, so the path printed and the path written are the same
    if Path(args.output).suffix.lower() != ".npz":
        raise RadiosityError(
            f"solution file {args.output}: the name must end in .npz (it is an .npz archive)"
        )
    check_writable(args.output, "solution file")
    defines = parse_defines(args.define)
    scene = radiosity_cl.load_file(args.scene, defines) if defines else radiosity_cl.load_file(args.scene)
    ctx = Context(args.device)
    kw = dict(
        elements=args.elements,
        element_size=args.element_size,
        rays_per_element=args.rays_per_element,
        solver=args.solver,
        seed=args.seed,
    )
    if args.target_error is not None:
        kw["target_error"] = args.target_error
    if args.tolerance is not None:
        kw["tol"] = args.tolerance
    if args.shoot_fraction is not None:
        kw["shoot_fraction"] = args.shoot_fraction
    if args.time_budget is not None:
        kw["time_budget"] = args.time_budget
    if args.view_importance:
        kw["view_importance"] = True
    sol = api.solve(ctx, scene, **kw)
    sol.save(args.output)
    s = sol.stats
    if args.json:
        out = {k: v for k, v in s.items() if k != "residuals"}
        out["residuals_last"] = s["residuals"][-5:]
        print(json.dumps(out, indent=2, default=float))
        return 0
    t = s["timings"]
    mem = s["memory"]
    if s["solver"] == "stochastic":
        _print_stochastic(s, args.output)
        return 0
    print(f"elements        : {s['n_elements']} ({s['n_triangles']} triangles)")
    print(
        f"rays            : {s['rays']} ({s['rays_per_element']} per element), escaped {s['escaped_rays']} "
        f"({s['escaped_fraction']:.3%}), absorbed {s['absorbed_rays']}"
    )
    if s["solver"] == "jacobi":
        print(
            f"solver          : jacobi, {s['iterations']} iterations, relative error bound "
            f"{s['relative_error_bound']:.2e}{'' if s['converged'] else '  (NOT CONVERGED)'}"
        )
    else:
        print(
            f"solver          : shooting, {s['iterations']} shots, {s['distributed']:.1%} of the "
            "energy distributed "
            f"(+ ambient correction)"
        )
    print(
        f"estimated error : indirect irradiance {s['rel_error_indirect']:.2%}, total "
        f"{s['rel_error_total']:.2%} "
        f"(relative, RMS over elements weighted by received power)"
    )
    p = s.get("pilot") or {}
    if p.get("rays_needed") is not None:
        print(
            f"pilot           : {p['pilot_error']:.2%} at {p['pilot_rays']} rays per element, so "
            f"{p['rays_needed']} for the target {s['target_error']:.1%}; traced {p['rays_per_element']}"
            f"{' (the cap)' if p['capped'] else ''}, predicted {p['predicted_error']:.2%}"
        )

    print(
        f"memory          : {mem['bytes_per_element']:.0f} bytes per element, "
        f"{mem['total_bytes'] / 2**20:.1f} MiB total"
    )
    rps = s["rays_per_second"]
    print(
        f"time            : {t['total']:.2f} s (meshing {t['meshing']:.2f}, BVH {t['bvh_upload']:.2f}, "
        f"pilot {t.get('pilot', 0.0):.2f}, trace {t['form_factor_trace']:.2f}"
        f"{f' @ {rps / 1e6:.2f} Mrays/s' if rps else ''}, assembly {t['form_factor_assembly']:.2f}, "
        f"solve {t['solve']:.2f})"
    )
    print(f"wrote           : {args.output}")
    return 0


def _print_stochastic(s, output):
    t, mem = s["timings"], s["memory"]
    rps = s["rays_per_second"]
    print(f"elements        : {s['n_elements']} ({s['n_triangles']} triangles)")
    print(
        f"solver          : stochastic Jacobi, {s['incremental_shots']} incremental shots + "
        f"{s['iterations']} iterations of {s['rays_per_iteration']} rays, {s['rays']} rays in all; "
        f"stopped by {s['stop']}"
    )
    print(
        f"estimated error : indirect irradiance {s['rel_error_indirect']:.2%} (relative, RMS over elements "
        f"weighted by received power, from the spread of the iterations; autocorrelation time "
        f"{s['autocorrelation_time']:.2f})"
    )
    print(
        f"memory          : {s['device_bytes_per_element']:.0f} device bytes per element of solver state; "
        f"{mem['bytes_per_element']:.0f} host bytes per element, "
        f"{mem['total_bytes'] / 2**20:.1f} MiB total"
    )
    print(
        f"time            : {t['total']:.2f} s (meshing {t['meshing']:.2f}, BVH {t['bvh_upload']:.2f}, "
        f"solve {t['solve']:.2f}, of which tracing {t['trace']:.2f}"
        f"{f' @ {rps / 1e6:.2f} Mrays/s' if rps else ''})"
    )
    print(f"wrote           : {output}")
